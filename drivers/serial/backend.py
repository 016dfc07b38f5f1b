"""The ``serial`` backend: the I/O board over a serial link (``docs/protocol.md``).

Settings and fault limits: the ``[serial]`` table (``configs/serial.toml``); keyword
arguments override any of its fields (tests, ``--port``).

``configure()`` opens the port (any pyserial URL: a device path, ``socket://``,
``loop://``, ``spy://``), asks a USB serial adapter for low latency where the OS allows,
sends HELLO and checks the board's HELLO_ACK (protocol version, and the board's DAC scale
against ``rig.scaling.dac``: a mismatch refuses to start), sends CONFIGURE (watchdog
timeout, sample period) and checks the HELLO_ACK that answers it, then FAULT_RESET (a
watchdog trip latched by an earlier session is not this run's fault). ``activate()``
sends nothing: the board's stream and watchdog start with the first COMMAND, which the
first ``read()`` sends (null, disarmed) when nothing is waiting; a board that streamed
anyway has all but its newest SAMPLE discarded.

Per tick, ``read()`` takes what is waiting on the port (one buffered read, split into
frames) and waits, at most ``link_timeout_s``, for the next SAMPLE; several waiting SAMPLEs
mean the host fell behind: the newest is returned and the older ones count as ``stale``.
Its ``seq`` is the board's u16 frame sequence extended to an increasing int. ``write()``
sends one COMMAND (DAC codes; disarmed -> codes 0, arm 0).

Faults (:class:`LinkFault`, a :class:`~drivers.errors.DriverError`; the loop nulls and
disarms in the same tick): no SAMPLE within ``link_timeout_s``, a burst of bad frames, a
stale sample, COMMANDs the board does not echo, a latched board fault, a board that
restarted its session (see :mod:`drivers.serial.health`). Against a lockstep board
(``lockstep=True``, a ``--fast`` run's) the board's clock is this host's pace: no stale
rule, and the bad-frame window runs on board time.

``close()`` repeats the null, disarmed COMMAND until a SAMPLE shows the board disarmed (at
most the board's watchdog timeout: after a link fault the first one may be lost):
:attr:`SerialBackend.disarm_confirmed`.

Link counters: :attr:`SerialBackend.link_stats`; the ``/loop/link`` record:
:meth:`SerialBackend.link_record`; round trips: :attr:`SerialBackend.rtt`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import select
import time

import serial

from drivers.base import Backend, RawSample, ValveCommand
from drivers.capabilities import LinkHealth
from drivers.errors import DriverError
from drivers.scaling import Scaling
from drivers.serial.board_checks import (
    armed_mismatch,
    ask_low_latency,
    check_dac,
    code_name,
    disarmed_echo,
    emulator_timing,
    fileno,
    finite,
)
from drivers.serial.health import BoardClock, DamageCounter, LinkMonitor, LinkRecord
from drivers.serial.protocol import (
    BOARD_TO_HOST,
    PROTOCOL_VERSION,
    BoardKind,
    Command,
    Configure,
    ErrorMessage,
    FaultReset,
    Frame,
    FrameDecoder,
    Hello,
    HelloAck,
    MsgType,
    Sample,
    Status,
)
from hopper_rt.config.schema import Config

__all__ = ["LinkFault", "SerialBackend"]

_POLL_S = 0.00005


class LinkFault(DriverError):
    """The serial link failed one of its health rules: a fault, valves to null."""


class SerialBackend(Backend):
    """The I/O board over a serial port (see the module docstring).

    Parameters
    ----------
    config : Config
        The resolved configuration (``serial``, ``rig.scaling``, ``loop.rate_hz``).
    lockstep : bool
        The board ticks once per COMMAND of ours (an emulator's ``--lockstep``, for a
        lockstep run): its clock is this host's pace, not a wall clock, so no SAMPLE is
        stale and the bad-frame window runs on board time; only the link timeout stays
        on the wall clock (a board gone silent is seen by nothing else).
    **overrides
        Fields of :class:`~hopper_rt.config.schema.SerialConfig` to replace (``port``,
        ``link_timeout_s``, ...).
    """

    name = "serial"
    provides = (LinkHealth,)
    topics = ("/loop/link",)

    @classmethod
    def lockstep_options(cls) -> dict:
        return {"lockstep": True}  # only against a board that ticks per COMMAND

    def __init__(self, config: Config, *, lockstep: bool = False, **overrides) -> None:
        super().__init__()
        self.lockstep = lockstep
        if lockstep:  # the age of a SAMPLE from a board with no clock of its own
            overrides["stale_age_s"] = 0.0
        try:
            link = dataclasses.replace(config.serial, **overrides)
        except TypeError as err:
            raise DriverError(f"serial: unknown option: {err}") from None
        self.config, self.link = config, link
        self._overrides = dict(overrides)  # the caller's: they win over a profile too
        #: One line when the link timing was changed for an emulator (else None).
        self.timing_note: str | None = None
        self.url = link.port
        self.sample_period_us = round(1e6 / config.loop.rate_hz)
        self.scaling = Scaling(config.rig.scaling)
        self.board: HelloAck | None = None
        self.low_latency: str = "not asked"
        #: After close(): whether the board confirmed it is disarmed (None: never asked).
        self.disarm_confirmed: bool | None = None
        self._port = None
        self._fd: int | None = None
        self._write_fd: int | None = None  # a plain device's: written by os.write
        self._decoder = FrameDecoder(BOARD_TO_HOST)
        self._monitor = LinkMonitor(link)
        self._clock = BoardClock()  # the board's u32 microseconds, extended to 64 bits
        self._armed_sent: dict[int, bool] = {}  # COMMAND seq -> armed, the recent ones
        self._pending: list[tuple[Frame, float]] = []  # frames and their arrival, s
        self._seq = 0
        self._last_sample_seq: int | None = None
        self._sample_seq = 0
        self._damage = DamageCounter()  # bad and lost frames, each once, as increments
        self._resets_seen = 0
        self._first_read = True
        self._stats = {"samples": 0, "seq_gaps": 0, "stale": 0, "cmd_stale": 0,
                       "link_resets": 0, "errors": 0}

    # counters ---------------------------------------------------------------------------
    @property
    def link_stats(self) -> dict[str, int]:
        """Decoder counters (``bad_crc``, ``lost``, ...; ``dropped`` their sum) plus
        ``samples``, ``seq_gaps`` (SAMPLEs that followed lost frames), ``stale`` (SAMPLEs
        superseded before being read), ``cmd_stale`` (SAMPLEs flagged CMD_STALE by the
        board), ``link_resets`` (board session restarts) and ``errors`` (ERROR frames)."""
        counters = self._decoder.counters
        stats = counters.as_dict()
        stats["dropped"] = counters.dropped
        stats.update(self._stats)
        stats["link_resets"] += stats["seq_resets"]
        return stats

    @property
    def rtt(self):
        """The session's COMMAND round trips (sent -> first SAMPLE echoing it):
        :class:`~drivers.serial.health.RttHistogram`."""
        return self._monitor.rtt_hist

    def link_record(self) -> LinkRecord | None:
        """The ``/loop/link`` record: counters, and latencies since the last call."""
        if self._latest is None:
            return None
        return self._monitor.record(self._latest.board_time_us * 1e-6, self.link_stats)

    def link_summary(self) -> dict:
        """The link's counters and round-trip percentiles over the session, µs."""
        rtt = self.rtt
        return {**self.link_stats, "rtt_p50_us": finite(rtt.percentile(0.5)),
                "rtt_p99_us": finite(rtt.percentile(0.99)), "rtt_max_us": finite(rtt.max_us),
                "low_latency": self.low_latency, "disarm_confirmed": self.disarm_confirmed}

    # what the session says of the board ------------------------------------------------
    def startup_notes(self) -> list[tuple[str, bool]]:
        board = self.board
        if board is None:
            return []
        notes = [(f"I/O board 0x{board.board_id:08x} firmware {board.firmware_version >> 8}."
                  f"{board.firmware_version & 0xFF}, protocol v{board.protocol_version}, "
                  f"sample period {board.sample_period_us} us on {self.url}; "
                  f"low latency: {self.low_latency}", False)]
        if self.timing_note:  # said once, on the terminal and in the log
            notes.append((self.timing_note, True))
        return notes

    def safe_state_text(self, close_error: Exception | None) -> str:
        watchdog_ms = self.link.watchdog_timeout_s * 1e3
        if self.disarm_confirmed is False:
            return (f"safe command not confirmed by the board; its watchdog nulls and "
                    f"disarms the valves within {watchdog_ms:g} ms of the last COMMAND")
        if close_error is not None:
            return (f"the safe command could not be sent; the board's watchdog nulls and "
                    f"disarms the valves within {watchdog_ms:g} ms of the last COMMAND")
        return super().safe_state_text(close_error)

    # transport --------------------------------------------------------------------------
    def _send(self, msg) -> int:
        seq = self._seq
        self._put(msg.encode(seq))
        self._seq = (seq + 1) & 0xFFFF
        return seq

    def _put(self, data: bytes) -> None:
        """Write ``data``; LinkFault once the board has taken none of it for the link
        timeout. On a plain device the bytes go out by ``os.write``, and a write that went
        through is never a fault, however long this process was descheduled in it:
        pyserial's write timeout counts that time too, so on a busy machine a COMMAND that
        had gone out ended the run as a "write timeout"."""
        fd = self._write_fd
        if fd is None:  # loop://, socket://, spy://: pyserial writes (and times) them
            try:
                self._port.write(data)
            except serial.SerialTimeoutException:
                raise self._write_fault() from None
            return
        view, deadline = memoryview(data), None
        while view:
            try:
                view = view[os.write(fd, view):]
                deadline = None  # the board takes bytes: its timeout starts again
                continue
            except BlockingIOError:
                pass  # the output buffer is full
            except OSError as err:
                raise LinkFault(f"serial: writing to the board on {self.url} failed: "
                                f"{err.strerror or err}") from None
            now = time.monotonic()
            if deadline is None:
                deadline = now + self.link.link_timeout_s
            elif now >= deadline:  # after one more try: the board took nothing meanwhile
                raise self._write_fault()
            select.select((), (fd,), (), deadline - now)

    def _write_fault(self) -> LinkFault:
        return LinkFault(f"serial: the board on {self.url} has taken nothing for "
                         f"{self.link.link_timeout_s * 1e3:g} ms (write timeout)")

    def _poll(self) -> None:
        """Move the bytes waiting on the port into ``_pending`` (one read of all of them)."""
        n = self._port.in_waiting
        if not n:
            return
        now = time.monotonic()
        counters = self._decoder.counters
        lost = counters.lost
        frames = self._decoder.feed(self._port.read(n))
        for frame in frames:
            if frame.type == MsgType.SAMPLE and counters.lost != lost:
                self._stats["seq_gaps"] += 1
                lost = counters.lost
            self._pending.append((frame, now))
        bad = self._damage.new(counters.dropped, counters.lost, len(frames))
        if bad and not self._first_read:
            # Lockstep: at the last SAMPLE's board time, so that a burst the board sent at
            # once is one burst however late this process read its second half.
            at = self._latest.board_time_us * 1e-6 if self.lockstep and self._latest else now
            fault = self._monitor.bad_frames(bad, at)
            if fault is not None:
                raise LinkFault(fault)

    def _wait(self, types: set[int], what: str, timeout_s: float) -> tuple[Frame, float]:
        """The first pending frame of ``types`` and its arrival time, within
        ``timeout_s`` (ERRORs are noted, other frames dropped)."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._poll()
            while self._pending:
                frame, arrival = self._pending.pop(0)
                if frame.type in types:
                    return frame, arrival
                if frame.type == MsgType.ERROR:
                    self._note_error(frame)
            now = time.monotonic()
            if now >= deadline:
                raise LinkFault(f"serial: no {what} from the board on {self.url} "
                                f"within {timeout_s * 1e3:g} ms")
            self._idle(deadline - now)

    def _idle(self, most_s: float) -> None:
        """Wait for bytes: on a port with a file descriptor, in ``select()`` (awake the
        moment they arrive, no CPU spent meanwhile); else a short sleep (``loop://``)."""
        fd = self._fd
        if fd is None:
            time.sleep(_POLL_S)
            return
        try:
            select.select((fd,), (), (), most_s)
        except (OSError, ValueError):  # closed under us: the next read says so
            time.sleep(_POLL_S)

    def _note_error(self, frame: Frame) -> ErrorMessage:
        err = ErrorMessage.unpack(frame.payload)
        self._stats["errors"] += 1
        return err

    # lifecycle --------------------------------------------------------------------------
    def _configure(self) -> None:
        link = self.link
        # A board that stops reading must not block a write for ever: the tick's write
        # fails after the link timeout, as a link fault.
        self._port = serial.serial_for_url(link.port, baudrate=link.baudrate, timeout=0,
                                           write_timeout=link.link_timeout_s)
        self.low_latency = ask_low_latency(self._port, link.low_latency)
        self._fd = fileno(self._port)
        # Only a plain device: a wrapper (spy://) must see every byte written.
        self._write_fd = self._fd if type(self._port) is serial.Serial else None
        self._port.reset_input_buffer()
        self._port.write(b"\x00")
        self.board = self._handshake()
        link = self._timing_for(self.board)
        self._send(Configure(round(link.watchdog_timeout_s * 1e6), self.sample_period_us))
        frame = self._configure_answer(link.handshake_timeout_s)
        if frame.type == MsgType.ERROR:
            err = self._note_error(frame)
            raise DriverError(f"serial: the board refused CONFIGURE "
                              f"({code_name(err.code)}: {err.text})")
        ack = self._check_board(frame)  # every HELLO_ACK, not only the first
        if ack.sample_period_us != self.sample_period_us:
            raise DriverError(f"serial: the board runs at {ack.sample_period_us} us, "
                              f"not the configured {self.sample_period_us} us")
        self._send(FaultReset())
        self.board = ack

    def _handshake(self) -> HelloAck:
        link = self.link
        for _ in range(link.hello_attempts):
            self._seq = 0
            self._send(Hello(PROTOCOL_VERSION))
            try:
                frame, _ = self._wait({MsgType.HELLO_ACK}, "HELLO_ACK",
                                      link.handshake_timeout_s)
            except LinkFault:
                continue
            return self._check_board(frame)
        raise DriverError(
            f"serial: no HELLO_ACK from the board on {self.url} after "
            f"{link.hello_attempts} HELLO(s), {link.handshake_timeout_s * 1e3:g} ms each")

    def _configure_answer(self, timeout_s: float) -> Frame:
        """The HELLO_ACK (or ERROR) answering CONFIGURE. A HELLO_ACK with sequence number
        0 answers a HELLO (the board restarts its count at each): one for a HELLO repeated
        while a slow board was still answering the first, skipped."""
        deadline = time.monotonic() + timeout_s
        while True:
            frame, _ = self._wait({MsgType.HELLO_ACK, MsgType.ERROR}, "answer to CONFIGURE",
                                  max(deadline - time.monotonic(), 0.0))
            if not (frame.type == MsgType.HELLO_ACK and frame.seq == 0):
                return frame

    def _timing_for(self, board: HelloAck):
        """The link limits for this board: an emulator (which shares this machine's
        scheduler) gets the emulator profile's, unless ``serial.emulator_timing`` is off or
        the caller set them; the health rules follow."""
        if board.board_kind != BoardKind.EMULATOR or not self.link.emulator_timing:
            return self.link
        link, self.timing_note = emulator_timing(self.link, self._overrides, self.url)
        self.link, self._monitor = link, LinkMonitor(link)
        return link

    def _check_board(self, frame: Frame) -> HelloAck:
        """Every HELLO_ACK: the protocol version (read from the first byte alone: the rest
        of a foreign version's HELLO_ACK may be laid out otherwise), then the board's DAC
        scale against ``rig.scaling.dac``."""
        version = frame.payload[0]
        if version != PROTOCOL_VERSION or frame.version != PROTOCOL_VERSION:
            raise DriverError(f"serial: protocol version mismatch: the board on {self.url} "
                              f"speaks v{version}, this host v{PROTOCOL_VERSION}")
        ack = HelloAck.unpack(frame.payload)
        check_dac(ack, self.config.rig.scaling.dac, self.url)
        return ack

    def _activate(self) -> None:
        # No COMMAND yet: the board's watchdog starts with the first one, which the loop's
        # first tick sends; what the board streams until then is not this run's data.
        self._first_read = True

    def _start_session(self) -> None:
        """At the first read: forget the samples streamed since the handshake but the
        newest (the host was setting up, not late), and the bad frames; a board that
        waits for a COMMAND (lockstep) gets a null, disarmed one."""
        self._poll()
        for frame, _ in self._pending:
            if frame.type == MsgType.HELLO_ACK:
                raise LinkFault("serial link: the board restarted its session before the "
                                "first tick (HELLO_ACK unasked)")
            if frame.type == MsgType.ERROR:
                self._note_error(frame)
        self._pending = [p for p in self._pending if p[0].type == MsgType.SAMPLE][-1:]
        self._decoder.rebase()  # frames a full buffer threw away are not a gap
        if not self._pending:  # a lockstep board sends its first SAMPLE for a COMMAND
            self._write(ValveCommand.safe())
        counters = self._decoder.counters
        self._damage.rebase(counters.dropped, counters.lost)
        self._resets_seen = counters.seq_resets
        self._first_read = False

    def _read(self) -> RawSample:
        if self._first_read:
            self._start_session()
        types = {MsgType.SAMPLE, MsgType.HELLO_ACK}
        frame, arrival = self._wait(types, "SAMPLE (link lost)", self.link.link_timeout_s)
        if frame.type == MsgType.HELLO_ACK:
            self._stats["link_resets"] += 1
            raise LinkFault("serial link: the board restarted its session (HELLO_ACK "
                            "unasked): it has nulled and disarmed the valves")
        # Newer SAMPLEs already waiting supersede this one.
        newer = [p for p in self._pending if p[0].type == MsgType.SAMPLE]
        if newer:
            for f, _ in [(frame, arrival), *newer[:-1]]:
                self._account(f)
            self._stats["stale"] += len(newer)
            frame, arrival = newer[-1]
            self._pending = [p for p in self._pending if p[0].type != MsgType.SAMPLE]
        if self._decoder.counters.seq_resets != self._resets_seen:
            raise LinkFault("serial link: the board's sequence numbers went back: it "
                            "restarted")
        seq = self._account(frame)
        sample = Sample.unpack(frame.payload)
        if sample.status & Status.CMD_STALE:
            self._stats["cmd_stale"] += 1
        self._stats["samples"] += 1
        board_us = self._clock.extend(sample.board_time_us)
        if board_us is None:
            raise LinkFault(f"serial link: the board's clock went backwards (to "
                            f"{sample.board_time_us} us): it restarted or its counter is "
                            "corrupt")
        fault = self._monitor.sample(board_us, sample.cmd_seq_echo, sample.status,
                                     arrival, time.monotonic())
        raw = sample.to_raw(seq, board_us)
        if fault is None:
            fault = armed_mismatch(sample, self._armed_sent)
        if fault is not None:
            self._latest = raw  # the log's last word is this sample's time
            raise LinkFault(fault)
        return raw

    def _confirm_disarmed(self) -> bool:
        """Repeat the null, disarmed COMMAND once a period until a SAMPLE echoing one of
        them shows the board disarmed, for at most the board's watchdog timeout (plus
        margin): after a link fault the first safe COMMAND may be lost on the way, and
        the board would hold the last armed one until its watchdog fires."""
        period = self.sample_period_us * 1e-6
        deadline = time.monotonic() + self.link.watchdog_timeout_s + 5 * period
        sent: set[int] = set()
        while time.monotonic() < deadline:
            sent.add(self._send(Command(0, 0, 0)))
            until = min(deadline, time.monotonic() + period)
            while (now := time.monotonic()) < until:
                self._pending.clear()
                with contextlib.suppress(LinkFault):  # bad frames while closing: go on
                    self._poll()
                if any(disarmed_echo(f, sent) for f, _ in self._pending):
                    return True
                self._idle(until - now)
        return False

    def _account(self, frame: Frame) -> int:
        """Extend the SAMPLE's u16 sequence number; returns the extended value."""
        last = self._last_sample_seq
        if last is not None:
            step = (frame.seq - last) & 0xFFFF
            self._sample_seq += step if 0 < step < 0x8000 else 1
        self._last_sample_seq = frame.seq
        return self._sample_seq

    def _write(self, command: ValveCommand) -> None:
        msg = Command.from_valve(command, self.scaling) if command.armed else Command(0, 0, 0)
        seq = self._send(msg)
        self._monitor.command_sent(seq, time.monotonic())
        armed = self._armed_sent
        armed[seq] = command.armed
        if len(armed) > 64:  # the recent ones only
            del armed[next(iter(armed))]

    def _close(self) -> None:
        if self._port is not None and self.board is not None:
            try:
                self.disarm_confirmed = self._confirm_disarmed()
            except Exception:  # closing must not stop on a dead port: the watchdog acts
                self.disarm_confirmed = False
        port, self._port = self._port, None
        if port is not None:
            try:
                port.flush()
            finally:
                port.close()
