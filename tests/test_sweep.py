"""``hopper-rt sweep``: spec files, rows, failures, --resume, and the same rows on local
processes and on a Dask LocalCluster (the executor seam, hopper_rt.executor)."""

from __future__ import annotations

import json
import math
import textwrap

import pytest
from click.testing import CliRunner

from hopper_rt.cli import cli
from hopper_rt.executor import LocalExecutor
from hopper_rt.run import execute as REAL_EXECUTE
from hopper_rt.sweep import load_spec, run_sweep
from hopper_rt.sweep.task import FIGURES

SPEC = """
[sweep]
seeds = [1, 2]
figures = ["rms_period_error_s", "max_period_error_s", "hops", "scored_hops"]
plot = "rms_period_error_s"

[run]
hops = 9

[grid]
controller.hop.law = ["paper", "model"]
"controller.hop.kp_v_per_s" = [20.0, 40.0]
"""


def three_seeds(figure: str, hops: int) -> str:
    return f"[sweep]\nseeds = [1, 2, 3]\nfigures = [{figure!r}]\n[run]\nhops = {hops}\n"


class StoppedRun:
    """What execute returns when Ctrl-C reached the run's loop: its summary, exit 130."""

    def __init__(self, summary: dict) -> None:
        self.summary = summary

    def as_dict(self) -> dict:
        return {**self.summary, "exit_code": 130}


def write_spec(tmp_path, text=SPEC, name="spec.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.fixture(scope="module")
def cluster():
    """A Dask LocalCluster of two single-threaded worker processes that may start
    processes of their own (a logged point's writer)."""
    dask = pytest.importorskip("dask")
    distributed = pytest.importorskip("distributed")
    with dask.config.set({"distributed.worker.daemon": False}), distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
            silence_logs=50) as c:
        yield c.scheduler_address


def test_the_spec_expands_to_every_combination_in_order(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    assert len(spec.points) == 2 * 2 * 2
    assert spec.swept_keys == ["controller.hop.law", "controller.hop.kp_v_per_s"]
    first = spec.points[0]
    assert (first.overrides, first.seed, first.scenario) == (
        {"controller.hop.law": "paper", "controller.hop.kp_v_per_s": 20.0}, 1, "default")
    assert [p.seed for p in spec.points[:2]] == [1, 2]
    # Each point's config is the whole resolved config: the override is in its text.
    assert 'law = "model"' in spec.points[-1].config_toml
    assert len({p.key for p in spec.points}) == 8


def test_a_sweep_on_local_processes_and_on_a_dask_cluster_gives_the_same_rows(
        tmp_path, cluster):
    spec = load_spec(write_spec(tmp_path))
    with LocalExecutor(2) as local:
        here = run_sweep(spec, tmp_path / "local", local)
    from hopper_rt.executor import DaskExecutor

    with DaskExecutor(cluster) as dask:
        there = run_sweep(spec, tmp_path / "dask", dask)
    assert here.failed == there.failed == 0
    assert without_wall(here.rows) == without_wall(there.rows)
    for row in here.rows:  # real runs: 9 hops each, periods met to within tens of ms
        assert row["hops"] >= 9 and row["scored_hops"] >= 3
        assert 0.0 < row["rms_period_error_s"] < 0.05
        assert row["fault"] is None and row["error"] is None and row["wall_s"] > 0
    # The paper law's gain matters; the model law does not use K_P.
    by = {(r["controller.hop.law"], r["controller.hop.kp_v_per_s"], r["seed"]): r
          for r in here.rows}
    assert by["paper", 20.0, 1]["rms_period_error_s"] != by["paper", 40.0, 1][
        "rms_period_error_s"]
    assert by["model", 20.0, 1]["rms_period_error_s"] == by["model", 40.0, 1][
        "rms_period_error_s"]
    csv_lines = (tmp_path / "local" / "results.csv").read_text().splitlines()
    assert csv_lines[0].startswith("index,scenario,seed,controller.hop.law,"
                                   "controller.hop.kp_v_per_s,rms_period_error_s")
    assert len(csv_lines) == 9
    jsonl = [json.loads(line) for line in
             (tmp_path / "dask" / "results.jsonl").read_text().splitlines()]
    assert without_wall(jsonl) == without_wall(there.rows)
    assert here.plot is not None and here.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_logged_point_on_the_cluster_writes_a_log_that_replays(tmp_path, cluster):
    spec = load_spec(write_spec(tmp_path, """
        [sweep]
        seeds = [3]
        log = true
        [run]
        hops = 6
        """))
    from hopper_rt.executor import DaskExecutor
    from replay import replay

    with DaskExecutor(cluster) as dask:
        out = run_sweep(spec, tmp_path / "out", dask)
    [row] = out.rows
    assert row["error"] is None
    assert row["log"] == str(tmp_path / "out" / "logs" / "point-00000.mcap")
    report = replay(row["log"])
    assert report.identical and report.ticks > 2000


@pytest.mark.slow
def test_replay_and_calibrate_take_the_same_seam_to_the_cluster(tmp_path, cluster):
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    logs = []
    for seed in (1, 2):
        path = tmp_path / f"run{seed}.mcap"
        execute(load_config(), RunOptions(driver="sim", fast=True, hops=6, seed=seed,
                                          log_path=path, print_hops=False))
        logs.append(str(path))
    runner = CliRunner()
    res = runner.invoke(cli, ["replay", *logs, "--scheduler", cluster, "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert [r["identical"] for r in rows] == [True, True]
    files = {}
    for how, args in (("local", ["--jobs", "2"]), ("dask", ["--scheduler", cluster])):
        out = tmp_path / f"cal-{how}.toml"
        res = runner.invoke(cli, ["calibrate", "--points", "4,5,6", "--speeds", "none",
                                  "--no-transient", "--max-hops", "40", "-o", str(out),
                                  *args])
        assert res.exit_code == 0, res.output
        files[how] = [line for line in out.read_text().splitlines()
                      if not line.startswith(("# hopper-rt calibration, written by",
                                              "date = "))]
    assert files["local"] == files["dask"]
    assert any(line.startswith("coefficients") for line in files["dask"])


def _failing_execute(fail_seed, calls):
    real = REAL_EXECUTE

    def execute(cfg, opts):
        calls.append(opts.seed)
        if opts.seed == fail_seed:
            raise RuntimeError(f"seed {fail_seed} broke")
        return real(cfg, opts)
    return execute


def test_a_failed_point_is_a_row_with_its_error_and_resume_runs_only_what_is_left(
        tmp_path, monkeypatch):
    spec_path = write_spec(tmp_path, three_seeds("rms_period_error_s", hops=6))
    out = tmp_path / "out"
    calls: list[int] = []
    monkeypatch.setattr("hopper_rt.run.execute", _failing_execute(2, calls))
    res = CliRunner().invoke(cli, ["sweep", str(spec_path), "-o", str(out), "--jobs", "1"])
    assert res.exit_code == 1  # a point failed; the sweep went on
    assert "point 1 (seed 2, default): RuntimeError: seed 2 broke" in res.stderr
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [r["seed"] for r in rows] == [1, 2, 3] and calls == [1, 2, 3]
    assert rows[1]["error"] == "RuntimeError: seed 2 broke"
    assert rows[1]["rms_period_error_s"] is None
    assert rows[0]["error"] is None and math.isfinite(rows[0]["rms_period_error_s"])
    assert "RuntimeError: seed 2 broke" in (out / "results.csv").read_text()

    # Again without --resume: refused in one line, nothing run.
    res = CliRunner().invoke(cli, ["sweep", str(spec_path), "-o", str(out), "--jobs", "1"])
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines()[-1] == (
        f"Error: {out}: already holds results.jsonl: --resume to go on with it, or -o "
        "another folder")
    assert "points on" not in res.stderr  # before: "3 points on ...", then the refusal

    # --resume: only the failed point runs again (now it works); a line cut by a kill
    # is skipped with a warning and its point runs again too.
    with open(out / "results.jsonl", "a") as fh:
        fh.write('{"index": 0, "key": "cut')
    calls.clear()
    monkeypatch.setattr("hopper_rt.run.execute", _failing_execute(None, calls))
    res = CliRunner().invoke(cli, ["sweep", str(spec_path), "-o", str(out), "--jobs", "1",
                                   "--resume"])
    assert res.exit_code == 0, res.output
    assert calls == [2]
    assert "1 unreadable line(s)" in res.stderr
    assert "resumed: 2 point(s) already done, 1 run now" in res.stderr
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [(r["seed"], r["error"]) for r in rows] == [(1, None), (2, None), (3, None)]


def test_a_logged_point_on_a_daemonic_worker_says_how_to_start_workers(monkeypatch):
    from hopper_rt.sweep import task

    class Daemonic:
        daemon = True

    monkeypatch.setattr(task.multiprocessing, "current_process", lambda: Daemonic())
    row = task.run_point({"index": 0, "config_toml": "", "seed": 1, "run": {},
                          "figures": ["hops"], "log_path": "/tmp/x.mcap"})
    assert row["error"].startswith("RuntimeError: this worker may not start the log writer")
    assert "DASK_DISTRIBUTED__WORKER__DAEMON=False" in row["error"]


BAD_SPECS = [
    ("[sweeps]\n", "top level: unknown key 'sweeps'; allowed: sweep, run, grid, points, "
                   "scenarios"),
    ("[sweep]\nseed = [1]\n", "[sweep]: unknown key 'seed'; allowed: base_config, seeds, "
                              "figures, plot, log"),
    ("[sweep]\nseeds = [1, -2]\n", "[sweep] seeds = [1, -2]: must be a non-empty list of "
                                   "integers 0 to 9223372036854775807"),
    ("[sweep]\nseeds = [18446744073709551616]\n", "[sweep] seeds = [18446744073709551616]: "
                                                  "must be a non-empty list of integers 0 to "),
    ("[sweep]\nfigures = ['hops', 'hops']\n", "[sweep] figures = ['hops', 'hops']: a figure "
                                              "is listed twice"),
    ("[grid]\nrun.seed = [1, 2]\n", "run.seed: a point's seed is [sweep] seeds (every point "
                                     "runs once per seed), not an override"),
    ("[grid]\ncontroller.hop.law = ['paper']\n[[points]]\n'controller.hop.law' = 'paper'\n",
     "override set 2 of scenario 'default', seed 1: the same run as point 0 (listed twice)"),
    ("[sweep]\nfigures = ['rms']\n", "[sweep] figures: unknown figure 'rms'; the run "
                                     "summary has: rms_period_error_s, "),
    ("[sweep]\nfigures = ['hops']\nplot = 'ticks'\n",
     "[sweep] plot = 'ticks': must be one of the collected figures (hops)"),
    ("[grid]\ncontroller.hop.kp_v_per_s = 30\n",
     "[grid] controller.hop.kp_v_per_s = 30: must be a non-empty list of values"),
    ("[run]\nhops = 5\nduration_s = 3.0\n",
     "[run]: hops and duration_s: give one (a run stops at either)"),
    ("[run]\nhops = 0\n", "[run] hops = 0: must be an integer 1-100000"),
    ("[run]\ndemand = 'random:0.5'\n", "[run]: "),
    ("[run]\nvariant = 'stiff'\n", "variant 'stiff': unknown; known: nominal, "),
    ("[run]\nspeed = 1\n", "[run]: unknown key 'speed'; allowed: hops, duration_s, "),
    ("[[scenarios]]\nground = 'soft'\n", "[[scenarios]] 1: needs a name of its own"),
    ("x = \n", "not valid TOML: "),
]


@pytest.mark.parametrize(("text", "expected"), BAD_SPECS)
def test_a_bad_spec_is_one_line_naming_the_file(tmp_path, text, expected):
    path = write_spec(tmp_path, text)
    res = CliRunner().invoke(cli, ["sweep", str(path), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"Error: {path}: {expected}"), lines
    assert not (tmp_path / "o").exists()


def test_a_config_key_or_value_a_config_may_not_have_is_one_line(tmp_path):
    for grid, expected in (
            ("controller.hop.kp = [1.0]", "unknown key controller.hop.kp"),
            ("controller.hop.kp_v_per_s = [30.0, -5.0]", "controller.hop.kp_v_per_s = -5.0: "
                                                         "must be ")):
        path = write_spec(tmp_path, f"[grid]\n{grid}\n")
        res = CliRunner().invoke(cli, ["sweep", str(path), "-o", str(tmp_path / "o")])
        assert res.exit_code == 2
        [line] = res.stderr.strip().splitlines()
        assert line.startswith(f"Error: {path}: override set ") and expected in line, line
    res = CliRunner().invoke(cli, ["sweep", str(tmp_path / "none.toml")])
    assert res.stderr.strip() == f"Error: {tmp_path / 'none.toml'}: no such sweep spec file"


def test_the_collectable_figures_are_the_run_summarys_numbers():
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    summary = execute(load_config(), RunOptions(driver="sim", fast=True, hops=6, seed=1,
                                                print_hops=False, log=False)).as_dict()
    for name in FIGURES:
        assert isinstance(summary[name], int | float), name


def test_base_config_variant_scenarios_and_points_make_each_points_config(tmp_path):
    (tmp_path / "base.toml").write_text("[controller.hop]\nki_v_per_s = 7.5\n")
    spec = load_spec(write_spec(tmp_path, """
        [sweep]
        base_config = "base.toml"
        seeds = [4]
        [run]
        duration_s = 3.0
        variant = "foot-stiffness-30"
        [[points]]
        "controller.hop.kp_v_per_s" = 25.0
        [[points]]
        controller.hop.law = "paper"
        [[scenarios]]
        name = "hard"
        [[scenarios]]
        name = "soft-belt"
        ground = "soft"
        treadmill_speed_m_s = 0.37
        hops = 12
        """))
    from hopper_rt.config import config_from_text, load_config

    nominal = load_config()
    assert [(p.scenario, p.overrides) for p in spec.points] == [
        ("hard", {"controller.hop.kp_v_per_s": 25.0}), ("hard", {"controller.hop.law": "paper"}),
        ("soft-belt", {"controller.hop.kp_v_per_s": 25.0}),
        ("soft-belt", {"controller.hop.law": "paper"})]
    cfg = config_from_text(spec.points[0].config_toml, "point 0")
    assert cfg.controller.hop.ki_v_per_s == 7.5  # the base config
    assert cfg.controller.hop.kp_v_per_s == 25.0  # the point's override
    assert cfg.rig.foot.stiffness_n_m == pytest.approx(0.7 * nominal.rig.foot.stiffness_n_m)
    # A scenario's hops replace [run]'s duration; its keys go on top of [run]'s.
    assert spec.points[0].run == {"duration_s": 3.0}
    assert spec.points[2].run == {"ground": "soft", "treadmill_speed_m_s": 0.37, "hops": 12}
    assert spec.swept_keys == ["controller.hop.kp_v_per_s", "controller.hop.law"]
    assert spec.scenarios == ["hard", "soft-belt"]


def test_a_point_a_stop_signal_cut_short_is_an_error_row_that_resume_runs_again(
        monkeypatch):
    from hopper_rt.sweep import task

    def execute(cfg, opts):
        return StoppedRun(REAL_EXECUTE(cfg, opts).as_dict())

    monkeypatch.setattr("hopper_rt.run.execute", execute)
    spec_toml = load_spec_text("[run]\nhops = 4\n").points[0].config_toml
    row = task.run_point({"index": 0, "config_toml": spec_toml, "seed": 1,
                          "run": {"hops": 4}, "figures": ["hops"], "log_path": None})
    assert row["error"] == ("stopped by a signal before its end (exit status 130); "
                            "--resume runs it again")


def test_a_point_that_made_no_hop_says_so_in_its_row(monkeypatch, tmp_path):
    """Issue 25, case 13: a run with no hop is exit status 3 and its row's fault says why
    (on the mock at rest: the sim with a plant that cannot hop faults first)."""
    import dataclasses

    from hopper_rt.sweep import task

    def execute(cfg, opts):
        return REAL_EXECUTE(cfg, dataclasses.replace(opts, driver="mock", hops=None,
                                                      duration_s=3.5))

    monkeypatch.setattr("hopper_rt.run.execute", execute)
    (tmp_path / "base.toml").write_text("[safety]\nflight_timeout_s = 0.0\n"
                                        "analog_freeze_s = 0.0\nencoder_freeze_s = 0.0\n")
    spec = write_spec(tmp_path, "[sweep]\nbase_config = 'base.toml'\n[run]\nhops = 4\n")
    spec_toml = load_spec(spec).points[0].config_toml
    row = task.run_point({"index": 0, "config_toml": spec_toml, "seed": 1,
                          "run": {"hops": 4}, "figures": ["hops", "exit_code"],
                          "log_path": str(tmp_path / "p.mcap")})
    assert row["error"] is None and row["exit_code"] == 3 and row["hops"] == 0
    assert row["fault"].startswith("the run made no hop in its 3.5 s")


def load_spec_text(text):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        return load_spec(write_spec(Path(tmp), text))


def test_a_spec_that_is_not_utf8_text_is_one_line(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe[run]\n")
    res = CliRunner().invoke(cli, ["sweep", str(path)])
    assert res.exit_code == 2
    assert res.stderr.strip() == f"Error: {path}: not valid TOML: not UTF-8 text (byte 0)"


def test_a_demand_file_is_found_beside_the_spec_and_sent_as_an_absolute_path(tmp_path,
                                                                          monkeypatch):
    (tmp_path / "d.csv").write_text("period_s\n0.45\n0.5\n")
    spec_path = write_spec(tmp_path, "[run]\ndemand = 'd.csv'\nhops = 3\n")
    monkeypatch.chdir(tmp_path.parent)  # not the spec's folder
    spec = load_spec(spec_path.relative_to(tmp_path.parent))
    assert spec.points[0].run["demand"] == str(tmp_path / "d.csv")


def test_with_one_job_each_row_is_kept_as_its_point_ends_and_ctrl_c_stops_the_sweep(
        tmp_path, monkeypatch):
    spec = load_spec(write_spec(tmp_path, three_seeds("hops", hops=4)))
    out = tmp_path / "out"
    seen_rows = []

    def execute(cfg, opts):
        # What the folder holds when each point starts: the rows of those before it.
        path = out / "results.jsonl"
        seen_rows.append(len(path.read_text().splitlines()) if path.exists() else 0)
        summary = REAL_EXECUTE(cfg, opts)
        return StoppedRun(summary.as_dict()) if opts.seed == 2 else summary

    monkeypatch.setattr("hopper_rt.run.execute", execute)
    with pytest.raises(KeyboardInterrupt), LocalExecutor(1) as inline:
        run_sweep(spec, out, inline)
    assert seen_rows == [0, 1]  # point 3 never ran
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [(r["seed"], r["error"] is None, r["hops"]) for r in rows] == [
        (1, True, rows[0]["hops"]), (2, False, None)]  # the cut-short run: no figures
    assert rows[0]["hops"] >= 4
    assert (out / "results.csv").read_text().count("\n") == 3  # header + 2 rows


def test_resume_runs_a_point_again_when_its_run_changed_and_keeps_rows_it_no_longer_has(
        tmp_path, monkeypatch):
    calls: list[int] = []
    monkeypatch.setattr("hopper_rt.run.execute", _failing_execute(None, calls))
    out = tmp_path / "out"
    first = load_spec(write_spec(tmp_path, "[sweep]\nseeds = [1, 2]\nfigures = ['hops']\n"
                                           "[run]\nhops = 3\n"))
    with LocalExecutor(1) as inline:
        run_sweep(first, out, inline)
    changed = load_spec(write_spec(tmp_path, "[sweep]\nseeds = [1]\nfigures = ['hops']\n"
                                             "[run]\nhops = 5\n"))
    calls.clear()
    with LocalExecutor(1) as inline:
        outcome = run_sweep(changed, out, inline, resume=True)
    assert calls == [1] and outcome.resumed == 0  # hops changed: not the same run
    assert outcome.rows[0]["hops"] >= 5
    assert outcome.warnings == [
        f"{out / 'results.jsonl'}: 2 row(s) of points this spec no longer has (or whose "
        "config or run keys changed): kept there, left out of results.csv and the plot"]
    assert len((out / "results.jsonl").read_text().splitlines()) == 3
    assert (out / "results.csv").read_text().count("\n") == 2


@pytest.mark.parametrize("name, points", [("sweep-gains.toml", 30),
                                          ("sweep-preview-trade.toml", 240)])
def test_the_shipped_example_specs_load(name, points):
    from pathlib import Path

    spec = load_spec(Path(__file__).parent.parent / "examples" / name)
    assert len(spec.points) == points


# --- the results folder: one sweep at a time, never through a symlink (issue 25) ---------


def test_a_second_sweep_into_a_folder_in_use_is_refused_and_loses_nothing(tmp_path):
    """Before: two sweeps into one folder both exited 0, and each one's finish rewrote the
    files from its own memory: rows of the first were lost."""
    from hopper_rt.sweep.results import ResultsError, ResultsFolder

    first = ResultsFolder(tmp_path / "F", resume=False)
    first.add({"key": "a", "index": 0, "x": 1.0})
    with pytest.raises(ResultsError, match="another sweep is writing its results here"):
        ResultsFolder(tmp_path / "F", resume=True)
    first.add({"key": "b", "index": 1, "x": 2.0})
    rows = first.finish(["a", "b"], ["index", "x", "key"])
    assert [r["key"] for r in rows] == ["a", "b"]
    again = ResultsFolder(tmp_path / "F", resume=True)  # the lock went with the first
    assert again.done("a") and again.done("b")
    again.finish(["a", "b"], ["index", "x", "key"])
    assert (tmp_path / "F" / "results.csv").read_text().splitlines()[1:] == [
        "0,1.0,a", "1,2.0,b"]


def test_the_csv_is_rebuilt_from_the_rows_on_disk(tmp_path):
    from hopper_rt.sweep.results import ResultsFolder

    folder = ResultsFolder(tmp_path / "F", resume=False)
    folder.add({"key": "a", "index": 0, "x": 1.0})
    with open(tmp_path / "F" / "results.jsonl", "ab") as fh:  # a row the memory never saw
        fh.write(b'{"key": "b", "index": 1, "x": 2.0}\n')
    rows = folder.finish(["a", "b"], ["index", "x", "key"])
    assert [r["key"] for r in rows] == ["a", "b"]


@pytest.mark.parametrize("dangling", [False, True])
@pytest.mark.parametrize("resume", [False, True])
def test_a_planted_results_symlink_is_refused_and_its_target_left_alone(tmp_path, dangling,
                                                                        resume):
    """Before: `--resume` appended rows to the link's target; a dangling link without it
    created the target."""
    from hopper_rt.sweep.results import ResultsError, ResultsFolder

    folder, target = tmp_path / "F", tmp_path / "elsewhere.txt"
    folder.mkdir()
    if not dangling:
        target.write_text("precious\n")
    (folder / "results.jsonl").symlink_to(target)
    message = "symlink" if resume else "already holds results.jsonl"
    with pytest.raises(ResultsError, match=message):
        ResultsFolder(folder, resume=resume)
    if dangling:
        assert not target.exists()
    else:
        assert target.read_text() == "precious\n"
    ResultsFolder(tmp_path / "G", resume=False).finish([], ["key"])  # the lock was let go
    with pytest.raises(ResultsError, match=message):  # ... and on the first folder too
        ResultsFolder(folder, resume=resume)


def test_a_grid_too_large_is_refused_before_it_is_expanded(tmp_path, monkeypatch):
    """Issue 25: 8 keys x 10 values (10^8 points) grew about 80 MB/s to 4.5 GB before the
    size check."""
    import itertools

    from hopper_rt.sweep import load_spec
    from hopper_rt.sweep.spec import SweepSpecError

    def no_expansion(*lists):
        raise AssertionError("the grid was expanded")

    monkeypatch.setattr(itertools, "product", no_expansion)
    keys = [f'"controller.model.{k}" = [{", ".join(str(0.1 * (i + 1)) for i in range(10))}]'
            for k in ("memory_hops", "huber_k", "speed_smoothing", "speed_carryover",
                      "contact_time_s", "prior_period_sd_s", "prior_speed_sd_m_s",
                      "period_noise_s")]
    spec = tmp_path / "big.toml"
    spec.write_text("[grid]\n" + "\n".join(keys) + "\n")
    with pytest.raises(SweepSpecError, match="100000000 points: at most 100000 in one sweep"):
        load_spec(spec)


def test_checking_many_points_reports_its_progress(tmp_path):
    from hopper_rt.sweep import load_spec
    from hopper_rt.sweep.spec import PROGRESS_EVERY_SETS

    spec = tmp_path / "many.toml"
    values = ", ".join(str(0.30 + 0.0001 * i) for i in range(2 * PROGRESS_EVERY_SETS + 1))
    spec.write_text(f'[grid]\n"run.random_hold_hops" = [3]\n'
                    f'"controller.model.speed_min_m_s" = [{values}]\n')
    heard = []
    s = load_spec(spec, progress=lambda done, total: heard.append((done, total)))
    total = 2 * PROGRESS_EVERY_SETS + 1
    assert len(s.points) == total
    assert heard == [(PROGRESS_EVERY_SETS, total), (2 * PROGRESS_EVERY_SETS, total)]
