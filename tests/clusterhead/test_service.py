"""The head's tick: selection among alive cameras, fusion, and the zenoh edge with bad nodes."""

import time

import numpy as np
import pytest

from clusterhead.core.bayes import CameraModel
from camnet.presets import paper_fig9_scene
from clusterhead.core.planning import Head, HeadConfig
from clusterhead.live.link import NodeLink
from camnet import protocol as P
from camnet.network import zenoh_config
from tests.support.net import free_port


def measurement(scene, cid, truth, rng=None, width=640):
    cam = next(c for c in scene.cameras if c.id == cid)
    m = CameraModel.from_camera(cam, width, 480)
    u, depth = m.project(truth[None])
    col = float(u[0] + (rng.normal(0, 0.5) if rng is not None else 0.0))
    seen = depth[0] > 0 and -0.5 <= col <= width - 0.5
    return P.Measurement(room=scene.room.name, camera_id=cid, frame_index=1, timestamp=time.time(), seen=bool(seen),
                         center_col=col if seen else None, width_px=6.0 if seen else 0.0, image_width=width)


@pytest.mark.parametrize("localizer", ["linear", "visibility", "bayes"])
def test_a_tick_selects_among_alive_cameras_and_localizes(localizer):
    scene = paper_fig9_scene(np.random.default_rng(2))
    head = Head(scene, HeadConfig(k=3, method="greedy", localizer=localizer))
    alive = set(scene.camera_ids) - {"cam05", "cam06"}
    truth = scene.target.mean + np.array([3.0, -6.0])
    plan = head.plan(0.0, alive)
    assert len(plan.camera_ids) == 3 and set(plan.camera_ids) <= alive
    answers = {cid: measurement(scene, cid, truth) for cid in plan.camera_ids}
    fix = head.finish(plan, answers)
    err = np.linalg.norm(fix.mean - truth)
    prior_err = np.linalg.norm(scene.target.mean - truth)
    assert err < 0.5 * prior_err
    # The tracker now centres the next prior on the fix.
    nxt = head.tracker.prior(1 / 15)
    assert np.linalg.norm(nxt.mean - fix.mean) < 1.0
    assert np.trace(nxt.cov) < np.trace(scene.target.cov)


def test_the_bayes_pass_prepared_before_the_answers_gives_the_same_fix():
    """The head prepares the Bayes first pass while waiting for the frames (`prepare_fusion`);
    with the image sizes it was prepared for, the fix is the one computed from scratch, and with
    other sizes the preparation is not used."""
    from dataclasses import replace

    from clusterhead.core.planning import fuse

    scene = paper_fig9_scene(np.random.default_rng(4))
    head = Head(scene, HeadConfig(k=3, method="greedy", localizer="bayes"))
    sizes = {cid: (640, 480) for cid in scene.camera_ids}
    plan = head.plan(0.0, scene.camera_ids, sizes)
    assert plan.prepared is not None
    truth = scene.target.mean + np.array([-4.0, 5.0])
    answers = {cid: measurement(scene, cid, truth, np.random.default_rng(1)) for cid in plan.camera_ids}
    answers[plan.camera_ids[1]] = None  # one camera did not answer
    prepared = fuse(plan, answers, "bayes", sizes)
    scratch = fuse(replace(plan, prepared=None), answers, "bayes", sizes)
    np.testing.assert_allclose(prepared.mean, scratch.mean, rtol=1e-12)
    np.testing.assert_allclose(prepared.cov, scratch.cov, rtol=1e-12)
    assert prepared.seen == scratch.seen
    # Different sizes (a node reporting half resolution): prepared for 640 x 480, not reused.
    half = {cid: (320, 240) for cid in scene.camera_ids}
    other = fuse(plan, answers, "bayes", half)
    again = fuse(replace(plan, prepared=None), answers, "bayes", half)
    np.testing.assert_allclose(other.mean, again.mean, rtol=1e-12)


def test_no_camera_alive_means_no_plan():
    scene = paper_fig9_scene()
    assert Head(scene, HeadConfig()).plan(0.0, set()) is None


def test_nobody_seeing_keeps_the_prior_mean():
    scene = paper_fig9_scene()
    head = Head(scene, HeadConfig(k=2, localizer="visibility"))
    plan = head.plan(0.0, scene.camera_ids)
    fix = head.finish(plan, {cid: None for cid in plan.camera_ids})
    assert np.allclose(fix.mean, scene.target.mean) and np.allclose(fix.cov, scene.target.cov)
    assert not fix.informative and not head.tracker.tracking


def test_link_counts_and_drops_bad_answers_without_blocking():
    import zenoh

    scene = paper_fig9_scene()
    room = scene.room.name
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    truth = scene.target.mean
    with zenoh.open(zenoh_config(listen=[ep])) as head_s, zenoh.open(zenoh_config(connect=[ep])) as node_s:
        link = NodeLink(head_s, room, scene.camera_ids)
        replies = {
            "cam01": lambda q: q.reply(P.query_key(room, "cam01"), measurement(scene, "cam01", truth).to_bytes()),
            "cam02": lambda q: q.reply(P.query_key(room, "cam02"), b"\xff{not json"),
            "cam03": lambda q: q.reply(P.query_key(room, "cam03"), measurement(scene, "cam04", truth).to_bytes()),
            "cam04": lambda q: time.sleep(2.0),  # never answers in time
            "cam07": lambda q: q.reply_err(P.ErrorReply(code="no_frame", message="none yet").to_bytes()),
        }
        handles = [node_s.declare_queryable(P.query_key(room, cid), cb) for cid, cb in replies.items()]
        tokens = [node_s.liveliness().declare_token(P.liveliness_key(room, cid)) for cid in replies]
        tokens.append(node_s.liveliness().declare_token(P.liveliness_key(room, "intruder")))
        tokens.append(node_s.liveliness().declare_token(P.liveliness_key("elsewhere", "cam05")))
        alive = link.wait_for(replies, timeout=5.0)
        assert alive == set(replies)  # the intruder is not in the scene, cam05 is in another room
        time.sleep(0.2)
        assert link.stats.by_reason["node in another room"] >= 1
        t0 = time.monotonic()
        out = link.query({cid: P.MeasurementRequest() for cid in replies}, timeout=0.1)
        assert time.monotonic() - t0 < 1.5  # bounded by the 0.1 s timeout, not by the 2 s slow node
        assert out["cam01"] is not None and out["cam01"].camera_id == "cam01"
        assert out["cam02"] is None and out["cam03"] is None and out["cam04"] is None and out["cam07"] is None
        assert link.stats.malformed == 2 and link.stats.timeouts == 1 and link.stats.error_replies == 1
        assert link.stats.by_reason["malformed measurement"] == 1
        assert link.stats.by_reason["unexpected measurement"] == 1
        tokens[0].undeclare()
        deadline = time.monotonic() + 5
        while "cam01" in link.alive() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert "cam01" not in link.alive()
        assert [(e.camera_id, e.kind) for e in link.events if e.camera_id == "cam01"][-1] == ("cam01", "lost")
        link.close()
        for h in handles + tokens[1:]:
            h.undeclare()


def test_batch_estimators_equal_the_selection_cores_estimators():
    from clusterhead.core import localization
    from clusterhead.core.fusion import linear_batch, visibility_batch
    from clusterhead.core.geometry import RoomModel
    from clusterhead.core.metric import prepare_metric

    scene = paper_fig9_scene(np.random.default_rng(4))
    room = RoomModel.from_scene(scene)
    metric = prepare_metric(room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)
    cams = [2, 6, 9, 13]
    rng = np.random.default_rng(0)
    z = rng.normal(0, 20, (5, 4))
    seen = rng.random((5, 4)) > 0.4
    means, covs = linear_batch(metric, cams, z, seen)
    vmeans, vcovs = visibility_batch(room, scene.target, cams, z, seen)
    ca = room.cameras
    for t in range(5):
        ref = localization.linear_estimate(metric, cams, z[t], seen[t])
        assert np.allclose(means[t], ref.mean) and np.allclose(covs[t], ref.cov)
        variance = ca.noise_variance(scene.target.mean)[cams]
        vref = localization.visibility_aware_estimate(ca.position[cams], ca.a[cams], variance, scene.target,
                                                      z[t], seen[t])
        assert np.allclose(vmeans[t], vref.mean) and np.allclose(vcovs[t], vref.cov)


def test_occluder_priors_from_another_tracker_are_used_and_bad_ones_dropped():
    import zenoh

    from clusterhead.live.link import OccluderPriorFeed

    scene = paper_fig9_scene()
    room = scene.room.name
    ep = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(zenoh_config(listen=[ep])) as head_s, zenoh.open(zenoh_config(connect=[ep])) as other:
        link = NodeLink(head_s, room, scene.camera_ids)
        feed = OccluderPriorFeed(head_s, room, link.reporter)
        time.sleep(0.3)
        key = P.occluders_key(room)
        other.put(key, P.OccluderPriors(room, time.time(), ((50.0, 60.0),), (((90.0, 0.0), (0.0, 40.0)),)).to_bytes())
        bad = b'{"v":1,"type":"occluder_priors","room":"%s","timestamp":1.0,"means":[[1,2]],"covs":[[[1,2],[2,1]]]}'
        other.put(key, bad % room.encode())  # not positive definite
        deadline = time.monotonic() + 5
        while (feed.priors is None or link.stats.malformed < 1) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert feed.priors is not None and len(feed.priors) == 1
        assert np.allclose(feed.priors[0].mean, [50, 60])
        assert link.stats.by_reason["malformed occluder priors"] == 1
        link.close()


def test_run_refuses_bad_flags_in_one_line(tmp_path):
    import subprocess
    import sys

    from camnet.scene import save_scene

    path = tmp_path / "room.toml"
    save_scene(paper_fig9_scene(), path)
    ep = ["--listen", "tcp/127.0.0.1:1"]
    for args, key in ((["--k", "40", *ep], "--k"), (["--rerun", "spawn", *ep], "--rerun"),
                      (["--timeout-ms", "-5", *ep], "--timeout-ms"),
                      (["--connect", "nonsense"], "--connect"), ([], "--listen")):
        proc = subprocess.run([sys.executable, "-m", "clusterhead.cli", "run", "--scene", str(path),
                               "--duration", "0.1", *args], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (args, proc.stderr)
        assert proc.stderr.startswith(f"error: {key}") and "Traceback" not in proc.stderr, proc.stderr


def test_the_selection_is_kept_while_the_priors_stay_put_and_redone_when_they_change():
    scene = paper_fig9_scene()
    head = Head(scene, HeadConfig(k=3, localizer="bayes", track=False))
    alive = set(scene.camera_ids)
    first = head.plan(0.0, alive)
    second = head.plan(1 / 15, alive)
    assert not first.reused and second.reused and second.camera_ids == first.camera_ids
    assert second.time == 1 / 15  # the tracker is updated at the tick's own time
    # A lost camera that was selected, or an old selection, makes the head select again.
    third = head.plan(2 / 15, alive - {first.camera_ids[0]})
    assert not third.reused and first.camera_ids[0] not in third.camera_ids
    assert not head.plan(5.0, alive - {first.camera_ids[0]}).reused
    # New occluder priors too.
    head.occluder_priors = scene.moving_occluders.priors[:3]
    assert not head.plan(5.01, alive - {first.camera_ids[0]}).reused
    # The paper's linear estimator needs each tick's own metric: never reused.
    lin = Head(scene, HeadConfig(k=3, localizer="linear", track=False))
    lin.plan(0.0, alive)
    assert not lin.plan(1 / 15, alive).reused


def test_a_node_streaming_at_half_the_calibrated_resolution_is_rescaled():
    from dataclasses import replace as dc_replace

    from camnet.scene import Intrinsics

    scene = paper_fig9_scene(np.random.default_rng(2))
    cams = tuple(dc_replace(c, intrinsics=Intrinsics.from_fov(640, 480, c.fov)) for c in scene.cameras)
    scene = dc_replace(scene, cameras=cams)
    head = Head(scene, HeadConfig(k=3, localizer="visibility", track=False))
    truth = scene.target.mean + np.array([4.0, -5.0])
    plan = head.plan(0.0, scene.camera_ids)
    full = {cid: measurement(scene, cid, truth, width=640) for cid in plan.camera_ids}
    half = {}
    for cid, m in full.items():  # the same view at 320 px: columns about the left edge, halved
        half[cid] = dc_replace(m, image_width=320, center_col=(m.center_col + 0.5) / 2 - 0.5)
    a, b = head.finish(plan, full), head.finish(plan, half)
    assert np.allclose(a.mean, b.mean, atol=1e-6)


def test_the_frame_lock_is_not_delayed_by_one_late_capture():
    """A node busy when its frame came stamps it late; the next frames come on schedule again,
    so the head should not wait for them as if the whole clock had moved."""
    from clusterhead.core.framelock import FrameLock

    period = 1 / 15
    lock = FrameLock(period, margin=0.002)
    t0 = 1000.0
    for n in range(5):
        late = 0.015 if n == 4 else 0.0  # the last answer's frame was grabbed 15 ms late
        ts = t0 + n * period + late
        m = P.Measurement(room="r", camera_id="cam01", frame_index=n, timestamp=ts, seen=False, center_col=None,
                          width_px=0.0, image_width=640)
        lock.observe(["cam01"], {"cam01": m}, now=ts + 0.004)
    now = t0 + 4 * period + 0.02
    due = lock.due(["cam01"], now)
    assert due == pytest.approx(t0 + 5 * period + lock.margin, abs=1e-9)
    assert FrameLock(period).due(["cam02"], now) is None  # never answered: unknown
    # Asked when frame 5 is due, an answer with frame 4 is stale (its node had not processed 5).
    asked_at = t0 + 5 * period + 0.003
    old = P.Measurement(room="r", camera_id="cam01", frame_index=4, timestamp=t0 + 4 * period + 0.015, seen=False,
                        center_col=None, width_px=0.0, image_width=640)
    assert lock.stale(["cam01"], {"cam01": old}, asked_at) == ["cam01"]
    new = P.Measurement(room="r", camera_id="cam01", frame_index=5, timestamp=t0 + 5 * period, seen=False,
                        center_col=None, width_px=0.0, image_width=640)
    assert lock.stale(["cam01"], {"cam01": new}, asked_at) == []
