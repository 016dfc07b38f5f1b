"""``hopper-rt bench replay``: how fast ``hopper-rt replay`` re-runs a 60 s 1 kHz log.

Records ``hopper-rt run --driver sim --fast --duration 60`` once, then, in the same
process: the replay (decode, controller, bit-for-bit comparison) and, as the baseline, a
bare read of every message of the same file with the plain ``mcap`` reader (no decoding).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from hopper_rt.bench import BenchResult

DURATION_S = 60.0


def _bare_read(path: Path) -> float:
    from mcap.reader import make_reader

    start = time.perf_counter()
    with open(path, "rb") as fh:
        for _ in make_reader(fh).iter_messages():
            pass
    return time.perf_counter() - start


def bench_replay(repeat: int) -> BenchResult:
    """See the module docstring (best of ``repeat`` for each timing)."""
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute
    from replay import replay

    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "run.mcap"
        execute(load_config(), RunOptions(driver="sim", fast=True, duration_s=DURATION_S,
                                          log_path=log, print_hops=False))
        best, report = float("inf"), None
        for _ in range(repeat):
            start = time.perf_counter()
            report = replay(log)
            best = min(best, time.perf_counter() - start)
        bare = min(_bare_read(log) for _ in range(repeat))
        size_mb = log.stat().st_size / 1e6
    return BenchResult(
        name="replay",
        figures={
            "ticks": float(report.ticks),
            "identical": float(report.identical),
            "replay_s": best,
            "replay_x_realtime": DURATION_S / best,
            "bare_mcap_read_s": bare,
            "replay_over_bare_read_ratio": best / bare,
            "log_mb": size_mb,
        },
        notes=[
            f"a {DURATION_S:g} s lockstep sim log (1 kHz, sim truth included), replayed with "
            "no override: decode, controller, bit-for-bit comparison",
            "bare: mcap.reader.make_reader(...).iter_messages() over every message, no "
            "decoding",
            f"best of {repeat} runs each",
        ],
    )
