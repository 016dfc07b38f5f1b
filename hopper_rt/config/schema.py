"""The configuration tree: one frozen dataclass per TOML table.

Field declarations carry type, range and unit (see :mod:`hopper_rt.config.fields`); the
values, defaults included, come from the TOML files in ``configs/``. A dataclass may add
cross-field rules in ``problems()``, which yields ``(field_name, message)`` pairs.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from hopper_rt.config.fields import choice, flag, integer, number, numbers, text


@dataclass(frozen=True)
class GroundConfig:
    """Ground of model (b), Eq. 19: ``F = F0 (-h_f/δ0)^1.5 - c_gr ḣ_f``, pushing only."""

    f0_n: float = number("ground force at the reference penetration", unit="N", gt=0)
    delta0_m: float = number("reference penetration", unit="m", gt=0)
    c_gr_n_s_m: float = number("ground damping", unit="N s/m", ge=0)


@dataclass(frozen=True)
class GroundsConfig:
    """The two grounds of Table 1."""

    hard: GroundConfig
    soft: GroundConfig


@dataclass(frozen=True)
class MasslessConfig:
    """Model (a), Eq. 1: body on a massless spring-damper foot."""

    zeta: float = number("damping ratio c / (2 sqrt(k m))", ge=0, lt=1)
    omega_n_rad_s: float = number("natural frequency sqrt(k/m)", unit="rad/s", gt=0)
    h0_m: float = number("initial apex height above the touchdown point", unit="m", gt=0)


@dataclass(frozen=True)
class CompliantConfig:
    """Model (b), Eq. 19 and Table 1: foot mass on compliant ground."""

    body_mass_kg: float = number("body mass m_b", unit="kg", gt=0)
    foot_mass_kg: float = number("foot mass m_f", unit="kg", gt=0)
    k_n_m: float = number("foot spring stiffness", unit="N/m", gt=0)
    c_n_s_m: float = number("foot damping", unit="N s/m", ge=0)
    h0_m: float = number("initial body and foot height", unit="m", gt=0)
    retract_speed_m_s: float = number("actuator retraction speed in flight", unit="m/s", gt=0)
    rtol: float = number("integrator relative tolerance", gt=0, lt=1e-3)
    atol: float = number("integrator absolute tolerance", unit="m, m/s", gt=0, lt=1e-3)


@dataclass(frozen=True)
class Fig3Config:
    """Fig. 3: the return map of Eq. 6 against model (a)."""

    q_m_s: tuple[float, ...] = numbers("actuator speeds of the curves", unit="m/s")
    height_min_m: float = number("smallest previous height", unit="m", gt=0)
    height_max_m: float = number("largest previous height", unit="m", gt=0)
    points: int = integer("points per curve", ge=2, le=10000)

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.height_min_m < self.height_max_m:
            yield "height_max_m", f"must be above height_min_m = {self.height_min_m:g}"


@dataclass(frozen=True)
class Fig5Config:
    """Fig. 5: the adaptive controller from deliberately poor gains."""

    k1_initial: float = number("initial K_a", unit="m^0.5/s")
    k2_initial: float = number("initial K_b", unit="m^0.5/s", gt=0)


@dataclass(frozen=True)
class GroundChangeConfig:
    """A soft-ground interval: soft for the stances after hops ``soft_after_hop`` to
    ``hard_after_hop - 1``, hard again from the stance after ``hard_after_hop``."""

    soft_after_hop: int = integer("last hop before the ground turns soft", ge=0)
    hard_after_hop: int = integer("last hop before the ground turns hard again", ge=0)

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.soft_after_hop < self.hard_after_hop:
            yield "hard_after_hop", f"must be after soft_after_hop = {self.soft_after_hop}"


@dataclass(frozen=True)
class Fig6Config(GroundChangeConfig):
    """Fig. 6: constant demand on model (b), soft ground for a while."""

    demand_m: float = number("constant demanded apex height", unit="m", gt=0)


@dataclass(frozen=True)
class PaperConfig:
    """The Section 3 studies run by ``hopper-rt paper``."""

    g_m_s2: float = number("gravity", unit="m/s^2", gt=0)
    seed: int = integer("seed of the random demands", ge=0)
    hops: int = integer("hops per run of Figs. 4-7", ge=4, le=100000)
    demand_min_m: float = number("smallest random demand", unit="m", gt=0)
    demand_max_m: float = number("largest random demand", unit="m", gt=0)
    error_from_hop: int = integer("first hop counted in the error statistics", ge=1)
    reconverge_tolerance: float = number("relative height error counted as converged",
                                         gt=0, lt=1)
    rho_min: float = number("Eq. 18 guard: adapt only when |rho| exceeds this", ge=0)
    k2_min_fraction: float = number(
        "hold K2 when the identified value is below this fraction of its analytic value",
        ge=0, lt=1)
    massless: MasslessConfig
    compliant: CompliantConfig
    ground: GroundsConfig
    fig3: Fig3Config
    fig5: Fig5Config
    fig6: Fig6Config
    fig7: GroundChangeConfig

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.demand_min_m < self.demand_max_m:
            yield "demand_max_m", f"must be above demand_min_m = {self.demand_min_m:g}"


# --- The rig (Table 2) and its sensor scaling ---------------------------------------


@dataclass(frozen=True)
class GeometryConfig:
    """Rig geometry (Table 2 where it gives a value)."""

    beam_length_m: float = number("hip-beam pivot distance", unit="m", gt=0)
    pivot_height_m: float = number("beam pivot height above the ground", unit="m", gt=0)
    thigh_length_m: float = number("link 1, hip to knee", unit="m", gt=0)
    shank_length_m: float = number("link 2, knee to foot", unit="m", gt=0)
    foot_radius_m: float = number("radius of the foot's contact sphere", unit="m", gt=0)
    imu_height_m: float = number("accelerometer height above the hip joint", unit="m", ge=0)


@dataclass(frozen=True)
class MassConfig:
    """Masses (Table 2); the hip body takes what the total leaves."""

    total_kg: float = number("total moving mass, beam included", unit="kg", gt=0)
    thigh_kg: float = number("link 1 mass", unit="kg", gt=0)
    shank_kg: float = number("link 2 mass", unit="kg", gt=0)
    foot_kg: float = number("foot mass below the foot spring", unit="kg", gt=0)
    beam_width_m: float = number("aluminium box beam width", unit="m", gt=0)
    beam_wall_m: float = number("aluminium box beam wall thickness", unit="m", gt=0)
    beam_density_kg_m3: float = number("beam material density", unit="kg/m^3", gt=0)


@dataclass(frozen=True)
class FootConfig:
    """The compliant foot: a spring along the shank."""

    stiffness_n_m: float = number("foot spring stiffness", unit="N/m", gt=0)
    damping_n_s_m: float = number("foot spring damping", unit="N s/m", ge=0)
    travel_m: float = number("foot spring travel before its stop", unit="m", gt=0)


@dataclass(frozen=True)
class HomeConfig:
    """The flight home pose."""

    hip_rad: float = number("home hip angle theta1", unit="rad", gt=-3.2, lt=3.2)
    knee_rad: float = number("home knee angle theta2", unit="rad", gt=-3.2, lt=3.2)


@dataclass(frozen=True)
class EncoderScaling:
    counts_per_rev: int = integer("encoder counts per revolution (after quadrature)", gt=0)
    hip_zero_counts: int = integer("hip counts at theta1 = 0")
    knee_zero_counts: int = integer("knee counts at theta2 = 0")
    hip_sign: int = integer("+1 or -1: counting direction against theta1", ge=-1, le=1)
    knee_sign: int = integer("+1 or -1: counting direction against theta2", ge=-1, le=1)

    def problems(self) -> Iterator[tuple[str, str]]:
        for name in ("hip_sign", "knee_sign"):
            if getattr(self, name) == 0:
                yield name, "must be +1 or -1"


@dataclass(frozen=True)
class StringPotScaling:
    adc_bits: int = integer("string-pot ADC resolution", unit="bits", ge=8, le=24)
    adc_vref_v: float = number("ADC full-scale voltage", unit="V", gt=0)
    volts_at_zero_rad: float = number("string-pot voltage at beam angle 0", unit="V")
    rad_per_volt: float = number("beam angle per volt", unit="rad/V")

    def problems(self) -> Iterator[tuple[str, str]]:
        if self.rad_per_volt == 0.0:
            yield "rad_per_volt", "must not be 0"


@dataclass(frozen=True)
class AccelScaling:
    counts_per_g: float = number("accelerometer counts per g", gt=0)
    zero_counts: float = number("reading at zero specific force")
    range_counts: int = integer("largest magnitude the device reports", gt=0)
    g_m_s2: float = number("standard gravity used for g", unit="m/s^2", gt=0)


@dataclass(frozen=True)
class DacScaling:
    range_v: float = number("DAC output range, +/-", unit="V", gt=0)
    bits: int = integer("DAC resolution", unit="bits", ge=8, le=24)


@dataclass(frozen=True)
class ScalingConfig:
    """Raw readings to SI units: shared by every backend."""

    encoder: EncoderScaling
    stringpot: StringPotScaling
    accel: AccelScaling
    dac: DacScaling


@dataclass(frozen=True)
class RigConfig:
    """The physical rig: geometry, masses, foot, home pose and sensor scaling."""

    geometry: GeometryConfig
    mass: MassConfig
    foot: FootConfig
    home: HomeConfig
    scaling: ScalingConfig


# --- The simulated rig --------------------------------------------------------------


@dataclass(frozen=True)
class ValveConfig:
    """Servo valve (critical centre, four-way)."""

    rated_flow_m3_s: float = number("rated flow at the rated pressure drop", unit="m^3/s", gt=0)
    rated_drop_pa: float = number("total valve drop of the rated flow (both edges)",
                                  unit="Pa", gt=0)
    spool_freq_hz: float = number("spool natural frequency", unit="Hz", gt=0)
    spool_damping: float = number("spool damping ratio", gt=0)
    null_leak_m3_s_pa: float = number("leakage flow per pascal at null", unit="m^3/(s Pa)",
                                      ge=0)


@dataclass(frozen=True)
class CylinderConfig:
    """Hydraulic cylinder (Table 2: 16 mm bore, 80 mm stroke)."""

    bore_m: float = number("piston diameter", unit="m", gt=0)
    rod_m: float = number("rod diameter on the B side (0: equal areas)", unit="m", ge=0)
    stroke_m: float = number("stroke", unit="m", gt=0)
    dead_volume_m3: float = number("oil volume per chamber at zero stroke, lines included",
                                   unit="m^3", gt=0)
    coulomb_n: float = number("Coulomb (seal) friction", unit="N", ge=0)
    viscous_n_s_m: float = number("viscous friction", unit="N s/m", ge=0)
    cross_leak_m3_s_pa: float = number("leakage across the piston", unit="m^3/(s Pa)", ge=0)

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.rod_m < self.bore_m:
            yield "rod_m", f"must be smaller than bore_m = {self.bore_m:g}"


@dataclass(frozen=True)
class CylinderMountConfig:
    """Where a cylinder attaches: base on the parent body, rod eye on the child link
    (x forward, z up, in each body's frame at the zero pose), and its extension at the
    home pose."""

    base_x_m: float = number("base attachment x on the parent body", unit="m")
    base_z_m: float = number("base attachment z on the parent body", unit="m")
    rod_x_m: float = number("rod-eye attachment x on the child link", unit="m")
    rod_z_m: float = number("rod-eye attachment z on the child link", unit="m")
    home_extension_m: float = number("rod extension at the home pose", unit="m", gt=0)


@dataclass(frozen=True)
class HydraulicsConfig:
    supply_pa: float = number("supply pressure (Table 2: 160 bar)", unit="Pa", gt=0)
    tank_pa: float = number("tank (return) pressure", unit="Pa", ge=0)
    relief_pa: float = number("highest chamber pressure under load (relief valve)",
                              unit="Pa", gt=0)
    bulk_modulus_pa: float = number("effective oil bulk modulus", unit="Pa", gt=0)
    valve: ValveConfig
    cylinder: CylinderConfig
    hip_mount: CylinderMountConfig
    knee_mount: CylinderMountConfig

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.tank_pa < self.supply_pa:
            yield "tank_pa", f"must be below supply_pa = {self.supply_pa:g}"
        if not self.relief_pa >= self.supply_pa:
            yield "relief_pa", f"must be at least supply_pa = {self.supply_pa:g}"


@dataclass(frozen=True)
class GroundPresetConfig:
    stiffness_n_m: float = number("ground contact stiffness", unit="N/m", gt=0)
    damping_n_s_m: float = number("ground contact damping", unit="N s/m", ge=0)
    friction: float = number("sliding friction coefficient", gt=0)


@dataclass(frozen=True)
class SimGroundConfig:
    initial: str = choice("ground at start", "hard", "soft")
    hard: GroundPresetConfig
    soft: GroundPresetConfig


@dataclass(frozen=True)
class SimNoiseConfig:
    stringpot_v: float = number("string-pot noise, standard deviation", unit="V", ge=0)
    accel_m_s2: float = number("accelerometer noise, standard deviation", unit="m/s^2", ge=0)
    accel_mount_hz: float = number(
        "natural frequency of the accelerometer's mount, which rings at touchdown "
        "(0: a rigid mount)", unit="Hz", ge=0, le=400)
    accel_mount_damping: float = number("damping ratio of the accelerometer's mount",
                                        gt=0, le=2)


@dataclass(frozen=True)
class SimBeamConfig:
    """How the beam and the hip are modelled (docs/sim.md, "Options")."""

    segments: int = integer(
        "beam bodies: 1 is rigid; 2 or 3 are joined by bending springs, so the beam "
        "flexes (first mode from its section)", ge=1, le=3)
    modulus_pa: float = number("Young's modulus of the beam", unit="Pa", gt=1e9, le=1e12)
    damping_ratio: float = number("damping ratio of the beam's first bending mode", ge=0,
                                  le=1)
    parallelogram: bool = flag("hold the hip level (false: rigid on the beam, it tilts "
                               "with the beam's swing)")


@dataclass(frozen=True)
class SimFootConfig:
    """How the compliant foot is modelled (docs/sim.md, "Stance coordination")."""

    axis: str = choice("the foot spring's axis: a pad under the contact (vertical) or a "
                       "telescoping shank (shank)", "vertical", "shank")
    shear_stiffness_n_m: float = number(
        "sideways give of the rubber at the contact (0: none, the pad slides only "
        "vertically)", unit="N/m", ge=0, le=1e7)
    shear_damping_n_s_m: float = number("damping of the sideways give", unit="N s/m", ge=0)


#: Longest stable physics step of the sim, s (docs/sim.md, "Time").
MAX_PHYSICS_DT_S = 0.001


@dataclass(frozen=True)
class SimConfig:
    """The simulated rig: physics, hydraulics, ground, belt and sensor noise."""

    physics_dt_s: float = number(
        "MuJoCo time step (the hydraulic coupling is unstable from 2 ms on; it must also "
        "be at most half of softness_timeconst_s)", unit="s", ge=1e-5, le=0.01)
    softness_timeconst_s: float = number(
        "time constant of the stiff constraints: foot contact, end stops, joint limits, "
        "the parallelogram", unit="s", ge=1e-4, le=0.02)
    seed: int = integer("seed of the sensor noise", ge=0)
    drop_height_m: float = number("foot clearance at the start", unit="m", ge=0)
    belt_speed_m_s: float = number("treadmill belt speed at the start", unit="m/s", ge=-3,
                                   le=3)
    hydraulics: HydraulicsConfig
    ground: SimGroundConfig
    noise: SimNoiseConfig
    beam: SimBeamConfig
    foot: SimFootConfig

    def problems(self) -> Iterator[tuple[str, str]]:
        # MuJoCo resolves a constraint no faster than two steps: a longer step would make
        # the contact and the stops softer than configured, so the physics would change
        # with the step (measured: +4 to +6 ms on the hop period at a 1 ms step).
        if self.physics_dt_s > MAX_PHYSICS_DT_S:
            yield "physics_dt_s", (
                f"must be at most {MAX_PHYSICS_DT_S:g} s: the oil columns are stiff springs "
                "on the leg's inertia, and at longer steps the hydraulic coupling is "
                "unstable (at 2 ms the chamber pressures jump between 0 and 210 bar each "
                "step)")
        elif not self.physics_dt_s <= 0.5 * self.softness_timeconst_s + 1e-12:
            yield "physics_dt_s", (
                f"must be at most half of sim.softness_timeconst_s = "
                f"{self.softness_timeconst_s:g} s (MuJoCo resolves a constraint over two "
                "steps at least; a longer step softens the contact and the end stops)")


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
class EstimatorConfig:
    """State estimation (``hopper_rt/estimator.py``)."""

    accel_noise_m_s2: float = number("accelerometer noise the height filter assumes",
                                     unit="m/s^2", ge=1e-4, le=100)
    height_noise_m: float = number("string-pot height noise the filter assumes", unit="m",
                                   ge=1e-7, le=0.1)
    joint_rate_cutoff_hz: float = number("joint-rate low-pass cutoff", unit="Hz", ge=0.1,
                                         le=1000)


@dataclass(frozen=True)
class PhaseConfig:
    """Flight/stance switching (Sec. 4.1)."""

    touchdown_accel_m_s2: float = number("touchdown when the accelerometer reads above",
                                         unit="m/s^2", gt=0)
    stance_timeout_s: float = number("stance ends this long after touchdown", unit="s", gt=0)
    flight_lockout_s: float = number("no touchdown this soon after lift-off", unit="s", ge=0)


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
    envelope_peak_accel_m_s2: float = number(
        "safety envelope, learned: a hop reading more than this on the accelerometer lowers "
        "the touchdown-speed ceiling below its touchdown speed", unit="m/s^2", gt=0, le=1000)
    retract_max_m: float = number(
        "the most the preview may retract the leg at the end of a flight to set up a step "
        "up (0: never)", unit="m", ge=0, le=0.1)

    def problems(self) -> Iterator[tuple[str, str]]:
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


@dataclass(frozen=True)
class SerialConfig:
    """The serial link to the I/O board and its fault limits (``docs/protocol.md``)."""

    port: str = text("pyserial URL of the board: a device path, socket://, loop://, spy://")
    baudrate: int = integer("line rate (virtual ports ignore it)", unit="baud", gt=0)
    low_latency: bool = flag("ask the USB serial driver for low latency, where allowed")
    emulator_timing: bool = flag("against a board that says it is an emulator, use the "
                                 "emulator profile's link timing")
    handshake_timeout_s: float = number("wait for each HELLO_ACK", unit="s", gt=0, le=5)
    hello_attempts: int = integer("HELLOs sent before giving up", ge=1, le=100)
    link_timeout_s: float = number("no SAMPLE this long: link lost", unit="s", gt=0, le=5)
    stale_age_s: float = number("a SAMPLE older than this when used is stale (0: no check)",
                                unit="s", ge=0, le=1)
    bad_frame_limit: int = integer("bad frames within bad_frame_window_s that are a fault",
                                   ge=1, le=1000)
    bad_frame_window_s: float = number("window of the bad-frame count", unit="s", gt=0,
                                       le=10)
    cmd_loss_limit: int = integer("COMMANDs in a row the board did not echo: a fault", ge=2,
                                  le=1000)
    watchdog_timeout_s: float = number("the board's watchdog: no valid COMMAND this long",
                                       unit="s", ge=0.002, le=1.0)

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.port.strip():
            yield "port", "must name a port (a device path or a pyserial URL)"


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


@dataclass(frozen=True)
class Config:
    """The whole resolved configuration."""

    paper: PaperConfig
    rig: RigConfig
    sim: SimConfig
    loop: LoopConfig
    estimator: EstimatorConfig
    controller: ControllerConfig
    safety: SafetyConfig
    serial: SerialConfig
    run: RunConfig
    log: LogConfig
