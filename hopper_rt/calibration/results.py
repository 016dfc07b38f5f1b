"""What a calibration measured and fitted: one record per steady point and per speed
point, and :class:`CalibrationResult` with the tables it gives (``[controller.lookup]``,
``[controller.model]``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from hopper_rt.calibration.errors import CalibrationError
from hopper_rt.calibration.fit import LineFit, LookupFit
from hopper_rt.calibration.settings import CalibrationSettings
from hopper_rt.calibration.transient import TransientResult

__all__ = ["CalibrationResult", "SpeedPoint", "SteadyPoint"]


@dataclass(frozen=True)
class SteadyPoint:
    """One point of the steady-state map.

    Attributes
    ----------
    v_c_v : float
        The stance command held, V.
    period_s, spread_s : float
        Steady period (the settled window's mean) and its standard deviation, s.
    range_s, drift_s : float
        The window's ``max - min`` and least-squares drift, s.
    settled : bool
        The periods settled within ``max_hops``.
    settle_hop : int or None
        Hop at which they did (the hop whose period completed the window).
    measured_from : int or None
        First hop of the window the statistics come from: the ``measure_hops`` hops
        after ``settle_hop`` (the settled window itself when ``measure_hops <= 1``, the
        last window when unsettled).
    hops : int
        Hop periods measured.
    periods_s : tuple of float
        Every measured period, hop 0 (from the first touchdown) first.
    fault : str or None
        Why the point ended early, if it did.
    wall_s : float
        Wall time of the point.
    """

    v_c_v: float
    period_s: float
    spread_s: float
    range_s: float
    drift_s: float
    settled: bool
    settle_hop: int | None
    measured_from: int | None
    hops: int
    periods_s: tuple[float, ...]
    fault: str | None
    wall_s: float


@dataclass(frozen=True)
class SpeedPoint:
    """One treadmill speed of the offset measurement.

    Attributes
    ----------
    speed_m_s : float
        Belt speed, m/s.
    v_c_v, v_c_spread_v : float
        Mean and standard deviation of the launching commands over the settled window, V.
    period_s, spread_s : float
        Mean and standard deviation of the same hops' periods, s.
    feedforward_v : float
        The constant feed-forward ``V_0`` the integral started from, V.
    settled : bool
        The search settled within ``offset_max_hops``.
    settle_hop : int or None
        Hop at which it did.
    hops : int
        Hop periods measured.
    periods_s, v_c_history_v : tuple of float
        Per hop: the period and the command that launched it.
    fault : str or None
        Why the point ended early, if it did.
    wall_s : float
        Wall time.
    """

    speed_m_s: float
    v_c_v: float
    v_c_spread_v: float
    period_s: float
    spread_s: float
    feedforward_v: float
    settled: bool
    settle_hop: int | None
    hops: int
    periods_s: tuple[float, ...]
    v_c_history_v: tuple[float, ...]
    fault: str | None
    wall_s: float


@dataclass
class CalibrationResult:
    """Everything one calibration measured and fitted.

    Attributes
    ----------
    settings : CalibrationSettings
    steady : list of SteadyPoint
        In the order of ``points_v``.
    fit : LookupFit or None
        The lookup fitted to the settled steady points (None if it could not be).
    speed : list of SpeedPoint
        In the order of :meth:`CalibrationSettings.speeds`.
    offsets_v : list of float
        ``V_c(v) - V_c(0)`` per speed point (NaN where either is missing).
    offset_fit : LineFit or None
        The line through the settled offsets against ``|v|``.
    foot_sweep_s : float or None
        The foot sweep the speed points ran with (None: no sweep in this build, or no
        speed measured).
    transient : TransientResult or None
        The transient stage (None: not run).
    warnings : list of str
    wall_s : float
    """

    settings: CalibrationSettings
    steady: list[SteadyPoint]
    fit: LookupFit | None
    speed: list[SpeedPoint] = field(default_factory=list)
    offsets_v: list[float] = field(default_factory=list)
    offset_fit: LineFit | None = None
    foot_sweep_s: float | None = None
    transient: TransientResult | None = None
    warnings: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    def model_values(self) -> dict:
        """The ``[controller.model]`` prior this calibration gives ({} without one)."""
        fit = self.transient.fit if self.transient is not None else None
        if fit is None or not fit.rising:
            return {}
        return {"prior_period_coefficients": list(fit.period_coefficients),
                "prior_speed_coefficients": list(fit.speed_coefficients)}

    def lookup_values(self) -> dict:
        """The ``[controller.lookup]`` table this calibration gives."""
        if self.fit is None:
            raise CalibrationError("no steady-state lookup was fitted: nothing to write")
        line = self.offset_fit
        return {
            "coefficients": list(self.fit.coefficients),
            "period_min_s": self.fit.period_min_s,
            "period_max_s": self.fit.period_max_s,
            "speed_offset_v_per_m_s": line.slope if line is not None else 0.0,
            "speed_offset_v": line.intercept if line is not None else 0.0,
        }
