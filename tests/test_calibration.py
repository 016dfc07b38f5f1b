"""Calibration: the lookup and line fits, the settling detector, the envelope of a fitted
lookup, the calibration file, and a short closed-loop calibration on the sim."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner

from hopper_rt.calibration.file import (
    CalibrationFileError,
    apply_calibration,
    calibration_document,
    calibration_override,
    check_rig,
    find_calibration,
    read_calibration,
    read_model_prior,
    rig_config_hash,
    write_calibration,
)
from hopper_rt.calibration.fit import (
    fit_line,
    fit_lookup,
    fit_selection,
    flat_segments,
    invert,
    lookup_warnings,
)
from hopper_rt.calibration.procedure import (
    CalibrationResult,
    CalibrationSettings,
    SpeedPoint,
    SteadyPoint,
    foot_sweep_s,
    open_loop_config,
    run_calibration,
)
from hopper_rt.calibration.settle import (
    SettleDetector,
    SettleError,
    SettleParams,
    detect_settling,
)
from hopper_rt.cli.calibrate import calibrate
from hopper_rt.config import load_config
from hopper_rt.control.controller import HopperController
from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.demand import DemandSchedule

EQ20 = (437.12, -517.4, 210.08, -26.36)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def cfg():
    return load_config()


# --- fit ---------------------------------------------------------------------------------


def test_a_cubic_is_recovered_from_noise_free_points():
    known = (52.0, -61.0, 36.0, -5.3)
    t = np.linspace(0.36, 0.60, 9)
    fit = fit_lookup(t, np.polyval(known, t))
    assert fit.degree == 3
    np.testing.assert_allclose(fit.coefficients, known, rtol=0, atol=1e-6)
    assert fit.max_abs_residual_v < 1e-9
    assert fit.max_abs_period_residual_s < 1e-9
    assert fit.valid_range_s == (pytest.approx(0.36), pytest.approx(0.60))
    assert fit.monotonic and fit.increasing
    # Eq. 20 itself, too: the fit is conditioned well enough for its large coefficients.
    eq20 = fit_lookup(t, np.polyval(EQ20, t))
    np.testing.assert_allclose(eq20.coefficients, EQ20, rtol=0, atol=1e-6)


def test_period_residuals_invert_the_fit():
    t = np.linspace(0.38, 0.57, 8)
    v = np.polyval(EQ20, t)
    v[3] += 0.05  # one command off: the fit is pulled, every point gets a residual
    fit = fit_lookup(t, v)
    for ti, vi, pred, res in zip(t, v, fit.predicted_periods_s, fit.period_residuals_s,
                                 strict=True):
        assert np.polyval(fit.coefficients, pred) == pytest.approx(vi, abs=1e-9)
        assert res == pytest.approx(ti - pred, abs=1e-15)
        assert abs(res) < 0.01
    # To first order the period residual is the volt residual over the slope.
    slope = np.polyval(np.polyder(fit.coefficients), t[3])
    assert fit.period_residuals_s[3] == pytest.approx(-fit.residuals_v[3] / slope, rel=0.05)
    assert fit.max_abs_period_residual_s == max(abs(r) for r in fit.period_residuals_s)


def test_invert_picks_the_root_nearest_the_guess():
    # (T - 0.4)(T - 0.5)(T - 0.6) = 0 at three periods.
    c = np.poly([0.4, 0.5, 0.6])
    assert invert(c, 0.0, 0.41) == pytest.approx(0.4)
    assert invert(c, 0.0, 0.52) == pytest.approx(0.5)
    assert math.isnan(invert([0.0, 0.0], 1.0, 0.4))


def test_few_points_lower_the_degree_and_pad_the_coefficients():
    fit = fit_lookup([0.40, 0.45, 0.50], [3.0, 4.0, 5.5])
    assert fit.degree == 2 and len(fit.coefficients) == 4 and fit.coefficients[0] == 0.0
    assert fit.max_abs_residual_v < 1e-9
    assert any("degree 2" in w for w in lookup_warnings(fit))


def test_warnings_for_coverage_and_monotonicity():
    t = np.array([0.40, 0.43, 0.46, 0.49, 0.52])
    fit = fit_lookup(t, np.polyval(EQ20, t))
    warnings = lookup_warnings(fit, (0.38, 0.57))
    assert any("start at 0.400 s" in w for w in warnings)
    assert any("end at 0.520 s" in w for w in warnings)
    assert not any("monotonic" in w for w in warnings)
    bumpy = fit_lookup(t, [3.0, 4.5, 3.2, 4.6, 5.0])
    assert not bumpy.monotonic
    assert any("not monotonic" in w for w in lookup_warnings(bumpy, (0.40, 0.52)))


def test_the_fit_takes_the_demanded_range_and_one_point_beyond_each_end():
    periods = [0.36, 0.33, 0.40, 0.45, 0.50, 0.55, 0.58, 0.60, 0.605]
    picked = fit_selection(periods, (0.38, 0.57))
    assert [periods[i] for i in picked] == [0.36, 0.40, 0.45, 0.50, 0.55, 0.58]
    assert fit_selection(periods, None) == sorted(range(9), key=lambda i: periods[i])


def test_a_flattening_map_is_reported():
    v = [3.0, 4.0, 5.0, 6.0, 6.5, 7.0]
    t = [0.40, 0.455, 0.51, 0.56, 0.585, 0.588]
    (warning,) = flat_segments(v, t)
    assert "6.50 to 7.00 V" in warning
    assert flat_segments(v[:-1], t[:-1]) == []


def test_the_offset_line_and_its_residuals():
    line = fit_line([0.0, 0.37, 0.71], [0.1, 0.1 + 0.37 * 1.5, 0.1 + 0.71 * 1.5])
    assert line.slope == pytest.approx(1.5) and line.intercept == pytest.approx(0.1)
    assert line.max_abs_residual < 1e-12
    noisy = fit_line([0.0, 0.37, 0.71], [0.0, 0.6, 0.9])
    assert sum(noisy.residuals) == pytest.approx(0.0, abs=1e-12)
    assert noisy.residuals[1] == pytest.approx(0.6 - noisy(0.37))
    assert fit_line([0.37], [0.5]).slope == 0.0


# --- settling ------------------------------------------------------------------------


def test_a_converging_sequence_settles_at_the_first_quiet_window():
    # Deviations 64, 32, 16, ... ms: a window of 4 spans 56 * 2**-(i-3) ms at index i,
    # within 3 ms from i = 8 on (3.5 ms at i = 7).
    values = [0.456 + 0.064 * 0.5**n for n in range(20)]
    p = SettleParams(window=4, tolerance=0.003, trend=0.003, skip=0, measure="range")
    s = detect_settling(values, p)
    assert s.settled and s.index == 8 and s.start == 5
    window = values[5:9]
    assert s.mean == pytest.approx(np.mean(window))
    assert s.spread == pytest.approx(np.std(window, ddof=1))
    assert s.range == pytest.approx(max(window) - min(window))
    # A running detector says so at the same value.
    det = SettleDetector(p)
    flags = [det.push(v) for v in values]
    assert flags.index(True) == 8 and all(flags[8:])


def test_skip_ignores_the_start_up_hops():
    values = [math.nan, 0.30, 0.456, 0.456, 0.456, 0.456, 0.456]
    p = SettleParams(window=4, tolerance=0.001, trend=0.001, skip=2, measure="range")
    assert detect_settling(values, p).index == 5
    assert detect_settling(values, dataclasses.replace(p, skip=0)).index == 5  # NaN, 0.30


def test_a_drifting_sequence_is_refused_even_with_a_small_spread():
    values = [0.45 + 0.0005 * n for n in range(60)]  # 0.5 ms per hop
    s = detect_settling(values, SettleParams())  # std 1.7 ms < 4 ms, drift 5.5 ms > 2 ms
    assert not s.settled and s.index is None
    assert s.drift == pytest.approx(0.0055)
    assert s.spread < SettleParams().tolerance
    assert s.mean == pytest.approx(np.mean(values[-12:]))  # the last window, reported


def test_a_noisy_but_steady_sequence_settles_and_reports_its_spread():
    rng = np.random.default_rng(3)
    values = list(0.426 + 0.003 * rng.standard_normal(80))
    s = detect_settling(values, SettleParams())
    assert s.settled
    assert 0.0015 < s.spread < 0.004
    assert abs(s.mean - 0.426) < 0.003


def test_too_short_a_sequence_has_no_window():
    s = detect_settling([0.4, 0.41], SettleParams())
    assert not s.settled and math.isnan(s.mean) and s.count == 2


@pytest.mark.parametrize("bad", [{"window": 2}, {"tolerance": 0.0}, {"trend": -1.0},
                                 {"skip": -1}, {"measure": "iqr"}])
def test_bad_settling_parameters_are_refused(bad):
    with pytest.raises(SettleError):
        SettleParams(**bad)


# --- envelope of a fitted lookup -----------------------------------------------------------


def test_the_fitted_lookup_clips_demands_to_its_envelope():
    t = np.linspace(0.36, 0.60, 9)
    known = (52.0, -61.0, 36.0, -5.3)
    lookup = fit_lookup(t, np.polyval(known, t)).lookup()
    assert isinstance(lookup, SteadyStateLookup)
    assert lookup.valid_range_s == (pytest.approx(0.36), pytest.approx(0.60))
    # The valve limits cut the top: the envelope ends where f_ss reaches 5 V.
    lo, hi = lookup.envelope(-1.5, 5.0)
    assert lo == pytest.approx(0.36)
    assert lookup(hi) == pytest.approx(5.0, abs=1e-9) and 0.5 < hi < 0.6
    assert lookup.clip(0.65, (lo, hi)) == (hi, True)
    assert lookup.clip(0.30, (lo, hi)) == (lo, True)
    assert lookup.clip(0.45, (lo, hi)) == (0.45, False)
    # Wide limits: the valid range itself.
    assert lookup.envelope(-10.0, 10.0) == (pytest.approx(0.36), pytest.approx(0.60))


# --- the calibration file ------------------------------------------------------------------


def _result(cfg, **settings) -> CalibrationResult:
    t = [0.36, 0.40, 0.44, 0.48, 0.52, 0.56, 0.60]
    known = (52.0, -61.0, 36.0, -5.3)
    v = list(np.polyval(known, t) + np.array([0.01, -0.02, 0.0, 0.015, -0.01, 0.02, -0.01]))
    steady = [SteadyPoint(vi, ti, 0.0005, 0.001, 0.0, True, 14, 15, 27, (ti,) * 27, None, 0.5)
              for ti, vi in zip(t, v, strict=True)]
    steady.append(SteadyPoint(7.5, 0.607, 0.004, 0.01, 0.003, False, None, 48, 60,
                              (0.607,) * 60, None, 1.0))
    fit = fit_lookup(t, v)
    speeds = [SpeedPoint(s, 4.3 + o, 0.02, 0.472, 0.001, 4.3, True, 20, 32, (0.472,) * 32,
                         (4.3,) * 32, None, 1.0)
              for s, o in ((0.0, 0.0), (0.37, 0.31), (0.71, 0.62))]
    offsets = [0.0, 0.31, 0.62]
    return CalibrationResult(CalibrationSettings(**settings), steady, fit, speed=speeds,
                             offsets_v=offsets, offset_fit=fit_line([0.0, 0.37, 0.71], offsets),
                             foot_sweep_s=0.08, warnings=["a warning"], wall_s=12.0)


def test_the_file_round_trips(cfg, tmp_path):
    result = _result(cfg, ground="hard", seed=4)
    lookup, meta = calibration_document(result, cfg)
    path = write_calibration(tmp_path / "cal.toml", lookup, meta)
    got_lookup, got_meta = read_calibration(path)
    assert got_lookup == lookup  # exactly: floats round-trip through TOML
    assert got_lookup["coefficients"] == list(result.fit.coefficients)
    assert got_lookup["period_min_s"] == 0.36 and got_lookup["period_max_s"] == 0.60
    assert got_lookup["speed_offset_v_per_m_s"] == result.offset_fit.slope
    assert got_lookup["speed_offset_v"] == result.offset_fit.intercept
    for key in ("date", "driver", "ground", "rig_config_hash", "software_version"):
        assert got_meta[key]
    assert got_meta["driver"] == "sim" and got_meta["ground"] == "hard"
    assert got_meta["seed"] == 4 and got_meta["warnings"] == ["a warning"]
    assert got_meta["foot_sweep_s"] == 0.08
    assert got_meta["rig_config_hash"] == rig_config_hash(cfg)
    assert got_meta["max_period_residual_ms"] == pytest.approx(
        result.fit.max_abs_period_residual_s * 1e3)
    assert [p["v_c_v"] for p in got_meta["steady"]] == [p.v_c_v for p in result.steady]
    assert "settle_hop" not in got_meta["steady"][-1]  # unsettled: no None in TOML
    assert "period_residual_ms" not in got_meta["steady"][-1]
    assert [p["offset_v"] for p in got_meta["speed"]] == [0.0, 0.31, 0.62]
    assert check_rig(cfg, got_meta) is None


def test_the_rig_hash_follows_the_rig_and_sim_tables(cfg):
    foot = dataclasses.replace(cfg.rig.foot, stiffness_n_m=cfg.rig.foot.stiffness_n_m + 1)
    other_rig = dataclasses.replace(cfg, rig=dataclasses.replace(cfg.rig, foot=foot))
    other_sim = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, seed=cfg.sim.seed + 1))
    other_gain = dataclasses.replace(cfg, controller=dataclasses.replace(
        cfg.controller, hop=dataclasses.replace(cfg.controller.hop, ki_v_per_s=1.0)))
    h = rig_config_hash(cfg)
    assert h.startswith("sha256:") and len(h) == 7 + 64
    assert rig_config_hash(other_rig) != h
    assert rig_config_hash(other_sim) != h
    assert rig_config_hash(other_gain) == h  # controller settings are not the rig
    assert "another rig" in check_rig(other_rig, {"rig_config_hash": h})


def test_the_lookup_part_is_a_config_override_and_applies(cfg, tmp_path):
    result = _result(cfg)
    path = write_calibration(tmp_path / "cal.toml", *calibration_document(result, cfg))
    override = calibration_override(path)
    assert set(override) == {"controller"} and set(override["controller"]) == {"lookup"}
    # Alone, the override is a valid --config file.
    lone = tmp_path / "override.toml"
    lone.write_text(tomli_w.dumps(override))
    loaded = load_config(lone)
    assert loaded.controller.lookup.coefficients == tuple(result.fit.coefficients)
    applied = apply_calibration(cfg, path)
    assert applied.controller.lookup == loaded.controller.lookup
    assert applied.controller.hop == cfg.controller.hop
    # The controller runs on it: the paper law's envelope lies in the calibration's valid
    # range; the model law takes its own demand range (it judges each hop's reach).
    paper = dataclasses.replace(applied, controller=dataclasses.replace(
        applied.controller, hop=dataclasses.replace(applied.controller.hop, law="paper")))
    ctrl = HopperController(paper, DemandSchedule((0.472,), 1, 0, "0.472"))
    lo, hi = ctrl.envelope
    assert 0.36 <= lo < hi <= 0.60
    model = applied.controller.model
    ctrl = HopperController(applied, DemandSchedule((0.472,), 1, 0, "0.472"))
    assert applied.controller.hop.law == "model"
    assert ctrl.envelope == (model.demand_min_s, model.demand_max_s)
    warned = []
    apply_calibration(dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, seed=9)),
                      path, warn=warned.append)
    assert len(warned) == 1 and "another rig" in warned[0]


def test_bad_calibration_files_are_one_line_errors(cfg, tmp_path):
    path = write_calibration(tmp_path / "cal.toml", *calibration_document(_result(cfg), cfg))
    doc = tomllib.loads(path.read_text())

    def broken(mutate) -> str:
        d = tomllib.loads(tomli_w.dumps(doc))
        mutate(d)
        bad = tmp_path / "bad.toml"
        bad.write_text(tomli_w.dumps(d))
        with pytest.raises(CalibrationFileError) as err:
            read_calibration(bad)
        assert "\n" not in str(err.value) and str(bad) in str(err.value)
        return str(err.value)

    assert "missing key calibration.rig_config_hash" in broken(
        lambda d: d["calibration"].pop("rig_config_hash"))
    assert "unknown table [run]" in broken(lambda d: d.update(run={"seed": 1}))
    assert "period_max_s = 0.1" in broken(
        lambda d: d["controller"]["lookup"].update(period_max_s=0.1))
    assert "coefficients" in broken(
        lambda d: d["controller"]["lookup"].update(coefficients=[1.0]))
    assert "[controller.hop]" in broken(lambda d: d["controller"].update(hop={}))
    with pytest.raises(CalibrationFileError, match="no such calibration file"):
        read_calibration(tmp_path / "missing.toml")


def test_find_calibration_prefers_the_ground_specific_file(tmp_path):
    assert find_calibration("hard", tmp_path) is None
    (tmp_path / "calibration.toml").write_text("")
    assert find_calibration("hard", tmp_path) == tmp_path / "calibration.toml"
    (tmp_path / "calibration-hard.toml").write_text("")
    assert find_calibration("hard", tmp_path) == tmp_path / "calibration-hard.toml"
    assert find_calibration(None, tmp_path) == tmp_path / "calibration.toml"


# --- the procedure on the sim -----------------------------------------------------------


def test_the_open_loop_config_holds_the_command_at_every_hop(cfg):
    c = open_loop_config(cfg, 4.2)
    ctrl = HopperController(c, DemandSchedule((0.40, 0.55), 1, 0, "steps"))
    h = ctrl.hop_controller
    decisions = [h.on_touchdown(t, d) for t, d in ((0.0, 0.40), (0.45, 0.55), (0.91, 0.40))]
    assert [d.v_c for d in decisions] == [4.2, 4.2, 4.2]
    assert ctrl.v_c == 4.2


@pytest.mark.slow
def test_a_short_closed_loop_calibration_on_the_sim(cfg, tmp_path):
    settings = CalibrationSettings(
        points_v=(3.0, 4.5, 6.0), speeds_m_s=(0.37,), max_hops=30, measure_hops=4,
        settle=SettleParams(window=6, tolerance=0.004, trend=0.003, skip=2),
        offset_settle=SettleParams(window=6, tolerance=0.2, trend=0.1, skip=2,
                                   measure="range"),
        offset_period_tolerance_s=0.004, offset_max_hops=40, fit_all=True, jobs=1)
    seen = []
    result = run_calibration(cfg, settings, progress=lambda *a: seen.append(a[:3]))
    assert seen[:3] == [("steady", 1, 3), ("steady", 2, 3), ("steady", 3, 3)]
    assert [k for k, *_ in seen[3:]] == ["transient", "speed", "speed"]
    assert all(p.settled and p.fault is None for p in result.steady)
    # The transient stage: 60 dithered hops determine the model law's prior; the sim's
    # periods scatter about 2-3 ms about it, on the fitted hops and on held-out ones.
    t = result.transient.fit
    assert result.transient.fault is None and t.samples == 60 and t.rising
    assert t.rms_period_residual_s < 0.004 and t.holdout_period_residual_s < 0.005
    assert t.holdout_speed_residual_m_s < 0.05
    periods = [p.period_s for p in result.steady]
    assert periods == sorted(periods) and 0.37 < periods[0] < periods[-1] < 0.65
    fit = result.fit
    assert fit.monotonic and fit.increasing and fit.degree == 2
    assert fit.max_abs_period_residual_s < 1e-9  # three points, a quadratic: exact
    assert [p.speed_m_s for p in result.speed] == [0.0, 0.37]
    base = result.speed[0]
    assert base.settled and abs(base.period_s - 0.472) < 0.004
    assert result.offsets_v[0] == 0.0 and math.isfinite(result.offsets_v[1])
    assert result.offset_fit is not None
    sweep = foot_sweep_s(cfg)
    assert result.foot_sweep_s == sweep
    assert any("foot sweep" in w for w in result.warnings) == (not sweep)
    path = write_calibration(tmp_path / "cal.toml", *calibration_document(result, cfg),
                             model=result.model_values())
    lookup, meta = read_calibration(path)
    assert meta["transient"]["hops"] == 60
    assert read_model_prior(path)["prior_period_coefficients"] == list(t.period_coefficients)
    model = apply_calibration(cfg, path).controller.model
    assert model.prior_speed_coefficients == t.speed_coefficients
    assert lookup["period_min_s"] == periods[0] and lookup["period_max_s"] == periods[-1]
    assert meta["driver"] == "sim" and len(meta["steady"]) == 3
    assert meta["foot_sweep_s"] == (sweep or 0.0)
    # The fitted lookup gives back the measured period of each point it was fitted to.
    lk = apply_calibration(cfg, path).controller.lookup
    for p in result.steady:
        assert np.polyval(lk.coefficients, p.period_s) == pytest.approx(p.v_c_v, abs=1e-6)


def test_the_command_line_writes_the_file_and_the_plot(tmp_path):
    out, png = tmp_path / "cal.toml", tmp_path / "cal.png"
    result = CliRunner().invoke(calibrate, [
        "--points", "3.5,5", "--speeds", "none", "--max-hops", "40", "--jobs", "2",
        "-o", str(out), "--plot", str(png), "--seed", "2"])
    assert result.exit_code == 0, result.output
    assert "steady 2/2" in result.stderr
    assert "max |period residual|" in result.stdout and f"wrote {out}" in result.stdout
    lookup, meta = read_calibration(out)
    assert meta["seed"] == 2 and "speed" not in meta
    assert lookup["speed_offset_v"] == 0.0 and lookup["speed_offset_v_per_m_s"] == 0.0
    assert png.read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize("args, message", [
    (["--driver", "serial", "--jobs", "2"], "parallel points need --driver sim"),
    (["--points", "3,11"], "DAC"),
    (["--periods", "0.5:0.4"], "MIN < MAX"),
    (["--points", "a,b"], "numbers"),
])
def test_bad_options_are_one_line_usage_errors(args, message):
    result = CliRunner().invoke(calibrate, args)
    assert result.exit_code == 2
    assert message in result.output


def _cli(*args, cwd, env_extra):
    import os
    import subprocess
    import sys

    env = {**os.environ, **env_extra}
    return subprocess.run([sys.executable, "-m", "hopper_rt", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_calibrate_writes_where_run_finds_it_from_any_folder(tmp_path):
    """Issue 14: after `pip install .`, `run` looked in site-packages and `calibrate -o`
    wrote ./calibration.toml: the calibration was never used. Now both use the user's
    config folder (platformdirs; XDG_CONFIG_HOME here), whatever the working folder."""
    xdg = {"XDG_CONFIG_HOME": str(tmp_path / "xdg")}
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    made = _cli("calibrate", "--points", "3.5,5", "--speeds", "none", "--max-hops", "40",
                "--jobs", "2", "--seed", "2", "--no-transient", cwd=tmp_path / "a",
                env_extra=xdg)
    want = tmp_path / "xdg" / "hopper-rt" / "calibration.toml"
    assert made.returncode == 0, made.stderr
    assert want.is_file() and f"wrote {want}" in made.stdout
    used = _cli("run", "--fast", "--hops", "1", "--log", str(tmp_path / "b" / "r.mcap"),
                cwd=tmp_path / "b", env_extra=xdg)
    assert used.returncode == 0, used.stderr
    assert f"calibration {want}" in used.stdout.splitlines()[0]


def test_a_project_folder_calibration_comes_first(tmp_path, monkeypatch):
    from hopper_rt.calibration.file import calibration_folders

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    monkeypatch.chdir(tmp_path)
    assert calibration_folders()[:2] == [tmp_path / "configs", tmp_path / "xdg" / "hopper-rt"]
    (tmp_path / "xdg" / "hopper-rt").mkdir(parents=True)
    (tmp_path / "xdg" / "hopper-rt" / "calibration.toml").write_text("")
    assert find_calibration() == tmp_path / "xdg" / "hopper-rt" / "calibration.toml"
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "calibration.toml").write_text("")
    assert find_calibration() == tmp_path / "configs" / "calibration.toml"


@pytest.mark.parametrize(("args", "message"), [
    (["--plot", "fig.txt"], "fig.txt: must end in .png"),
    (["-o", "/proc/nope/cal.toml"], "cannot make its folder"),
])
def test_bad_outputs_are_refused_before_the_work(args, message):
    """Before, `calibrate --plot x.txt` failed with a traceback after the whole run."""
    result = CliRunner().invoke(calibrate, ["--points", "3.5,5", "--speeds", "none", *args])
    assert result.exit_code == 2 and message in result.output, result.output
    assert "steady" not in result.output  # nothing ran


def test_the_help_states_the_default_points():
    """The CLI keeps its imports lazy, so its help spells the default points out."""
    from hopper_rt.calibration.settings import DEFAULT_POINTS_V

    res = CliRunner().invoke(calibrate, ["--help"], terminal_width=200)
    text = " ".join(res.output.split())
    lo, hi = DEFAULT_POINTS_V[0], DEFAULT_POINTS_V[-1]
    step = DEFAULT_POINTS_V[1] - lo
    assert f"Default: {lo}:{hi:g}:{step}." in text, text  # "2.0:7:0.5"
    assert tuple(lo + i * step for i in range(len(DEFAULT_POINTS_V))) == DEFAULT_POINTS_V


def test_the_default_points_cover_the_demanded_range_on_the_sim(cfg):
    """The default points' ends hold periods beyond each end of the demanded range, so the
    lookup's envelope does not clip demands the calibration was asked to cover (from
    2.5 V the sim's map began at 0.3955 s, past the 0.38 s asked)."""
    from hopper_rt.calibration.settings import DEFAULT_DEMANDED_S, DEFAULT_POINTS_V

    settings = CalibrationSettings(points_v=(DEFAULT_POINTS_V[0], DEFAULT_POINTS_V[-1]),
                                   speeds_m_s=(), transient=False, fit_all=True, jobs=1)
    result = run_calibration(cfg, settings)
    low, high = (p.period_s for p in result.steady)
    assert all(p.settled for p in result.steady)
    assert low < DEFAULT_DEMANDED_S[0] and high > DEFAULT_DEMANDED_S[1], (low, high)
