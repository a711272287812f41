"""A short soak (`benchmarks/bench_soak.py`, a minute instead of an hour): a real `clusterhead run`
and 16 log-replay cameras (`labnode replay-measurements --loop`, 4 processes); the head's and every
node's RSS (/proc) must not grow and the tick rate a real subscriber counts must stay flat.

The hour-long run is the benchmark's (docs/performance.md, "Soak"); here the bounds are a short
run's on a shared 2-core machine: RSS growth within 10% from the end of the first window to the
end, every window's rate within 10% of the first's and at least 60% of the frame rate. A minute's
RSS slope is no projection of an hour's (the head grows about 1.5 MB in its first two minutes,
then stays flat): the loop's own objects are held flat tick by tick in
tests/clusterhead/test_loop_memory.py."""

from __future__ import annotations

import pytest

from benchmarks.bench_soak import SoakSettings, run_soak

RSS_GROWTH = 0.10
RATE_SPREAD = 0.10


@pytest.mark.process  # head and node processes (benchmarks.bench_soak.run_soak)
@pytest.mark.slow
def test_a_minute_of_head_and_16_cameras_keeps_memory_and_tick_rate_flat(tmp_path):
    settings = SoakSettings(seconds=60.0, cameras=16, processes=4, fps=15.0, sample_every=2.0, window=15.0,
                            warmup=8.0)
    result = run_soak(settings, tmp_path, progress=lambda line: None)
    assert len(result.rates) == 4 and len(result.samples) >= 25
    head, nodes = result.rss_growth()
    assert head <= RSS_GROWTH, f"head RSS grew {head:.1%}: {[s.head_kb for s in result.samples]}"
    assert len(nodes) == 4 and max(nodes) <= RSS_GROWTH, f"node RSS grew {max(nodes):.1%}"
    assert min(result.rates) >= 0.6 * settings.fps, result.rates
    assert result.rate_deviation() <= RATE_SPREAD, result.rates
    assert result.head_summary["failed_ticks"] == 0 and result.head_summary["ticks"] > 0
