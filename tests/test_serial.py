"""The serial backend against the board emulator over a pseudo-terminal pair.

Transport: ``os.openpty()``; the host (``SerialBackend``) opens the slave by its device
name through ``serial.serial_for_url`` exactly as it would a real UART (pyserial puts it in
raw mode), the emulator uses the master fd (``PtyMaster``). Real tty, real byte stream, no
sockets or servers.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import time
import types

import pytest

serial = pytest.importorskip("serial")

from scripted import run_against_emulator  # noqa: E402

from drivers.base import ValveCommand  # noqa: E402
from drivers.errors import DriverError  # noqa: E402
from drivers.serial.backend import SerialBackend  # noqa: E402
from drivers.serial.emulator import BoardEmulator, open_pty  # noqa: E402
from drivers.serial.protocol import (  # noqa: E402
    BOARD_TO_HOST,
    PROTOCOL_VERSION,
    Command,
    FaultReset,
    FrameDecoder,
    Hello,
    HelloAck,
    MsgType,
    Sample,
    Status,
)
from hopper_rt.config import load_config  # noqa: E402
from hopper_rt.config.schema import DacScaling  # noqa: E402

CONFIG = load_config()


@pytest.fixture
def pty():
    master, name, slave_fd = open_pty()
    yield master, name
    master.close()
    os.close(slave_fd)


#: Longest wait for what must come (a failing test's guard, never a verdict), s: the
#: board runs in a thread of this process, which a busy machine may pause for a while.
GUARD_S = 5.0


def _backend(name: str, timeout_s: float = GUARD_S) -> SerialBackend:
    """A host against a lockstep board (no real clock: no stale-age check)."""
    return SerialBackend(CONFIG, port=name, link_timeout_s=timeout_s,
                         handshake_timeout_s=timeout_s, stale_age_s=0.0)


def _wait_until(cond, timeout=GUARD_S):
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True


def test_handshake_ticks_and_close(pty):
    master, name = pty
    board = BoardEmulator(CONFIG, master)
    board.sim.set_noise(0.0)
    backend = _backend(name)
    with board.run_in_thread():
        with backend:
            assert backend.board is not None
            assert backend.board.protocol_version == PROTOCOL_VERSION
            assert backend.board.sample_period_us == 1000
            assert (backend.board.dac_full_scale_mv, backend.board.dac_bits) == (10_000, 16)
            times, seqs = [], []
            for i in range(200):
                raw = backend.read()
                # Lockstep: the board's sim holds the sampled state until our COMMAND.
                truth = board.sim.truth()
                assert (raw.hip_counts, raw.knee_counts) == backend.scaling.encoder_counts(
                    truth.hip_rad, truth.knee_rad)
                assert raw.board_time_us == round(truth.t_s * 1e6)
                times.append(raw.board_time_us)
                seqs.append(raw.seq)
                assert bool(raw.status & Status.ARMED) == (i > 0)
                backend.write(ValveCommand(0.5 if i % 2 else -0.5, 0.2, armed=True))
            assert [b - a for a, b in itertools.pairwise(times)] == [1000] * 199
            assert all(b > a for a, b in itertools.pairwise(seqs))
            raw = backend.read()
            assert raw.status & Status.ARMED
            assert board.command.armed
            assert board.command.knee_v == pytest.approx(0.2, abs=1e-3)
            stats = backend.link_stats
            assert stats["bad_crc"] == 0 and stats["lost"] == 0 and stats["seq_gaps"] == 0
            assert stats["samples"] == 201
        # close() sent the safe command; wait for the board to apply it.
        assert _wait_until(lambda: not board.command.armed)
    assert board.command == ValveCommand.safe()
    assert board.sim.last_command == ValveCommand.safe()
    assert not board.latched


def test_version_mismatch_is_one_line(pty):
    master, name = pty
    board = BoardEmulator(CONFIG, master, protocol_version=PROTOCOL_VERSION + 1)
    backend = _backend(name)
    with board.run_in_thread(), pytest.raises(DriverError) as info, backend:
        pass
    msg = str(info.value)
    assert "\n" not in msg and "version" in msg and f"v{PROTOCOL_VERSION + 1}" in msg


def test_no_board_answers(pty):
    _master, name = pty  # nobody runs the emulator
    with pytest.raises(DriverError, match="no HELLO_ACK") as info:
        SerialBackend(CONFIG, port=name, handshake_timeout_s=0.02, hello_attempts=2).configure()
    assert "\n" not in str(info.value)


def test_link_loss_raises(pty):
    master, name = pty
    board = BoardEmulator(CONFIG, master)
    backend = _backend(name)
    with board.run_in_thread():
        backend.configure()
        backend.activate()
        backend.read()
        backend.write(ValveCommand.safe())
        backend.read()
    # The emulator has stopped: the next SAMPLE never comes (no need to wait long).
    backend.link = dataclasses.replace(backend.link, link_timeout_s=0.05)
    backend.write(ValveCommand.safe())
    with pytest.raises(DriverError, match="link lost"):
        backend.read()
    backend.close()


def _host(name, board):
    """A raw host: ``send(msg)`` writes a frame and has the board handle it once it is
    there; ``frames()`` reads until every byte the board wrote has come through the pty
    (never for a settle time, which a busy machine's late pty delivery outlasts)."""
    port = serial.serial_for_url(name, timeout=0)
    decoder = FrameDecoder(BOARD_TO_HOST)
    seq = iter(range(1 << 16))
    count = {"written": 0, "received": 0}
    write = board.port.write

    def counted(data):
        n = write(data)
        count["written"] += n
        return n

    board.port.write = counted

    def send(msg):
        data = msg.encode(next(seq))
        port.write(data)
        port.flush()
        assert _wait_until(lambda: board.port.in_waiting >= len(data))
        board.step(clock=False)

    def frames():
        out = []
        guard = time.monotonic() + GUARD_S
        while count["received"] < count["written"] and time.monotonic() < guard:
            data = port.read(port.in_waiting or 1)
            count["received"] += len(data)
            out += decoder.feed(data)
        return out

    return port, send, frames


def test_watchdog_in_board_time(pty):
    """Free running, ticked by hand: without COMMANDs the watchdog trips in board time."""
    master, name = pty
    board = BoardEmulator(CONFIG, master, lockstep=False)
    port, send, frames = _host(name, board)
    try:
        send(Hello())
        (ack,) = frames()
        assert ack.type == MsgType.HELLO_ACK
        assert HelloAck.unpack(ack.payload).protocol_version == PROTOCOL_VERSION
        send(Command(1000, -1000, 1))
        assert board.command.armed
        samples = [board.tick() for _ in range(25)]  # 25 ms of board time, no COMMAND
        armed = [bool(s.status & Status.ARMED) for s in samples]
        tripped = [bool(s.status & Status.WATCHDOG_TRIPPED) for s in samples]
        assert armed[:19] == [True] * 19 and not any(armed[21:])
        assert not any(tripped[:19]) and all(tripped[21:])
        assert all(s.status & Status.CMD_STALE for s in samples[1:])
        assert board.sim.last_command == ValveCommand.safe()
        # Latched: commands resume, arming is refused until FAULT_RESET.
        send(Command(1000, -1000, 1))
        s = board.tick()
        assert s.status & Status.WATCHDOG_TRIPPED and not s.status & Status.ARMED
        send(FaultReset())
        send(Command(1000, -1000, 1))
        s = board.tick()
        assert s.status & Status.ARMED and not s.status & Status.WATCHDOG_TRIPPED
        got = [f for f in frames() if f.type == MsgType.SAMPLE]
        assert got and Sample.unpack(got[-1].payload).status & Status.ARMED
    finally:
        port.close()


@pytest.mark.parametrize("clock", ["lockstep", pytest.param("realtime",
                                                             marks=pytest.mark.realtime)])
def test_run_driver_serial_hops_against_the_emulator(tmp_path, clock):
    """End to end: `run --driver serial` against the board emulator on a pseudo-terminal,
    lockstep (--fast) and in real time: the controller hops the emulated rig and the log
    is complete."""
    from hopper_rt.mcaplog import log_info

    # The emulator shares this process (and its GIL) with the host, which a busy machine
    # turns into overrun bursts: this test is of the serial path, not of the scheduler.
    relaxed = tmp_path / "relaxed.toml"
    relaxed.write_text("[loop]\noverrun_burst = 1000\nmax_lateness_s = 1.0\n")
    summary = run_against_emulator(load_config(relaxed), tmp_path / "serial.mcap",
                                   fast=clock == "lockstep")
    assert summary.exit_code == 0, summary.fault
    assert summary.hops == 8
    info = log_info(tmp_path / "serial.mcap")
    assert info.complete and info.hops >= 9 and "/sim/truth" not in info.topics


def test_a_spy_url_wraps_the_port_and_logs_the_traffic(pty, capfd):
    """URL-selected transports: ``spy://DEVICE`` runs the same session through pyserial's
    spy wrapper, which writes a hex dump of both directions to stderr. (Its ``?file=``
    option opens the file once per URL parse, so the dumps overwrite each other.)"""
    master, name = pty
    board = BoardEmulator(CONFIG, master)
    backend = SerialBackend(CONFIG, port=f"spy://{name}", link_timeout_s=GUARD_S,
                            handshake_timeout_s=GUARD_S, stale_age_s=0.0)
    with board.run_in_thread(), backend:
        for _ in range(5):
            raw = backend.read()
            backend.write(ValveCommand.safe())
    assert raw.board_time_us == 5000 and backend.link_stats["samples"] == 5
    dump = capfd.readouterr().err
    # The HELLO frame on the wire (protocol.md, worked example), and SAMPLEs coming back.
    assert "TX   0000  03 02 01 01 04 02 79 03  00" in dump
    assert dump.count("RX ") >= 5


# --- The DAC scale is the board's (issue 12, case 3) -------------------------------------


def _backend_for(cfg, name: str) -> SerialBackend:
    return SerialBackend(cfg, port=name, link_timeout_s=GUARD_S, handshake_timeout_s=GUARD_S,
                         stale_age_s=0.0)


def _config_with_dac(tmp_path, range_v: float, bits: int = 16, more: str = ""):
    path = tmp_path / "dac.toml"
    path.write_text(f"[rig.scaling.dac]\nrange_v = {range_v}\nbits = {bits}\n{more}")
    return path


@pytest.mark.parametrize(("host", "board_dac", "ratio"), [
    ((1.0, 16), DacScaling(10.0, 16), "10x"),  # the case: the valves get 10 V
    ((10.0, 16), DacScaling(10.0, 12), "16x"),  # a 12-bit board takes 16-bit codes
])
def test_a_board_with_another_dac_scale_is_refused(pty, tmp_path, host, board_dac, ratio):
    """Before, the host assumed ±10 V in 16 bits whatever the board: with range_v = 1 V
    the clamp allowed ±1 V while the code sent was full scale (10 V at the valve)."""
    master, name = pty
    cfg = load_config(_config_with_dac(tmp_path, *host))
    board = BoardEmulator(cfg, master, dac=board_dac)
    backend = _backend_for(cfg, name)
    with board.run_in_thread(), pytest.raises(DriverError) as info, backend:
        pass
    msg = str(info.value)
    assert "\n" not in msg
    assert f"±{board_dac.range_v:g} V in {board_dac.bits} bits" in msg
    assert f"rig.scaling.dac says ±{host[0]:g} V in {host[1]} bits" in msg
    assert f"{ratio} as large" in msg
    assert board.commands_received == 0 and not board.command.armed


def test_the_board_turns_codes_into_volts_by_its_own_scale(pty, tmp_path):
    """A ±5 V board and a host configured for it: what the host commands, in volts, is
    what the board outputs and the rig behind it sees."""
    master, name = pty
    cfg = load_config(_config_with_dac(tmp_path, 5.0))
    board = BoardEmulator(load_config(), master, dac=DacScaling(5.0, 16))  # its own side
    backend = _backend_for(cfg, name)
    with board.run_in_thread(), backend:
        assert backend.board.dac_range_v == 5.0
        backend.read()
        backend.write(ValveCommand(2.5, -1.25, armed=True))
        backend.read()
        assert board.command.hip_v == pytest.approx(2.5, abs=2e-4)
        assert board.command.knee_v == pytest.approx(-1.25, abs=2e-4)
        assert board.sim.last_command.hip_v == pytest.approx(2.5, abs=2e-4)
        backend.write(ValveCommand.safe())


def test_run_refuses_a_board_with_another_dac_scale_in_one_line(pty, tmp_path):
    """`hopper-rt run --driver serial` against a ±10 V board with range_v = 1 V: exit 1,
    one line naming both scales, and the board never armed."""
    from click.testing import CliRunner

    from hopper_rt.cli import cli

    master, name = pty
    board = BoardEmulator(CONFIG, master)
    # The board shares this process: patient with its HELLO_ACK on a busy machine.
    cfg = _config_with_dac(tmp_path, 1.0, more=f"[serial]\nhandshake_timeout_s = {GUARD_S}\n")
    args = ["run", "--driver", "serial", "--port", name, "--hops", "2",
            "--config", str(cfg), "--log", str(tmp_path / "r.mcap")]
    with board.run_in_thread():
        result = CliRunner().invoke(cli, args)
    assert result.exit_code != 0
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if "rig.scaling.dac" in line]
    assert len(lines) == 1 and "±10 V in 16 bits" in lines[0], result.output
    assert board.commands_received == 0 and not board.disarms


# --- Writes: a write that went through is never a fault ---------------------------------


def _jumping_clock():
    """A clock that moves 1 s on at every reading (this process descheduled between any
    two lines, as a busy machine may), behind the real one: the times it stamps are
    still in the past of every later arrival."""
    ticks = itertools.count(time.monotonic() - 1000.0, 1.0)
    return lambda: next(ticks)


def test_a_write_that_went_through_is_not_a_write_timeout(pty, monkeypatch):
    """Before, pyserial timed the whole write, and a COMMAND that had gone out was a
    "write timeout" when this process was descheduled in it (a busy machine). Nor is a
    write that the board's full buffer held back, then took, however late this process
    saw the room."""
    import drivers.serial.backend as backend_module

    master, name = pty
    board = BoardEmulator(CONFIG, master)
    backend = _backend(name)
    with board.run_in_thread(), backend:
        backend.read()
        with monkeypatch.context() as m:
            m.setattr(serial.serialutil.Timeout, "TIME", staticmethod(_jumping_clock()))
            backend.write(ValveCommand(0.5, 0.2, armed=True))
        assert backend.read().status & Status.ARMED
        full = [True]

        def write(fd, data):
            if full.pop() if full else False:
                raise BlockingIOError
            return os.write(fd, data)

        with monkeypatch.context() as m:
            m.setattr(backend_module, "os", types.SimpleNamespace(write=write))
            m.setattr(backend_module, "time", types.SimpleNamespace(
                monotonic=_jumping_clock()))
            backend.write(ValveCommand(0.5, 0.2, armed=True))
        assert not full and backend.read().status & Status.ARMED
        assert board.commands_received == 3


def test_a_board_that_takes_nothing_is_a_write_timeout(pty, monkeypatch):
    import drivers.serial.backend as backend_module

    master, name = pty
    board = BoardEmulator(CONFIG, master)
    backend = _backend(name)
    with board.run_in_thread(), backend:
        backend.read()
        backend.link = dataclasses.replace(backend.link, link_timeout_s=0.05)

        def full(fd, data):  # the board's input buffer, for good
            raise BlockingIOError

        with monkeypatch.context() as m:
            m.setattr(backend_module, "os", types.SimpleNamespace(write=full))
            with pytest.raises(DriverError,
                               match=r"has taken nothing for 50 ms \(write timeout\)"):
                backend.write(ValveCommand.safe())


def test_low_latency_on_a_pseudo_terminal_is_not_supported_not_an_error(pty):
    """Issue 25, case 18: every emulator run's summary said "low latency: refused: [Errno
    25] Inappropriate ioctl for device"."""
    import serial

    from drivers.serial.board_checks import ask_low_latency as _ask_low_latency

    _, name = pty
    port = serial.Serial(name, timeout=0)
    try:
        assert _ask_low_latency(port, True) == "not supported by this port"
        assert _ask_low_latency(port, False) == "not asked"
    finally:
        port.close()
