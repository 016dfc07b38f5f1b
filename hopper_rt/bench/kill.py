"""``hopper-rt bench kill``: how much a SIGKILLed run loses, and that it can be recovered.

Starts ``hopper-rt run --driver sim --duration 60`` in real time in its own process group,
SIGKILLs the whole group (the loop and its log writer) ``KILL_AFTER_S`` seconds after the
run's first tick, then ``log recover``s the cut file and reads the result with the plain
``mcap`` reader. The loss is the log time of the last record the loop handed over (read
from the shared-memory ring the kill left behind) minus the last log time the recovered
file holds.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hopper_rt.bench import BenchResult

KILL_AFTER_S = float(os.environ.get("HOPPER_BENCH_KILL_AFTER_S", "10"))


def _first_tick_unix(path: Path, deadline: float) -> float:
    from hopper_rt.mcaplog import read_messages

    while time.time() < deadline:
        if path.exists() and path.stat().st_size > 0:
            try:
                for topic, _, msg in read_messages(path, ["/events"]):
                    m = re.search(r"first tick at unix time ([0-9.]+)", msg["text"])
                    if topic == "/events" and m:
                        return float(m.group(1))
            except Exception:  # the file is being written: try again
                pass
        time.sleep(0.1)
    raise RuntimeError(f"{path}: the run never logged its first tick")


def _last_handed_over(segments: set[str]) -> int:
    """The log time (ns) of the newest record in the log ring a killed run left behind in
    shared memory; the segments are unlinked."""
    from hopper_rt.mcaplog.ring import HEADER_BYTES, SLOT_HEADER, W_HEAD, Ring

    newest = None
    for name in segments:
        try:
            ring = Ring.attach(name)
        except Exception:  # not ours
            continue
        head = int(ring.words[W_HEAD])
        if head:
            off = HEADER_BYTES + ((head - 1) & ring.mask) * ring.slot_size
            t_ns = SLOT_HEADER.unpack_from(ring.buf, off)[4]
            newest = t_ns if newest is None else max(newest, t_ns)
        ring.words.release()
        ring.shm.close()
        ring.shm.unlink()
    if newest is None:
        raise RuntimeError("the killed run left no log ring in /dev/shm")
    return newest


def bench_kill(repeat: int) -> BenchResult:
    """See the module docstring (``repeat`` runs; the worst loss is reported too)."""
    from mcap.reader import make_reader

    from hopper_rt.mcaplog import recover

    losses, kept = [], []
    for _ in range(repeat):
        shm_before = set(os.listdir("/dev/shm"))
        with tempfile.TemporaryDirectory() as tmp:
            log, fixed = Path(tmp) / "killed.mcap", Path(tmp) / "fixed.mcap"
            proc = subprocess.Popen(
                [sys.executable, "-m", "hopper_rt", "run", "--driver", "sim",
                 "--duration", "60", "--log", str(log)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
            try:
                start = _first_tick_unix(log, time.time() + 60)
                time.sleep(max(0.0, start + KILL_AFTER_S - time.time()))
                killed_at = time.time()
                os.killpg(proc.pid, signal.SIGKILL)
            finally:
                proc.wait()
            time.sleep(0.2)
            recover(log, fixed)
            with open(fixed, "rb") as fh:
                reader = make_reader(fh)
                times = [m.log_time for _, _, m in reader.iter_messages()]
            reached_ns = _last_handed_over(set(os.listdir("/dev/shm")) - shm_before)
            losses.append((reached_ns - max(times)) * 1e-9)
            kept.append(len(times))
            del killed_at
    return BenchResult(
        name="kill",
        figures={
            "kill_after_s": KILL_AFTER_S,
            "loss_s_mean": sum(losses) / len(losses),
            "loss_s_worst": max(losses),
            "messages_kept_mean": sum(kept) / len(kept),
            "runs": float(repeat),
        },
        notes=[
            "loss = log time of the last record the loop handed to the ring before the "
            "SIGKILL of the loop and its writer, minus the last log time recovered",
            "the recovered file is read with the plain mcap reader (mcap.reader.make_reader)",
        ],
    )
