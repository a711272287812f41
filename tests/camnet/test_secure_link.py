"""Mutual TLS and the generated access control, between real zenoh peers on 127.0.0.1: a peer
without the lab's certificate delivers nothing, and a camera can speak only for itself."""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import replace
import shutil
import time

import pytest
import zenoh

from camnet import protocol as P
from camnet.flags import NETWORK_FLAGS
from camnet.keys import Lab, add_identity, init_lab
from camnet.network import NetworkError, NetworkSettings, Security, check_exposure, zenoh_config
from tests.support.net import free_port
from tests.support.wait import wait_until

LAB = Lab("lab", ("cam01", "cam02"), ("viewer",))
SETTLE = 1.0  # s for links and declarations to propagate


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    folder = tmp_path_factory.mktemp("keys") / "lab-keys"
    init_lab(folder, LAB)
    return folder


class Head:
    """A head-like peer: listens with TLS, records what reaches it."""

    def __init__(self, keys, port: int):
        self.endpoint = f"tls/127.0.0.1:{port}"
        self.session = zenoh.open(zenoh_config(listen=[self.endpoint], security=Security(keys, "head")))
        self.measurements: list[tuple[str, bytes]] = []
        self.alive: list[str] = []
        self._subs = [
            self.session.declare_subscriber(P.measurement_wildcard("lab"),
                                            lambda s: self.measurements.append((str(s.key_expr), s.payload.to_bytes()))),
            self.session.liveliness().declare_subscriber(P.liveliness_wildcard("lab"),
                                                         lambda s: self.alive.append(str(s.key_expr))),
        ]

    def close(self):
        self.session.close()


@pytest.fixture
def head(keys):
    h = Head(keys, free_port())
    yield h
    h.close()


def peer(keys, name: str, endpoint: str):
    return zenoh.open(zenoh_config(connect=[endpoint], security=Security(keys, name)))


def test_a_camera_speaks_for_itself_only(keys, head):
    with peer(keys, "cam01", head.endpoint) as cam:
        assert wait_until(lambda: cam.info.peers_zid())
        time.sleep(SETTLE)
        cam.put(P.measurement_key("lab", "cam01"), b"own")
        cam.put(P.measurement_key("lab", "cam02"), b"forged")
        own = cam.liveliness().declare_token(P.liveliness_key("lab", "cam01"))
        forged = cam.liveliness().declare_token(P.liveliness_key("lab", "cam02"))
        ghost = cam.liveliness().declare_token(P.liveliness_key("lab", "cam99"))
        answers = cam.declare_queryable(P.query_key("lab", "cam02"), lambda q: q.reply(q.key_expr, b"forged"))
        assert wait_until(lambda: head.measurements and head.alive)
        time.sleep(SETTLE)
        replies = list(head.session.get(P.query_key("lab", "cam02"), timeout=1.0))
        assert head.measurements == [(P.measurement_key("lab", "cam01"), b"own")]
        assert head.alive == [P.liveliness_key("lab", "cam01")]
        assert not [r for r in replies if r.ok is not None]
        for handle in (own, forged, ghost, answers):
            handle.undeclare()


def test_only_the_head_publishes_the_estimate(keys, head):
    seen: list[bytes] = []
    with peer(keys, "viewer", head.endpoint) as viewer, peer(keys, "cam01", head.endpoint) as cam:
        viewer.declare_subscriber(P.estimate_key("lab"), lambda s: seen.append(s.payload.to_bytes()))
        assert wait_until(lambda: len(viewer.info.peers_zid()) >= 1 and cam.info.peers_zid())
        time.sleep(SETTLE)
        cam.put(P.estimate_key("lab"), b"forged")
        head.session.put(P.estimate_key("lab"), b"real")
        assert wait_until(lambda: seen)
        time.sleep(0.5)
        assert seen == [b"real"]


def test_an_observer_cannot_publish(keys, head):
    with peer(keys, "viewer", head.endpoint) as viewer:
        assert wait_until(lambda: viewer.info.peers_zid())
        time.sleep(SETTLE)
        viewer.put(P.measurement_key("lab", "cam01"), b"forged")
        viewer.liveliness().declare_token(P.liveliness_key("lab", "cam01"))
        time.sleep(SETTLE)
        assert head.measurements == [] and head.alive == []


def _raw_tls_peer(endpoint: str, tls: dict):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    return zenoh.open(conf)


def _try_to_deliver(head: Head, session) -> None:
    time.sleep(SETTLE)
    session.put(P.measurement_key("lab", "cam01"), b"intruder")
    session.liveliness().declare_token(P.liveliness_key("lab", "cam01"))
    time.sleep(SETTLE)
    assert head.measurements == [] and head.alive == []
    assert not session.info.peers_zid(), "the link was accepted"


def test_a_peer_without_a_certificate_cannot_connect(keys, head):
    with _raw_tls_peer(head.endpoint, {"root_ca_certificate": str(keys / "ca.pem")}) as intruder:
        _try_to_deliver(head, intruder)


def test_a_peer_of_another_ca_cannot_connect(keys, head, tmp_path):
    other = tmp_path / "other"
    init_lab(other, LAB)
    with peer(other, "cam01", head.endpoint) as intruder:
        _try_to_deliver(head, intruder)


def test_a_peer_with_an_expired_certificate_cannot_connect(keys, head, tmp_path):
    stale = tmp_path / "stale"
    shutil.copytree(keys, stale)
    add_identity(stale, "cam01", "camera", days=1, not_before=dt.datetime.now(dt.timezone.utc) - dt.timedelta(days=3))
    tls = {"root_ca_certificate": str(stale / "ca.pem"), "enable_mtls": True,
           "connect_certificate": str(stale / "cam01.pem"), "connect_private_key": str(stale / "cam01.key"),
           "verify_name_on_connect": False}
    with _raw_tls_peer(head.endpoint, tls) as intruder:
        _try_to_deliver(head, intruder)


@pytest.mark.parametrize(("settings", "setting", "message"), [
    (NetworkSettings(listen=("tcp/0.0.0.0:7447",)), "listen", "tcp/0.0.0.0:7447 reaches beyond this machine"),
    (NetworkSettings(connect=("tcp/192.0.2.10:7447",)), "connect", "tcp/192.0.2.10:7447 reaches beyond"),
    (NetworkSettings(listen=("tcp/127.0.0.1:7447",), multicast_scouting=True), "multicast_scouting",
     "multicast scouting reaches beyond"),
    (NetworkSettings(listen=("tcp/127.0.0.1:7447",), keys="k"), "listen",
     "tcp/127.0.0.1:7447 is not encrypted: with {keys} every endpoint is tls"),
    (NetworkSettings(listen=("nonsense",)), "listen", "bad endpoint 'nonsense': expected <protocol>/<address>"),
])
def test_an_open_link_beyond_loopback_is_refused_in_one_line_in_the_users_words(settings, setting, message):
    """The library names settings; a command's flags (camnet.flags) or node.toml's keys say them."""
    node_toml = {"keys": 'keys = "DIR"', "insecure": "insecure = true"}  # labnode.config.NETWORK_WORDS
    for words, field, keys, insecure in ((None, setting, "keys", "insecure"),
                                         (NETWORK_FLAGS, NETWORK_FLAGS[setting], "--keys DIR", "--insecure"),
                                         (node_toml, setting, 'keys = "DIR"', "insecure = true")):
        with pytest.raises(NetworkError) as err:
            check_exposure(replace(settings, words=words or {}))
        said = str(err.value)
        assert said.startswith(f"{field}: {message.format(keys=keys)}") and "\n" not in said, said
        assert err.value.setting == setting and err.value.field == field
        if "reaches beyond" in message:
            assert "clusterhead keys init" in said and said.endswith(f"use them ({keys}), or accept an open link "
                                                                     f"({insecure})"), said
        if words is not NETWORK_FLAGS:  # no flag where the user gave none (the keys command's own aside)
            assert "--" not in said.replace("clusterhead keys init --scene SCENE --out DIR", ""), said
    again = err.value.in_words(NETWORK_FLAGS, source="node.toml")  # a command re-says a library's refusal
    assert str(again).startswith(f"node.toml: {NETWORK_FLAGS[setting]}: ")


def test_loopback_stays_open_and_insecure_warns():
    assert check_exposure(NetworkSettings(listen=("tcp/127.0.0.1:7447",), connect=("tcp/[::1]:7448",))) is None
    assert check_exposure(NetworkSettings(listen=("tcp/localhost:7447",))) is None
    warning = check_exposure(NetworkSettings(listen=("tcp/0.0.0.0:7447",), insecure=True))
    assert warning == ("INSECURE: listen tcp/0.0.0.0:7447 without keys: anyone who reaches it can read and forge "
                       "camnet messages (insecure)")
    flags = check_exposure(NetworkSettings(listen=("tcp/0.0.0.0:7447",), multicast_scouting=True, insecure=True,
                                           words=NETWORK_FLAGS))
    assert flags.startswith("INSECURE: --listen tcp/0.0.0.0:7447, --multicast-scouting without keys") \
        and flags.endswith("(--insecure)")
    assert check_exposure(NetworkSettings(listen=("tls/0.0.0.0:7447",), keys="k")) is None
