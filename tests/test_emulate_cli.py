"""``hopper-rt emulate`` and :func:`drivers.serial.serve.serve`: a free-running board a host
in another thread or process drives through the port link; the report it leaves.

The board runs by the wall clock, so how many SAMPLEs a host gets in a given time depends
on how busy the machine is: the hosts here act on what they see (board times, echoes),
the board stops when the host is done, and nothing asserts a count per wall-clock time."""

from __future__ import annotations

import itertools
import multiprocessing
import os
import threading
import time

import orjson
import pytest
from click.testing import CliRunner

serial = pytest.importorskip("serial")

from drivers.serial.faults import parse_fault  # noqa: E402
from drivers.serial.protocol import (  # noqa: E402
    BOARD_TO_HOST,
    Command,
    FrameDecoder,
    Hello,
    MsgType,
    Sample,
    Status,
)
from drivers.serial.serve import serve  # noqa: E402
from hopper_rt.cli import cli  # noqa: E402
from hopper_rt.config import load_config  # noqa: E402

REPORT_KEYS = {"faults", "disarms", "commands", "truth", "samples_sent", "board_time_s",
               "watchdog_tripped", "decoder"}


@pytest.mark.parametrize(("args", "why"), [
    (["--fault", "bogus"], "kind 'bogus' is not one of"),
    (["--fault", "drop@1", "--fault", "freeze@2"], "freeze needs a sensor target"),
    (["--fault", "drop@rand"], "WHEN 'rand' needs a window"),
    (["--fault-window", "3:1"], "is not LO:HI"),
])
def test_bad_fault_is_one_line(args, why):
    result = CliRunner().invoke(cli, ["emulate", *args])
    assert result.exit_code == 2
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and why in errors[0]
    assert "Traceback" not in result.output


def test_port_link_never_overwrites_a_file(tmp_path):
    (tmp_path / "board").write_text("not a link")
    result = CliRunner().invoke(cli, ["emulate", "--port-link", str(tmp_path / "board")])
    assert result.exit_code == 2 and "exists and is not a symlink" in result.output
    assert (tmp_path / "board").read_text() == "not a link"


#: Longest wait for what must come (a failing test's guard, never a verdict), s.
GUARD_S = 30.0


def _drive(link, out: dict, *, past_us: int, idle_samples: int = 0, done=None) -> None:
    """A host: wait for the link, HELLO, then answer every SAMPLE with a COMMAND until one
    is ``past_us`` of board time old; then send none and wait for ``idle_samples`` more
    (a free-running board streams whatever the host does: a lockstep one would wait).
    Ends on what it saw, never after a wall-clock spell: a board that stopped first
    would have taken what it had sent with it. ``done.set()`` at the end."""
    guard = time.monotonic() + GUARD_S
    try:
        while not link.exists() and time.monotonic() < guard:
            time.sleep(0.002)
        port = serial.serial_for_url(str(link), timeout=0)
        try:
            _answer(port, out, past_us, idle_samples, guard)
        finally:
            port.close()
    finally:
        if done is not None:
            done.set()


def _answer(port, out: dict, past_us: int, idle_samples: int, guard: float) -> None:
    decoder = FrameDecoder(BOARD_TO_HOST)
    seq = commands = 0

    def send(msg) -> int:
        nonlocal seq, commands
        port.write(msg.encode(seq))
        commands += msg.TYPE == MsgType.COMMAND
        seq += 1
        return seq - 1

    send(Hello())
    last = send(Command(0, 0, 0))  # the first COMMAND starts the board's stream
    samples, idle, answering = [], 0, True
    while (answering or idle < idle_samples) and time.monotonic() < guard:
        data = port.read(port.in_waiting or 1)
        for frame in decoder.feed(data):
            if frame.type != MsgType.SAMPLE:
                continue
            sample = Sample.unpack(frame.payload)
            samples.append(sample)
            answering = answering and sample.board_time_us < past_us
            if answering:
                last = send(Command(1000, -1000, 1))
            elif sample.cmd_seq_echo == last:  # the board applied our last COMMAND
                idle += 1
        if not data:
            time.sleep(0.0002)
    out.update(samples=samples, lost=decoder.counters.lost, commands=commands, idle=idle)


def test_emulate_free_runs_and_writes_the_report(tmp_path, monkeypatch):
    """The host stops the board when it has seen what it came for (``serve``'s stop
    event): before, the board stopped after 0.5 s of wall time, and on a busy machine the
    host had seen a few SAMPLEs by then, or was still reading when the pty went away."""
    import drivers.serial.serve as serve_module

    link, path = tmp_path / "board", tmp_path / "report.json"
    link.symlink_to(tmp_path / "gone")  # a stale link from an earlier run: replaced
    got: dict = {}
    done = threading.Event()
    real_serve = serve_module.serve
    monkeypatch.setattr(serve_module, "serve", lambda *a, **k: real_serve(*a, stop=done, **k))
    host = threading.Thread(target=_drive, args=(link, got),
                            kwargs={"past_us": 60_000, "idle_samples": 10, "done": done},
                            daemon=True)
    host.start()
    result = CliRunner().invoke(cli, ["emulate", "--duration", str(2 * GUARD_S), "--report",
                                      str(path), "--port-link", str(link),
                                      "--fault", "drop@0.05x2"])
    host.join(GUARD_S)
    assert result.exit_code == 0, result.output
    assert f"({link}), free running at 1000 Hz" in result.output
    assert not link.exists() and not link.is_symlink()  # removed at the end
    report = orjson.loads(path.read_bytes())
    assert set(report) >= REPORT_KEYS and report["stopped_by_signal"] is None
    # Free running: SAMPLEs went on coming after the host's last COMMAND.
    samples = got["samples"]
    assert got["idle"] >= 10 and report["samples_sent"] >= len(samples)
    assert all(b.board_time_us > a.board_time_us for a, b in itertools.pairwise(samples))
    assert report["board_time_s"] >= samples[-1].board_time_us * 1e-6 >= 0.06
    assert report["commands"]["received"] == got["commands"]  # every one, the last echoed
    assert report["commands"]["max_abs_hip_code"] == 1000
    (fault,) = report["faults"]
    # From the first SAMPLE due at 50 ms on: later by the ticks the board missed (sent as
    # one OVERRUN sample) if this process was descheduled right then.
    assert fault["frames_affected"] == 2
    assert 0.05 - 1e-9 <= fault["start_board_s"] <= 0.05 + 0.001 * (1 + report["missed_ticks"])
    assert got["lost"] >= 2
    assert not report["lockstep"]


def test_emulate_stops_at_its_duration(tmp_path):
    """--duration with no host: the board never streams (its clock starts with the first
    COMMAND), stops on its own, exits 0 and leaves its report."""
    path = tmp_path / "report.json"
    result = CliRunner().invoke(cli, ["emulate", "--duration", "0.1", "--report", str(path)])
    assert result.exit_code == 0, result.output
    assert "stopped at board time 0.000 s: 0 samples sent, 0 commands received" in result.output
    report = orjson.loads(path.read_bytes())
    assert report["wall_time_s"] >= 0.1 and report["stopped_by_signal"] is None
    assert report["board_time_s"] == 0.0 and report["ticks"] == 0


def _serve_in_child(cfg, link, path, stop):
    serve(cfg, port_link=link, faults=[parse_fault("disconnect@0.05+0.1")], lockstep=False,
          duration_s=None, report_path=path, stop=stop)


@pytest.mark.parametrize("how", ["event", "sigterm"])
def test_serve_in_a_forked_process(tmp_path, how):
    """serve() as a multiprocessing.Process target: the host drives it through the link,
    the cable is pulled from 50 to 150 ms, the board's watchdog disarms it; stopped by an
    event or SIGTERM, it leaves its report. The host reads until the cable is back (not
    for a wall-clock spell): everything sent before the cut has come through by then."""
    ctx = multiprocessing.get_context("fork")
    link, path = tmp_path / "board", tmp_path / "report.json"
    stop = ctx.Event()
    proc = ctx.Process(target=_serve_in_child, args=(load_config(), link, path, stop))
    proc.start()
    try:
        got: dict = {}
        _drive(link, got, past_us=150_000)
    finally:
        if how == "event":
            stop.set()
        else:
            proc.terminate()
        proc.join(GUARD_S)
    assert proc.exitcode == 0
    report = orjson.loads(path.read_bytes())
    assert not link.is_symlink()
    # Silent from 50 to 150 ms of board time; before that one SAMPLE a tick, but for ticks
    # the board missed when this loaded machine descheduled it (sent as one OVERRUN sample).
    sent = got["samples"]
    before = [s for s in sent if s.board_time_us < 50_000]
    assert len(before) <= 49 and len(before) + report["missed_ticks"] >= 49
    assert not [s for s in sent if 50_000 <= s.board_time_us < 150_000]
    # It acts on the first frame due from 50 ms on: later by the ticks the board missed
    # (sent as one OVERRUN sample) if this process was descheduled right then.
    fault = report["faults"][0]
    assert fault["when_s"] == 0.05
    assert 0.05 - 1e-9 <= fault["start_board_s"] <= 0.05 + 0.001 * (1 + report["missed_ticks"])
    assert report["watchdog_tripped"] and sent[-1].status & Status.WATCHDOG_TRIPPED
    assert [d["cause"] for d in report["disarms"]] == ["watchdog"]
    assert report["board_time_s"] >= sent[-1].board_time_us * 1e-6 >= 0.15  # it ran on


@pytest.mark.parametrize(("args", "message"), [
    (["--seed", "-1"], "-1 is not in the range x>=0"),
    (["--fault-window", "0:inf"], "'0:inf' is not LO:HI with 0 <= LO <= HI, finite"),
    (["--port-link", "/proc/no/such"], "no folder /proc/no to make the link in"),
    (["--port-link", "/proc/x"], "port link /proc/x: cannot make it there"),
])
def test_bad_emulator_options_are_one_line(args, message):
    from click.testing import CliRunner

    from hopper_rt.cli import cli

    result = CliRunner().invoke(cli, ["emulate", "--duration", "0.1", *args])
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output


def test_driver_options_set_the_rig_behind_the_board_for_every_session(monkeypatch):
    """Before: emulate had no --driver-option; the sim behind the board was always the
    config's. Now its options reach the sim, and a new session's rig gets them too."""
    import drivers.serial.serve as serve_module
    from drivers.serial.emulator import BoardEmulator
    from drivers.serial.pty_port import open_pty

    seen = {}

    def fake_serve(cfg, **kwargs):
        seen.update(kwargs["sim_options"])
        return {"board_time_s": 0.0, "samples_sent": 0, "commands": {"received": 0},
                "watchdog_tripped": False}

    monkeypatch.setattr(serve_module, "serve", fake_serve)
    result = CliRunner().invoke(cli, ["emulate", "--duration", "0.1", "--driver-option",
                                      "ground='soft'", "--driver-option", "seed=7"])
    assert result.exit_code == 0, result.output
    assert seen == {"ground": "soft", "seed": 7}
    master, _, slave_fd = open_pty()
    try:
        board = BoardEmulator(load_config(), master, sim_options=seen)
        assert (board.sim.ground_name, board.sim.seed) == ("soft", 7)
        board._new_rig()  # the next session's rig
        assert (board.sim.ground_name, board.sim.seed) == ("soft", 7)
        board.sim.close()
    finally:
        master.close()
        os.close(slave_fd)


def test_a_driver_option_the_sim_does_not_take_is_one_line():
    result = CliRunner().invoke(cli, ["emulate", "--duration", "0.1", "--driver-option",
                                      "port=/dev/ttyX"])
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert result.exit_code == 2 and errors == [
        "Error: --driver-option: driver 'sim' takes no option 'port'; its options: seed, "
        "ground, belt_speed_m_s, drop_height_m"]
