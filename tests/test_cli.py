"""The command line through click's CliRunner."""

from __future__ import annotations

import json
import tomllib

import pytest
from click.testing import CliRunner

from hopper_rt.cli import cli
from hopper_rt.config import config_to_dict, load_config

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def runner():
    return CliRunner()


def test_paper_writes_figures_json_and_summary(runner, tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(
        cli, ["paper", "--out", str(out), "--figure", "4", "--figure", "6", "--hops", "20",
              "--seed", "3"],
    )
    assert result.exit_code == 0, result.output
    for n in (4, 6):
        assert (out / f"fig{n}.png").read_bytes()[:8] == PNG_MAGIC
    assert not (out / "fig3.json").exists()
    fig4 = json.loads((out / "fig4.json").read_text())
    assert fig4["figure"] == 4 and fig4["model"] == "massless"
    assert {"g", "zeta", "omega_n", "h0"} <= fig4["params"].keys()
    assert len(fig4["hops"]) == 21
    first, second = fig4["hops"][:2]
    assert first["n"] == 0 and first["demand"] is None and first["height"] == 0.15
    assert {"n", "height", "demand", "q", "k1", "k2", "ground"} <= second.keys()
    assert 0.05 <= second["demand"] <= 0.15
    fig6 = json.loads((out / "fig6.json").read_text())
    assert fig6["model"] == "compliant"
    assert [h["ground"] for h in fig6["hops"][8:11]] == ["hard", "soft", "soft"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == 3 and summary["hops"] == 20
    assert set(summary["figures"]) == {"4", "6"}
    assert "reconverge_hops" in summary["figures"]["6"]
    # The printed table has one row per figure.
    rows = [line.split()[0] for line in result.stdout.splitlines()[1:3]]
    assert rows == ["4", "6"]


def test_paper_same_seed_same_data_other_seed_other_demands(runner, tmp_path):
    def demands(seed, name):
        out = tmp_path / name
        result = runner.invoke(cli, ["paper", "--out", str(out), "--figure", "4",
                                     "--hops", "6", "--seed", str(seed)])
        assert result.exit_code == 0, result.output
        return [h["demand"] for h in json.loads((out / "fig4.json").read_text())["hops"]]

    assert demands(5, "a") == demands(5, "b")
    assert demands(5, "a") != demands(6, "c")


def test_paper_rejects_unknown_figure(runner, tmp_path):
    result = runner.invoke(cli, ["paper", "--out", str(tmp_path), "--figure", "9"])
    assert result.exit_code == 2
    assert "Invalid value for '--figure'" in result.output


def test_bad_config_is_one_line_exit_2(runner, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[paper.massless]\nzeta = 2.0\n")
    result = runner.invoke(cli, ["paper", "--out", str(tmp_path), "--config", str(bad)])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert lines == [f"Error: {bad}: paper.massless.zeta = 2.0: must be a number >= 0 and < 1"]


def test_config_show_prints_resolved_toml(runner, tmp_path):
    override = tmp_path / "o.toml"
    override.write_text("[paper]\nseed = 42\n")
    result = runner.invoke(cli, ["config", "show", "--config", str(override)])
    assert result.exit_code == 0, result.output
    shown = tomllib.loads(result.output)
    expected = config_to_dict(load_config())
    expected["paper"]["seed"] = 42
    assert shown == expected


def test_version(runner):
    result = runner.invoke(cli, ["--version"])
    assert result.exit_code == 0
    assert result.output.startswith("hopper-rt, version ")


@pytest.mark.slow
def test_bench_paper_reports_ratio_against_its_baseline(runner):
    result = runner.invoke(cli, ["bench", "paper", "--repeat", "1", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    f = data["figures"]
    # Two separate timings: on a loaded machine the one with plots can come out the shorter,
    # so only their bookkeeping is checked, not their order.
    assert f["paper_total_s"] > 0 and f["studies_s"] > 0 and f["baseline_s"] > 0
    assert f["plotting_s"] == f["paper_total_s"] - f["studies_s"]
    assert f["studies_over_baseline_ratio"] == pytest.approx(f["studies_s"] / f["baseline_s"])
    assert data["machine"]["cores"].isdigit()


def test_bench_rejects_unknown_name(runner):
    result = runner.invoke(cli, ["bench", "nope"])
    assert result.exit_code == 2
    from hopper_rt.bench import REGISTRY

    known = ", ".join(f"'{name}'" for name in [*sorted(REGISTRY), "list"])
    assert f"Invalid value for 'NAME': 'nope' is not one of {known}." in result.output


@pytest.mark.parametrize("speed", ["nan", "inf", "50", "-3.5"])
def test_a_belt_speed_that_is_not_finite_or_beyond_the_rig_is_refused(runner, speed):
    """It feeds the hip's stance feed-forward at 3 V per m/s: bounded as --at HOP:belt= is."""
    result = runner.invoke(cli, ["run", "--fast", "--hops", "2", "--treadmill-speed", speed])
    assert result.exit_code == 2
    assert "the belt speed must be a finite number within +/-3 m/s" in result.output


def test_bench_list_and_help_name_every_benchmark():
    """Issue 25, case 18: `bench list` was refused and `bench --help` named none."""
    from hopper_rt.bench import REGISTRY, SUMMARIES

    listed = CliRunner().invoke(cli, ["bench", "list"])
    assert listed.exit_code == 0
    assert [line.split()[0] for line in listed.output.splitlines()] == sorted(REGISTRY)
    assert set(SUMMARIES) == set(REGISTRY)
    helped = CliRunner().invoke(cli, ["bench", "--help"]).output
    assert all(f"  {name}  " in helped for name in REGISTRY)
