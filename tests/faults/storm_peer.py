"""A local process that storms one camera's queryables (issue 24's query storm): `python -m
tests.faults.storm_peer ENDPOINT ROOM CAMERA SECONDS` connects to ENDPOINT and, from four threads,
sends measurement, info and clock queries (every seventh one malformed) as fast as it can without
waiting for the answers; it prints one JSON line: the queries sent and the replies received (a
query that timed out may have two: zenoh's timeout and a late answer)."""

from __future__ import annotations

import json
import sys
import threading
import time

import zenoh

from camnet import protocol as P
from camnet.network import zenoh_config

THREADS = 4


def main(endpoint: str, room: str, camera: str, seconds: float) -> None:
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    keys = [P.query_key(room, camera), P.info_key(room, camera), P.clock_key(room, camera)]
    counts = {"sent": 0, "answers": 0}
    lock = threading.Lock()

    def on_reply(reply) -> None:
        with lock:
            counts["answers"] += 1

    def storm() -> None:
        end = time.monotonic() + seconds
        i = 0
        while time.monotonic() < end:
            session.get(keys[i % 3], on_reply, payload=b"junk" if i % 7 == 0 else None, timeout=0.5)
            i += 1
        with lock:
            counts["sent"] += i

    threads = [threading.Thread(target=storm) for _ in range(THREADS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    time.sleep(0.6)  # the last answers
    print(json.dumps(counts), flush=True)
    session.close()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]))
