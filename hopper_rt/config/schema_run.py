"""The ``[loop]``, ``[serial]``, ``[run]`` and ``[log]`` tables: how a run is carried
out: the control loop's timing, the serial link to the I/O board, ``hopper-rt run``'s
defaults and MCAP logging.

Part of the configuration tree (:mod:`hopper_rt.config.schema`, which re-exports it).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from hopper_rt.config.fields import choice, flag, integer, number, text


@dataclass(frozen=True)
class LoopConfig:
    """The control loop."""

    rate_hz: float = number("control rate", unit="Hz", ge=100, le=20000)
    spin_s: float = number("busy-wait this long before each deadline", unit="s", ge=0,
                           le=0.01)
    overrun_burst: int = integer("this many overruns within overrun_window_s is a fault "
                                 "(a plant on wall-clock time: not the sim)", ge=1, le=10000)
    overrun_window_s: float = number("window of the overrun burst", unit="s", gt=0, le=60)
    max_lateness_s: float = number("real time: a tick that ends this long after its "
                                   "deadline is a fault (a stall)", unit="s", gt=0, le=10)
    realtime_priority: int = integer("SCHED_FIFO priority in real-time mode (0: none)",
                                     ge=0, le=99)
    cpu: int = integer("CPU to pin the loop to in real-time mode (-1: none)", ge=-1)
    lock_memory: bool = flag("mlockall in real-time mode")
    stuck_tick_s: float = number("real time: a backend call that has not returned after "
                                 "this long is a fault", unit="s", ge=0.005, le=10)

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.spin_s < 1.0 / self.rate_hz:
            yield "spin_s", f"must be shorter than the period 1/rate_hz = {1 / self.rate_hz:g} s"


@dataclass(frozen=True)
class RunConfig:
    """``hopper-rt run``'s defaults."""

    duration_s: float = number("run length when neither --hops nor --duration is given",
                               unit="s", gt=0, le=86400)
    demand: str = text("demand: PERIOD, steps:P1,P2,..., random:LO:HI or a CSV file")
    step_hops: int = integer("hops each value of a steps: demand is held", ge=1)
    random_hold_hops: int = integer("hops each random demand is held", ge=1)
    start_hops: int = integer("hops at the first demand before the schedule starts", ge=0)
    seed: int = integer("seed of random demands and sim noise", ge=0)
    log_dir: str = text("folder for logs")


@dataclass(frozen=True)
class LogConfig:
    """MCAP logging."""

    # At most a quarter of the readers' bound (mcaplog.chunks.MAX_CHUNK_BYTES): the writer
    # holds a full chunk open to the end of its tick, up to twice this.
    chunk_size_bytes: int = integer("MCAP chunk size before compression", unit="bytes",
                                    ge=1024, le=16 << 20)
    flush_interval_s: float = number("force a chunk boundary at least this often", unit="s",
                                     gt=0, le=0.5)
    truth: bool = flag("log the sim's ground truth on /sim/truth")
    on_overflow: str = choice("a real-time record lost from a full ring: 'fault' stops the "
                              "run safe; 'drop' goes on with a gap", "fault", "drop")
    writer_stall_s: float = number("the writer taking no record this long while records "
                                   "wait is a fault", unit="s", ge=0.05, le=10)
