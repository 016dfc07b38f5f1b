"""The ``[estimator]``, ``[controller]`` and ``[safety]`` tables: state estimation, the
two-state controller (phase switching, flight, stance, the hop laws and the lookup) and
the safety clamps and fault limits.

Part of the configuration tree (:mod:`hopper_rt.config.schema`, which re-exports it).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from hopper_rt.config.fields import choice, flag, integer, number, numbers


@dataclass(frozen=True)
class EstimatorConfig:
    """State estimation (``hopper_rt/control/estimator.py``)."""

    accel_noise_m_s2: float = number("accelerometer noise the height filter assumes",
                                     unit="m/s^2", ge=1e-4, le=100)
    height_noise_m: float = number("string-pot height noise the filter assumes", unit="m",
                                   ge=1e-7, le=0.1)
    joint_rate_cutoff_hz: float = number("joint-rate low-pass cutoff", unit="Hz", ge=0.1,
                                         le=1000)


@dataclass(frozen=True)
class PhaseConfig:
    """Flight/stance switching (Sec. 4.1)."""

    detector: str = choice(
        "touchdown instant: 'onset' (where the impact's rise left the flight's band) or "
        "'threshold' (the crossing tick itself, as before 2026-12-24)", "onset", "threshold")
    touchdown_accel_m_s2: float = number("touchdown when the accelerometer reads above",
                                         unit="m/s^2", gt=2, le=100)
    stance_timeout_s: float = number("stance ends this long after touchdown", unit="s", gt=0)
    flight_lockout_s: float = number("no touchdown this soon after lift-off", unit="s", ge=0)
    onset_window_s: float = number("onset: how far before the crossing the rise may start",
                                   unit="s", ge=0.002, le=0.05)
    onset_band_s: float = number("onset: the flight's band is measured over this long "
                                 "before that window", unit="s", ge=0.004, le=0.1)
    onset_band_sd: float = number("onset: the band's half-width in standard deviations of "
                                  "the flight's reading", ge=1, le=10)
    onset_floor_m_s2: float = number("onset: the band's least half-width", unit="m/s^2",
                                     gt=0, le=20)
    onset_level_hops: float = number(
        "onset: a one-sample rise dated within its sample interval by the estimated foot "
        "height, its contact level averaged over about this many touchdowns (0: off)",
        unit="hops", ge=0, le=1000)
    onset_contact_height_m: float = number(
        "onset: the estimated foot height at contact until the touchdowns teach it",
        unit="m", ge=-0.05, le=0.05)


@dataclass(frozen=True)
class FlightConfig:
    """Flight: position control back to the home pose (Sec. 4.2)."""

    hip_kp_v_per_rad: float = number("hip P gain", unit="V/rad", gt=0)
    knee_kp_v_per_rad: float = number("knee P gain", unit="V/rad", gt=0)
    zvd: bool = flag("shape the hip reference with a ZVD shaper (closed-loop signal shaping)")
    zvd_freq_hz: float = number("hip closed-loop mode the shaper cancels", unit="Hz",
                                ge=0.5, le=100)
    zvd_zeta: float = number("damping ratio of that mode", ge=0, lt=1)


@dataclass(frozen=True)
class StanceConfig:
    """Stance: the knee at V_c; the hip keeps the foot under the hip."""

    hip_kp_v_per_rad: float = number("hip P gain on the foot-under-hip angle", unit="V/rad",
                                     gt=0)
    hip_feedforward: float = number("hip volts per knee volt, so the leg extends straight")
    belt_feedforward_v_s_per_m: float = number(
        "hip volts per m/s of belt speed, so the hip follows the belt", unit="V s/m")
    sweep_s: float = number("running: sweep the foot at belt speed this long before the "
                            "predicted touchdown", unit="s", ge=0)


@dataclass(frozen=True)
class HopConfig:
    """The per-hop controller: which law, and the paper law's gains (Fig. 11, Eq. 21)."""

    law: str = choice("hop law: 'paper' (Fig. 11) or 'model' (docs/controller.md)",
                      "paper", "model")

    kp_v_per_s: float = number("initial K_P", unit="V/s", ge=0)
    ki_v_per_s: float = number("K_I", unit="V/s", ge=0)
    i_limit_v: float = number("anti-windup: the integral term stays within +/-", unit="V",
                              ge=0)
    v_c_min_v: float = number("lowest stance command", unit="V", ge=-10, le=10)
    v_c_max_v: float = number("highest stance command", unit="V", ge=-10, le=10)
    adapt_kp: bool = flag("adapt K_P on hops where the demand changed (Eq. 21, corrected)")
    kp_step: float = number("delta of Eq. 21", unit="V/s per s of error", ge=0)
    kp_min_v_per_s: float = number("K_P lower bound", unit="V/s", ge=0)
    kp_max_v_per_s: float = number("K_P upper bound", unit="V/s", ge=0)
    integrate_on_steps: bool = flag("also integrate hops whose demand changed")

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.v_c_min_v < self.v_c_max_v:
            yield "v_c_max_v", f"must be above v_c_min_v = {self.v_c_min_v:g}"
        if not self.kp_min_v_per_s <= self.kp_max_v_per_s:
            yield "kp_max_v_per_s", f"must be at least kp_min_v_per_s = {self.kp_min_v_per_s:g}"


@dataclass(frozen=True)
class ModelConfig:
    """The model hop law (``hopper_rt/control/model_law.py``, docs/controller.md)."""

    preview: int = integer("look one hop ahead: 1 prepares steps one hop cannot meet, 0 "
                           "solves each hop alone", ge=0, le=1)
    preview_max_miss_s: float = number("the most a prepared hop may be planned to miss its "
                                       "own demand", unit="s", gt=0, le=1)
    memory_hops: float = number("hops over which what a hop taught fades back to the prior",
                                gt=1, le=1000)
    period_noise_s: float = number("a hop's period about the model, standard deviation",
                                   unit="s", gt=0, le=0.1)
    speed_noise_m_s: float = number("a touchdown speed about the speed model, standard "
                                    "deviation", unit="m/s", gt=0, le=1)
    prior_period_sd_s: float = number("how far each prior period coefficient may be off",
                                      unit="s", gt=0, le=1)
    prior_speed_sd_m_s: float = number("how far each prior speed coefficient may be off",
                                       unit="m/s", gt=0, le=5)
    huber_k: float = number("a hop missing the model by more standard deviations than this "
                            "is down-weighted", gt=0, le=100)
    speed_min_m_s: float = number("lowest downward touchdown speed the model works over",
                                  unit="m/s", ge=0, le=10)
    speed_max_m_s: float = number("highest downward touchdown speed the model works over",
                                  unit="m/s", gt=0, le=10)
    contact_time_s: float = number("lookup prior: ground contact time of a hop", unit="s",
                                   gt=0, le=1)
    speed_carryover: float = number("lookup prior: share of a touchdown speed surplus the "
                                    "leg returns at lift-off", ge=0, le=1)
    prior_period_coefficients: tuple[float, ...] = numbers(
        "calibrated prior of the period, terms 1, V, s, V^2, V s, s^2, max(0, -V) (empty: "
        "from the lookup)", unit="s/V^i/(m/s)^j", min_items=0)
    prior_speed_coefficients: tuple[float, ...] = numbers(
        "calibrated prior of the next touchdown speed, same terms (empty: from the lookup)",
        unit="m/s/V^i/(m/s)^j", min_items=0)
    max_touchdown_speed_m_s: float = number(
        "safety envelope: no command whose predicted next touchdown is faster", unit="m/s",
        gt=0, le=10)
    speed_smoothing: float = number("share of the measured touchdown speed against the "
                                    "speed model's prediction (1: measured only)", gt=0, le=1)
    fallback_to_paper: bool = flag("hand the hop over to the paper law's PI while the model "
                                   "is refused")
    envelope: str = choice(
        "the demands the model law is given: 'model' (demand_min_s..demand_max_s; the law "
        "judges each hop's reach itself) or 'lookup' (the lookup's envelope, as before "
        "2026-12-24)", "model", "lookup")
    demand_min_s: float = number("the model law's shortest demand (envelope = 'model')",
                                 unit="s", ge=0.2, le=1.0)
    demand_max_s: float = number("the model law's longest demand (envelope = 'model')",
                                 unit="s", ge=0.2, le=1.0)
    envelope_peak_accel_m_s2: float = number(
        "safety envelope, learned: a hop reading more than this on the accelerometer lowers "
        "the touchdown-speed ceiling below its touchdown speed", unit="m/s^2", gt=0, le=1000)
    retract_max_m: float = number(
        "the most the preview may retract the leg at the end of a flight to set up a step "
        "up (0: never)", unit="m", ge=0, le=0.1)

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.demand_max_s - self.demand_min_s >= 0.01:
            yield "demand_max_s", (f"must be at least 0.01 s above demand_min_s = "
                                   f"{self.demand_min_s:g}")
        if not self.speed_max_m_s - self.speed_min_m_s >= 0.1:
            yield "speed_max_m_s", (f"must be at least 0.1 m/s above speed_min_m_s = "
                                    f"{self.speed_min_m_s:g}")
        for name in ("prior_period_coefficients", "prior_speed_coefficients"):
            if len(getattr(self, name)) not in (0, 6, 7):
                yield name, ("must hold 7 numbers (1, V, s, V^2, V s, s^2, max(0, -V)), 6 "
                             "(no hinge: a calibration from before it) or none")
        if bool(self.prior_period_coefficients) != bool(self.prior_speed_coefficients):
            yield "prior_speed_coefficients", ("give both prior_period_coefficients and "
                                               "prior_speed_coefficients, or neither")


@dataclass(frozen=True)
class LookupConfig:
    """The steady-state feed-forward f_ss(T) (Eq. 20 until a calibration replaces it)."""

    coefficients: tuple[float, ...] = numbers("cubic coefficients, highest power first",
                                              unit="V/s^k", min_items=2)
    period_min_s: float = number("valid from", unit="s", gt=0)
    period_max_s: float = number("valid to", unit="s", gt=0)
    speed_offset_v_per_m_s: float = number("treadmill offset slope (Fig. 16)", unit="V s/m")
    speed_offset_v: float = number("treadmill offset at zero speed", unit="V")

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.period_min_s < self.period_max_s:
            yield "period_max_s", f"must be above period_min_s = {self.period_min_s:g}"


@dataclass(frozen=True)
class ControllerConfig:
    """The two-state controller of Secs. 4.1-4.3."""

    phase: PhaseConfig
    flight: FlightConfig
    stance: StanceConfig
    hop: HopConfig
    model: ModelConfig
    lookup: LookupConfig


@dataclass(frozen=True)
class SafetyConfig:
    """Clamps and fault limits. Soft stroke limits are stated at the joints: a command
    that would drive a joint further past its limit is zeroed."""

    # Bounds: a joint turns less than half a turn either way; the string pot reads
    # +/-0.30 rad at its ADC ends; the accelerometer's range is +/-16 g.
    hip_soft_min_rad: float = number("hip soft stroke limit, low", unit="rad", ge=-3.2, le=3.2)
    hip_soft_max_rad: float = number("hip soft stroke limit, high", unit="rad", ge=-3.2,
                                     le=3.2)
    knee_soft_min_rad: float = number("knee soft stroke limit, low", unit="rad", ge=-3.2,
                                      le=3.2)
    knee_soft_max_rad: float = number("knee soft stroke limit, high", unit="rad", ge=-3.2,
                                      le=3.2)
    sensor_margin_rad: float = number("a joint this far past its soft limit is a sensor fault",
                                      unit="rad", gt=0, le=1.0)
    beam_min_rad: float = number("lowest plausible beam angle", unit="rad", ge=-0.3, le=0.3)
    beam_max_rad: float = number("highest plausible beam angle", unit="rad", ge=-0.3, le=0.3)
    accel_limit_m_s2: float = number("an accelerometer reading beyond this is a fault",
                                     unit="m/s^2", gt=0, le=157)
    foot_depth_limit_m: float = number(
        "encoders and string pot disagree when the foot is this far below the ground",
        unit="m", gt=0, le=0.5)
    foot_height_limit_m: float = number(
        "encoders and string pot disagree when the foot is this far above the ground",
        unit="m", gt=0, le=1.5)
    analog_freeze_s: float = number(
        "string pot or accelerometer code unchanged this long: frozen (0: no check)",
        unit="s", ge=0, le=1)
    encoder_freeze_s: float = number(
        "encoder count unchanged this long while its valve is driven: frozen (0: no check)",
        unit="s", ge=0, le=1)
    flight_timeout_s: float = number(
        "no touchdown this long after the last lift-off or the start: not hopping "
        "(0: no check)", unit="s", ge=0, le=60)
    encoder_freeze_min_v: float = number("valve command that must move its joint", unit="V",
                                         gt=0, le=10)

    def problems(self) -> Iterator[tuple[str, str]]:
        for joint in ("hip", "knee"):
            if not getattr(self, f"{joint}_soft_min_rad") < getattr(self, f"{joint}_soft_max_rad"):
                yield f"{joint}_soft_max_rad", f"must be above {joint}_soft_min_rad"
        if not self.beam_min_rad < self.beam_max_rad:
            yield "beam_max_rad", "must be above beam_min_rad"
