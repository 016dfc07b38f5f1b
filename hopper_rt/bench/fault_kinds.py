"""The fault campaign's kinds (``hopper-rt bench faults``): per kind, how one run's fault
is made (a :class:`Plan`: emulator fault specs, the board's DAC, a host-side fault) and the
fault text the host must give (a regex), or :data:`TOLERATED` for what it must ride out.

Plan makers take ``(rng, t_s, cfg)``: a numpy Generator, the board time of the injection
and the configuration in force, so each fault is well past the limit it tests.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["KINDS", "ONLY", "TOLERATED", "Plan"]

TOLERATED = "tolerated"


@dataclass(frozen=True)
class Plan:
    """One run's fault: emulator specs, the board's DAC, a host-side fault, run extension."""

    specs: tuple[str, ...] = ()
    dac: tuple[float, int] | None = None  # the board's (range_v, bits); None: the reference
    host: str | None = None  # a fault_host kind
    extra_s: float = 0.0  # the run goes on this much longer (slower rules)

    def text(self, t_s: float) -> str:
        if self.host is not None:
            return f"{self.host}@{t_s}"
        if self.dac is not None:
            return f"board DAC ±{self.dac[0]:g} V in {self.dac[1]} bits"
        return " then ".join(self.specs)


def _burst(r, c) -> int:
    return int(r.integers(c.serial.bad_frame_limit, 12))


def _garbage_then_loss(r, t, c) -> Plan:
    """Isolated bad frames at a steady rate, spaced so that no window holds the burst
    limit, from 0.1 s to WHEN; then a loss burst: the rule must see it however much
    garbage came first."""
    spacing = 1.5 * c.serial.bad_frame_window_s / (c.serial.bad_frame_limit - 1)
    garbage = f"{r.choice(['drop', 'corrupt'])}@0.1+{t - 0.1 - spacing:.6f}/{spacing:.6f}"
    return Plan((garbage, f"drop@{t}x{_burst(r, c)}"))


_OTHER_DACS = ((1.0, 16), (5.0, 16), (10.0, 12), (20.0, 16))
_SENSOR = ("hip", "knee", "stringpot", "accel")

# kind -> (plan maker (rng, t_s, cfg) -> Plan, the fault text the host should give)
KINDS = {
    "drop": (lambda r, t, c: Plan((f"drop@{t}x{_burst(r, c)}",)), r"burst of bad frames"),
    "drop:rx": (lambda r, t, c: Plan((f"drop:rx@{t}+{r.uniform(0.01, 0.04):.4f}",)),
                r"none of our last \d+ COMMANDs|WATCHDOG_TRIPPED"),
    "corrupt": (lambda r, t, c: Plan((f"corrupt@{t}x{_burst(r, c)}",)),
                r"burst of bad frames"),
    "isolated": (lambda r, t, c: Plan((f"{r.choice(['drop', 'corrupt', 'drop:rx'])}@{t}x1",)),
                 TOLERATED),
    "delay": (lambda r, t, c: Plan(
        (f"delay@{t}+{r.uniform(1.2, 3.0) * c.serial.link_timeout_s:.4f}",)), r"link lost"),
    "lag": (lambda r, t, c: Plan(
        (f"delay:lag@{t}+{r.uniform(1.5, 4.0) * c.serial.stale_age_s:.4f}",)),
        r"stale sample"),
    "freeze": (lambda r, t, c: Plan((f"freeze:{r.choice(_SENSOR)}@{t}",)),
               r"sensor frozen|disagreement"),
    "range": (lambda r, t, c: Plan((f"range:{r.choice(_SENSOR)}@{t}",)),
              r"sensor out of range"),
    "disconnect": (lambda r, t, c: Plan((f"disconnect@{t}",)), r"link lost"),
    # Issue 12's kinds: the log writer, the board clock, the DAC scale, a long history.
    "writer-kill": (lambda r, t, c: Plan(host="writer-kill"), r"the log writer died"),
    "writer-stop": (lambda r, t, c: Plan(host="writer-stop", extra_s=c.log.writer_stall_s),
                    r"the log writer has taken no record|log ring overflowed"),
    "disk-full": (lambda r, t, c: Plan(host="disk-full", extra_s=c.log.writer_stall_s),
                  r"the log writer"),
    "clock-wrap": (lambda r, t, c: Plan((f"wrap@{t}",)), TOLERATED),
    "dac-mismatch": (lambda r, t, c: Plan(dac=_OTHER_DACS[int(r.integers(len(_OTHER_DACS)))]),
                     r"rig\.scaling\.dac says"),
    "garbage-loss": (_garbage_then_loss, r"burst of bad frames"),
}
ONLY = [k for k in os.environ.get("HOPPER_BENCH_FAULTS_KINDS", "").split(",") if k]
