"""The ``[rig]`` tables: the physical rig (Table 2) and the scaling of its raw sensor
readings to SI units.

Part of the configuration tree (:mod:`hopper_rt.config.schema`, which re-exports it).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from hopper_rt.config.fields import integer, number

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
