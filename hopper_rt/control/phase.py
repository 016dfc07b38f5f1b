"""The flight/stance state machine of the rig (Sec. 4.1).

Two phases, :data:`FLIGHT` and :data:`STANCE` (the values of
:attr:`hopper_rt.records.StateRecord.phase`), and three events per tick, :data:`NONE`,
:data:`TOUCHDOWN` and :data:`LIFTOFF`:

* flight -> stance (``TOUCHDOWN``) is *decided* on a threshold crossing of the
  accelerometer: the reading (specific force along the body's up axis, m/s²: about 0 in
  free flight, about ``g`` standing, a spike at impact) goes from at or below
  ``touchdown_accel_m_s2`` on the previous tick to above it on this one. Crossings within
  ``flight_lockout_s`` of the last lift-off are ignored: retracting the leg shakes the
  body. The first sample can never be a crossing (there is no previous one).
* The touchdown is *dated* (:attr:`PhaseDetector.touchdown_s`) by the detector's
  :class:`Onset`: at the onset of the rise that crossed (see :meth:`Onset.locate`), so
  whether an impact's first peak tops the threshold or its second rise does, the same
  instant is declared; without one (the paper's detector, ``detector = "threshold"``), at
  the crossing tick itself.
* stance -> flight (``LIFTOFF``) on the first tick at which the time since the touchdown
  exceeds ``stance_timeout_s``, the estimated stance period (about 0.14 s on the paper's
  rig). The accelerometer is not looked at in stance.

The detector starts in flight with no touchdown or lift-off seen. ``update`` is a handful
of float comparisons and two list stores, and allocates nothing; the onset search runs
once a hop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_rt.errors import ModelError
from hopper_rt.records import FLIGHT, STANCE

NONE = 0  #: no transition this tick
TOUCHDOWN = 1  #: flight -> stance this tick
LIFTOFF = 2  #: stance -> flight this tick

#: A bounce: the reading may drop back under the flight's band for this many samples
#: within a rise (a foot that touches, skips and lands, as on the belt) when the sample
#: before the drop read more than half the threshold.
BOUNCE_SAMPLES = 2

__all__ = ["FLIGHT", "LIFTOFF", "NONE", "STANCE", "TOUCHDOWN", "Onset", "PhaseDetector"]


@dataclass(frozen=True)
class Onset:
    """Where a touchdown's rise began, from the samples before the crossing.

    The flight's band is the reading's mean ``m`` plus ``max(floor_m_s2, band_sd * sd)``
    over ``band_samples`` samples that end ``window_samples`` before the crossing (so the
    rise itself is not in them). Walking back from the crossing, the rise's first sample
    is the earliest of the run of samples above the band (a bounce of up to
    :data:`BOUNCE_SAMPLES` under it continues the run); the onset is where the line through
    the last sample inside the band and that first sample meets ``m``, clamped to within a
    sample of the former.

    Parameters
    ----------
    window_samples : int
        How many samples before the crossing the rise may begin, ``>= 2``.
    band_samples : int
        Samples the flight's band is measured over, ``>= 4``.
    band_sd : float
        The band's half-width in standard deviations of those samples.
    floor_m_s2 : float
        The band's least half-width, m/s², ``> 0``.
    """

    window_samples: int
    band_samples: int
    band_sd: float
    floor_m_s2: float

    @property
    def history(self) -> int:
        """Samples kept: the band, the window and the crossing."""
        return self.band_samples + self.window_samples + 1

    def locate(self, accel: list[float], threshold: float) -> tuple[int, float]:
        """The onset in ``accel`` (oldest first, the crossing last, :attr:`history` long):
        ``(i, x)``, the onset at ``i + x`` samples (``x`` in ``[-1, 1]``)."""
        k = len(accel) - 1
        lo = k - self.window_samples
        band = accel[lo - self.band_samples:lo]
        n = len(band)
        m = math.fsum(band) / n
        sd = math.sqrt(math.fsum([(a - m) * (a - m) for a in band]) / (n - 1))
        top = m + max(self.floor_m_s2, self.band_sd * sd)
        half = 0.5 * threshold
        j = k
        while j - 1 > lo:
            if accel[j - 1] > top:
                j -= 1
                continue
            for gap in range(2, BOUNCE_SAMPLES + 2):
                if j - gap > lo and accel[j - gap] > half:
                    j -= gap
                    break
            else:
                break
        inside, first = accel[j - 1], accel[j]
        rise = first - inside
        x = (m - inside) / rise if rise > 0.0 else 0.0
        return j - 1, min(max(x, -1.0), 1.0)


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
    onset : Onset, optional
        Date each touchdown at the onset of its rise; None: at the crossing tick.
    """

    __slots__ = ("_accel", "_i", "_last_accel", "_lockout", "_n", "_onset", "_phase",
                 "_td", "_threshold", "_timeout", "_times", "_to", "onset_back")

    def __init__(self, touchdown_accel_m_s2: float, stance_timeout_s: float,
                 flight_lockout_s: float, onset: Onset | None = None) -> None:
        if not math.isfinite(touchdown_accel_m_s2):
            raise ModelError(f"touchdown_accel_m_s2 = {touchdown_accel_m_s2!r}: must be finite")
        if not (math.isfinite(stance_timeout_s) and stance_timeout_s > 0.0):
            raise ModelError(f"stance_timeout_s = {stance_timeout_s!r}: must be > 0")
        if not (math.isfinite(flight_lockout_s) and flight_lockout_s >= 0.0):
            raise ModelError(f"flight_lockout_s = {flight_lockout_s!r}: must be >= 0")
        if onset is not None and (onset.window_samples < 2 or onset.band_samples < 4):
            raise ModelError(f"onset {onset}: needs a window of >= 2 samples and a band "
                             "of >= 4")
        self._threshold = float(touchdown_accel_m_s2)
        self._timeout = float(stance_timeout_s)
        self._lockout = float(flight_lockout_s)
        self._onset = onset
        self._n = onset.history if onset is not None else 1
        self._accel = [math.nan] * self._n  # the last samples, a ring at _i
        self._times = [math.nan] * self._n
        self._i = 0
        self._phase = FLIGHT
        self._td = math.nan
        self._to = math.nan
        self._last_accel = math.nan
        #: At the last touchdown: how many samples before the deciding one its onset was
        #: (fractional; 0 at the crossing tick).
        self.onset_back = 0.0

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
        i = self._i
        self._accel[i] = accel_m_s2
        self._times[i] = t_s
        self._i = i + 1 if i + 1 < self._n else 0
        if self._phase == FLIGHT:
            # NaN compares false: no crossing on the first sample, no lockout before the
            # first lift-off.
            locked_out = t_s - self._to < self._lockout
            if accel_m_s2 > self._threshold >= previous and not locked_out:
                self._phase = STANCE
                self._td = self._date(t_s)
                return TOUCHDOWN
            return NONE
        if t_s - self._td > self._timeout:
            self._phase = FLIGHT
            self._to = t_s
            return LIFTOFF
        return NONE

    def _date(self, t_s: float) -> float:
        """The touchdown's instant, s: the onset of the rise that crossed at ``t_s``, or
        ``t_s`` itself without an onset or when the samples it needs are not all from
        this flight (the run's first ticks; a flight shorter than the search)."""
        self.onset_back = 0.0
        if self._onset is None:
            return t_s
        i = self._i  # the oldest sample
        accel = self._accel[i:] + self._accel[:i]
        times = self._times[i:] + self._times[:i]
        first = times[0]
        if first != first or first <= self._to + self._lockout:  # NaN _to: no lift-off yet
            return t_s
        j, x = self._onset.locate(accel, self._threshold)
        if x >= 0.0:
            onset = times[j] + x * (times[j + 1] - times[j])
        else:
            onset = times[j] + x * (times[j] - times[j - 1])
        self.onset_back = (self._n - 1) - (j + x)
        return onset

    @property
    def history(self) -> int:
        """Samples the detector keeps (1 without an onset)."""
        return self._n

    @property
    def phase(self) -> int:
        """Current phase, :data:`FLIGHT` or :data:`STANCE`."""
        return self._phase

    @property
    def touchdown_s(self) -> float:
        """Time of the last touchdown, s (NaN before the first): its onset, or the
        crossing tick without an :class:`Onset`."""
        return self._td

    @property
    def liftoff_s(self) -> float:
        """Time of the last lift-off, s (NaN before the first)."""
        return self._to
