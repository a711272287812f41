"""Finishing a saved Rerun file (`save:FILE.rrd`), also when the disk filled while it was written.

Rerun's file writer (its own thread) stops at the first failed write: it logs that once, the
recording stream goes on accepting data it drops, and the head goes on estimating (the file is a
record of the run, not its purpose). At the end the flush fails; then the file holds every chunk
written before the disk filled and a torn last one, and no footer (`rerun rrd verify` refuses it,
`rerun rrd print` and the viewer read it). `finish_saved` then rewrites it in place, in the space
it already holds: completed by `rerun rrd merge` (a footer: verify passes) when that is no larger,
else cut back to its last whole message by `rerun rrd route` (Rerun 0.41's merge re-encodes a torn
200 kB file into 300 kB: on a full disk it is the usual case); puts it at its target all the same,
and logs one error line naming the file, the reason and how to complete it elsewhere."""

from __future__ import annotations

import errno
import logging
import os
import subprocess
from pathlib import Path

log = logging.getLogger("clusterhead")

MAX_COMPLETE_BYTES = 256 * 2 ** 20  # a larger torn file is kept as it is (completing it reads it whole into memory)


def finish_saved(rec, partial: Path | None, target: Path | None) -> None:
    """Flush and disconnect `rec`; put the file written at `partial` onto `target` (atomic)."""
    try:
        rec.flush(timeout_sec=10.0)
        failed = None
    except RuntimeError as exc:  # "File-writer thread shut down prematurely": a write failed
        failed = exc
    rec.disconnect()
    if partial is None or target is None:
        return
    if failed is None:
        os.replace(partial, target)
        return
    reason = _reason(partial, failed)
    outcome = complete_in_place(partial)
    os.replace(partial, target)
    kept = f"{target.stat().st_size / 1024:.0f} kB"
    log.error("%s: %s: the Rerun recording stopped there and the head went on without it; what was written is kept "
              "(%s, %s)", target, reason, kept,
              "completed: rerun rrd verify passes" if outcome == "completed" else
              f"rerun opens it; `rerun rrd merge {target} -o OTHER.rrd` on a disk with room completes it")


def _reason(partial: Path, exc: Exception) -> str:
    try:
        full = os.statvfs(partial.parent).f_bavail == 0
    except OSError:
        full = False
    return f"disk full ({os.strerror(errno.ENOSPC)})" if full else f"the file could not be written ({exc})"


def complete_in_place(path: Path, rerun_exe: str | None = None) -> str | None:
    """Rewrite a torn .rrd over itself, when the result is no larger (it then needs no new space):
    "completed" by `rerun rrd merge` (whole chunks and a footer: `rerun rrd verify` passes), else
    "cut" by `rerun rrd route` (the messages as written, the torn last one dropped: it ends whole,
    with no footer); None when neither fits. On any failure the bytes go back."""
    from clusterhead.views.viz import analytics_off, rerun_cli  # viz imports this module: not at the top

    size = path.stat().st_size
    if size == 0 or size > MAX_COMPLETE_BYTES:
        return None
    analytics_off()
    original = path.read_bytes()
    for command, outcome in (("merge", "completed"), ("route", "cut")):
        try:
            proc = subprocess.run([rerun_exe or rerun_cli(), "rrd", command, str(path)], capture_output=True,
                                  timeout=120)
        except (OSError, subprocess.SubprocessError):
            return None
        if proc.returncode != 0 or not proc.stdout or len(proc.stdout) > size:
            continue
        try:
            _overwrite(path, proc.stdout)
        except OSError:
            _overwrite(path, original)  # no larger than it was: its blocks are still there
            return None
        return outcome
    return None


def _overwrite(path: Path, data: bytes) -> None:
    with open(path, "r+b") as f:
        f.write(data)
        f.truncate()
        f.flush()
        os.fsync(f.fileno())
