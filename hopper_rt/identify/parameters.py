"""The sim parameters ``hopper-rt identify`` can fit: each with its config key, its bounds
and its prior.

A parameter's prior is its value in the config the user starts from (``--config``, else the
defaults): the nominal sim. Scale parameters are fitted as ``z = ln(value / prior)`` (a
stiffness is as likely to be half as to be double), the null bias as ``z = value - prior``.
``z`` is bounded by the parameter's range and pulled gently towards 0 by the prior's spread
``prior_sd`` (in ``z``), so a parameter the data cannot see stays at its prior instead of
drifting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_rt.config import Config


@dataclass(frozen=True)
class Parameter:
    """One fittable sim parameter.

    Attributes
    ----------
    name : str
        Its name on the command line (``--params``).
    key : str
        Its config key; ``{ground}`` stands for the ground the log ran on.
    unit : str
    what : str
        What it is, for the report.
    low, high : float
        Bounds of ``z`` (log scale: ``ln`` of the factor on the prior).
    prior_sd : float
        Spread of the prior in ``z``.
    log_scale : bool
        ``z = ln(value / prior)``; else ``z = value - prior``.
    """

    name: str
    key: str
    unit: str
    what: str
    low: float
    high: float
    prior_sd: float
    log_scale: bool = True

    def config_key(self, ground: str) -> str:
        return self.key.format(ground=ground)

    def prior(self, config: Config, ground: str) -> float:
        value = config
        for part in self.config_key(ground).split("."):
            value = getattr(value, part)
        return float(value)

    def value(self, z: float, prior: float) -> float:
        """The parameter's value at ``z``."""
        return prior * math.exp(z) if self.log_scale else prior + z

    def z_of(self, value: float, prior: float) -> float:
        return math.log(value / prior) if self.log_scale else value - prior

    def relative(self, value: float, prior: float) -> str:
        """``value`` against the prior, as the report says it."""
        if self.log_scale:
            return f"x{value / prior:.3f}"
        return f"{value - prior:+.4f}"


def _factor(low: float, high: float) -> tuple[float, float]:
    return math.log(low), math.log(high)


CANDIDATES: tuple[Parameter, ...] = (
    Parameter("foot_stiffness", "rig.foot.stiffness_n_m", "N/m",
              "the compliant foot's stiffness", *_factor(0.4, 2.5), 0.3),
    Parameter("foot_damping", "rig.foot.damping_n_s_m", "N s/m",
              "the compliant foot's damping", *_factor(0.3, 3.0), 0.4),
    Parameter("ground_stiffness", "sim.ground.{ground}.stiffness_n_m", "N/m",
              "the ground pad's stiffness (of the ground the log ran on)",
              *_factor(0.05, 20.0), 0.5),
    Parameter("supply_pressure", "sim.hydraulics.supply_pa", "Pa",
              "the supply pressure", *_factor(0.5, 1.3), 0.2),
    Parameter("valve_gain", "sim.hydraulics.valve.rated_flow_m3_s", "m^3/s",
              "the valves' flow gain (rated flow)", *_factor(0.5, 2.0), 0.3),
    Parameter("null_bias", "sim.hydraulics.valve.null_bias", "of spool travel",
              "the valves' null bias", -0.05, 0.05, 0.02, log_scale=False),
    Parameter("cylinder_friction", "sim.hydraulics.cylinder.coulomb_n", "N",
              "the cylinders' Coulomb (seal) friction", *_factor(0.1, 10.0), 0.5),
    Parameter("bulk_modulus", "sim.hydraulics.bulk_modulus_pa", "Pa",
              "the oil's effective bulk modulus", *_factor(0.2, 3.0), 0.4),
)

#: What ``--params`` fits when not given: all of them.
DEFAULT_NAMES = tuple(p.name for p in CANDIDATES)


def parse_names(text: str | None) -> tuple[Parameter, ...]:
    """The parameters ``--params NAME,...`` names, in the candidates' order.

    Raises
    ------
    ValueError
        One line naming the unknown names and the allowed ones.
    """
    if text is None:
        return CANDIDATES
    names = [n.strip() for n in text.split(",") if n.strip()]
    known = {p.name: p for p in CANDIDATES}
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        what = ", ".join(unknown) if unknown else "(none)"
        raise ValueError(f"--params: unknown parameter {what}; allowed: "
                         + ", ".join(known))
    return tuple(p for p in CANDIDATES if p.name in names)
