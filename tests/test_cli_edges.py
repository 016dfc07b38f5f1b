"""What a new user trips over on the command line (issue 14): each a clear one-line error,
or a run that carries on; none a traceback."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from hopper_rt.cli import cli
from hopper_rt.mcaplog import log_info

SAMPLE = Path(__file__).resolve().parents[1] / "logs" / "sample.mcap"


def _error_line(result) -> str:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    (line,) = [x for x in result.output.splitlines() if x.startswith("Error:")]
    return line


def test_the_mock_driver_is_not_offered_as_a_rig():
    """Before, `run --help` listed mock first, and `--driver mock` faulted in 20 ms."""
    assert "mock" not in CliRunner().invoke(cli, ["run", "--help"]).output
    assert "'mock' is not one of 'sim', 'serial'" in _error_line(
        CliRunner().invoke(cli, ["run", "--driver", "mock"]))


@pytest.mark.parametrize(("args", "message"), [
    (["--demand", "steps:0.4,,0.5"], "an empty period between commas"),
    (["--hops", "3", "--duration", "1"], "--hops and --duration both given"),
    (["--fast", "--hops", "3", "--at", "5:ground=soft"], "hop 5 is past the run's last"),
])
def test_run_options_that_contradict_themselves_are_one_line(args, message):
    assert message in _error_line(CliRunner().invoke(cli, ["run", *args]))


def test_an_event_past_the_end_of_a_timed_run_is_a_warning(tmp_path):
    result = CliRunner().invoke(cli, ["run", "--fast", "--duration", "2", "--at",
                                      "50:ground=soft", "--log", str(tmp_path / "r.mcap"),
                                      "--json"])
    assert result.exit_code == 0, result.output
    assert "--at 50:ground=soft never applied" in result.output


@pytest.mark.parametrize(("out", "message"), [
    ("plot.txt", "must end in .png"), ("/proc/none/plot.png", "cannot make its folder"),
])
def test_plot_refuses_a_bad_output_in_one_line(out, message):
    """Before, a non-PNG suffix or a missing folder gave a matplotlib traceback."""
    line = _error_line(CliRunner().invoke(cli, ["plot", str(SAMPLE), "-o", out]))
    assert message in line


def _hopper(*args, cwd):
    return subprocess.Popen([sys.executable, "-m", "hopper_rt", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_a_run_whose_stdout_reader_goes_away_carries_on(tmp_path):
    """`run ... | head -2`: before, the writer died of BrokenPipeError and the run
    faulted. Now the table stops; the run and its log do not."""
    log = tmp_path / "r.mcap"
    proc = _hopper("run", "--fast", "--hops", "20", "--log", str(log), cwd=tmp_path)
    proc.stdout.readline()
    proc.stdout.readline()
    proc.stdout.close()  # what `head -2` does after its two lines
    assert proc.wait(timeout=120) == 0, proc.stderr.read()
    info = log_info(log)
    assert info.complete and info.hops == 21


def test_sighup_stops_a_run_in_the_safe_state_with_129(tmp_path):
    """A closed terminal: before, SIGHUP ended the run without the safe-state line (and
    killed the log writer)."""
    log = tmp_path / "r.mcap"
    # Lockstep (long enough never to end first): a real-time run on a busy machine could
    # end in an overrun burst before the signal, which is not this test's.
    proc = _hopper("run", "--fast", "--duration", "3600", "--log", str(log), cwd=tmp_path)
    proc.stdout.readline()  # the header: the run is set up
    proc.stdout.readline()  # the table's header: hop 0 came, the loop runs
    os.kill(proc.pid, signal.SIGHUP)
    code = proc.wait(timeout=120)
    err = proc.stderr.read()
    assert code == 129, err
    # The signal lands between ticks or inside a backend call (the sim's step): either
    # way the one line says so and the valves end nulled.
    assert re.search(r"hopper-rt: stopped by SIGHUP( inside a backend call)?; valves "
                     r"nulled and disarmed", err), err
    assert log_info(log).complete
    # Issue 25, case 14: `log info` said "complete", no word that it was stopped.
    listed = CliRunner().invoke(cli, ["log", "info", str(log)]).output.splitlines()
    assert listed[0].startswith(f"{log}: complete, the run stopped from outside, ")
    assert any(re.fullmatch(r"  stopped: stopped by SIGHUP.*", line) for line in listed)


def test_log_info_of_a_run_killed_with_its_writer_alive_says_so(tmp_path):
    """Issue 25, case 14: `kill -9` of the run (its log writer lives on, sees its parent
    gone and finishes the file): `log info` said "complete"."""
    log = tmp_path / "k.mcap"
    proc = _hopper("run", "--fast", "--duration", "3600", "--log", str(log), cwd=tmp_path)
    proc.stdout.readline()
    proc.stdout.readline()  # the loop runs
    proc.kill()
    proc.wait(timeout=60)
    deadline = time.monotonic() + 60  # a guard: the writer finishes within its drain time
    while time.monotonic() < deadline and not _complete(log):
        time.sleep(0.05)
    listed = CliRunner().invoke(cli, ["log", "info", str(log)]).output.splitlines()
    assert listed[0].startswith(f"{log}: complete, but the run's process died before it "
                                "closed the log (killed?)"), listed[0]


def _complete(log: Path) -> bool:
    try:
        return log_info(log).ended is not None
    except Exception:  # the writer is still at it
        return False


def test_log_info_prints_what_a_file_names_on_one_line_and_bounded(tmp_path):
    """Issue 25, case 18: a topic named with a newline printed a line of its own ("FAKE
    LINE: log is complete"), and a 100 KB event text was printed whole."""
    import json

    from mcap.writer import Writer

    log = tmp_path / "crafted.mcap"
    with open(log, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("x", "jsonschema", b"{}")
        fake = w.register_channel("/x\nFAKE LINE: log is complete", "json", schema)
        events = w.register_channel("/events", "json", schema)
        w.add_message(fake, 1, b"{}", 1)
        text = "\x1b[2J" + "y" * 100_000
        w.add_message(events, 2, json.dumps({"t_s": 0, "kind": "fault", "text": text}).encode(),
                      2)
        w.finish()
    listed = CliRunner().invoke(cli, ["log", "info", str(log)]).output.splitlines()
    assert not any(line.startswith("FAKE LINE") for line in listed)
    assert "  /x\\nFAKE LINE: log is complete         1" in listed
    assert max(len(line) for line in listed) < 300
    (fault,) = [line for line in listed if line.startswith("  fault: ")]
    assert fault.startswith("  fault: \\x1b[2Jyyy") and fault.endswith(
        "... (99,804 more characters)")


def test_plot_of_a_run_shorter_than_its_window_says_what_it_shows(tmp_path):
    """Before, a window past a short log's end (the default 5:7 s of a 2.5 s log) was
    drawn empty, silently. The sample log is 6 s long."""
    result = CliRunner().invoke(cli, ["plot", str(SAMPLE), "--window", "8:10", "-o",
                                      str(tmp_path / "p.png")])
    assert result.exit_code == 0, result.output
    assert "the window 8:10 s is past the log's end (6.00 s): showing 4.00:6.00 s" in (
        result.stderr)
    from hopper_rt.plots import load_run

    data = load_run(SAMPLE, (8.0, 10.0))
    assert data["window_s"] == pytest.approx((4.0, 6.0), abs=2e-3) and data["ticks"]


def test_a_built_in_profile_by_name_from_any_folder(tmp_path, monkeypatch):
    """Before, the emulator profile resolved only from the repository's root as
    `--config configs/profiles/emulator.toml`; now `--profile emulator` anywhere, and
    `--config` goes on top."""
    monkeypatch.chdir(tmp_path)
    shown = CliRunner().invoke(cli, ["config", "show", "--profile", "emulator"])
    assert shown.exit_code == 0 and "link_timeout_s = 0.25" in shown.output
    mine = tmp_path / "mine.toml"
    mine.write_text("[serial]\nlink_timeout_s = 0.5\n")
    both = CliRunner().invoke(cli, ["config", "show", "--profile", "emulator", "--config",
                                    str(mine)])
    assert "link_timeout_s = 0.5" in both.output and "stale_age_s = 0.05" in both.output
    assert "no such profile; built in: emulator" in _error_line(
        CliRunner().invoke(cli, ["run", "--profile", "nope"]))


def test_ctrl_c_is_one_line_and_130_for_every_command(monkeypatch):
    """Before: 130 for run, 1 and click's "Aborted!" for the others, 0 for emulate."""
    import hopper_rt.mcaplog

    def interrupted(path):
        raise KeyboardInterrupt

    monkeypatch.setattr(hopper_rt.mcaplog, "log_info", interrupted)
    result = CliRunner().invoke(cli, ["log", "info", str(SAMPLE)])
    assert result.exit_code == 130
    assert "Aborted!" not in result.output and "interrupted" in result.output


def test_emulate_stopped_by_a_signal_exits_128_plus_it(tmp_path):
    proc = _hopper("emulate", "--port-link", str(tmp_path / "board"), cwd=tmp_path)
    line = proc.stdout.readline()
    assert "board emulator on" in line, proc.stderr.read()
    os.kill(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=60) == 130


def test_calibrate_with_too_few_points_fails_before_the_sweep():
    """Before, `calibrate --points 3` ran the steady point and the whole speed sweep, then
    failed ("no lookup could be fitted")."""
    from hopper_rt.cli.calibrate import calibrate

    result = CliRunner().invoke(calibrate, ["--points", "3"])
    assert result.exit_code == 2
    assert "1 steady-state point(s) (--points): the lookup needs at least 2" in result.output
    assert "speed 1/" not in result.output  # nothing ran


def _readme() -> str:
    return (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_the_readme_config_examples_load_and_run_as_printed(tmp_path, monkeypatch):
    """Issue 14: the README's only config example made `hopper-rt paper` fail. Each
    ```toml block named `# FILE.toml` is written out, loads, and the README's commands
    that use it run as printed (exit 0)."""
    import re
    import shlex

    from hopper_rt.config import load_config

    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```toml\n# (\S+\.toml)[^\n]*\n(.*?)```", _readme(), re.S)
    assert blocks, "no named TOML example in the README"
    for name, body in blocks:
        (tmp_path / name).write_text(body)
        load_config(tmp_path / name)
        commands = re.findall(rf"`(hopper-rt [^`]*--config {re.escape(name)}[^`]*)`",
                              _readme().replace("\n", " "))
        assert commands, name
        for command in commands:
            args = shlex.split(command)[1:]
            result = CliRunner().invoke(cli, args)
            assert result.exit_code == 0, (command, result.output[-500:])


def test_a_paper_study_that_fails_names_its_figure(tmp_path):
    path = tmp_path / "stiffer.toml"
    path.write_text("[paper.massless]\nomega_n_rad_s = 28.284271247461902\n")
    result = CliRunner().invoke(cli, ["paper", "--config", str(path), "--figure", "5",
                                      "--out", str(tmp_path / "out")])
    assert _error_line(result).startswith("Error: Fig. 5: ")


def _readme_commands() -> list[str]:
    """Every `hopper-rt ...` the README shows, inline or in a code block, without its
    placeholders (NAME, FILE, [...]) or shell globs."""
    import re

    text = _readme()
    found = {m.group(1) for m in re.finditer(r"`(hopper-rt [^`]+)`", text.replace("\n", " "))}
    for block in re.findall(r"```(?:sh)?\n(.*?)```", text, re.S):
        found |= {line.strip() for line in block.splitlines()
                  if line.strip().startswith("hopper-rt ")}
    placeholder = re.compile(r"[\[\]*|]|\b(NAME|FILE|LOG|PATH|OUT|PNG|DIR|SPEC|N|S)\b")
    return sorted(c for c in found if not placeholder.search(c.removeprefix("hopper-rt")))


@pytest.mark.parametrize("command", _readme_commands())
def test_every_readme_command_parses_as_printed(command, monkeypatch):
    """Each command the README prints names options and arguments that exist (click
    parses it, callbacks included); the ones that are quick are run in their own tests."""
    import shlex

    import click

    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # README paths are the repo's
    args = shlex.split(command)[1:]
    group: click.Command = cli
    ctx = group.make_context("hopper-rt", list(args))
    while isinstance(group, click.Group):
        # The subcommand's tokens (click 8.2 keeps them apart from args, 9 will not).
        tokens = [*getattr(ctx, "_protected_args", []), *ctx.args]
        name, group, rest = group.resolve_command(ctx, tokens)
        ctx = group.make_context(name, rest, parent=ctx)
    assert ctx.command is group


@pytest.fixture
def drawn(monkeypatch):
    """The matplotlib figures the plot functions close, kept for inspection."""
    import matplotlib.pyplot as plt

    figures = []
    real = plt.close

    def keep(fig=None):
        figures.append(fig)
        return real(fig)

    monkeypatch.setattr(plt, "close", keep)
    return figures


def test_the_run_plot_shares_its_hop_axis_and_marks_ground_changes(tmp_path, drawn):
    """Before: no x label on the top panel, its x axis not lined up with V_c's, and
    ground changes made with --at not marked."""
    from hopper_rt.config import load_config
    from hopper_rt.plots import plot_run
    from hopper_rt.run import RunOptions, execute

    log = tmp_path / "g.mcap"
    execute(load_config(), RunOptions(driver="sim", fast=True, hops=14, demand="0.47",
                                      log_path=log, print_hops=False,
                                      events=(_event("8:ground=soft"),)))
    plot_run(log, tmp_path / "g.png", (1.0, 2.0))
    top, v_c, _ = drawn[-1].axes
    assert top.get_xlabel() == "hop" and top.get_shared_x_axes().joined(top, v_c)
    marks = [line for line in top.lines if line.get_linestyle() == "--"]
    assert [m.get_xdata()[0] for m in marks] == [7.5]  # ground soft from hop 8
    assert any("ground = soft" in t.get_text() for t in top.texts)


def _event(text):
    from hopper_rt.demand import parse_event

    return parse_event(text)


def test_paper_figures_draw_demands_as_dashes_in_the_legend_too(tmp_path, drawn):
    from hopper_rt.config import load_config
    from hopper_rt.section3 import studies
    from hopper_rt.section3.figures import plot_figure

    plot_figure(studies.fig7(load_config().paper, 1, 12), tmp_path / "f7.png")
    ax = drawn[-1].axes[0]
    (demand,) = [h for h in ax.get_legend().legend_handles if h.get_label() == "demand"]
    assert demand.get_marker() == "_" and demand.get_linestyle() == "None"


# --- outputs: checked before the work, never written through a symlink (issue 25) --------


def test_plot_replaces_a_planted_symlink_and_leaves_its_target_alone(tmp_path):
    """Before: `plot LOG -o link.png` overwrote the link's target."""
    target = tmp_path / "precious.txt"
    target.write_text("keep me\n")
    link = tmp_path / "out.png"
    link.symlink_to(target)
    res = CliRunner().invoke(cli, ["plot", str(SAMPLE), "-o", str(link)])
    assert res.exit_code == 0, res.output
    assert target.read_text() == "keep me\n"
    assert not link.is_symlink() and link.read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("args", [
    ["plot", str(SAMPLE), "-o", "/proc/x.png"],
    ["calibrate", "--points", "3,4", "--speeds", "none", "-o", "/proc/cal.toml"],
])
def test_an_output_where_nothing_can_be_made_is_refused_before_the_work(args):
    """Before: `plot` ended in a FileNotFoundError traceback; `calibrate` ran every point,
    then said it could not write (os.access says yes for root in /proc)."""
    if not Path("/proc/self").exists():
        pytest.skip("needs /proc")
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "cannot be written here" in errors[0]
    assert "Traceback" not in res.output and "point" not in res.output.lower()


def test_a_log_into_a_missing_folder_is_one_line_and_makes_no_folder(tmp_path):
    """Before: `run --log /nonexist/dir/x.mcap` made /nonexist/dir and ran."""
    missing = tmp_path / "nonexist" / "dir"
    res = CliRunner().invoke(cli, ["run", "--driver", "sim", "--fast", "--hops", "5",
                                   "--log", str(missing / "x.mcap")])
    assert res.exit_code == 2
    errors = [line for line in res.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "does not exist" in errors[0] and "'--log'" in errors[0]
    assert not (tmp_path / "nonexist").exists()


def test_paper_into_a_folder_that_cannot_be_made_is_one_line_before_the_work():
    """Issue 25: `paper --out /proc/p` ended in a FileNotFoundError traceback."""
    if not Path("/proc/self").exists():
        pytest.skip("needs /proc")
    res = CliRunner().invoke(cli, ["paper", "--out", "/proc/p", "--figure", "3"])
    assert res.exit_code == 2 and "Traceback" not in res.output
    errors = [line for line in res.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "/proc/p" in errors[0] and "'--out'" in errors[0]


def test_plot_of_a_log_with_nothing_in_it_says_so_and_writes_no_figure(tmp_path):
    """Issue 25: `plot` of an 8-byte file said "wrote ... (0 hops)" and exited 0."""
    log = tmp_path / "eight.mcap"
    log.write_bytes(SAMPLE.read_bytes()[:8])
    out = tmp_path / "eight.png"
    res = CliRunner().invoke(cli, ["plot", str(log), "-o", str(out)])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1].startswith(f"Error: {log}: nothing to draw")
    assert not out.exists()


def test_the_run_plot_draws_hop_0s_command_names_saturated_hops_and_ends_with_the_log(
        tmp_path, drawn):
    """Issue 25, case 19: the V_c panel started at hop 1, its saturated dots had no
    legend entry, and the default window 5:7 s ran past the end of a 6 s log (a blank
    strip). The sample log (6 s) with hops 3 and 4 marked saturated."""
    import json

    from logcraft import copy_log, on_topic

    from hopper_rt.mcaplog import read_messages

    def saturate(data: bytes) -> bytes:
        hop = json.loads(data)
        return json.dumps(hop | {"saturated": hop["hop"] in (3, 4)}).encode()

    log = copy_log(SAMPLE, tmp_path / "sat.mcap", payload=on_topic("/hop", saturate))
    hops = [m for _, _, m in read_messages(log, ["/hop"])]
    res = CliRunner().invoke(cli, ["plot", str(log), "-o", str(tmp_path / "sat.png")])
    assert res.exit_code == 0 and res.stderr == "", res.output
    top, v_c, window = drawn[-1].axes
    circled = next(line for line in top.lines if line.get_label() == "V_c saturated")
    assert list(circled.get_xdata()) == [3, 4]  # the hops whose command saturated
    command = v_c.lines[0]
    assert list(command.get_xdata()) == [h["hop"] for h in hops]  # from hop 0
    assert command.get_ydata()[0] == hops[0]["v_c"]
    labels = [t.get_text() for t in v_c.get_legend().get_texts()]
    assert labels == ["V_c", "saturated"]
    end_s = log_info(log).duration_s
    assert window.get_xlim() == pytest.approx((5.0, end_s)) and end_s < 6.1


def test_the_run_plot_of_a_log_with_no_hop_says_so_on_a_readable_axis(tmp_path, drawn):
    """Issue 25, case 19: a log of no hop drew empty panels with a hop axis from -0.04
    to 0.04, silently."""
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    log = tmp_path / "none.mcap"
    execute(load_config(), RunOptions(driver="sim", fast=True, duration_s=0.1, log_path=log,
                                      print_hops=False))
    res = CliRunner().invoke(cli, ["plot", str(log), "-o", str(tmp_path / "n.png")])
    assert res.exit_code == 0, res.output
    assert "no hop completed in this log: the hop panels are empty" in res.stderr
    assert "(0 hops)" in res.stdout
    top = drawn[-1].axes[0]
    assert top.get_xlim() == (-0.5, 0.5)
    assert [t.get_text() for t in top.texts] == ["no hop completed"]


def test_a_demand_wholly_outside_the_envelope_is_refused_and_a_partly_outside_one_warned_first():
    """Issue 25: `--demand 4.72` ran a whole run clipped to 0.57 s, and the clipping's
    warning came in the middle of the table."""
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    res = CliRunner().invoke(cli, ["run", "--driver", "sim", "--fast", "--hops", "5",
                                   "--demand", "4.72"])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1] == (
        "Error: --demand 4.72: every period is outside the controller's envelope "
        "0.330-0.630 s (the model law's demand_min_s..demand_max_s, [controller.model]); "
        "ask within it")
    res = CliRunner().invoke(cli, ["run", "--driver", "sim", "--fast", "--hops", "5",
                                   "--law", "paper", "--demand", "4.72"])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1] == (
        "Error: --demand 4.72: every period is outside the controller's envelope "
        "0.380-0.570 s (what its lookup and V_c limits reach); ask within it")
    said = []
    s = execute(load_config(), RunOptions(driver="sim", fast=True, hops=8, seed=1,
                                          demand="steps:0.45,0.7", log=False,
                                          print_hops=False, warn=said.append))
    assert s.exit_code == 0
    assert said[0] == ("--demand steps:0.45,0.7: 1 of its 2 periods are outside the "
                       "controller's envelope 0.330-0.630 s: those hops are clipped into it "
                       "and scored against what was asked")


def test_log_info_samples_prints_the_raw_fields_median_and_range():
    """Issue 25, case 18: README's bring-up said `log info` shows the /sensors/raw values
    (it showed counts of messages)."""
    import statistics

    from hopper_rt.mcaplog import read_messages

    rows = [m for _, _, m in read_messages(SAMPLE, ["/sensors/raw"])]
    out = CliRunner().invoke(cli, ["log", "info", "--samples", str(SAMPLE)]).output
    hip = [r["hip_counts"] for r in rows]
    assert f"/sensors/raw, {len(rows)} samples: median (least .. greatest)" in out
    assert (f"  hip_counts        {statistics.median(hip):>9g} ({min(hip)} .. {max(hip)})"
            in out.splitlines())


# --- plots in words and units (issue 25, case 19) --------------------------------------


def _renderer(fig):
    """A renderer of ``fig`` as saved (a closed figure's canvas draws nothing)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def _inside_figure(fig, artist) -> bool:
    box = artist.get_window_extent(_renderer(fig))
    whole = fig.bbox
    return whole.x0 <= box.x0 and box.x1 <= whole.x1 and whole.y0 <= box.y0 and (
        box.y1 <= whole.y1)


def test_the_sweep_plot_says_its_axes_in_words_with_units_and_shows_its_whole_title(
        tmp_path, drawn):
    """Before: the title was cut off ("bar: their r"), the y label was the raw key
    rms_period_error_unsaturated_s in seconds, the x label a raw key with no unit."""
    from hopper_rt.sweep import load_spec
    from hopper_rt.sweep.plot import plot_sweep

    spec_path = tmp_path / "a-sweep-with-a-rather-long-name.toml"
    spec_path.write_text('[sweep]\nseeds = [1, 2]\nplot = "rms_period_error_unsaturated_s"\n'
                         '[grid]\n"controller.hop.kp_v_per_s" = [20.0, 30.0]\n'
                         '"controller.hop.law" = ["paper", "model"]\n')
    spec = load_spec(spec_path)
    rows = [{"seed": seed, "controller.hop.kp_v_per_s": kp, "controller.hop.law": law,
             "rms_period_error_unsaturated_s": 0.001 * kp / 10 + 0.0001 * seed, "error": None}
            for seed in (1, 2) for kp in (20.0, 30.0) for law in ("paper", "model")]
    plot_sweep(spec, rows, tmp_path)
    fig = drawn[-1]
    ax = fig.axes[0]
    assert ax.get_ylabel() == "RMS period error, hops not saturated (ms)"
    assert ax.get_xlabel() == "initial K_P (V/s)\n[controller.hop.kp_v_per_s]"
    means = sorted(y for line in ax.lines if line.get_marker() == "o"
                   for y in line.get_ydata())
    assert means == pytest.approx([2.15, 2.15, 3.15, 3.15])  # ms: (2.1 + 2.2) / 2, ...
    assert _inside_figure(fig, ax.title)


def test_fig3s_legend_names_each_speed_once_and_each_style_once(tmp_path, drawn):
    """Before: "model (a)" three times, told apart only by colour."""
    from hopper_rt.config import load_config
    from hopper_rt.section3 import studies
    from hopper_rt.section3.figures import plot_figure

    cfg = load_config().paper
    plot_figure(studies.fig3(cfg), tmp_path / "f3.png")
    labels = [t.get_text() for t in drawn[-1].axes[0].get_legend().get_texts()]
    assert len(labels) == len(set(labels))
    assert labels == [f"q = {q:g} m/s" for q in cfg.fig3.q_m_s] + [
        "line: Eq. 6 (analytic)", "crosses: model (a) (simulated)", "no change"]


def test_fig7s_legend_is_beside_the_data_not_on_it(tmp_path, drawn):
    from hopper_rt.config import load_config
    from hopper_rt.section3 import studies
    from hopper_rt.section3.figures import plot_figure

    plot_figure(studies.fig7(load_config().paper, 1, 12), tmp_path / "f7.png")
    fig = drawn[-1]
    renderer = _renderer(fig)
    for ax in fig.axes:
        legend = ax.get_legend().get_window_extent(renderer)
        assert legend.x0 >= ax.get_window_extent(renderer).x1  # right of the axes
        assert _inside_figure(fig, ax.get_legend())


def test_the_calibration_plot_never_says_minus_zero(tmp_path, drawn):
    """Before: the speed-offset line's legend said "-0.000 V"."""
    from hopper_rt.calibration.plot import plot_calibration

    lookup = {"coefficients": [0.3, 0.05], "period_min_s": 0.38, "period_max_s": 0.57,
              "speed_offset_v": -0.0000004, "speed_offset_v_per_m_s": 2.5}
    meta = {"steady": [], "speed": [{"speed_m_s": 0.0, "offset_v": 0.0},
                                    {"speed_m_s": 0.5, "offset_v": 1.25}]}
    plot_calibration(lookup, meta, tmp_path / "cal.png")
    texts = [t.get_text() for ax in drawn[-1].axes if ax.get_legend()
             for t in ax.get_legend().get_texts()]
    assert "+0.000 V +2.500 V s/m × v" in texts and not any("-0.000" in t for t in texts)


def test_paper_says_each_figure_when_its_output_is_not_a_terminal(tmp_path):
    """Before: 27 s with no output when stderr was not a terminal (the bar draws on a
    terminal only)."""
    res = CliRunner().invoke(cli, ["paper", "--out", str(tmp_path / "p"), "--figure", "3",
                                   "--figure", "6", "--hops", "8"])
    assert res.exit_code == 0, res.output
    said = [line for line in res.stderr.splitlines() if line.startswith("paper: Fig.")]
    assert [line.split(" written")[0] for line in said] == ["paper: Fig. 3", "paper: Fig. 6"]


# --- --driver-option (issue 26, item 1) -------------------------------------------------


def test_driver_options_reach_the_backend_typed_as_toml(monkeypatch, tmp_path):
    """Before: the only backend option on the command line was serial's --port."""
    import hopper_rt.session as session_module
    from hopper_rt.errors import HopperError

    seen = {}

    def open_backend(name, cfg, **options):
        seen.update(options, name=name)
        raise HopperError("stop here")

    monkeypatch.setattr(session_module, "open_backend", open_backend)
    res = CliRunner().invoke(cli, [
        "run", "--driver", "serial", "--port", "/dev/ttyX", "--driver-option",
        "link_timeout_s=0.05", "--driver-option", "low_latency=false", "--driver-option",
        "note=plain text", "--log", str(tmp_path / "x.mcap")])
    assert res.exit_code == 2 and "stop here" in res.output
    assert seen == {"name": "serial", "port": "/dev/ttyX", "link_timeout_s": 0.05,
                    "low_latency": False, "note": "plain text"}


@pytest.mark.parametrize("args, message", [
    (["--driver-option", "bogus=1"], "driver 'sim' takes no option 'bogus'; its options: "
                                     "seed, ground, belt_speed_m_s, drop_height_m"),
    (["--driver-option", "=3"], "'=3': write KEY=VALUE, KEY a name"),
    (["--driver-option", "a=1", "--driver-option", "a=2"], "'a' given twice"),
])
def test_a_bad_driver_option_is_one_line(tmp_path, args, message):
    res = CliRunner().invoke(cli, ["run", "--fast", "--duration", "0.2", *args, "--log",
                                   str(tmp_path / "x.mcap")])
    assert res.exit_code == 2 and message in _error_line(res), res.output
    assert not (tmp_path / "x.mcap").exists()
