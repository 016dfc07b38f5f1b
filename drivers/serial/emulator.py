"""A software I/O board: the board side of ``docs/protocol.md`` over a serial port, backed
by the simulated rig (:class:`~drivers.sim.backend.SimBackend`).

The port is anything with ``read(n)``, ``write(data)`` and ``in_waiting`` (a pyserial
port, or :class:`PtyMaster`, the master end of a pseudo-terminal from :func:`open_pty`).

Two clocks:

- ``lockstep=True`` (default): board time is sim time and advances only with the host's
  COMMANDs: each valid COMMAND is applied, the sim advances one tick with it and one
  SAMPLE is sent. Nothing is sent before the first COMMAND.
- ``lockstep=False`` (free running): :meth:`BoardEmulator.step` advances one tick per
  sample period of wall-clock time with the command last applied, whatever the host
  does; :meth:`BoardEmulator.tick` advances one tick by hand (deterministic tests).

The board watchdog runs in board time: no valid COMMAND for ``watchdog_timeout_us`` after
the first one of the session -> valves nulled and disarmed, ``WATCHDOG_TRIPPED`` latched
until FAULT_RESET.
"""

from __future__ import annotations

import fcntl
import os
import termios
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

from drivers.base import ValveCommand
from drivers.serial.protocol import (
    HOST_TO_BOARD,
    LATCHED,
    PROTOCOL_VERSION,
    Command,
    Configure,
    Error,
    ErrorCode,
    FrameDecoder,
    Hello,
    HelloAck,
    MsgType,
    Sample,
    Status,
)
from drivers.sim.backend import SimBackend
from hopper_rt.config.schema import Config

__all__ = ["BoardEmulator", "PtyMaster", "open_pty"]

_WATCHDOG_RANGE = (2000, 1_000_000)
_PERIOD_RANGE = (250, 100_000)


class PtyMaster:
    """The master end of a pseudo-terminal as a minimal port (read/write/in_waiting)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        os.set_blocking(fd, False)

    @property
    def in_waiting(self) -> int:
        buf = fcntl.ioctl(self.fd, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, "little")

    def read(self, n: int = 1) -> bytes:
        try:
            return os.read(self.fd, n)
        except (BlockingIOError, OSError):
            return b""

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            try:
                sent = os.write(self.fd, view)
            except BlockingIOError:
                time.sleep(0.0001)
                continue
            view = view[sent:]
        return len(data)

    def close(self) -> None:
        os.close(self.fd)


def open_pty() -> tuple[PtyMaster, str, int]:
    """A pseudo-terminal pair: (master port, slave device name, slave fd).

    Open the slave by name with pyserial (``serial.serial_for_url(name)``), which puts it
    in raw mode; keep ``slave_fd`` open while the pair is used, close it afterwards.
    """
    master, slave = os.openpty()
    return PtyMaster(master), os.ttyname(slave), slave


class BoardEmulator:
    """The board side of the protocol over ``port``, backed by a :class:`SimBackend`.

    Parameters
    ----------
    config : Config
        The resolved configuration (for the sim).
    port
        The board's end of the link (read/write/in_waiting).
    lockstep : bool
        True: one tick and one SAMPLE per valid COMMAND. False: free running.
    protocol_version : int
        The version this board speaks (set it to something else to test a mismatch).
    """

    def __init__(self, config: Config, port, *, lockstep: bool = True,
                 protocol_version: int = PROTOCOL_VERSION, board_id: int = 0xB0A2D001,
                 firmware_version: int = 0x0100, sim: SimBackend | None = None) -> None:
        self.port = port
        self.lockstep = lockstep
        self.protocol_version = protocol_version
        self.board_id = board_id
        self.firmware_version = firmware_version
        self.sim = SimBackend(config) if sim is None else sim
        self.sim.configure()
        self.sim.activate()
        self.scaling = self.sim.scaling
        self.decoder = FrameDecoder(HOST_TO_BOARD, version=protocol_version)
        self.session = False
        self.seq = 0
        self.latched = 0
        self.command = ValveCommand.safe()  # the command in effect (after the rules)
        self.cmd_seq_echo = 0
        self.last_cmd_time_us: int | None = None
        self.samples_sent = 0
        self.errors_sent: list[int] = []
        self._cmd_since_sample = False
        self._dropped_seen = 0
        self._next_tick: float | None = None
        self._last_refusal_us: int | None = None
        self._restore_defaults()

    # state ------------------------------------------------------------------------------
    def _restore_defaults(self) -> None:
        self.watchdog_timeout_us = Configure().watchdog_timeout_us
        self.sample_period_us = round(1e6 / self.sim.config.loop.rate_hz)

    @property
    def board_time_us(self) -> int:
        return round(self.sim.data.time * 1e6)

    @property
    def status(self) -> int:
        """The status bits of the next SAMPLE."""
        s = self.latched
        if self.command.armed:
            s |= Status.ARMED
        if not self._cmd_since_sample:
            s |= Status.CMD_STALE
        if self.decoder.counters.dropped != self._dropped_seen:
            s |= Status.RX_ERROR
        return int(s)

    # sending ----------------------------------------------------------------------------
    def _send(self, msg) -> None:
        self.port.write(msg.encode(self.seq))
        self.seq = (self.seq + 1) & 0xFFFF

    def _error(self, code: ErrorCode, text: str = "") -> None:
        self.errors_sent.append(int(code))
        self._send(Error(int(code), text[:48]))

    def _hello_ack(self) -> None:
        self._send(HelloAck(self.protocol_version, self.board_id, self.firmware_version,
                            self.sample_period_us))

    # receiving --------------------------------------------------------------------------
    def step(self, *, clock: bool = True) -> int:
        """Handle the frames waiting on the port and, free running with ``clock``, the
        ticks due by the wall clock (``clock=False``: tick by hand with :meth:`tick`).

        Returns the number of valid frames handled.
        """
        n = self.port.in_waiting
        frames = self.decoder.feed(self.port.read(n)) if n else []
        for frame in frames:
            self._handle(frame)
        if clock and not self.lockstep and self.session and self._next_tick is not None:
            now = time.monotonic()
            while now >= self._next_tick:
                self.tick()
                self._next_tick += self.sample_period_us * 1e-6
        return len(frames)

    def _handle(self, frame) -> None:
        msg = frame.message()
        if frame.type == MsgType.HELLO:
            self._on_hello(msg)
        elif not self.session:
            self._error(ErrorCode.NOT_READY, "send HELLO first")
        elif frame.type == MsgType.COMMAND:
            self._on_command(frame.seq, msg)
        elif frame.type == MsgType.CONFIGURE:
            self._on_configure(msg)
        elif frame.type == MsgType.FAULT_RESET:
            self.latched = 0  # the emulated sensors never fault

    def _on_hello(self, msg: Hello) -> None:
        self._apply(ValveCommand.safe())
        self.seq = 0
        self.cmd_seq_echo = 0
        self.last_cmd_time_us = None
        self._restore_defaults()
        self._hello_ack()
        if msg.protocol_version != self.protocol_version:
            self.session = False
            self._error(ErrorCode.VERSION_MISMATCH,
                        f"board speaks v{self.protocol_version}, not v{msg.protocol_version}")
            return
        self.session = True
        self._next_tick = time.monotonic() + self.sample_period_us * 1e-6

    def _on_configure(self, msg: Configure) -> None:
        if self.command.armed:
            self._error(ErrorCode.NOT_ALLOWED, "CONFIGURE while armed")
            return
        wd, period = msg.watchdog_timeout_us, msg.sample_period_us
        if not (_WATCHDOG_RANGE[0] <= wd <= _WATCHDOG_RANGE[1]
                and _PERIOD_RANGE[0] <= period <= _PERIOD_RANGE[1]):
            self._error(ErrorCode.BAD_VALUE, f"CONFIGURE out of range: {wd} us, {period} us")
            return
        self.watchdog_timeout_us = wd
        self.sample_period_us = period
        self._hello_ack()

    def _on_command(self, seq: int, msg: Command) -> None:
        self.cmd_seq_echo = seq
        self.last_cmd_time_us = self.board_time_us
        self._cmd_since_sample = True
        wanted = msg.to_valve(self.scaling) if msg.arm else ValveCommand.safe()
        if wanted.armed and self.latched & LATCHED:
            now = self.board_time_us
            if self._last_refusal_us is None or now - self._last_refusal_us >= 100_000:
                self._last_refusal_us = now
                self._error(ErrorCode.ARM_REFUSED, "latched fault: send FAULT_RESET")
            wanted = ValveCommand.safe()
        self._apply(wanted)
        if self.lockstep:
            self.tick()

    def _apply(self, command: ValveCommand) -> None:
        self.command = command

    # one sample period ------------------------------------------------------------------
    def tick(self) -> Sample:
        """Advance the sim one tick with the command in effect, run the watchdog, send
        the SAMPLE (and return it)."""
        if (self.last_cmd_time_us is not None
                and self.board_time_us - self.last_cmd_time_us >= self.watchdog_timeout_us):
            self.latched |= Status.WATCHDOG_TRIPPED
            self._apply(ValveCommand.safe())
        self.sim.write(self.command)
        now = self.board_time_us
        raw = self.sim.read()
        sample = Sample(now & 0xFFFFFFFF, self.cmd_seq_echo, raw.hip_counts, raw.knee_counts,
                        raw.stringpot_counts, raw.accel_counts, self.status)
        self._cmd_since_sample = False
        self._dropped_seen = self.decoder.counters.dropped
        self._send(sample)
        self.samples_sent += 1
        return sample

    # threads ----------------------------------------------------------------------------
    @contextmanager
    def run_in_thread(self, poll_s: float = 0.0001) -> Iterator[BoardEmulator]:
        """Run :meth:`step` in a daemon thread for the ``with`` block."""
        stop = threading.Event()
        errors: list[BaseException] = []

        def loop() -> None:
            try:
                while not stop.is_set():
                    if not self.step():
                        time.sleep(poll_s)
            except BaseException as err:  # reported when the block ends
                errors.append(err)

        thread = threading.Thread(target=loop, name="board-emulator", daemon=True)
        thread.start()
        try:
            yield self
        finally:
            stop.set()
            thread.join(timeout=2.0)
        if errors:
            raise errors[0]
