"""``hopper-rt identify``: the sim restarted mid-run, the fit that recovers hidden plant
parameters from a log, the twin it writes, and the logs it refuses (one line each).

The logs are recorded on the sim with a parameter changed that the fit is not told: its
base config is the defaults, and every candidate starts at the defaults' value.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from hopper_rt.cli import cli
from hopper_rt.config import load_config, with_overrides
from hopper_rt.executor import LocalExecutor
from hopper_rt.identify import procedure
from hopper_rt.identify.parameters import CANDIDATES, parse_names
from hopper_rt.identify.recording import load_recording, segments
from hopper_rt.identify.simulate import simulate_segments
from hopper_rt.mcaplog.errors import LogError
from hopper_rt.run import RunOptions, execute

SOFT_FOOT_N_M = 10400.0  # the hidden rig: the defaults' 13000 N/m x 0.8


def _record(path: Path, cfg, duration_s: float = 9.0, seed: int = 5) -> Path:
    s = execute(cfg, RunOptions(driver="sim", fast=True, print_hops=False,
                                duration_s=duration_s, demand="random:0.40:0.55", seed=seed,
                                log_path=path))
    assert s.fault is None
    return path


@pytest.fixture(scope="module")
def soft_foot_log(tmp_path_factory) -> Path:
    cfg = with_overrides(load_config(), {"rig.foot.stiffness_n_m": SOFT_FOOT_N_M})
    return _record(tmp_path_factory.mktemp("identify") / "soft.mcap", cfg)


def _cli(*args):
    return CliRunner().invoke(cli, ["identify", *map(str, args)], catch_exceptions=False)


# --- the sim restarted at a recorded state --------------------------------------------


def test_the_sim_restarted_at_a_recorded_hop_and_driven_by_its_commands_rereads_it(
        soft_foot_log):
    """With the rig's own parameters, each segment restarted from the state the log
    measures (and the spools from the commands before it) and driven open loop by the
    recorded commands lands within 1 ms of the recorded stance timing and follows the
    string pot within 0.5 mrad RMS (its noise: 0.12 mrad) for the whole 0.6 s."""
    rec = load_recording(soft_foot_log)
    segs = segments(rec, 0)
    assert len(segs) >= 8
    sims = simulate_segments(rec.config, rec.ground, 0.0, segs)
    for seg, sim in zip(segs, sims, strict=True):
        assert sim.fault is None
        assert abs(sim.stances_s[1] - seg.stances_s[1]) < 1e-3
        beam = sim.traces[:, 2] - seg.measured[:, 2]
        assert math.sqrt(float(np.mean(beam * beam))) < 0.5e-3


def test_the_prior_sim_misses_the_soft_foot_by_more_than_the_twin_may(soft_foot_log):
    """The recovery test below means something: on the defaults' foot the same segments
    miss the recorded period by milliseconds."""
    rec = load_recording(soft_foot_log)
    segs = segments(rec, 0)
    sims = simulate_segments(load_config(), rec.ground, 0.0, segs)
    misses = [abs((s.stances_s[1] - s.stances_s[0]) - seg.period_s)
              for seg, s in zip(segs, sims, strict=True)]
    assert float(np.mean(misses)) > 2e-3


# --- the fit --------------------------------------------------------------------------


@pytest.mark.slow
def test_identify_recovers_a_hidden_foot_stiffness_from_a_short_log(soft_foot_log):
    """Recovery on a small known case: one parameter, a 9 s log, six hops. The fit is told
    nothing of the rig (the defaults' 13000 N/m is its prior) and finds 10400 N/m within
    3 %, and the residuals fell; every other candidate stays at its prior."""
    with LocalExecutor(1) as pool:
        result = procedure.identify([soft_foot_log], load_config(), CANDIDATES,
                                    parse_names("foot_stiffness"), pool, jobs=1,
                                    segments_per_log=6, start_count=1)
    p, *others = result.params
    assert p.parameter.name == "foot_stiffness" and p.fixed is None
    assert all(o.fixed == procedure.NOT_ASKED and o.value == o.prior for o in others)
    assert p.prior == 13000.0
    assert p.value == pytest.approx(SOFT_FOOT_N_M, rel=0.03)
    assert result.after.rms["period_s"] < 0.5 * result.before.rms["period_s"]
    assert result.after.rms["beam_rad"] < 0.5 * result.before.rms["beam_rad"]
    assert result.cost_after < 0.2 * result.cost_before


@pytest.mark.slow
def test_a_parameter_the_log_cannot_see_is_fixed_at_its_prior_and_said_so(soft_foot_log):
    """The cylinders' seal friction barely moves a hop: asked for with the foot, it is
    found not identified, fixed at the prior (20 N) with the reason, and the foot is
    still recovered."""
    with LocalExecutor(1) as pool:
        result = procedure.identify([soft_foot_log], load_config(), CANDIDATES,
                                    parse_names("foot_stiffness,cylinder_friction"), pool,
                                    jobs=1, segments_per_log=6, start_count=1)
    foot, friction = (p for p in result.params if p.fixed != procedure.NOT_ASKED)
    assert friction.fixed is not None and "not identified" in friction.fixed
    assert friction.value == 20.0
    assert foot.fixed is None and foot.value == pytest.approx(SOFT_FOOT_N_M, rel=0.03)


@pytest.mark.slow
def test_the_cli_writes_a_twin_that_config_takes_and_replay_names(soft_foot_log, tmp_path):
    """identify -o twin.toml: the overlay holds every candidate's key (the fixed ones at
    the prior, so a log's own config cannot leak into the twin), loads with --config, and
    `replay --sim --config twin.toml` names the twin and compares periods hop by hop."""
    twin = tmp_path / "twin.toml"
    res = _cli(soft_foot_log, "-o", twin, "--params", "foot_stiffness", "--segments", 4,
               "--starts", 1, "--jobs", 1, "--no-plot", "--json")
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    (p,) = [q for q in report["parameters"] if q["name"] == "foot_stiffness"]
    assert p["value"] == pytest.approx(SOFT_FOOT_N_M, rel=0.05)
    assert "identify: 4 hop segments" in res.stderr  # the progress, on stderr
    doc = tomllib.loads(twin.read_text())
    assert doc["rig"]["foot"]["stiffness_n_m"] == pytest.approx(p["value"])
    assert doc["sim"]["hydraulics"]["supply_pa"] == 16.0e6
    assert set(_keys(doc)) == {c.config_key("hard") for c in CANDIDATES}
    cfg = load_config(twin)
    assert cfg.rig.foot.stiffness_n_m == pytest.approx(p["value"])
    run = CliRunner().invoke(cli, ["replay", "--sim", "--config", str(twin), "--json",
                                   str(soft_foot_log)], catch_exceptions=False)
    assert run.exit_code == 0, run.output
    what = json.loads(run.stdout)
    assert what["sim_name"].startswith(f"the twin {twin} (A sim twin of the rig that recorded")
    assert what["hop_by_hop"]["hops"] > 5


@pytest.mark.slow
def test_the_figure_is_drawn_beside_the_twin(soft_foot_log, tmp_path):
    """Without --plot the figure goes beside the twin, as a PNG (its steady maps are
    lockstep runs of the prior sim and the twin)."""
    twin = tmp_path / "twin.toml"
    res = _cli(soft_foot_log, "-o", twin, "--params", "foot_stiffness", "--segments", 3,
               "--starts", 1, "--jobs", 1)
    assert res.exit_code == 0, res.output
    png = tmp_path / "twin.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"figure: {png}" in res.stdout


def _keys(doc: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in doc.items():
        out += _keys(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]
    return out


# --- bad input ------------------------------------------------------------------------


def _one_line_error(res, *needles: str) -> None:
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert err.startswith("Error:") and "\n" not in err and "Traceback" not in res.output
    for n in needles:
        assert n in err, err


def test_a_log_without_hops_is_one_line(tmp_path):
    """1.5 s: the drop and a landing, no hop past the skipped start-up ones."""
    log = _record(tmp_path / "short.mcap", load_config(), duration_s=1.5)
    _one_line_error(_cli(log, "-o", tmp_path / "t.toml", "--jobs", 1, "--no-plot"),
                    "no hop to fit")


def test_a_log_whose_valves_were_never_armed_is_one_line(tmp_path, soft_foot_log):
    """A log whose /command says disarmed throughout (a dry run of a rig) has no commands
    to drive the sim."""
    from logcraft import copy_log, on_topic

    def disarm(data: bytes) -> bytes:
        return json.dumps({**json.loads(data), "armed": False}).encode()

    log = copy_log(soft_foot_log, tmp_path / "disarmed.mcap",
                   payload=on_topic("/command", disarm))
    _one_line_error(_cli(log, "-o", tmp_path / "t.toml", "--jobs", 1, "--no-plot"),
                    "never armed")


@pytest.mark.damaged_logs
def test_a_damaged_log_is_one_line(tmp_path, soft_foot_log):
    cut = tmp_path / "cut.mcap"
    data = soft_foot_log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    _one_line_error(_cli(cut, "-o", tmp_path / "t.toml", "--jobs", 1, "--no-plot"),
                    str(cut), "damaged")


def test_not_a_log_and_a_folder_are_one_line(tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("hello\n")
    _one_line_error(_cli(text, "-o", tmp_path / "t.toml", "--no-plot"), str(text))
    _one_line_error(_cli(tmp_path, "-o", tmp_path / "t.toml", "--no-plot"), str(tmp_path))


def test_an_unknown_parameter_is_one_line_naming_the_allowed(tmp_path, soft_foot_log):
    res = _cli(soft_foot_log, "--params", "foot_stiffness,spring", "-o", tmp_path / "t.toml")
    assert res.exit_code == 2
    assert "unknown parameter spring" in res.output and "bulk_modulus" in res.output
    assert not (tmp_path / "t.toml").exists()


def test_a_twin_another_command_is_writing_is_refused(tmp_path, soft_foot_log):
    """Two identify runs never write one twin at once: the second is refused before any
    work, in one line."""
    from hopper_rt.atomic import output_lock

    twin = tmp_path / "twin.toml"
    with output_lock(twin):
        res = _cli(soft_foot_log, "-o", twin, "--params", "foot_stiffness", "--jobs", 1,
                   "--no-plot")
    assert res.exit_code == 2
    assert "another command is writing it now" in res.output
    assert not twin.exists()


def test_load_recording_refuses_a_log_it_cannot_use_with_a_log_error(tmp_path):
    with pytest.raises(LogError, match=r"missing\.mcap: cannot read: No such file"):
        load_recording(tmp_path / "missing.mcap")


def test_hop_by_hop_pairs_the_hops_by_index_from_the_scored_hop_on():
    """replay --sim's hop-by-hop figure: each re-run hop against the recorded hop of the
    same index, from hop 5 (the scorecard's start), where both closed it."""
    from hopper_rt.records import HopRecord
    from replay.whatif import hop_by_hop

    def hops(periods):
        fields = {f: 0.0 for f in HopRecord.__dataclass_fields__}
        return [HopRecord(**{**fields, "hop": i, "period_s": p, "law": "model",
                             "saturated": False, "demand_clipped": False,
                             "reachable": True, "prepared": False})
                for i, p in enumerate(periods)]

    recorded = hops([0.40] * 5 + [0.45, 0.46, 0.47, 0.50])
    # Hops 0-4 are not scored; hop 8 is not closed; hop 7 is 3 ms off, not more.
    rerun = hops([0.30] * 5 + [0.46, 0.44, 0.473])
    figure = hop_by_hop(recorded, rerun)
    assert figure.hops == 3
    assert figure.rms_s == pytest.approx(math.sqrt((0.01**2 + 0.02**2 + 0.003**2) / 3))
    assert figure.max_s == pytest.approx(0.02)
    assert figure.mean_s == pytest.approx(-0.007 / 3)
    assert figure.large == 2


def test_the_help_states_the_defaults_identify_uses():
    """The CLI keeps its imports lazy, so its help spells the defaults out; they must be
    the procedure's own."""
    res = CliRunner().invoke(cli, ["identify", "--help"], terminal_width=200)
    text = " ".join(res.output.split())
    assert f"default {procedure.SEGMENTS_PER_LOG}, spread" in text
    assert f"(default {procedure.STARTS})" in text


# --- touchdowns that do not flip between close plants ------------------------------------


@pytest.mark.parametrize("paper_detector, flips", [(False, False), (True, True)])
def test_a_log_dated_at_the_onset_does_not_flip_touchdowns_between_close_plants(
        tmp_path, paper_detector, flips):
    """docs/identify.md, step 3: with touchdowns dated at their onset (the shipped
    detector), a log re-run on the same rig 0.1 % away has no hop off by more than 3.5 ms;
    at the paper's threshold crossing (15 m/s²) some touchdowns flip to the second rise."""
    from hopper_rt.bench.identify import FEED_FORWARD, THRESHOLD_TOUCHDOWN
    from replay.whatif import whatif_on_sim

    overrides = {**FEED_FORWARD, **(THRESHOLD_TOUCHDOWN if paper_detector else {})}
    log = _record(tmp_path / "check.mcap", with_overrides(load_config(), overrides),
                  duration_s=20.0, seed=12)
    near = tmp_path / "near.toml"
    stiffer = load_config().rig.foot.stiffness_n_m * 1.001
    near.write_text(f"[rig.foot]\nstiffness_n_m = {stiffer!r}\n")
    periods = whatif_on_sim(log, near).periods
    assert periods.hops > 30
    assert (periods.large > 0) == flips, periods
    if not paper_detector:  # measured 0.18 ms (the paper's: 3.15 ms, 9 hops flipped)
        assert periods.rms_s < 1.0e-3, periods
