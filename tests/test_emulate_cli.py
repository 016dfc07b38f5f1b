"""``hopper-rt emulate`` and :func:`drivers.serial.serve.serve`: a free-running board a host
in another thread or process drives through the port link; the report it leaves."""

from __future__ import annotations

import multiprocessing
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


def _drive(link, seconds: float, out: dict) -> None:
    """A host: wait for the link, HELLO, then answer every SAMPLE with a COMMAND, for
    ``seconds`` from the first SAMPLE (the board's clock starts at the first COMMAND)."""
    deadline = time.monotonic() + 5.0
    while not link.exists():
        if time.monotonic() > deadline:
            return
        time.sleep(0.002)
    port = serial.serial_for_url(str(link), timeout=0)
    decoder = FrameDecoder(BOARD_TO_HOST)
    seq = 0

    def send(msg):
        nonlocal seq
        port.write(msg.encode(seq))
        seq += 1

    try:
        send(Hello())
        send(Command(0, 0, 0))  # the first COMMAND starts the board's stream
        end = time.monotonic() + 5.0
        samples = []
        while time.monotonic() < end:
            for frame in decoder.feed(port.read(port.in_waiting or 1)):
                if frame.type == MsgType.SAMPLE:
                    if not samples:
                        end = time.monotonic() + seconds
                    samples.append(Sample.unpack(frame.payload))
                    send(Command(1000, -1000, 1))
            time.sleep(0.0002)
        send(Command(0, 0, 0))
        out["samples"] = samples
        out["lost"] = decoder.counters.lost
    finally:
        port.close()


def test_emulate_free_runs_and_writes_the_report(tmp_path):
    link, path = tmp_path / "board", tmp_path / "report.json"
    link.symlink_to(tmp_path / "gone")  # a stale link from an earlier run: replaced
    got: dict = {}
    host = threading.Thread(target=_drive, args=(link, 0.25, got), daemon=True)
    host.start()
    result = CliRunner().invoke(cli, ["emulate", "--duration", "0.5", "--report", str(path),
                                      "--port-link", str(link), "--fault", "drop@0.05x2"])
    host.join(2.0)
    assert result.exit_code == 0, result.output
    assert f"({link}), free running at 1000 Hz" in result.output
    assert not link.exists() and not link.is_symlink()  # removed at the end
    report = orjson.loads(path.read_bytes())
    assert set(report) >= REPORT_KEYS
    # Free running: the board streamed by the wall clock whatever the host did.
    samples = got["samples"]
    assert len(samples) > 50 and report["samples_sent"] >= len(samples)
    assert report["board_time_s"] > 0.2 and report["commands"]["received"] > 50
    assert report["commands"]["max_abs_hip_code"] == 1000
    (fault,) = report["faults"]
    # From the first SAMPLE due at 50 ms on: later by the ticks the board missed (sent as
    # one OVERRUN sample) if this process was descheduled right then.
    assert fault["frames_affected"] == 2
    assert 0.05 - 1e-9 <= fault["start_board_s"] <= 0.05 + 0.001 * (1 + report["missed_ticks"])
    assert got["lost"] >= 2
    assert not report["lockstep"]


def _serve_in_child(cfg, link, path, stop):
    serve(cfg, port_link=link, faults=[parse_fault("disconnect@0.05")], lockstep=False,
          duration_s=None, report_path=path, stop=stop)


@pytest.mark.parametrize("how", ["event", "sigterm"])
def test_serve_in_a_forked_process(tmp_path, how):
    """serve() as a multiprocessing.Process target: the host drives it through the link,
    the cable is pulled at 50 ms, the board's watchdog disarms it; stopped by an event or
    SIGTERM, it leaves its report."""
    ctx = multiprocessing.get_context("fork")
    link, path = tmp_path / "board", tmp_path / "report.json"
    stop = ctx.Event()
    proc = ctx.Process(target=_serve_in_child, args=(load_config(), link, path, stop))
    proc.start()
    try:
        got: dict = {}
        _drive(link, 0.15, got)
    finally:
        if how == "event":
            stop.set()
        else:
            proc.terminate()
        proc.join(5.0)
    assert proc.exitcode == 0
    report = orjson.loads(path.read_bytes())
    assert not link.is_symlink()
    # Silent from 50 ms of board time on; before that one SAMPLE a tick, but for ticks the
    # board missed when this loaded machine descheduled it (sent as one OVERRUN sample).
    sent = got["samples"]
    assert len(sent) <= 49 and len(sent) + report["missed_ticks"] >= 40
    assert all(s.board_time_us < 50_000 for s in sent)
    # It acts on the first frame due from 50 ms on: later by the ticks the board missed
    # (sent as one OVERRUN sample) if this process was descheduled right then.
    fault = report["faults"][0]
    assert fault["when_s"] == 0.05
    assert 0.05 - 1e-9 <= fault["start_board_s"] <= 0.05 + 0.001 * (1 + report["missed_ticks"])
    assert report["watchdog_tripped"]
    assert [d["cause"] for d in report["disarms"]] == ["watchdog"]
    assert report["board_time_s"] > 0.1  # the sim kept running with the cable out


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
