"""The ``serial`` backend: the I/O board over a serial link (``docs/protocol.md``).

``configure()`` opens the port (any pyserial URL: a device path, ``socket://``,
``loop://``), sends HELLO and checks the board's HELLO_ACK (protocol version), then sends
CONFIGURE (watchdog timeout, sample period) and checks the HELLO_ACK that answers it.
``activate()`` sends one null, disarmed COMMAND, so that a lockstep board (the emulator)
has a SAMPLE on the way for the first ``read()``.

Per tick, ``read()`` waits (at most ``timeout_s``) for the next SAMPLE; several waiting
SAMPLEs mean the host fell behind: the newest is returned and the older ones are counted
as ``stale``. Its ``seq`` is the board's u16 frame sequence extended to an increasing int.
``write()`` sends one COMMAND (DAC codes; disarmed -> codes 0, arm 0). No SAMPLE within
``timeout_s`` is a link loss: :class:`~drivers.errors.DriverError`.

Link counters: :attr:`SerialBackend.link_stats`.
"""

from __future__ import annotations

import time

import serial

from drivers.base import Backend, RawSample, ValveCommand
from drivers.errors import DriverError
from drivers.scaling import Scaling
from drivers.serial.protocol import (
    BOARD_TO_HOST,
    DEFAULT_WATCHDOG_TIMEOUT_US,
    PROTOCOL_VERSION,
    Command,
    Configure,
    Error,
    ErrorCode,
    Frame,
    FrameDecoder,
    Hello,
    HelloAck,
    MsgType,
    Sample,
    Status,
)
from hopper_rt.config.schema import Config

__all__ = ["SerialBackend"]

_POLL_S = 0.0001


class SerialBackend(Backend):
    """The I/O board over a serial port (see the module docstring).

    Parameters
    ----------
    config : Config
        The resolved configuration (``rig.scaling``, ``loop.rate_hz``).
    port : str
        pyserial URL of the port.
    baudrate : int
        Line rate (ignored by virtual ports).
    timeout_s : float
        Longest wait for an answer to HELLO/CONFIGURE and for each SAMPLE.
    hello_attempts : int
        HELLOs sent before giving up on the handshake.
    watchdog_timeout_us : int
        Board watchdog timeout sent in CONFIGURE.
    """

    name = "serial"

    def __init__(self, config: Config, *, port: str = "loop://", baudrate: int = 2_000_000,
                 timeout_s: float = 0.05, hello_attempts: int = 3,
                 watchdog_timeout_us: int = DEFAULT_WATCHDOG_TIMEOUT_US) -> None:
        super().__init__()
        self.config = config
        self.url = port
        self.baudrate = baudrate
        self.timeout_s = float(timeout_s)
        self.hello_attempts = max(1, int(hello_attempts))
        self.watchdog_timeout_us = int(watchdog_timeout_us)
        self.sample_period_us = round(1e6 / config.loop.rate_hz)
        self.scaling = Scaling(config.rig.scaling)
        self.board: HelloAck | None = None
        self.last_error: Error | None = None
        self._port = None
        self._decoder = FrameDecoder(BOARD_TO_HOST)
        self._pending: list[Frame] = []
        self._seq = 0
        self._last_sample_seq: int | None = None
        self._sample_seq = 0
        self._stats = {"samples": 0, "seq_gaps": 0, "stale": 0, "cmd_stale": 0,
                       "link_resets": 0, "errors": 0}

    # counters ---------------------------------------------------------------------------
    @property
    def link_stats(self) -> dict[str, int]:
        """Decoder counters (``bad_crc``, ``lost``, ...) plus ``samples``, ``seq_gaps``
        (SAMPLEs that followed lost frames), ``stale`` (SAMPLEs superseded before being
        read), ``cmd_stale`` (SAMPLEs flagged CMD_STALE by the board), ``link_resets``
        (board restarts: sequence went backwards or an unasked-for HELLO_ACK) and
        ``errors`` (ERROR frames received)."""
        stats = self._decoder.counters.as_dict()
        stats.update(self._stats)
        stats["link_resets"] += stats["seq_resets"]
        return stats

    # transport --------------------------------------------------------------------------
    def _send(self, msg) -> None:
        self._port.write(msg.encode(self._seq))
        self._seq = (self._seq + 1) & 0xFFFF

    def _poll(self) -> None:
        """Move the bytes waiting on the port into ``_pending`` frames."""
        n = self._port.in_waiting
        if n:
            lost = self._decoder.counters.lost
            for frame in self._decoder.feed(self._port.read(n)):
                if frame.type == MsgType.SAMPLE and self._decoder.counters.lost != lost:
                    self._stats["seq_gaps"] += 1
                    lost = self._decoder.counters.lost
                self._pending.append(frame)

    def _wait(self, types: set[int], what: str) -> Frame:
        """The first pending frame of ``types`` within ``timeout_s`` (ERRORs are noted,
        other frames dropped)."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            self._poll()
            while self._pending:
                frame = self._pending.pop(0)
                if frame.type in types:
                    return frame
                if frame.type == MsgType.ERROR:
                    self._note_error(frame)
            if time.monotonic() >= deadline:
                raise DriverError(f"serial: no {what} from the board on {self.url} "
                                  f"within {self.timeout_s * 1e3:g} ms")
            time.sleep(_POLL_S)

    def _note_error(self, frame: Frame) -> Error:
        err = Error.unpack(frame.payload)
        self.last_error = err
        self._stats["errors"] += 1
        return err

    # lifecycle --------------------------------------------------------------------------
    def _configure(self) -> None:
        self._port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0)
        self._port.reset_input_buffer()
        self._port.write(b"\x00")
        ack = None
        for _ in range(self.hello_attempts):
            self._seq = 0
            self._send(Hello(PROTOCOL_VERSION))
            try:
                frame = self._wait({MsgType.HELLO_ACK}, "HELLO_ACK")
            except DriverError:
                continue
            ack = HelloAck.unpack(frame.payload)
            break
        if ack is None:
            raise DriverError(
                f"serial: no HELLO_ACK from the board on {self.url} after "
                f"{self.hello_attempts} HELLO(s), {self.timeout_s * 1e3:g} ms each")
        if ack.protocol_version != PROTOCOL_VERSION:
            raise DriverError(
                f"serial: protocol version mismatch: the board on {self.url} speaks "
                f"v{ack.protocol_version}, this host v{PROTOCOL_VERSION}")
        self._send(Configure(self.watchdog_timeout_us, self.sample_period_us))
        frame = self._wait({MsgType.HELLO_ACK, MsgType.ERROR}, "answer to CONFIGURE")
        if frame.type == MsgType.ERROR:
            err = self._note_error(frame)
            raise DriverError(f"serial: the board refused CONFIGURE "
                              f"({_code_name(err.code)}: {err.text})")
        ack = HelloAck.unpack(frame.payload)
        if ack.sample_period_us != self.sample_period_us:
            raise DriverError(f"serial: the board runs at {ack.sample_period_us} us, "
                              f"not the configured {self.sample_period_us} us")
        self.board = ack
        self._last_sample_seq = None

    def _activate(self) -> None:
        self._write(ValveCommand.safe())

    def _read(self) -> RawSample:
        frame = self._wait({MsgType.SAMPLE, MsgType.HELLO_ACK}, "SAMPLE (link lost)")
        while frame.type == MsgType.HELLO_ACK:  # the board restarted its session
            self._stats["link_resets"] += 1
            self._last_sample_seq = None
            frame = self._wait({MsgType.SAMPLE, MsgType.HELLO_ACK}, "SAMPLE (link lost)")
        # Newer SAMPLEs already waiting supersede this one.
        newer = [f for f in self._pending if f.type == MsgType.SAMPLE]
        if newer:
            for f in [*newer[:-1], frame]:
                self._account(f)
            self._stats["stale"] += len(newer)
            frame = newer[-1]
            self._pending = [f for f in self._pending if f.type != MsgType.SAMPLE]
        seq = self._account(frame)
        sample = Sample.unpack(frame.payload)
        if sample.status & Status.CMD_STALE:
            self._stats["cmd_stale"] += 1
        self._stats["samples"] += 1
        return sample.to_raw(seq)

    def _account(self, frame: Frame) -> int:
        """Extend the SAMPLE's u16 sequence number; returns the extended value."""
        last = self._last_sample_seq
        if last is not None:
            step = (frame.seq - last) & 0xFFFF
            self._sample_seq += step if 0 < step < 0x8000 else 1
        self._last_sample_seq = frame.seq
        return self._sample_seq

    def _write(self, command: ValveCommand) -> None:
        armed = command.armed
        self._send(Command.from_valve(command, self.scaling) if armed else Command(0, 0, 0))

    def _close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.flush()
            finally:
                port.close()


def _code_name(code: int) -> str:
    try:
        return ErrorCode(code).name
    except ValueError:
        return f"code 0x{code:02x}"
