"""``hopper-rt bench replay``: how fast ``hopper-rt replay`` re-runs a 60 s 1 kHz log, and
how much memory replay, ``log info`` and ``plot`` take on a 1 and a 10 min log.

Records ``hopper-rt run --driver sim --fast --duration 60`` once (the writer's layout: the
control topics, ``/state`` and ``/sim/truth`` in chunks of their own), and a copy in the
layout before the chunk groups (every topic in every chunk: rewritten by ``log recover``,
which chunks in file order). Then, in the same process, best of ``repeat``:

- the replay of each (decode, controller, bit-for-bit comparison), as x real time;
- baseline 1: our own read of the topics replay needs (``read_messages`` of
  ``/sensors/raw`` and ``/command``), no controller;
- baseline 2: mcap-py's reader over the same topics, each message decoded with orjson.

Memory: a 10 min log is recorded too, and replay, ``log info`` and ``plot`` (its default
2 s window) each run in a fresh process on the 1 and the 10 min log; the figure is that
process's peak resident set (``VmHWM``: ``resource.getrusage``'s ``ru_maxrss`` survives
``exec`` on Linux and would report the forking parent's), and ``*_10min_over_1min`` the
ratio.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hopper_rt.bench import BenchResult

DURATION_S = 60.0
LONG_S = 600.0
TOPICS = ("/sensors/raw", "/command")

_PEAK = """
import sys
from pathlib import Path
what, path, out = sys.argv[1], sys.argv[2], sys.argv[3]
if what == "replay":
    from replay import replay
    assert replay(path).identical
elif what == "info":
    from hopper_rt.mcaplog import log_info
    log_info(path)
else:
    from hopper_rt.plots import plot_run
    plot_run(Path(path), Path(out), (5.0, 7.0))
# VmHWM, the peak resident set of this process image: getrusage's ru_maxrss survives
# exec on Linux, so in a child it reports the forking parent's size.
with open("/proc/self/status") as fh:
    print(next(line.split()[1] for line in fh if line.startswith("VmHWM:")))
"""


def _record(path: Path, duration_s: float) -> None:
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    execute(load_config(), RunOptions(driver="sim", fast=True, duration_s=duration_s,
                                      log_path=path, print_hops=False))


def _best(repeat: int, fn) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def _own_read(path: Path) -> int:
    from hopper_rt.mcaplog import read_messages

    return sum(1 for _ in read_messages(path, TOPICS))


def _mcap_py_read(path: Path) -> int:
    import orjson
    from mcap.reader import make_reader

    n = 0
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=list(TOPICS)):
            orjson.loads(message.data)
            n += 1
    return n


def _peak_kb(what: str, path: Path, tmp: str) -> float:
    out = subprocess.run([sys.executable, "-c", _PEAK, what, str(path),
                          str(Path(tmp) / f"{what}.png")],
                         check=True, capture_output=True, text=True).stdout
    return float(out.split()[-1])


def bench_replay(repeat: int) -> BenchResult:
    """See the module docstring (best of ``repeat`` for each timing)."""
    from hopper_rt.mcaplog import recover
    from replay import replay

    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        split = Path(tmp) / "run.mcap"
        _record(split, DURATION_S)
        mixed = Path(tmp) / "mixed.mcap"
        recover(split, mixed)  # one chunk builder: every topic in every chunk
        for name, log in (("split", split), ("mixed", mixed)):
            best, report = _best(repeat, lambda log=log: replay(log))
            figures[f"replay_{name}_s"] = best
            figures[f"replay_{name}_x_realtime"] = DURATION_S / best
            figures[f"replay_{name}_identical"] = float(report.identical)
            figures[f"own_read_{name}_s"] = _best(repeat, lambda log=log: _own_read(log))[0]
            figures[f"mcap_py_read_{name}_s"] = _best(
                repeat, lambda log=log: _mcap_py_read(log))[0]
            figures[f"replay_{name}_over_own_read"] = best / figures[f"own_read_{name}_s"]
        figures["ticks"] = float(report.ticks)
        figures["log_mb"] = split.stat().st_size / 1e6
        long = Path(tmp) / "long.mcap"
        _record(long, LONG_S)
        for what in ("replay", "info", "plot"):
            short_kb, long_kb = _peak_kb(what, split, tmp), _peak_kb(what, long, tmp)
            figures[f"{what}_1min_peak_mb"] = short_kb / 1024
            figures[f"{what}_10min_peak_mb"] = long_kb / 1024
            figures[f"{what}_10min_over_1min"] = long_kb / short_kb
    return BenchResult(
        name="replay",
        figures=figures,
        notes=[
            f"a {DURATION_S:g} s lockstep sim log (1 kHz, sim truth included), replayed with "
            "no override: decode, controller, bit-for-bit comparison; split = the writer's "
            "chunk groups, mixed = every topic in every chunk (the layout before them)",
            "own_read: read_messages of /sensors/raw and /command; mcap_py_read: "
            "mcap.reader iter_messages of the same, orjson per message",
            f"peak memory: a fresh process each, on the 60 s and a {LONG_S:g} s log; plot "
            "draws its default 5-7 s window",
            f"best of {repeat} runs each",
        ],
    )
