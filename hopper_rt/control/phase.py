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

#: A rise whose first sample out of the flight's band is this many of the band's
#: half-widths above its mean jumped in one sample (the foot's damping): its contact is
#: somewhere in the interval before that sample.
JUMP_BANDS = 2.0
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
    contact_height_m : float
        The estimated foot height at contact before any touchdown says otherwise, m.
    level_hops : float
        A rise that jumps out of the band in one sample (the foot's damping) says only
        which sample interval the contact fell in; with
        ``level_hops > 0`` the estimated foot height dates it within that interval, where
        its descent meets the contact height, an average over about this many touchdowns
        (:class:`ContactLevel`). 0: the accelerometer alone.
    """

    window_samples: int
    band_samples: int
    band_sd: float
    floor_m_s2: float
    level_hops: float = 0.0
    contact_height_m: float = 0.0

    @property
    def history(self) -> int:
        """Samples kept: the band, the window and the crossing."""
        return self.band_samples + self.window_samples + 1

    def locate(self, accel: list[float], threshold: float) -> tuple[int, float, bool]:
        """The onset in ``accel`` (oldest first, the crossing last, :attr:`history` long):
        ``(i, x, jump)``, the onset at ``i + x`` samples (``x`` in ``[-1, 1]``); ``jump``:
        the rise's first sample read more than :data:`JUMP_BANDS` band half-widths above
        the band's mean (a jump in one sample, which dates only its interval)."""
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
        jump = first - m > JUMP_BANDS * (top - m)
        return j - 1, min(max(x, -1.0), 1.0), jump


#: Below this downward foot speed the foot's descent cannot date a contact, m/s.
LEVEL_MIN_SPEED_M_S = 0.2
#: The foot's descent speed is taken over this many samples before the contact interval.
LEVEL_SPEED_SAMPLES = 3
#: A jump whose foot was this many samples' descent below the contact level at its last
#: sample inside the band had touched before: its rise built up unseen.
JUMP_BELOW_SAMPLES = 1.0
#: A crossing of the contact level this far (samples) before the accelerometer's onset is
#: not the contact's: the accelerometer's date stands.
LEVEL_AGREE_SAMPLES = 5.0


class ContactLevel:
    """The estimated foot height at which contacts happen, m.

    The foot height comes from the kinematics and the string pot (the estimator's
    ``foot_height_m``: hip height less the leg's reach, 0 on the ground surface by its
    geometry), so the level starts at ``prior_m`` (the config's
    ``onset_contact_height_m``, 0). A calibration offset, a pad or a ground surface of its
    own shift where the foot meets the ground, so the level learns from the rises that
    jump out of the flight's band in one sample: such a contact is as likely anywhere in
    that sample interval, so the foot height at the interval's start less half the
    interval's descent is the level on average (a rise that builds over samples, through a
    ringing mount, says when the reading moved, which lags the contact: it does not
    teach). The prior counts as one touchdown, then an exponential average over
    ``hops``. A level that is biased (the contacts all falling at one phase of the
    sample clock) dates every touchdown by the same offset, which no period sees.
    """

    __slots__ = ("_hops", "count", "level_m")

    def __init__(self, hops: float, prior_m: float = 0.0) -> None:
        self._hops = max(hops, 1.0)
        self.count = 0  #: touchdowns learned from
        self.level_m = prior_m

    def learn(self, observed_m: float) -> None:
        """One touchdown's contact height, m."""
        self.count += 1
        self.level_m += (observed_m - self.level_m) / min(self.count + 1, self._hops)


def _crossing(feet: list[float], level_m: float, start: int) -> float:
    """Where ``feet`` (oldest first) first falls through ``level_m`` from ``start`` on,
    linear between the samples, in samples; NaN if it does not."""
    for i in range(max(start, 1), len(feet)):
        above, below = feet[i - 1], feet[i]
        if above > level_m >= below:
            return i - 1 + (above - level_m) / (above - below)
    return math.nan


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

    __slots__ = ("_accel", "_feet", "_i", "_last_accel", "_level", "_lockout", "_n",
                 "_onset", "_phase", "_speeds", "_td", "_threshold", "_timeout", "_times",
                 "_to", "onset_back")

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
        self._feet = [math.nan] * self._n  # the estimator's, by record()
        self._speeds = [math.nan] * self._n
        self._level = (ContactLevel(onset.level_hops, onset.contact_height_m)
                       if onset is not None and onset.level_hops > 0.0 else None)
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

    def record(self, foot_height_m: float, hip_speed_m_s: float) -> None:
        """This tick's estimated foot height (m) and hip speed (m/s, up positive), after
        :meth:`update`: the onset is dated, and its speed read, from these."""
        i = self._i - 1 if self._i else self._n - 1
        self._feet[i] = foot_height_m
        self._speeds[i] = hip_speed_m_s

    def onset_speed(self) -> float:
        """The hip's vertical speed at the last touchdown's instant, m/s (up positive),
        linear between the two samples around it; this tick's at the crossing tick.
        Call after this tick's :meth:`record`."""
        n, newest = self._n, (self._i - 1) % self._n
        back = self.onset_back
        whole = math.floor(back)
        later = self._speeds[(newest - whole) % n]
        frac = back - whole
        if not frac:
            return later
        earlier = self._speeds[(newest - whole - 1) % n]
        return later + frac * (earlier - later)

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
        j, x, jump = self._onset.locate(accel, self._threshold)
        at = j + x  # the onset, in samples of the history (chronological)
        if self._level is not None:
            at = self._by_descent(at, j, jump, times)
        self.onset_back = (self._n - 1) - at
        whole = min(math.floor(at), self._n - 2)
        return times[whole] + (at - whole) * (times[whole + 1] - times[whole])

    def _by_descent(self, at: float, j: int, jump: bool, times: list[float]) -> float:
        """The onset where the estimated foot height's descent crossed the contact level
        (:class:`ContactLevel`), given the accelerometer's onset ``at`` (``j``: its last
        sample inside the flight's band). For a rise that jumped out of the band in one
        sample the crossing is kept within that sample interval, the one the
        accelerometer brackets, and the level learns from it; any other crossing more than
        :data:`LEVEL_AGREE_SAMPLES` before ``at`` or more than half a sample past the
        deciding one (the ground moved, a stumble), or none, leaves the accelerometer's
        date."""
        i = self._i
        feet = self._feet[i:] + self._feet[:i]
        back = j - LEVEL_SPEED_SAMPLES
        speed = (feet[back] - feet[j]) / (times[j] - times[back])
        if not speed > LEVEL_MIN_SPEED_M_S:  # NaN too: no estimate recorded
            return at
        known = self._level.level_m
        interval = times[j + 1] - times[j]
        step = speed * interval  # a sample's descent
        if jump and feet[j] - known >= -JUMP_BELOW_SAMPLES * step:
            # Within the interval after j, at the descent's speed. One touchdown moves
            # the level by at most a sample's descent (over the hops it averages); a
            # "jump" whose foot had long passed the level is a rise that built before
            # it crossed the band (a mount's delay), and neither dates nor teaches.
            self._level.learn(min(max(feet[j] - 0.5 * step, known - step), known + step))
            return j + min(max((feet[j] - known) / speed, 0.0), interval) / interval
        # This tick's foot height is recorded after the dating: the newest is the last's.
        newest = len(feet) - 2
        crossing = _crossing(feet[:newest + 1], known,
                             newest - self._onset.window_samples)
        if crossing != crossing and feet[newest] > known:  # still above: extrapolate
            crossing = newest + (feet[newest] - known) / speed / (
                times[newest + 1] - times[newest])
        # The accelerometer's walk back errs early (the flight's shake merged with the
        # rise): a crossing after its onset stands, one before it by more than
        # LEVEL_AGREE_SAMPLES does not. One extrapolated a little past the deciding sample
        # (the descent's speed a little off) is that sample's: its reading has risen.
        if at - LEVEL_AGREE_SAMPLES <= crossing <= newest + 1.5:
            return min(crossing, newest + 1.0)
        return at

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
