"""Rig variants: the nominal sim changed the way a real rig may differ from it.

The controllers' defaults (the Eq. 20 lookup, the model law's prior, the gains) were tuned
on the nominal sim; ``hopper-rt bench robustness`` runs them on these variants, so a
controller is judged on rigs it was not tuned on. Each variant is a set of config
overrides relative to the nominal config (applied with
:func:`hopper_rt.config.with_overrides`, so every value is validated as a file's would
be).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hopper_rt.config import Config, with_overrides


@dataclass(frozen=True)
class Variant:
    """One rig variant: a name, what it models, and its overrides of a config."""

    name: str
    description: str
    overrides: Callable[[Config], dict[str, Any]]

    def config(self, base: Config) -> Config:
        """``base`` with this variant's overrides."""
        return with_overrides(base, self.overrides(base), source=f"variant {self.name}")


def _scaled(key: str, factor: float) -> Callable[[Config], dict[str, Any]]:
    def overrides(cfg: Config) -> dict[str, Any]:
        value: Any = cfg
        for part in key.split("."):
            value = getattr(value, part)
        return {key: value * factor}
    return overrides


def _noise(factor: float) -> Callable[[Config], dict[str, Any]]:
    def overrides(cfg: Config) -> dict[str, Any]:
        n = cfg.sim.noise
        return {"sim.noise.stringpot_v": n.stringpot_v * factor,
                "sim.noise.accel_m_s2": n.accel_m_s2 * factor}
    return overrides


def _fixed(values: dict[str, Any]) -> Callable[[Config], dict[str, Any]]:
    return lambda cfg: dict(values)


VARIANTS: tuple[Variant, ...] = (
    Variant("nominal", "the sim the controllers were tuned on", _fixed({})),
    Variant("foot-damping-30", "foot damping -30 %", _scaled("rig.foot.damping_n_s_m", 0.7)),
    Variant("foot-damping+30", "foot damping +30 %", _scaled("rig.foot.damping_n_s_m", 1.3)),
    Variant("foot-stiffness-30", "foot stiffness -30 %",
            _scaled("rig.foot.stiffness_n_m", 0.7)),
    Variant("foot-stiffness+30", "foot stiffness +30 %",
            _scaled("rig.foot.stiffness_n_m", 1.3)),
    Variant("bulk-modulus-50", "oil bulk modulus -50 % (air in the oil, soft hoses)",
            _scaled("sim.hydraulics.bulk_modulus_pa", 0.5)),
    Variant("bulk-modulus+50", "oil bulk modulus +50 %",
            _scaled("sim.hydraulics.bulk_modulus_pa", 1.5)),
    Variant("supply-120bar", "supply at 120 bar instead of 160",
            _fixed({"sim.hydraulics.supply_pa": 12.0e6})),
    Variant("supply-180bar", "supply at 180 bar",
            _fixed({"sim.hydraulics.supply_pa": 18.0e6})),
    Variant("beam-flex", "the beam in 3 segments on bending springs (first mode 28 Hz)",
            _fixed({"sim.beam.segments": 3})),
    Variant("single-rod", "single-rod cylinders, 10 mm rods",
            _fixed({"sim.hydraulics.cylinder.rod_m": 0.010})),
    Variant("tilting-hip", "no parallelogram: the hip tilts with the beam",
            _fixed({"sim.beam.parallelogram": False})),
    Variant("noise-x3", "string-pot and accelerometer noise x 3", _noise(3.0)),
    Variant("accel-ringing", "the accelerometer on a 29 Hz mount (damping ratio 0.05)",
            _fixed({"sim.noise.accel_mount_hz": 29.0, "sim.noise.accel_mount_damping": 0.05})),
)


def variant(name: str) -> Variant:
    """The variant called ``name``.

    Raises
    ------
    KeyError
        With the known names.
    """
    for v in VARIANTS:
        if v.name == name:
            return v
    raise KeyError(f"unknown rig variant {name!r}; known: "
                   + ", ".join(v.name for v in VARIANTS))


__all__ = ["VARIANTS", "Variant", "variant"]
