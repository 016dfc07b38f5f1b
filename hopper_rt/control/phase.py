"""The flight/stance state machine of the rig (Sec. 4.1).

Two phases, :data:`FLIGHT` and :data:`STANCE` (the values of
:attr:`hopper_rt.records.StateRecord.phase`), and three events per tick, :data:`NONE`,
:data:`TOUCHDOWN` and :data:`LIFTOFF`:

* flight -> stance (``TOUCHDOWN``) on a threshold crossing of the accelerometer: the
  reading (specific force along the body's up axis, m/s²: about 0 in free flight, about
  ``g`` standing, a spike at impact) goes from at or below ``touchdown_accel_m_s2`` on the
  previous tick to above it on this one. Crossings within ``flight_lockout_s`` of the last
  lift-off are ignored: retracting the leg shakes the body. The first sample can never be
  a crossing (there is no previous one).
* stance -> flight (``LIFTOFF``) on the first tick at which the time since touchdown
  exceeds ``stance_timeout_s``, the estimated stance period (about 0.14 s on the paper's
  rig). The accelerometer is not looked at in stance.

The detector starts in flight with no touchdown or lift-off seen. ``update`` is a handful
of float comparisons and allocates nothing.
"""

from __future__ import annotations

import math

from hopper_rt.errors import ModelError
from hopper_rt.records import FLIGHT, STANCE

NONE = 0  #: no transition this tick
TOUCHDOWN = 1  #: flight -> stance this tick
LIFTOFF = 2  #: stance -> flight this tick

__all__ = ["FLIGHT", "LIFTOFF", "NONE", "STANCE", "TOUCHDOWN", "PhaseDetector"]


class PhaseDetector:
    """Flight/stance detection from the accelerometer and a stance timeout.

    Parameters
    ----------
    touchdown_accel_m_s2 : float
        Touchdown threshold on the accelerometer reading, m/s²; set it above the stance
        level of the reading and below the impact spike.
    stance_timeout_s : float
        Stance duration after which lift-off is declared, s, ``> 0``.
    flight_lockout_s : float
        Time after lift-off during which no touchdown is accepted, s, ``>= 0``.
    """

    __slots__ = ("_last_accel", "_lockout", "_phase", "_td", "_threshold", "_timeout", "_to")

    def __init__(
        self, touchdown_accel_m_s2: float, stance_timeout_s: float, flight_lockout_s: float
    ) -> None:
        if not math.isfinite(touchdown_accel_m_s2):
            raise ModelError(f"touchdown_accel_m_s2 = {touchdown_accel_m_s2!r}: must be finite")
        if not (math.isfinite(stance_timeout_s) and stance_timeout_s > 0.0):
            raise ModelError(f"stance_timeout_s = {stance_timeout_s!r}: must be > 0")
        if not (math.isfinite(flight_lockout_s) and flight_lockout_s >= 0.0):
            raise ModelError(f"flight_lockout_s = {flight_lockout_s!r}: must be >= 0")
        self._threshold = float(touchdown_accel_m_s2)
        self._timeout = float(stance_timeout_s)
        self._lockout = float(flight_lockout_s)
        self._phase = FLIGHT
        self._td = math.nan
        self._to = math.nan
        self._last_accel = math.nan

    def update(self, t_s: float, accel_m_s2: float) -> int:
        """Advance one tick.

        Parameters
        ----------
        t_s : float
            Sample time, s (non-decreasing from call to call).
        accel_m_s2 : float
            Accelerometer reading, m/s².

        Returns
        -------
        int
            :data:`NONE`, :data:`TOUCHDOWN` or :data:`LIFTOFF`.
        """
        previous = self._last_accel
        self._last_accel = accel_m_s2
        if self._phase == FLIGHT:
            # NaN compares false: no crossing on the first sample, no lockout before the
            # first lift-off.
            locked_out = t_s - self._to < self._lockout
            if accel_m_s2 > self._threshold >= previous and not locked_out:
                self._phase = STANCE
                self._td = t_s
                return TOUCHDOWN
            return NONE
        if t_s - self._td > self._timeout:
            self._phase = FLIGHT
            self._to = t_s
            return LIFTOFF
        return NONE

    @property
    def phase(self) -> int:
        """Current phase, :data:`FLIGHT` or :data:`STANCE`."""
        return self._phase

    @property
    def touchdown_s(self) -> float:
        """Time of the last touchdown, s (NaN before the first)."""
        return self._td

    @property
    def liftoff_s(self) -> float:
        """Time of the last lift-off, s (NaN before the first)."""
        return self._to
