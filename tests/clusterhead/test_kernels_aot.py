"""The metric's kernels ahead of time (issue 22's cold start): the module built by
`clusterhead.kernels_aot` gives every selection the JIT gives, digit for digit, in a process that
never imports numba; a call with argument types it was not built for, or sources edited since the
build, fall back to the JIT."""

from __future__ import annotations

import json
import subprocess
import sys

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clusterhead import aot, kernels_aot
from clusterhead.core import kernels

_DTYPES = ("float64", "int64", "bool", "float32")


@st.composite
def _arrays(draw):
    dtype = draw(st.sampled_from(_DTYPES))
    shape = tuple(draw(st.lists(st.integers(1, 4), min_size=1, max_size=3)))
    a = np.zeros(shape, dtype)
    order = draw(st.sampled_from(["C", "F", "strided"]))
    if order == "F":
        a = np.asfortranarray(a)
    elif order == "strided":
        a = np.zeros(tuple(2 * s for s in shape), dtype)[tuple(slice(None, None, 2) for _ in shape)]
    if draw(st.booleans()):
        a.flags.writeable = False
    return a


_VALUES = st.one_of(_arrays(), st.floats(allow_nan=False), st.integers(-2**62, 2**62), st.booleans(),
                    st.builds(np.float64, st.floats(allow_nan=False)), st.builds(np.int64, st.integers(-9, 9)))


@settings(max_examples=300, deadline=None)
@given(_VALUES, _VALUES)
def test_an_export_takes_exactly_the_values_numba_would_type_as_its_arguments(value, other):
    """The law the dispatch rests on: a value matches the spec of numba's own type for it, and it
    matches another value's spec only when code compiled for that type is valid for it: the same
    scalar type, or an array of the same dtype and dimensions laid out as the type says ('A' takes
    every layout; a 1 x 1 array is both 'C' and 'F'), writeable where the type writes."""
    spec, other_spec = kernels.describe_type(numba.typeof(value)), kernels.describe_type(numba.typeof(other))
    assert kernels._matches(spec, value)
    t, u = numba.typeof(value), numba.typeof(other)
    if kernels._matches(other_spec, value):
        if isinstance(u, numba.types.Array):
            assert isinstance(t, numba.types.Array) and (t.dtype, t.ndim) == (u.dtype, u.ndim)
            contiguous = {"A": True, "C": value.flags.c_contiguous, "F": value.flags.f_contiguous}[u.layout]
            assert contiguous and (t.mutable or not u.mutable)
        else:
            assert t == u


def test_the_kernel_modules_import_without_numba_and_load_it_at_the_first_call():
    code = ("import sys\nfrom clusterhead.core import kernels, metric, selection\n"
            "print('numba' in sys.modules, kernels.mode())\n"
            "from camnet.presets import preset_scene\nfrom clusterhead.commands.select import scene_metric\n"
            "import numpy as np\nroom, build = scene_metric(preset_scene('paper-fig6', np.random.default_rng(1)), "
            "None, None)\nselection.greedy(build(), 3)\nprint('numba' in sys.modules, kernels.mode())\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    assert out == ["False", "None", "True", "jit"]


@pytest.mark.process
def test_the_module_built_ahead_of_time_selects_what_the_jit_selects(tmp_path):
    meta = kernels_aot.build(tmp_path)
    assert (tmp_path / meta["file"]).exists() and meta["exports"]
    assert kernels_aot.check(tmp_path) == []  # fresh processes: AOT without numba, every selection equal

    # An edited kernel file (another hash): the JIT, not a module built from other sources.
    sidecar = tmp_path / aot.SIDECAR
    stale = json.loads(sidecar.read_text())
    stale["sources"] = "0" * 64
    sidecar.write_text(json.dumps(stale))
    fresh = kernels_aot.run_fresh("aot", tmp_path)
    assert fresh["mode"] == "jit" and fresh["numba"]


def test_a_module_built_for_other_sources_another_numpy_or_another_cpu_is_not_loaded(tmp_path):
    """The sidecar's checks, before the extension is opened: each mismatch alone means the JIT."""
    (tmp_path / "broken.so").write_bytes(b"not an extension module")
    good = {"file": "broken.so", "sources": aot.sources_checksum(), "numpy": np.__version__, "cpu": aot.cpu_id(),
            "exports": {}}
    for field, other in (("sources", "x"), ("numpy", "0.0"), ("cpu", "x86_64:00000000"), (None, None)):
        meta = dict(good) if field is None else {**good, field: other}
        (tmp_path / aot.SIDECAR).write_text(json.dumps(meta))
        assert aot.current_module(tmp_path) is None  # a mismatch, or (all matching) a file that is no module
        assert not aot.load(tmp_path)
