"""Config loading: defaults, overrides, and one-line errors naming file, key and value."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest

from hopper_rt.config import dump_config, load_config
from hopper_rt.config.loader import default_files
from hopper_rt.errors import ConfigError, HopperError


def write(tmp_path, text: str):
    path = tmp_path / "override.toml"
    path.write_text(text)
    return path


def test_defaults_load_from_the_shipped_files():
    names = [p.name for p in default_files()]
    assert "paper.toml" in names
    cfg = load_config()
    assert cfg.paper.massless.zeta == 0.1
    assert cfg.paper.ground.hard.f0_n == 10000.0
    assert cfg.paper.fig3.q_m_s == (0.0, 0.1, 0.2)


def test_override_changes_only_the_keys_it_names(tmp_path):
    base = load_config()
    cfg = load_config(write(tmp_path, "[paper.massless]\nzeta = 0.2\n"))
    assert cfg.paper.massless.zeta == 0.2
    assert cfg.paper.massless.omega_n_rad_s == base.paper.massless.omega_n_rad_s
    assert cfg.paper.compliant == base.paper.compliant


def test_integers_are_accepted_for_floats_and_held_as_float(tmp_path):
    cfg = load_config(write(tmp_path, "[paper.ground.soft]\nf0_n = 200\n"))
    assert cfg.paper.ground.soft.f0_n == 200.0
    assert isinstance(cfg.paper.ground.soft.f0_n, float)


def test_dump_round_trips(tmp_path):
    cfg = load_config()
    text = dump_config(cfg)
    assert load_config(write(tmp_path, text)) == cfg
    assert tomllib.loads(text)["paper"]["fig6"]["soft_after_hop"] == 9


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[paper.massless]\nzeta = 1.5\n",
         "paper.massless.zeta = 1.5: must be a number >= 0 and < 1"),
        ("[paper.massless]\nzeta = 'low'\n",
         "paper.massless.zeta = 'low': must be a number >= 0 and < 1"),
        ("[paper]\nhops = 2.5\n", "paper.hops = 2.5: must be a whole number >= 4"),
        ("[paper]\nseed = true\n", "paper.seed = true: must be a whole number >= 0"),
        ("[paper.fig3]\nq_m_s = []\n",
         "paper.fig3.q_m_s = []: must be a list of at least 1 numbers, each (m/s)"),
        ("[paper.ground.hard]\nf0_n = -1.0\n",
         "paper.ground.hard.f0_n = -1.0: must be a number > 0 (N)"),
        ("[paper.massless]\nomega = 3.0\n",
         "unknown key paper.massless.omega; allowed in [paper.massless]: "
         "h0_m, omega_n_rad_s, zeta"),
        ("[robot]\nmass_kg = 18.0\n",
         "unknown table [robot]; allowed: backends, controller, estimator, log, loop, paper, rig, "
         "run, safety, serial, sim"),
        ("[paper]\nmassless = 3\n", "paper.massless = 3: must be a table [paper.massless]"),
        ("[paper]\ndemand_min_m = 0.2\n",
         "paper.demand_max_m = 0.15: must be above demand_min_m = 0.2"),
        ("[paper.fig7]\nsoft_after_hop = 30\n",
         "paper.fig7.hard_after_hop = 23: must be after soft_after_hop = 30"),
    ],
)
def test_bad_values_give_one_line_naming_file_key_value_and_rule(tmp_path, text, expected):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert expected in message
    assert message.startswith(str(path)) or "configs" in message.split(":")[0]


def test_cross_field_error_names_the_file_that_set_the_offending_value(tmp_path):
    path = write(tmp_path, "[paper]\ndemand_max_m = 0.01\n")
    with pytest.raises(ConfigError, match=rf"^{path}: paper.demand_max_m = 0.01: must be above"):
        load_config(path)


def test_invalid_toml_is_one_line(tmp_path):
    path = write(tmp_path, "[paper\nzeta = \n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: not valid TOML")
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=f"^{missing}: no such config file$"):
        load_config(missing)


def test_config_is_frozen():
    cfg = load_config()
    with pytest.raises(AttributeError):
        cfg.paper.seed = 3  # type: ignore[misc]


@pytest.mark.parametrize(("key", "value", "allowed"), [
    # Values that switched a safety check off, or hung the run, now refused on load.
    ("safety.hip_soft_max_rad", 1e308, "<= 3.2"),
    ("safety.sensor_margin_rad", 1e308, "<= 1"),
    ("safety.beam_max_rad", 1e308, "<= 0.3"),
    ("safety.accel_limit_m_s2", 1e308, "<= 157"),
    ("safety.foot_depth_limit_m", 1e308, "<= 0.5"),
    ("safety.foot_height_limit_m", 1e308, "<= 1.5"),
    ("safety.analog_freeze_s", 1e308, "<= 1"),
    ("serial.bad_frame_limit", 2**62, "<= 1000"),
    ("serial.cmd_loss_limit", 2**62, "<= 1000"),
    ("loop.overrun_burst", 2**62, "<= 10000"),
    ("loop.rate_hz", 1e-308, ">= 100"),
    ("sim.physics_dt_s", 1e-308, ">= 1e-05"),
    ("sim.physics_dt_s", 0.002, "at most 0.001 s: the oil columns are stiff springs"),
    ("sim.physics_dt_s", 0.001, "at most half of sim.softness_timeconst_s = 0.001 s"),
    ("sim.belt_speed_m_s", 50.0, "<= 3"),
    ("estimator.accel_noise_m_s2", 1e308, "<= 100"),
    ("controller.flight.zvd_freq_hz", 1e-308, ">= 0.5"),
    ("run.duration_s", 1e308, "<= 86400"),
])
def test_limits_that_would_switch_safety_off_are_refused(tmp_path, key, value, allowed):
    table, name = key.rsplit(".", 1)
    f = tmp_path / "over.toml"
    f.write_text(f"[{table}]\n{name} = {value!r}\n")
    with pytest.raises(ConfigError) as err:
        load_config(f)
    message = str(err.value)
    assert message.startswith(f"{f}: {key} = ") and allowed in message


def test_a_nul_in_a_string_is_refused(tmp_path):
    f = tmp_path / "nul.toml"
    f.write_text('[run]\nlog_dir = "a\\u0000b"\n')
    with pytest.raises(ConfigError, match="must be a string without NUL characters"):
        load_config(f)


# --- input files: regular, bounded, not too deep (issue 25, cases 7-8) -------------------


def _refused(load, path, match):
    with pytest.raises(HopperError, match=match) as err:
        load(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


@pytest.mark.parametrize("make, match", [
    (lambda d: Path("/dev/zero"), "not a regular file"),
    (lambda d: (d / "fifo.toml", os.mkfifo(d / "fifo.toml"))[0], "not a regular file"),
    (lambda d: (d / "big.toml", (d / "big.toml").write_text("#" * 2_000_000))[0],
     "2,000,000 bytes, too large; a config file must be a regular file of at most"),
    (lambda d: (d / "deep.toml", (d / "deep.toml").write_text(
        "a = " + "{b = " * 3000 + "1" + "}" * 3000))[0], "nested more than 32 levels"),
    (lambda d: (d / "dotted.toml", (d / "dotted.toml").write_text(
        "[run]\n" + ".".join(["k"] * 1000) + " = 1\n"))[0], "nested more than 32 levels"),
])
def test_a_config_that_is_no_regular_bounded_shallow_file_is_one_line(tmp_path, make, match):
    """Before: /dev/zero grew the read past 4 GB, a FIFO hung, deep nesting raised
    RecursionError."""
    if not Path("/dev/zero").exists() or not hasattr(os, "mkfifo"):
        pytest.skip("needs /dev/zero and FIFOs")
    _refused(load_config, make(tmp_path), match)


def test_sweep_specs_and_their_base_configs_are_checked_the_same(tmp_path):
    from hopper_rt.sweep.spec import load_spec

    spec = tmp_path / "s.toml"
    spec.write_text("[grid]\n" + ".".join(["k"] * 1000) + " = [1, 2]\n")
    _refused(load_spec, spec, "nested more than 32 levels")
    spec.write_text('[sweep]\nbase_config = "/dev/zero"\n[grid]\n"run.hops" = [5, 6]\n')
    with pytest.raises(HopperError, match="/dev/zero: not a regular file"):
        load_spec(spec)


def test_a_log_whose_config_metadata_nests_too_deep_is_one_line():
    from hopper_rt.mcaplog import LogError
    from replay.log import config_from_toml

    with pytest.raises(LogError, match="nested more than 32 levels"):
        config_from_toml("a = " + "{b = " * 5000 + "1" + "}" * 5000, where="x.mcap")


def test_a_backends_table_is_kept_as_read_and_must_hold_tables(tmp_path):
    """[backends.NAME] tables belong to the backends that declare them (their own
    dataclass checks them when opened); the default config has none and dumps as before."""
    path = tmp_path / "b.toml"
    path.write_text("[backends.daq]\ninterface = 'eth1'\ncycle_us = 500\n")
    cfg = load_config(path)
    assert cfg.backends == {"daq": {"interface": "eth1", "cycle_us": 500}}
    assert "[backends.daq]" in dump_config(cfg)
    assert "backends" not in dump_config(load_config())
    path.write_text("[backends]\ndaq = 3\n")
    with pytest.raises(ConfigError, match=r"b\.toml: backends\.daq = 3: must be a table "
                                          r"\[backends\.daq\]$"):
        load_config(path)
