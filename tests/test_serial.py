"""The serial backend against the board emulator over a pseudo-terminal pair.

Transport: ``os.openpty()``; the host (``SerialBackend``) opens the slave by its device
name through ``serial.serial_for_url`` exactly as it would a real UART (pyserial puts it in
raw mode), the emulator uses the master fd (``PtyMaster``). Real tty, real byte stream, no
sockets or servers.
"""

from __future__ import annotations

import itertools
import os
import time

import pytest

serial = pytest.importorskip("serial")

from drivers.base import ValveCommand  # noqa: E402
from drivers.errors import DriverError  # noqa: E402
from drivers.serial.backend import SerialBackend  # noqa: E402
from drivers.serial.emulator import BoardEmulator, open_pty  # noqa: E402
from drivers.serial.protocol import (  # noqa: E402
    BOARD_TO_HOST,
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

CONFIG = load_config()


@pytest.fixture
def pty():
    master, name, slave_fd = open_pty()
    yield master, name
    master.close()
    os.close(slave_fd)


def _backend(name: str, timeout_s: float) -> SerialBackend:
    """A host against a lockstep board (no real clock: no stale-age check)."""
    return SerialBackend(CONFIG, port=name, link_timeout_s=timeout_s,
                         handshake_timeout_s=timeout_s, stale_age_s=0.0)


def _wait_until(cond, timeout=2.0):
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
    backend = _backend(name, 0.5)
    with board.run_in_thread():
        with backend:
            assert backend.board is not None
            assert backend.board.protocol_version == 1
            assert backend.board.sample_period_us == 1000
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
    board = BoardEmulator(CONFIG, master, protocol_version=2)
    backend = _backend(name, 0.3)
    with board.run_in_thread(), pytest.raises(DriverError) as info, backend:
        pass
    msg = str(info.value)
    assert "\n" not in msg and "version" in msg and "v2" in msg


def test_no_board_answers(pty):
    _master, name = pty  # nobody runs the emulator
    with pytest.raises(DriverError, match="no HELLO_ACK") as info:
        SerialBackend(CONFIG, port=name, handshake_timeout_s=0.02, hello_attempts=2).configure()
    assert "\n" not in str(info.value)


def test_link_loss_raises(pty):
    master, name = pty
    board = BoardEmulator(CONFIG, master)
    backend = _backend(name, 0.2)
    with board.run_in_thread():
        backend.configure()
        backend.activate()
        backend.read()
        backend.write(ValveCommand.safe())
        backend.read()
    # The emulator has stopped: the next SAMPLE never comes.
    backend.write(ValveCommand.safe())
    with pytest.raises(DriverError, match="link lost"):
        backend.read()
    backend.close()


def _host(name):
    port = serial.serial_for_url(name, timeout=0)
    decoder = FrameDecoder(BOARD_TO_HOST)
    seq = iter(range(1 << 16))

    def send(msg):
        port.write(msg.encode(next(seq)))
        port.flush()

    def frames():
        time.sleep(0.01)
        return decoder.feed(port.read(port.in_waiting or 1)) if port.in_waiting else []

    return port, send, frames


def test_watchdog_in_board_time(pty):
    """Free running, ticked by hand: without COMMANDs the watchdog trips in board time."""
    master, name = pty
    board = BoardEmulator(CONFIG, master, lockstep=False)
    port, send, frames = _host(name)
    try:
        send(Hello())
        time.sleep(0.01)
        board.step(clock=False)
        (ack,) = frames()
        assert ack.type == MsgType.HELLO_ACK
        assert HelloAck.unpack(ack.payload).protocol_version == 1
        send(Command(1000, -1000, 1))
        time.sleep(0.01)
        board.step(clock=False)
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
        time.sleep(0.01)
        board.step(clock=False)
        s = board.tick()
        assert s.status & Status.WATCHDOG_TRIPPED and not s.status & Status.ARMED
        send(FaultReset())
        send(Command(1000, -1000, 1))
        time.sleep(0.01)
        board.step(clock=False)
        s = board.tick()
        assert s.status & Status.ARMED and not s.status & Status.WATCHDOG_TRIPPED
        got = [f for f in frames() if f.type == MsgType.SAMPLE]
        assert got and Sample.unpack(got[-1].payload).status & Status.ARMED
    finally:
        port.close()


def test_run_driver_serial_hops_against_the_emulator(tmp_path):
    """End to end: `run --driver serial` (real time) against the board emulator on a
    pseudo-terminal: the controller hops the emulated rig and the log is complete."""
    from drivers.serial.emulator import BoardEmulator, open_pty
    from hopper_rt.config import load_config
    from hopper_rt.mcaplog import log_info
    from hopper_rt.run import RunOptions, execute

    cfg = load_config()
    master, name, slave_fd = open_pty()
    try:
        board = BoardEmulator(cfg, master)
        with board.run_in_thread():
            summary = execute(cfg, RunOptions(
                driver="serial", hops=8, demand="0.472", log_path=tmp_path / "serial.mcap",
                print_hops=False,
                # A generous link timeout: this shared VM stalls for up to ~0.2 s at times,
                # and a stall longer than the timeout is (rightly) a link-loss fault.
                driver_options={"port": name, "link_timeout_s": 0.5, "stale_age_s": 0.0}))
    finally:
        master.close()
        os.close(slave_fd)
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
    backend = SerialBackend(CONFIG, port=f"spy://{name}", link_timeout_s=0.5,
                            handshake_timeout_s=0.5, stale_age_s=0.0)
    with board.run_in_thread(), backend:
        for _ in range(5):
            raw = backend.read()
            backend.write(ValveCommand.safe())
    assert raw.board_time_us == 5000 and backend.link_stats["samples"] == 5
    dump = capfd.readouterr().err
    # The HELLO frame on the wire (protocol.md, worked example), and SAMPLEs coming back.
    assert "TX   0000  03 01 01 01 04 01 C8 DD  00" in dump
    assert dump.count("RX ") >= 5
