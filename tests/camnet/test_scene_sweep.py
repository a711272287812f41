"""A property sweep over the scene file: every generated file is accepted, or refused with one
SceneError line that names the key — never another exception, never a silent change of value."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camnet.scene import SceneError, scene_from_dict, scene_to_toml, parse_scene

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "paper-fig9.toml"
BASE = tomllib.loads(EXAMPLE.read_text())
BASE["cameras"][1]["room"] = "hall"  # a shared camera (its home room's node serves it): the sweep mutates it too


def _paths(node, prefix=()):
    """Every leaf of the parsed TOML, as a path of keys and indices."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list) and node and isinstance(node[0], dict):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))
    else:
        yield prefix


LEAVES = sorted(set(_paths(BASE)), key=str)

junk = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**12, max_value=10**12),
    st.booleans(),
    st.text(max_size=8),
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=4),
    st.lists(st.lists(st.floats(min_value=-1e4, max_value=1e4), min_size=2, max_size=2), max_size=5),
    st.dictionaries(st.sampled_from(["mean", "cov", "x", "center", "radius"]), st.floats(), max_size=2),
)


def _set(doc, path, value):
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


def _key_of(path) -> str:
    out = ""
    for k in path:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else k)
    return out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(LEAVES), value=junk)
@pytest.mark.slow  # a sweep of 300 mutated scenes
def test_a_mutated_scene_is_accepted_or_refused_in_one_line(path, value):
    doc = copy.deepcopy(BASE)
    _set(doc, path, value)
    try:
        scene = scene_from_dict(doc, "room.toml")
    except SceneError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith("room.toml")
        top = _key_of(path).split(".")[0].split("[")[0]
        assert top in text, f"{text!r} does not name {top!r}"
        return
    # accepted: it must round-trip through the file format unchanged
    again = parse_scene(scene_to_toml(scene), "again.toml")
    assert again.camera_ids == scene.camera_ids
    for a, b in zip(again.cameras, scene.cameras):
        assert np.allclose(a.position, b.position) and math.isclose(a.theta, b.theta, abs_tol=1e-9)
        assert math.isclose(a.sigma_o, b.sigma_o, rel_tol=1e-9, abs_tol=1e-12)
        assert a.home_room == b.home_room
    assert np.allclose(again.target.cov, scene.target.cov)


@settings(max_examples=150, deadline=None)
@given(path=st.sampled_from(LEAVES))
def test_a_missing_or_unknown_key_is_refused_in_one_line(path):
    doc = copy.deepcopy(BASE)
    node = doc
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]
    node["surplus_key"] = 1
    try:
        scene_from_dict(doc, "room.toml")
    except SceneError as exc:
        assert "\n" not in str(exc)
    else:
        raise AssertionError("an unknown key was accepted")
