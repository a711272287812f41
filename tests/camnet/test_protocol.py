"""The wire contract: payloads round-trip, malformed input is refused, keys parse."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet import protocol as P

from camnet.network import zenoh_config


def measurement(**kw) -> P.Measurement:
    base = dict(room="lab", camera_id="cam1", frame_index=7, timestamp=1_700_000_000.25, seen=True,
                center_col=321.375, width_px=14.0, image_width=640, occluder_runs=[(10, 70), (400.5, 460)],
                node_version="0.1.0")
    base.update(kw)
    return P.Measurement(**base)


def estimate(**kw) -> P.Estimate:
    base = dict(room="lab", tick=3, timestamp=1_700_000_000.5, mean=[163.8, 111.4],
                cov=[[35.5, -43.5], [-43.5, 126.5]], cameras_asked=["c1", "c2", "c3"], cameras_seen=["c1", "c3"],
                method="linear")
    base.update(kw)
    return P.Estimate(**base)


PAYLOADS = [
    measurement(),
    measurement(seen=False, center_col=None, width_px=0.0, occluder_runs=[]),
    P.NodeInfo(room="lab", camera_id="cam1", resolution=(640, 480), source="v4l2:serial=ABC", fps=30.0,
               version="0.1.0", hostname="pc-1", scanline={"row_step": 4}),
    P.MeasurementRequest(),
    P.MeasurementRequest(timestamp=1_700_000_000.0, max_dt=0.05),
    P.ErrorReply(code="no_frame", message="not yet"),
    estimate(),
]


@pytest.mark.parametrize("payload", PAYLOADS, ids=lambda p: type(p).__name__)
def test_round_trip(payload):
    data = payload.to_bytes()
    assert type(payload).from_bytes(data) == payload
    assert P.decode(data) == payload
    d = json.loads(data)
    assert d["v"] == P.PROTOCOL_VERSION and d["type"] == payload.TYPE


def test_measurement_json_is_plain():
    d = json.loads(measurement().to_bytes())
    assert d["center_col"] == 321.375
    assert d["occluder_runs"] == [[10.0, 70.0], [400.5, 460.0]]


def test_unknown_fields_are_ignored_within_a_version():
    d = json.loads(measurement().to_bytes())
    d["exposure_us"] = 5000  # a newer node adds an optional field
    assert P.Measurement.from_bytes(json.dumps(d).encode()) == measurement()


def _mutate(**changes) -> bytes:
    d = json.loads(measurement().to_bytes())
    for k, v in changes.items():
        if v is KeyError:
            del d[k]
        else:
            d[k] = v
    return json.dumps(d).encode()


MALFORMED = {
    "empty": b"",
    "not json": b"{oops",
    "not utf-8": b"\xff\xfe",
    "array": b"[1, 2]",
    "NaN literal": measurement().to_bytes().replace(b"321.375", b"NaN"),
    "huge number": measurement().to_bytes().replace(b"321.375", b"1e999"),
    "other version": _mutate(v=2),
    "no version": _mutate(v=KeyError),
    "wrong type": _mutate(type="estimate"),
    "missing field": _mutate(timestamp=KeyError),
    "string column": _mutate(center_col="321"),
    "seen without column": _mutate(center_col=None),
    "column when not seen": _mutate(seen=False),
    "column outside image": _mutate(center_col=700.0),
    "bool frame index": _mutate(frame_index=True),
    "negative frame index": _mutate(frame_index=-1),
    "bad run": _mutate(occluder_runs=[[70, 10]]),
    "run not a pair": _mutate(occluder_runs=[[1, 2, 3]]),
    "runs not a list": _mutate(occluder_runs="0-10"),
    "camera id with slash": _mutate(camera_id="a/b"),
    "camera id wildcard": _mutate(camera_id="*"),
    "seen as string": _mutate(seen="true"),
    "too big": b"{" + b" " * (P.MAX_PAYLOAD_BYTES + 1) + b"}",
}


@pytest.mark.parametrize("data", list(MALFORMED.values()), ids=list(MALFORMED))
def test_malformed_measurements_raise_protocol_error(data):
    with pytest.raises(P.ProtocolError):
        P.Measurement.from_bytes(data)


@pytest.mark.parametrize("cov", [[[1, 2], [3, 4]], [[1, 0], [0, -1]], [[1, 5], [5, 1]], [[1, 0]], "eye"])
def test_estimate_rejects_bad_covariance(cov):
    with pytest.raises(P.ProtocolError):
        estimate(cov=cov)


def test_estimate_seen_must_be_asked():
    with pytest.raises(P.ProtocolError):
        estimate(cameras_seen=["c9"])


def test_protocol_error_is_a_value_error():
    assert issubclass(P.ProtocolError, ValueError)


def test_keys_and_parsing():
    assert P.measurement_key("lab", "cam1") == "camnet/lab/node/cam1/measurement"
    assert P.info_key("lab", "cam1") == "camnet/lab/node/cam1/info"
    assert P.query_key("lab", "cam1") == "camnet/lab/node/cam1/query"
    assert P.liveliness_key("lab", "cam1") == "camnet/lab/alive/cam1"
    assert P.estimate_key("lab") == "camnet/lab/estimate"
    assert P.measurement_wildcard("lab") == "camnet/lab/node/*/measurement"
    assert P.liveliness_wildcard() == "camnet/*/alive/*"
    for key in (P.measurement_key("r-2", "c.7"), P.info_key("r-2", "c.7"), P.query_key("r-2", "c.7"),
                P.liveliness_key("r-2", "c.7")):
        assert P.parse_key(key) == ("r-2", "c.7")
        assert P.camera_id_from_key(key) == "c.7"
    for bad in ("camnet/lab/estimate", "camnet/lab/node/c1", "other/lab/alive/c1", "camnet/lab/alive/*"):
        with pytest.raises(P.ProtocolError):
            P.camera_id_from_key(bad)
    for bad_name in ("", "a/b", "*", "**", "a b", "$x", "é"):
        with pytest.raises(P.ProtocolError):
            P.measurement_key("lab", bad_name)


def test_keys_are_valid_zenoh_key_expressions():
    import zenoh

    for key in (P.measurement_key("lab", "cam1"), P.measurement_wildcard(), P.liveliness_wildcard("lab"),
                P.query_wildcard("lab"), P.info_wildcard("lab"), P.estimate_key("lab")):
        assert str(zenoh.KeyExpr(key)) == key
    assert zenoh.KeyExpr(P.measurement_wildcard("lab")).intersects(zenoh.KeyExpr(P.measurement_key("lab", "c1")))


def test_parse_request_from_payload_or_parameters():
    assert P.parse_request(None, "") == P.MeasurementRequest()
    assert P.parse_request(b"", None) == P.MeasurementRequest()
    assert P.parse_request(None, "timestamp=12.5;max_dt=0.1") == P.MeasurementRequest(12.5, 0.1)
    req = P.MeasurementRequest(timestamp=3.0)
    assert P.parse_request(req.to_bytes(), "timestamp=9") == req  # the payload wins
    for bad in ("timestamp=abc", "frame=3", "timestamp=-1"):
        with pytest.raises(P.ProtocolError):
            P.parse_request(None, bad)
    with pytest.raises(P.ProtocolError):
        P.parse_request(b'{"v":1,"type":"measurement_request","timestamp":"soon"}')


def test_zenoh_config_is_explicit_peer_without_multicast():
    conf = zenoh_config(connect=["tcp/127.0.0.1:7447"], listen=["tcp/127.0.0.1:7448"])
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7448"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(zenoh_config(multicast_scouting=True).get_json("scouting/multicast/enabled")) is True
    with pytest.raises(P.ProtocolError, match="endpoint"):
        zenoh_config(connect=["127.0.0.1:7447"])


def test_center_row_is_optional_and_old_payloads_still_decode():
    old = measurement().to_bytes()
    assert "center_row" not in json.loads(old)  # a node that measures no row sends v1 as before
    assert P.Measurement.from_bytes(old).center_row is None
    with_row = measurement(center_row=251.25)
    d = json.loads(with_row.to_bytes())
    assert d["v"] == 1 and d["center_row"] == 251.25
    assert P.Measurement.from_bytes(with_row.to_bytes()) == with_row
    for bad, reason in ((dict(center_row=float("nan")), "finite"), (dict(center_row="12"), "number"),
                        (dict(seen=False, center_col=None, center_row=3.0), "null when seen is false"),
                        (dict(center_row=-3.0), ">= -0.5")):
        with pytest.raises(P.ProtocolError, match=reason):
            measurement(**bad)


def test_runs_with_feet_rows_are_optional_and_old_payloads_still_decode():
    old = measurement().to_bytes()
    assert "runs" not in json.loads(old)  # a node that does not send them speaks v1 as before
    assert P.Measurement.from_bytes(old).runs is None
    m = measurement(runs=((10.0, 20.0, 300.0), [30.0, 40.0], P.ForegroundRun(50.0, 60.0, None)))
    d = json.loads(m.to_bytes())
    assert d["v"] == 1 and d["runs"] == [[10.0, 20.0, 300.0], [30.0, 40.0], [50.0, 60.0]]
    back = P.Measurement.from_bytes(m.to_bytes())
    assert back == m and back.runs[0] == P.ForegroundRun(10.0, 20.0, 300.0) and back.runs[1].bottom_row is None
    assert json.loads(measurement(runs=()).to_bytes())["runs"] == []  # known: no foreground at all
    for bad, reason in (([[5.0, 3.0]], "0 <= start < end"), ([[0.0, 1e9]], "image_width"),
                        ([[1.0, 2.0, float("nan")]], "finite"), ([[1.0]], r"\[start, end\]"),
                        ("x", "list"), ([[1.0, 2.0, -3.0]], ">= -0.5")):
        with pytest.raises(P.ProtocolError, match=reason):
            measurement(runs=bad)


def test_node_info_says_whether_its_scan_reaches_the_floor():
    info = P.NodeInfo(room="lab", camera_id="c1", resolution=(640, 480), source="x", fps=30.0, version="1",
                      hostname="h")
    assert "foot_rows" not in json.loads(info.to_bytes())  # an older node: not said
    said = P.NodeInfo(**{**info.__dict__, "foot_rows": False})
    assert json.loads(said.to_bytes())["foot_rows"] is False and P.NodeInfo.from_bytes(said.to_bytes()) == said
    with pytest.raises(P.ProtocolError, match="true or false"):
        P.NodeInfo(**{**info.__dict__, "foot_rows": "no"})


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 639, allow_nan=False), st.floats(0.5, 100, allow_nan=False),
                          st.one_of(st.none(), st.floats(-0.5, 2000, allow_nan=False))), max_size=40))
def test_any_valid_runs_survive_the_wire(spans):
    """Law: every run list a node may send decodes to the very same runs, feet rows and unknowns alike."""
    runs = tuple((a, min(a + w, 640.0), b) for a, w, b in spans if a < min(a + w, 640.0))
    m = measurement(image_width=640, runs=runs)
    back = P.Measurement.from_bytes(m.to_bytes())
    assert back == m
    assert [(r.start, r.end, r.bottom_row) for r in back.runs] == [tuple(float(v) if v is not None else None
                                                                        for v in r) for r in runs]
