"""What a calibration measures and how: :class:`CalibrationSettings` and its defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from drivers import is_simulated
from hopper_rt.calibration.settle import SettleParams
from hopper_rt.config.schema import Config

#: Default stance commands of the steady-state map, V: on the sim's hard ground they
#: hold 0.351-0.593 s, beyond each end of the 0.38-0.57 s of Fig. 14 (from 2.5 V the map
#: began at 0.3955 s, so the lookup's envelope clipped demands of 0.38-0.395 s).
DEFAULT_POINTS_V = (2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5, 7.0)
#: Default treadmill speeds, m/s (Sec. 5.2-5.3).
DEFAULT_SPEEDS_M_S = (0.0, 0.37, 0.71)
#: The demanded period range the lookup must cover, s (Fig. 14).
DEFAULT_DEMANDED_S = (0.38, 0.57)
#: The period the speed offset holds, s (Fig. 16).
REFERENCE_PERIOD_S = 0.472
#: The fitted lookup must predict every measured steady period within this, s.
PERIOD_RESIDUAL_LIMIT_S = 0.005

def foot_sweep_s(cfg: Config) -> float | None:
    """The running controller's foot sweep (``controller.stance.sweep_s``, s) when this
    build has one, else None: without it the foot is dragged at belt speed."""
    sweep = getattr(cfg.controller.stance, "sweep_s", None)
    return float(sweep) if sweep is not None else None


FOOT_SWEEP_CAVEAT = (
    "no treadmill foot sweep (Sec. 5.2) in this build: at belt speed the foot is "
    "dragged through the stance, so these offsets are a dragged foot's, not running's"
)


@dataclass(frozen=True)
class CalibrationSettings:
    """What to measure and how (the ``hopper-rt calibrate`` options).

    Attributes
    ----------
    driver : str
        Backend name (``sim``, or a rig's).
    points_v : tuple of float
        Stance commands of the steady-state map, V.
    speeds_m_s : tuple of float
        Treadmill speeds of the offset, m/s; 0 is added when missing; empty: no offset.
    demanded_s : (float, float)
        Period range the lookup must cover, s (a warning otherwise).
    reference_period_s : float
        Period the speed offset holds, s.
    ground : str or None
        ``hard`` or ``soft``: the sim's ground (None: ``sim.ground.initial``); on a rig
        what the operator set up, for the file's metadata.
    seed : int or None
        Sim noise seed (None: ``run.seed``).
    max_hops : int
        Hops after which a steady point gives up settling.
    fit_all : bool
        Fit every settled point; by default only those inside ``demanded_s`` and the
        nearest beyond each end (:func:`~hopper_rt.calibration.fit.fit_selection`).
    measure_hops : int
        Hops measured after settling (steady points and offset runs alike); the steady
        values are their mean and standard deviation (``<= 1``: the settled window's).
    settle : SettleParams
        Settling of the steady points' periods, s.
    offset_settle : SettleParams
        Settling of the offset runs' commands, V.
    offset_period_tolerance_s : float
        An offset run is settled only when its window's mean period is this close to
        the reference, s.
    offset_ki_v_per_s, offset_kp_v_per_s : float
        Gains of the offset search loop.
    offset_max_hops : int
        Hops after which an offset run gives up.
    jobs : int
        Worker processes (sim only; 1 runs in this process).
    scheduler : str or None
        A Dask scheduler's address: the points run on that cluster instead of local
        processes (:mod:`hopper_rt.executor`; sim only).
    realtime : bool or None
        Clock; None: lockstep on the sim, real time on any other driver.
    driver_options : dict
        Extra backend keyword arguments.
    log_dir : Path or None
        Write one MCAP log per point there (None: no logs).
    transient : bool
        Run the transient stage (:mod:`hopper_rt.calibration.transient`): the model law's
        prior, fitted to dithered hops.
    transient_hops : int
        Hops it measures (after ``transient_skip`` that start the leg hopping).
    transient_dither_v : float
        Half-width of its uniform dither about the lookup, V.
    """

    driver: str = "sim"
    points_v: tuple[float, ...] = DEFAULT_POINTS_V
    speeds_m_s: tuple[float, ...] = DEFAULT_SPEEDS_M_S
    demanded_s: tuple[float, float] = DEFAULT_DEMANDED_S
    reference_period_s: float = REFERENCE_PERIOD_S
    ground: str | None = None
    seed: int | None = None
    max_hops: int = 60
    fit_all: bool = False
    measure_hops: int = 12
    settle: SettleParams = field(default_factory=SettleParams)
    offset_settle: SettleParams = field(default_factory=lambda: SettleParams(
        window=10, tolerance=0.15, trend=0.06, skip=4, measure="range"))
    offset_period_tolerance_s: float = 0.002
    offset_ki_v_per_s: float = 10.0
    offset_kp_v_per_s: float = 0.0
    offset_max_hops: int = 80
    jobs: int = 1
    scheduler: str | None = None
    realtime: bool | None = None
    driver_options: dict = field(default_factory=dict)
    log_dir: Path | None = None
    transient: bool = True
    transient_hops: int = 60
    transient_dither_v: float = 4.0
    transient_skip: int = 4

    @property
    def lockstep(self) -> bool:
        return not self.realtime if self.realtime is not None else is_simulated(self.driver)

    def speeds(self) -> tuple[float, ...]:
        """The speeds measured: 0 first (the baseline), then the others, no repeats."""
        if not self.speeds_m_s:
            return ()
        rest = sorted({abs(float(v)) for v in self.speeds_m_s} - {0.0})
        return (0.0, *rest)

    def problems(self) -> list[str]:
        out = []
        if len(set(self.points_v)) < 2:  # found now, not after the whole speed sweep
            out.append(f"{len(set(self.points_v))} steady-state point(s) (--points): the "
                       "lookup needs at least 2 (a line), 4 for its cubic")
        for v in self.points_v:
            if not (math.isfinite(v) and -10.0 <= v <= 10.0):
                out.append(f"point {v!r} V: must be within the DAC's -10..10 V")
        for v in self.speeds_m_s:
            if not (math.isfinite(v) and abs(v) <= 5.0):
                out.append(f"speed {v!r} m/s: must be within -5..5 m/s")
        lo, hi = self.demanded_s
        if not (0.05 <= lo < hi <= 5.0):
            out.append(f"demanded range {lo!r}:{hi!r} s: need 0.05 <= min < max <= 5")
        if not 0.05 <= self.reference_period_s <= 5.0:
            out.append(f"reference period {self.reference_period_s!r} s: must be 0.05-5 s")
        if self.jobs < 1:
            out.append(f"jobs = {self.jobs}: must be >= 1")
        simulated = is_simulated(self.driver)
        if self.jobs > 1 and not simulated:
            out.append(f"jobs = {self.jobs}: parallel points need --driver sim (one rig)")
        if self.scheduler is not None and not simulated:
            out.append("--scheduler: points on a cluster need --driver sim (one rig)")
        if self.realtime is False and not simulated:
            out.append("lockstep runs on sim time: only with --driver sim")
        need = self.settle.skip + self.settle.window
        if self.max_hops < need:
            out.append(f"max_hops = {self.max_hops}: a settled window needs {need} hops")
        if self.offset_max_hops < self.offset_settle.skip + self.offset_settle.window + 1:
            out.append(f"offset_max_hops = {self.offset_max_hops}: too few for a window")
        if not (self.offset_ki_v_per_s > 0 and self.offset_kp_v_per_s >= 0):
            out.append("offset search gains: need K_I > 0 and K_P >= 0")
        if self.ground not in (None, "hard", "soft"):
            out.append(f"ground {self.ground!r}: must be hard or soft")
        if self.transient and self.transient_hops < 12:
            out.append(f"transient hops = {self.transient_hops}: the model needs at least 12")
        if not (math.isfinite(self.transient_dither_v) and 0.0 <= self.transient_dither_v
                <= 20.0):
            out.append(f"transient dither {self.transient_dither_v!r} V: must be 0-20 V")
        return out


# --- results ---------------------------------------------------------------------------
