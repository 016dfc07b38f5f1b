"""The ``[sim]`` tables: the simulated rig's physics step, hydraulics, ground, sensor
noise, beam and foot, owned by the sim backend (defaults in ``configs/sim.toml``).

Part of the configuration tree (:mod:`hopper_rt.config.schema`, which holds it as
``Config.sim`` and re-exports it): a leaf of declarations that imports only the config's
field helpers.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from hopper_rt.config.fields import choice, flag, integer, number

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
    null_bias: float = number("spool offset at a zero command, as a fraction of full "
                              "travel (the valve's null shift)", ge=-0.2, le=0.2)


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
