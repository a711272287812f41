"""Router hop: publish -> receive latency of a measurement-sized message from a node to a head,
directly (peer to peer, as one room runs today) and through a `clusterhead router` process (both
ends zenoh clients, as a lab of several rooms runs), each with and without the lab's mutual TLS.

Run: ``.venv/bin/python -m benchmarks.bench_router`` (``--messages N``, ``--rate HZ``, ``--json``).
Everything runs on 127.0.0.1: the node and the head are two sessions of this process (one clock,
so a message carries its send time), the router its own process. Figures go to docs/performance.md.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from camnet.access import init_lab_rooms, lab_rooms  # noqa: E402
from camnet.keys import Lab  # noqa: E402
from camnet.network import Security, zenoh_config  # noqa: E402

PAYLOAD_BYTES = 300  # a Measurement's size on the wire
KEY = "camnet/A/node/cam01/measurement"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _keys(folder: Path) -> Path:
    keys = folder / "lab-keys"
    init_lab_rooms(keys, lab_rooms([Lab("A", ("cam01",), ("viewer",)), Lab("B", ("cam09",))], routers=["router"]))
    return keys


def _router(endpoint: str, keys: Path | None) -> subprocess.Popen:
    args = [sys.executable, "-m", "clusterhead.cli", "router", "--listen", endpoint]
    if keys is not None:
        args += ["--keys", str(keys)]
    return subprocess.Popen(args, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _sessions(via_router: bool, tls: bool, keys: Path | None, port: int):
    """(node, head) sessions; through a router both connect to it as clients."""
    proto = "tls" if tls else "tcp"
    endpoint = f"{proto}/127.0.0.1:{port}"
    head_id, cam_id = ("head-A", "cam01")
    sec = (lambda name: Security(keys, name)) if tls else (lambda name: None)
    if via_router:
        head = zenoh.open(zenoh_config(connect=[endpoint], security=sec(head_id), mode="client"))
        node = zenoh.open(zenoh_config(connect=[endpoint], security=sec(cam_id), mode="client"))
    else:
        head = zenoh.open(zenoh_config(listen=[endpoint], security=sec(head_id)))
        node = zenoh.open(zenoh_config(connect=[endpoint], security=sec(cam_id)))
    return node, head


def measure(via_router: bool, tls: bool, keys: Path | None, messages: int, rate: float) -> dict:
    """Median and p99 publish -> receive latency (ms) over `messages` messages at `rate` Hz."""
    port = _free_port()
    router = _router(f"{'tls' if tls else 'tcp'}/127.0.0.1:{port}", keys if tls else None) if via_router else None
    if router is not None:
        time.sleep(1.5)  # the router process starts (a client's open waits for it anyway)
    node, head = _sessions(via_router, tls, keys, port)
    lat: list[float] = []
    done = threading.Event()

    def on_sample(sample) -> None:
        sent = struct.unpack_from("<q", sample.payload.to_bytes())[0]
        lat.append((time.perf_counter_ns() - sent) / 1e6)
        if len(lat) >= messages:
            done.set()

    try:
        sub = head.declare_subscriber(KEY, on_sample)
        pub = node.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.DROP, express=True)
        time.sleep(1.0)
        pad = b"\0" * (PAYLOAD_BYTES - 8)
        for _ in range(200):  # warm-up, not counted
            pub.put(struct.pack("<q", time.perf_counter_ns()) + pad)
            time.sleep(1.0 / rate)
        time.sleep(0.3)
        lat.clear()
        period = 1.0 / rate
        start = time.perf_counter()
        for i in range(messages + 50):
            while time.perf_counter() < start + i * period:
                time.sleep(min(period / 4, 0.0005))
            pub.put(struct.pack("<q", time.perf_counter_ns()) + pad)
            if done.is_set():
                break
        done.wait(5.0)
        sub.undeclare()
        pub.undeclare()
    finally:
        node.close()
        head.close()
        if router is not None:
            router.terminate()
            router.wait(20)
    got = sorted(lat[:messages])
    return {"path": "router" if via_router else "direct", "tls": tls, "messages": len(got),
            "median_ms": statistics.median(got), "p99_ms": got[min(len(got) - 1, int(0.99 * len(got)))],
            "max_ms": got[-1]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--messages", type=int, default=3000, help="messages per configuration (default 3000)")
    p.add_argument("--rate", type=float, default=500.0, help="messages per second (default 500)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        keys = _keys(Path(tmp))
        for via_router in (False, True):
            for tls in (False, True):
                rows.append(measure(via_router, tls, keys, args.messages, args.rate))
    if args.json:
        print(json.dumps({"messages": args.messages, "rate_hz": args.rate, "rows": rows}))
        return 0
    print(f"node -> head, {PAYLOAD_BYTES} B at {args.rate:g} Hz, {args.messages} messages each (127.0.0.1)")
    print(f"  {'path':<8} {'tls':<5} {'n':>6} {'median ms':>10} {'p99 ms':>8} {'max ms':>8}")
    for r in rows:
        print(f"  {r['path']:<8} {str(r['tls']).lower():<5} {r['messages']:>6} {r['median_ms']:>10.3f} "
              f"{r['p99_ms']:>8.3f} {r['max_ms']:>8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
