"""A recorded run as the fit sees it: the sensor and command streams as arrays, cut into
hop segments, each with the state the sim restarts from.

A segment runs from ``LEAD_S`` before one touchdown to the end of the next stance: the
end of a flight, a landing, a stance, the lift-off, the whole next flight and the next
stance, so the period lies inside it. Its start state is taken from the log where the
rig measures it: the beam angle (string pot) and the joint angles (encoders), each with its
rate, from a least-squares quadratic over the ``FIT_HALF_TICKS`` ticks either side (in the
flight the beam is ballistic and the joints follow the flight controller smoothly, so a
quadratic is the shape and the fit averages the string pot's noise and the encoders'
counts away). What no sensor measures is set by the physics: the spools from the recorded
commands before the start (a linear filter of the command alone), the chamber pressures
at zero net force about mid-supply (in the flight the rods carry only the leg's few kg),
the foot pad and the ground plate at rest under their weight (see
:meth:`drivers.sim.backend.SimBackend.restart`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from drivers.scaling import Scaling
from hopper_rt.config import Config
from hopper_rt.mcaplog.errors import LogError, one_line

#: A segment starts this long before its first touchdown (late in the flight), s.
LEAD_S = 0.10
#: Ticks either side of a segment's start in the quadratic fits of its start state.
FIT_HALF_TICKS = 15
#: Ticks of commands before the start that set the spools (a 150 Hz spool forgets in 10).
SPOOL_HISTORY_TICKS = 40
#: Hops at the start of a run left out: the drop and the first landings.
SKIPPED_HOPS = 3
#: Signals of a trace, in the columns of :attr:`Segment.measured`.
SIGNALS = ("hip_rad", "knee_rad", "beam_rad", "accel_m_s2")


@dataclass(frozen=True)
class Recording:
    """One log's ticks as arrays (SI units; tick ``i`` is the sample read and the command
    written that tick).

    Attributes
    ----------
    path : str
    config : Config
        The config the run recorded.
    ground : str
        The ground it ran on (``hard``, ``soft``).
    belt_speed_m_s : float
    t_s, hip_rad, knee_rad, beam_rad, accel_m_s2 : ndarray
        Board time and the scaled sensor readings.
    hip_v, knee_v : ndarray
        The valve commands, volts.
    armed : ndarray of bool
    touchdowns_s : ndarray
        The controller's touchdowns (its phase events), s.
    events : tuple
        The run's scenario events (``--at``): ground or belt changes mid-run.
    """

    path: str
    config: Config
    ground: str
    belt_speed_m_s: float
    t_s: np.ndarray
    hip_rad: np.ndarray
    knee_rad: np.ndarray
    beam_rad: np.ndarray
    accel_m_s2: np.ndarray
    hip_v: np.ndarray
    knee_v: np.ndarray
    armed: np.ndarray
    touchdowns_s: np.ndarray
    events: tuple = ()

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) else 0.0


@dataclass(frozen=True)
class Segment:
    """One hop's stretch of a recording, to be simulated from its start state.

    Attributes
    ----------
    recording : int
        Index of its recording in the fit's list.
    first : int
        Tick of the start state; the sim then takes the commands of ticks ``first`` to
        ``first + n - 1`` and is compared with the samples of ticks ``first + 1`` to
        ``first + n``.
    start : tuple of float
        ``(beam, beam rate, hip, hip rate, knee, knee rate)``, rad and rad/s.
    recent : ndarray, shape (SPOOL_HISTORY_TICKS, 3)
        The commands before ``first``: hip and knee volts, armed (1.0 or 0.0).
    commands : ndarray, shape (n, 3)
        The commands the sim is driven by, the same columns (arrays, not
        :class:`~drivers.base.ValveCommand` objects: a segment is shipped to a worker).
    measured : ndarray, shape (n, 4)
        The recorded samples after each command, columns :data:`SIGNALS`.
    stances_s : tuple of float
        The centres of the segment's two stances, from its start, s (see
        :func:`stance_centre_s`).
    windows_s : tuple of (float, float)
        The window of each, from the segment's start, s.
    period_s : float
        The recorded period, the second stance's centre less the first's, s.
    """

    recording: int
    first: int
    start: tuple[float, float, float, float, float, float]
    recent: np.ndarray
    commands: np.ndarray
    measured: np.ndarray
    stances_s: tuple[float, float]
    windows_s: tuple[tuple[float, float], tuple[float, float]]

    @property
    def period_s(self) -> float:
        return self.stances_s[1] - self.stances_s[0]


def load_recording(path: str | os.PathLike) -> Recording:
    """Read a hopper-rt log into a :class:`Recording`.

    Raises
    ------
    LogError
        One line: not a hopper-rt log, damaged, or with no commands or no hops to fit.
    """
    from replay.log import open_run_log, run_value

    name = os.fspath(path)
    log = open_run_log(name)
    scaling = Scaling(log.config.rig.scaling)
    rows, commands = [], []
    try:
        for tick in log.ticks():
            s = scaling.scale(tick.raw)
            rows.append((s.t_s, s.theta1_rad, s.theta2_rad, s.beam_rad, s.accel_m_s2))
            c = tick.command
            commands.append((float(c["hip_v"]), float(c["knee_v"]), bool(c["armed"])))
    except (KeyError, TypeError, ValueError) as err:
        raise LogError(f"{name}: a /command message is not a valve command "
                       f"({one_line(err)})") from err
    if log.problem and not log.complete:
        raise LogError(f"{name}: damaged ({log.problem.removeprefix(name + ': ')}): "
                       "identify needs the whole run; `hopper-rt log recover` saves what "
                       "is left")
    if not rows:
        raise LogError(f"{name}: no ticks (no /sensors/raw with /command): nothing to fit")
    data = np.array(rows, dtype=float)
    cmd = np.array([(h, k) for h, k, _ in commands], dtype=float)
    armed = np.array([a for _, _, a in commands], dtype=bool)
    if not armed.any():
        raise LogError(f"{name}: the valves were never armed: no commands to drive the sim")
    touchdowns = np.array([e["t_s"] for e in log.phase_events
                           if str(e.get("text", "")).startswith("touchdown")], dtype=float)
    ground = log.run.get("ground") or log.config.sim.ground.initial
    return Recording(name, log.config, ground, float(run_value(log.run, "treadmill_speed_m_s",
                                                                0.0)),
                     data[:, 0], data[:, 1], data[:, 2], data[:, 3], data[:, 4],
                     cmd[:, 0], cmd[:, 1], armed, touchdowns, tuple(log.events))


def _quadratic_at(y: np.ndarray, dt_s: float) -> tuple[float, float]:
    """Value and slope at the centre of ``y`` (odd length, evenly spaced by ``dt_s``) of
    the least-squares quadratic: on a symmetric window the slope is the linear fit's and
    the value ``(S4 Σy - S2 Σt²y) / (n S4 - S2²)``."""
    n = len(y)
    t = (np.arange(n) - (n - 1) / 2.0) * dt_s
    s2, s4 = float(np.dot(t, t)), float(np.dot(t * t, t * t))
    value = (s4 * float(y.sum()) - s2 * float(np.dot(t * t, y))) / (n * s4 - s2 * s2)
    return value, float(np.dot(t, y)) / s2


def stance_centre_s(t_s: np.ndarray, accel: np.ndarray, window: tuple[float, float]) -> float:
    """The centre in time of the specific force the accelerometer reads within ``window``
    (s): ``Σ t a / Σ a``, the stance's impulse-weighted time; NaN without a stance there.

    A stance's timing in one number that moves smoothly with the plant's parameters,
    where the touchdown's threshold crossing does not (in a flight the accelerometer
    ripples a few m/s^2 under the threshold, so a small change of a parameter can make a
    ripple cross it and move the "touchdown" by milliseconds at once); and linear in the
    reading, so the rig's sensor noise does not bias it (a weight clipped at a threshold
    would rectify the noise at the stance's edges).
    """
    inside = (t_s >= window[0]) & (t_s <= window[1])
    a = accel[inside]
    total = float(a.sum())
    return float(np.dot(t_s[inside], a)) / total if total > 0.0 else math.nan


#: The stance window about a recorded touchdown: from a little before it (the sim may land
#: earlier) to past its stance (the controller's timeout, 0.14 s), s. A segment ends where
#: its second stance's window does.
STANCE_WINDOW_S = (-0.04, 0.17)


def segments(rec: Recording, index: int) -> list[Segment]:
    """The recording's hop segments (see the module docstring): one per pair of
    consecutive touchdowns after the first ``SKIPPED_HOPS``, with the valves armed
    throughout and the history and fit windows inside the run."""
    dt = float(np.median(np.diff(rec.t_s))) if len(rec.t_s) > 1 else 0.001
    out = []
    tds = rec.touchdowns_s
    for k in range(SKIPPED_HOPS, len(tds) - 1):
        first = round((tds[k] - LEAD_S - rec.t_s[0]) / dt)
        last = round((tds[k + 1] + STANCE_WINDOW_S[1] - rec.t_s[0]) / dt)
        if first - max(SPOOL_HISTORY_TICKS, FIT_HALF_TICKS) < 0 or last >= len(rec.t_s):
            continue
        if not rec.armed[first - SPOOL_HISTORY_TICKS:last].all():
            continue
        t0 = rec.t_s[first]
        t0 = rec.t_s[first]
        windows = tuple((td - t0 + STANCE_WINDOW_S[0], td - t0 + STANCE_WINDOW_S[1])
                        for td in (tds[k], tds[k + 1]))
        centres = tuple(stance_centre_s(rec.t_s - t0, rec.accel_m_s2, w)
                        for w in windows)
        if not all(math.isfinite(c) for c in centres):
            continue
        window = slice(first - FIT_HALF_TICKS, first + FIT_HALF_TICKS + 1)
        start = (*_quadratic_at(rec.beam_rad[window], dt),
                 *_quadratic_at(rec.hip_rad[window], dt),
                 *_quadratic_at(rec.knee_rad[window], dt))
        span = slice(first - SPOOL_HISTORY_TICKS, last)
        commands = np.column_stack((rec.hip_v[span], rec.knee_v[span],
                                    rec.armed[span].astype(float)))
        measured = np.column_stack((rec.hip_rad, rec.knee_rad, rec.beam_rad,
                                    rec.accel_m_s2))[first + 1:last + 1]
        out.append(Segment(index, first, start, commands[:SPOOL_HISTORY_TICKS],
                           commands[SPOOL_HISTORY_TICKS:], measured, centres, windows))
    return out
