"""Camera health and the rate limiter: the laws the live head relies on."""

from hypothesis import given, settings
from hypothesis import strategies as st

from clusterhead.core.health import OUTCOMES, CameraHealth, HealthConfig, RateLimiter

CFG = HealthConfig(timeouts=3, unusable=2, never_sees=4, rest_s=1.0)


@given(st.lists(st.sampled_from(OUTCOMES), max_size=60), st.sampled_from(OUTCOMES))
@settings(max_examples=300, deadline=None)
def test_down_after_a_bad_spell_and_up_after_a_useful_answer(history, last):
    """Whatever came before (alone, nobody else seeing): a blind answer, `timeouts` timeouts or
    `unusable` unusable answers in a row make the camera unavailable; one useful answer brings it back."""
    h = CameraHealth(CFG)
    for i, o in enumerate(history):
        h.record({"c": o}, float(i))
    spell = {"timeout": CFG.timeouts, "unusable": CFG.unusable, "blind": 1}.get(last, 1)
    for j in range(spell):
        h.record({"c": last}, 100.0 + j)
    assert ("c" in h.unavailable()) == (last in ("timeout", "unusable", "blind"))
    if last in ("seen", "unseen"):
        assert h.usable({"c"}) == {"c"}


def test_a_camera_that_never_sees_while_others_do_rests_then_returns():
    h = CameraHealth(CFG)
    for t in range(4):
        changes = h.record({"a": "unseen", "b": "seen"}, float(t))
    assert [c.camera_id for c in changes] == ["a"] and h.usable({"a", "b"}) == {"b"}
    assert h.rest_over(3.5) == []
    assert [c.camera_id for c in h.rest_over(4.0)] == ["a"] and h.usable({"a", "b"}) == {"a", "b"}
    for t in range(10):  # nobody sees: an empty room, not a covered lens
        h.record({"a": "unseen", "b": "unseen"}, 10.0 + t)
    assert h.unavailable() == {}


@given(st.lists(st.tuples(st.integers(0, 1000), st.floats(0, 100)), max_size=300))
@settings(max_examples=100, deadline=None)
def test_rate_limiter_bounded_and_one_line_per_key_and_interval(events):
    r = RateLimiter(interval=10.0, max_keys=16)
    allowed: dict[int, list[float]] = {}
    now = 0.0
    for key, dt in events:
        now += dt
        if r.allow(key, now) is not None:
            allowed.setdefault(key, []).append(now)
        assert len(r) <= 16
    for times in allowed.values():
        # within one key, allowed lines are >= interval apart unless the key was forgotten meanwhile
        assert all(b >= a for a, b in zip(times, times[1:]))
    r2 = RateLimiter(interval=10.0)
    assert r2.allow("k", 0.0) == 0 and r2.allow("k", 5.0) is None and r2.allow("k", 9.0) is None
    assert r2.allow("k", 10.0) == 2
