"""Soak: a `clusterhead run` and 16 log-replay nodes for an hour; the memory (RSS, from /proc) of
the head and of every node, and the tick rate, against time.

    python benchmarks/bench_soak.py [--minutes 60] [--cameras 16] [--processes 16] [--fps 15]
                                    [--sample-every 5] [--out out/bench-soak]

The lab is `benchmarks.scale`'s (the demo room, N cameras along its walls, the target walking an
ellipse), logged for 8 s and served by `labnode replay-measurements --loop` (the cameras dealt over
--processes processes, one per camera by default), so the run can last any time without a log
growing. The head is a real `clusterhead run` process; the tick rate is what a real subscriber
counts of its estimates, per window (a minute by default). Writes `soak.json` (every sample, the
windows, the figures, the machine's load) and `soak.png` (RSS and tick rate against minutes) to
--out.

Goals (issue 24): RSS of the head and of each node grows by at most 10% from the end of minute 1 to
the end of the run; every later minute's tick rate within 2% of the first minute's.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.scale import T0, make_lab  # noqa: E402
from camnet import protocol as P  # noqa: E402
from camnet.network import zenoh_config  # noqa: E402
from camnet.scene import load_scene  # noqa: E402
from clusterhead.offline.nodes import free_port, start_log_nodes, stop_nodes, with_parent  # noqa: E402

RSS_GROWTH_GOAL = 0.10  # fraction, end of minute 1 -> end of the run
RATE_GOAL = 0.02  # fraction, each later window's tick rate against the first's
LOG_SECONDS = 8.0  # s of logged walk, looped (the ellipse's period: the walk loops seamlessly)


@dataclass(frozen=True)
class SoakSettings:
    seconds: float = 3600.0  # s of measured run (after the warm-up)
    cameras: int = 16
    processes: int = 16  # node processes the cameras are dealt over
    fps: float = 15.0
    sample_every: float = 5.0  # s between RSS samples
    window: float = 60.0  # s per tick-rate window ("minute")
    warmup: float = 10.0  # s after the first estimate before the clock starts (nodes still appearing)


@dataclass
class Sample:
    t: float  # s since the start of the measured run
    head_kb: int
    nodes_kb: list[int]  # per node process, in start order


@dataclass
class SoakResult:
    settings: SoakSettings
    samples: list[Sample] = field(default_factory=list)
    rates: list[float] = field(default_factory=list)  # estimates/s per full window
    head_summary: dict = field(default_factory=dict)
    load: tuple[float, float] = (0.0, 0.0)  # 5-minute load average at the start and at the end
    cpus: int = 0

    def baseline(self) -> Sample:
        """The sample at the end of the first window (minute 1): what growth is measured from."""
        return min(self.samples, key=lambda s: abs(s.t - self.settings.window))

    def rss_growth(self) -> tuple[float, list[float]]:
        """(head, per node) RSS growth, the end of the first window to the last sample (fraction)."""
        base, last = self.baseline(), self.samples[-1]
        nodes = [b and (e - b) / b for b, e in zip(base.nodes_kb, last.nodes_kb)]
        return (last.head_kb - base.head_kb) / base.head_kb, nodes

    def growth_per_hour(self) -> tuple[float, list[float]]:
        """(head, per node) RSS slope after the first window (least squares), as a fraction of the
        first window's RSS an hour: what a short run says of an hour-long one."""
        after = [s for s in self.samples if s.t >= self.settings.window]
        base = self.baseline()
        if len(after) < 3 or after[-1].t - after[0].t <= 0:
            return math.nan, []
        t = np.array([s.t for s in after]) / 3600.0
        head = np.polyfit(t, [s.head_kb for s in after], 1)[0] / base.head_kb
        nodes = [np.polyfit(t, [s.nodes_kb[i] for s in after], 1)[0] / (base.nodes_kb[i] or 1)
                 for i in range(len(base.nodes_kb))]
        return float(head), [float(x) for x in nodes]

    def rate_deviation(self) -> float:
        """The largest |rate - first rate| / first rate over the later windows (fraction)."""
        if len(self.rates) < 2 or not self.rates[0]:
            return math.nan
        return max(abs(r - self.rates[0]) / self.rates[0] for r in self.rates[1:])

    def figures(self) -> dict:
        head, nodes = self.rss_growth()
        head_slope, node_slopes = self.growth_per_hour()
        dev = self.rate_deviation()
        worst = max(nodes) if nodes else 0.0
        return {"head_rss_growth": round(head, 4), "node_rss_growth_max": round(worst, 4),
                "head_rss_growth_per_hour": round(head_slope, 4),
                "node_rss_growth_per_hour_max": round(max(node_slopes), 4) if node_slopes else None,
                "head_rss_mb": [round(self.baseline().head_kb / 1024, 1), round(self.samples[-1].head_kb / 1024, 1)],
                "node_rss_mb_max": round(max(self.samples[-1].nodes_kb) / 1024, 1) if nodes else 0.0,
                "rate_first": round(self.rates[0], 3) if self.rates else None,
                "rate_min": round(min(self.rates), 3) if self.rates else None,
                "rate_max": round(max(self.rates), 3) if self.rates else None,
                "rate_deviation": round(dev, 4),
                "rss_goal_met": head <= RSS_GROWTH_GOAL and worst <= RSS_GROWTH_GOAL,
                "rate_goal_met": bool(dev <= RATE_GOAL)}


def rss_kb(pid: int) -> int:
    """The resident set of a process, kB (0 once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


class EstimateCounter:
    """A subscriber of the room's estimates on its own session: arrival times (monotonic s)."""

    def __init__(self, endpoint: str, room: str):
        self.times: list[float] = []
        self._lock = threading.Lock()
        self._session = zenoh.open(zenoh_config(connect=[endpoint]))
        self._sub = self._session.declare_subscriber(P.estimate_key(room), self._on)

    def _on(self, sample) -> None:
        with self._lock:
            self.times.append(time.monotonic())

    def count(self, start: float, end: float) -> int:
        with self._lock:
            return sum(start <= t < end for t in self.times)

    def first(self) -> float | None:
        with self._lock:
            return self.times[0] if self.times else None

    def close(self) -> None:
        self._sub.undeclare()
        self._session.close()


def start_head(scene: Path, endpoint: str, fps: float, seconds: float, workdir: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "clusterhead.cli", "run", "--scene", str(scene), "--listen", endpoint,
            "--rate", str(fps), "--duration", str(seconds), "--summary-json", str(workdir / "head.json")]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(workdir / "head.log", "wb") as out:
        return subprocess.Popen(with_parent(argv), stdout=out, stderr=subprocess.STDOUT, env=env, cwd=ROOT)


def run_soak(settings: SoakSettings, workdir: Path, progress=print) -> SoakResult:
    """One soak run in `workdir` (the lab's files, the head's and nodes' logs)."""
    workdir.mkdir(parents=True, exist_ok=True)
    scene_path, logs = make_lab(workdir / "lab", settings.cameras, settings.fps, LOG_SECONDS)
    room = load_scene(scene_path).room.name
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    result = SoakResult(settings, load=(os.getloadavg()[1], 0.0), cpus=os.cpu_count() or 0)
    counter = EstimateCounter(endpoint, room)
    total = settings.seconds + settings.warmup + 60.0  # the head ends by itself should this process die
    head = start_head(scene_path, endpoint, settings.fps, total, workdir)
    shift = int(math.ceil(time.time() + 3.0 - T0))
    nodes = start_log_nodes(sorted(logs.glob("*.jsonl")), endpoint, workdir, processes=settings.processes,
                            shift=shift, extra=["--loop"])
    try:
        deadline = time.monotonic() + 60.0
        while counter.first() is None:
            if time.monotonic() > deadline or head.poll() is not None:
                raise RuntimeError(f"no estimate within 60 s; see {workdir / 'head.log'}")
            time.sleep(0.1)
        t0 = counter.first() + settings.warmup
        time.sleep(max(0.0, t0 - time.monotonic()))
        _measure(settings, result, t0, head.pid, [n.proc.pid for n in nodes.values()], counter, progress)
    finally:
        stop_nodes(nodes)
        if head.poll() is None:
            head.terminate()
        try:
            head.wait(30)
        except subprocess.TimeoutExpired:
            head.kill()
        counter.close()
    summary = workdir / "head.json"
    result.head_summary = json.loads(summary.read_text()) if summary.is_file() else {}
    result.load = (result.load[0], os.getloadavg()[1])
    return result


def _measure(settings: SoakSettings, result: SoakResult, t0: float, head: int, nodes: list[int],
             counter: EstimateCounter, progress) -> None:
    next_window = t0 + settings.window
    end = t0 + settings.seconds
    while True:
        now = time.monotonic()
        result.samples.append(Sample(round(now - t0, 2), rss_kb(head), [rss_kb(p) for p in nodes]))
        while now >= next_window and next_window <= end + 1e-6:
            result.rates.append(counter.count(next_window - settings.window, next_window) / settings.window)
            s = result.samples[-1]
            lo, hi = min(s.nodes_kb) / 1024, max(s.nodes_kb) / 1024
            progress(f"  {(next_window - t0) / 60:6.1f} min: {result.rates[-1]:6.2f} ticks/s, head "
                     f"{s.head_kb / 1024:6.1f} MB, nodes {lo:5.1f}-{hi:5.1f} MB")
            next_window += settings.window
        if now >= end:
            return
        time.sleep(max(0.0, min(settings.sample_every, end - now)))


def plot(result: SoakResult, path: Path) -> None:
    import matplotlib  # the plot only, after the run: the soak test and a bare run need no matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after choosing the headless backend

    t = [s.t / 60 for s in result.samples]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    ax1.plot(t, [s.head_kb / 1024 for s in result.samples], lw=2, label="head")
    for i in range(len(result.samples[0].nodes_kb)):
        ax1.plot(t, [s.nodes_kb[i] / 1024 for s in result.samples], lw=0.8, alpha=0.6,
                 label="nodes" if i == 0 else None)
    ax1.set_ylabel("RSS (MB)")
    ax1.legend(loc="lower right")
    ax1.grid(alpha=0.3)
    w = result.settings.window / 60
    ax2.step([w * i for i in range(len(result.rates) + 1)], result.rates + result.rates[-1:], where="post",
             label="estimates/s")
    if result.rates:
        for f in (1 - RATE_GOAL, 1 + RATE_GOAL):
            ax2.axhline(result.rates[0] * f, color="grey", ls="--", lw=0.8)
    ax2.set_xlabel("minutes")
    ax2.set_ylabel("tick rate (per window)")
    ax2.grid(alpha=0.3)
    s = result.settings
    fig.suptitle(f"soak: head + {s.cameras} log-replay cameras in {s.processes} processes at {s.fps:g} fps")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write(result: SoakResult, out: Path, command: str) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    doc = {"command": command, "settings": asdict(result.settings), "figures": result.figures(),
           "rates": result.rates, "load_5min": list(result.load), "cpus": result.cpus,
           "head_summary": {k: result.head_summary.get(k) for k in ("ticks", "failed_ticks", "latency_ms")},
           "samples": [asdict(s) for s in result.samples]}
    (out / "soak.json").write_text(json.dumps(doc, indent=1))
    plot(result, out / "soak.png")
    return doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="measured minutes (default 60)")
    ap.add_argument("--cameras", type=int, default=16)
    ap.add_argument("--processes", type=int, default=16, help="node processes (default: one per camera)")
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--sample-every", type=float, default=5.0, metavar="S")
    ap.add_argument("--window", type=float, default=60.0, metavar="S", help="tick-rate window (default 60 s)")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench-soak")
    args = ap.parse_args(argv)
    settings = SoakSettings(args.minutes * 60.0, args.cameras, min(args.processes, args.cameras), args.fps,
                            args.sample_every, args.window)
    print(f"soak: {settings.seconds / 60:g} min, {settings.cameras} cameras in {settings.processes} processes, "
          f"{settings.fps:g} fps; load {os.getloadavg()[1]:.1f} on {os.cpu_count()} CPUs")
    result = run_soak(settings, args.out / "run")
    doc = write(result, args.out, " ".join(["python", "benchmarks/bench_soak.py", *(argv or sys.argv[1:])]))
    f = doc["figures"]
    print(f"head RSS {f['head_rss_mb'][0]} -> {f['head_rss_mb'][1]} MB ({f['head_rss_growth']:+.1%}), nodes' "
          f"largest growth {f['node_rss_growth_max']:+.1%} (goal <= {RSS_GROWTH_GOAL:.0%}): "
          f"{'met' if f['rss_goal_met'] else 'NOT met'}")
    print(f"RSS slope after minute 1, as a share of it an hour: head {f['head_rss_growth_per_hour']:+.1%}, nodes' "
          f"largest {f['node_rss_growth_per_hour_max']:+.1%}")
    print(f"tick rate first window {f['rate_first']}/s, range {f['rate_min']}-{f['rate_max']}, largest deviation "
          f"{f['rate_deviation']:.2%} (goal <= {RATE_GOAL:.0%}): {'met' if f['rate_goal_met'] else 'NOT met'}")
    print(f"load (5 min) {result.load[0]:.1f} -> {result.load[1]:.1f}; wrote {args.out / 'soak.json'}, "
          f"{args.out / 'soak.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
