"""The rig variants of ``hopper-rt bench robustness`` (drivers.sim.variants): each is a
valid config that differs from the nominal one in what its name says, and runs."""

from __future__ import annotations

import pytest

from drivers.base import ValveCommand
from drivers.sim.backend import SimBackend
from drivers.sim.variants import VARIANTS, variant
from hopper_rt.config import config_to_dict, load_config

BASE = load_config()


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _flat(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = v
    return out


def _changed(name: str) -> dict:
    a, b = _flat(config_to_dict(BASE)), _flat(config_to_dict(variant(name).config(BASE)))
    return {k: (a[k], b[k]) for k in a if a[k] != b[k]}


@pytest.mark.parametrize(("name", "expected"), [
    ("nominal", {}),
    ("foot-damping-30", {"rig.foot.damping_n_s_m": (77.0, pytest.approx(53.9))}),
    ("foot-stiffness+30", {"rig.foot.stiffness_n_m": (13000.0, pytest.approx(16900.0))}),
    ("bulk-modulus-50", {"sim.hydraulics.bulk_modulus_pa": (1e9, 5e8)}),
    ("supply-120bar", {"sim.hydraulics.supply_pa": (16e6, 12e6)}),
    ("beam-flex", {"sim.beam.segments": (1, 3)}),
    ("single-rod", {"sim.hydraulics.cylinder.rod_m": (0.0, 0.010)}),
    ("tilting-hip", {"sim.beam.parallelogram": (True, False)}),
    ("noise-x3", {"sim.noise.stringpot_v": (0.002, pytest.approx(0.006)),
                  "sim.noise.accel_m_s2": (0.2, pytest.approx(0.6))}),
    # (the mount's damping ratio, 0.05, is the default's)
    ("accel-ringing", {"sim.noise.accel_mount_hz": (0.0, 29.0)}),
])
def test_a_variant_changes_what_its_name_says_and_nothing_else(name, expected):
    assert _changed(name) == expected


def test_every_variant_is_a_rig_the_sim_runs():
    assert len({v.name for v in VARIANTS}) == len(VARIANTS) == 14
    for v in VARIANTS:
        sim = SimBackend(v.config(BASE), drop_height_m=0.05)
        with sim:
            for _ in range(150):  # through the first touchdown
                sim.read()
                sim.write(ValveCommand(0.0, 0.0, True))
            assert sim.touch(), v.name


def test_an_unknown_variant_names_the_known_ones():
    with pytest.raises(KeyError, match="unknown rig variant 'wet-floor'; known: nominal, "):
        variant("wet-floor")
