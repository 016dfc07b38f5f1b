"""The grey-box half of the fit: the sim restarted at each segment's start state and driven
by the recorded valve commands, the controller out of the loop.

:func:`simulate_segments` is the executor's task: a module-level function of picklable
arguments (the candidate's config, the segments), so local workers and a Dask cluster
give the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper_rt.identify.recording import Segment, stance_centre_s


@dataclass(frozen=True)
class Simulated:
    """One segment as the sim ran it: the noise-free readings after each command
    (columns of :data:`~hopper_rt.identify.recording.SIGNALS`) and the centres of its
    two stances from the segment's start, s (NaN where the foot did not land)."""

    traces: np.ndarray
    stances_s: tuple[float, float]
    fault: str | None = None


def _backend(config, ground: str, belt_m_s: float):
    from drivers.sim.backend import SimBackend

    backend = SimBackend(config, seed=0, ground=ground, belt_speed_m_s=belt_m_s)
    backend.configure()
    backend.activate()
    backend.set_noise(0.0)
    return backend


def run_segment(backend, segment: Segment) -> Simulated:
    """Restart ``backend`` at the segment's start and drive it with its commands."""
    from drivers.base import ValveCommand
    from drivers.errors import DriverError
    from drivers.sim.backend import LegState

    beam, beam_rate, hip, hip_rate, knee, knee_rate = segment.start
    n = len(segment.commands)
    traces = np.full((n, 4), np.nan)
    try:
        recent = tuple(ValveCommand(h, k, a > 0.5) for h, k, a in segment.recent.tolist())
        backend.restart(LegState(beam, beam_rate, hip, hip_rate, knee, knee_rate, recent))
        write, read = backend.write, backend.readings
        for i, (h, k, a) in enumerate(segment.commands.tolist()):
            write(ValveCommand(h, k, a > 0.5))
            traces[i] = read()
    except DriverError as err:
        return Simulated(traces, (math.nan, math.nan), str(err))
    t = (np.arange(n) + 1) * backend._period_s
    found = tuple(stance_centre_s(t, traces[:, 3], w)
                  for w in segment.windows_s)
    return Simulated(traces, found)


def simulate_segments(config, ground: str, belt_m_s: float,
                      segments: list[Segment]) -> list[Simulated]:
    """The executor's task: each segment on a sim built from ``config`` (a Config)."""
    backend = _backend(config, ground, belt_m_s)
    try:
        return [run_segment(backend, s) for s in segments]
    finally:
        backend.close()
