"""The ``[paper]`` tables: the Section 3 studies of ``hopper-rt paper``, their two hopper
models (massless foot, compliant foot and ground) and one table per figure.

Part of the configuration tree (:mod:`hopper_rt.config.schema`, which re-exports it).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from hopper_rt.config.fields import integer, number, numbers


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
