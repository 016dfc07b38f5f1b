"""A software I/O board: the board side of ``docs/protocol.md`` over a serial port, backed
by the simulated rig (:class:`~drivers.sim.backend.SimBackend`).

The port is anything with ``read(n)``, ``write(data)`` and ``in_waiting`` (a pyserial
port, or :class:`PtyMaster`, the master end of a pseudo-terminal from :func:`open_pty`;
both in :mod:`drivers.serial.pty_port`, re-exported here).

Two clocks:

- ``lockstep=True`` (default): board time is sim time and advances only with the host's
  COMMANDs: each valid COMMAND is applied, the sim advances one tick with it and one
  SAMPLE is sent. Nothing is sent before the first COMMAND.
- ``lockstep=False`` (free running): from the session's first COMMAND on,
  :meth:`BoardEmulator.step` advances one tick per sample period of wall-clock time with
  the command last applied, whatever the host does; :meth:`BoardEmulator.tick` advances
  one tick by hand (deterministic tests).

The board watchdog runs in board time: no valid COMMAND for ``watchdog_timeout_us`` after
the first one of the session -> valves nulled and disarmed, ``WATCHDOG_TRIPPED`` latched
until FAULT_RESET.

Faults (:mod:`drivers.serial.faults`, ``faults=``) act on the frames and SAMPLE fields. In
lockstep a lost board→host SAMPLE (drop, corrupt) or a lost COMMAND (rx drop, corrupt) makes
the board tick again at once, so the waiting host sees a sequence gap or ``CMD_STALE``
instead of a deadlock; while a delay holds frames or the cable is pulled (disconnect) the
host cannot pace the board, so its clock runs by the wall clock as a free-running board's
would (the watchdog trips, the delay ends in board time). :meth:`BoardEmulator.report`
is the board's record of a fault campaign (docs/emulator.md).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace

from drivers.base import ValveCommand
from drivers.scaling import Scaling
from drivers.serial.faults import FaultInjector, FaultSpec
from drivers.serial.protocol import (
    DAC_BITS_RANGE,
    DAC_FULL_SCALE_V_RANGE,
    HOST_TO_BOARD,
    LATCHED,
    MAX_ENCODED_LEN,
    PROTOCOL_VERSION,
    REFERENCE_DAC_BITS,
    REFERENCE_DAC_FULL_SCALE_V,
    BoardKind,
    Command,
    Configure,
    ErrorCode,
    ErrorMessage,
    FrameDecoder,
    Hello,
    HelloAck,
    MsgType,
    Sample,
    Status,
)
from drivers.serial.pty_port import PtyMaster, open_pty
from drivers.sim.backend import SimBackend
from hopper_rt.config.schema import Config, DacScaling

__all__ = ["BOARD_DAC", "BoardEmulator", "PtyMaster", "open_pty"]

_WATCHDOG_RANGE = (2000, 1_000_000)
_PERIOD_RANGE = (250, 100_000)
#: The emulated board's valve DACs by default, a property of its hardware (not of the
#: host's config), stated in every HELLO_ACK.
BOARD_DAC = DacScaling(range_v=REFERENCE_DAC_FULL_SCALE_V, bits=REFERENCE_DAC_BITS)


def _check_dac(dac: DacScaling) -> None:
    lo, hi = DAC_FULL_SCALE_V_RANGE
    if not lo <= dac.range_v <= hi:
        raise ValueError(f"board DAC range {dac.range_v!r} V is outside {lo:g}..{hi:g} V "
                         "(HELLO_ACK states it in u16 millivolts)")
    lo, hi = DAC_BITS_RANGE
    if not lo <= dac.bits <= hi:
        raise ValueError(f"board DAC resolution {dac.bits!r} bits is outside {lo}..{hi} "
                         "(COMMAND carries i16 codes)")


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
    faults : sequence of FaultSpec, or FaultInjector, optional
        Faults to inject (:mod:`drivers.serial.faults`); times in board seconds.
    dac : DacScaling
        The board's own valve DACs (default :data:`BOARD_DAC`), whatever
        ``config.rig.scaling.dac`` says: COMMAND codes become volts by this scale, the sim
        behind sees those volts, and HELLO_ACK states it, so a host configured otherwise
        can see the mismatch.
    """

    def __init__(self, config: Config, port, *, lockstep: bool = True,
                 protocol_version: int = PROTOCOL_VERSION, board_id: int = 0xB0A2D001,
                 firmware_version: int = 0x0100, sim: SimBackend | None = None,
                 faults: Sequence[FaultSpec] | FaultInjector = (),
                 dac: DacScaling = BOARD_DAC, sim_options: dict | None = None) -> None:
        _check_dac(dac)
        self.port = port
        self.lockstep = lockstep
        self.protocol_version = protocol_version
        self.board_id = board_id
        self.firmware_version = firmware_version
        self.dac = dac
        # The rig behind the board has the board's DACs: the valve amplifiers see the
        # volts this board outputs, not the ones the host believes it commands.
        board_scaling = replace(config.rig.scaling, dac=dac)
        self._board_config = replace(config, rig=replace(config.rig, scaling=board_scaling))
        self._own_sim = sim is None
        self._sim_options = dict(sim_options or {})  # the rig's own, every session's
        self.sim = self._new_sim() if sim is None else sim
        self.sim.configure()
        self.sim.activate()
        self._streamed = False  # a session has ticked: the next HELLO starts afresh
        self.scaling = Scaling(board_scaling)
        half_turn = self.sim.config.rig.scaling.encoder.counts_per_rev // 2
        self.faults = (faults if isinstance(faults, FaultInjector)
                       else FaultInjector(faults, half_turn_counts=half_turn))
        self.decoder = FrameDecoder(HOST_TO_BOARD, version=protocol_version)
        self.session = False
        self.seq = 0
        self.latched = 0
        self.command = ValveCommand.safe()  # the command in effect (after the rules)
        self.cmd_seq_echo = 0
        self.last_cmd_time_us: int | None = None
        self.samples_sent = 0  # SAMPLE frames written to the port (corrupted ones too)
        self.ticks = 0
        self.errors_sent: list[int] = []
        self._cmd_since_sample = False
        self._dropped_seen = 0
        self._next_tick: float | None = None
        self._missed = False  # a tick went unsent since the last SAMPLE (OVERRUN)
        self.missed_ticks = 0
        self._pacing = False  # the board's clock runs by the wall clock right now
        self._tx_lost = False  # the last SAMPLE was dropped or corrupted by a fault
        self._rx_buf = bytearray()  # received bytes up to the next delimiter (faults on rx)
        self._last_refusal_us: int | None = None
        # The board-side record of a fault campaign (report()).
        self.disarms: list[dict] = []
        self.arms: list[dict] = []  # disarmed -> armed changes: board_time_s, monotonic_s
        self.commands_received = 0
        self.max_abs_code = [0, 0]  # hip, knee
        self.theta_range = [math.inf, -math.inf, math.inf, -math.inf]  # θ1 min/max, θ2 min/max
        self.watchdog_trip: tuple[float, float] | None = None  # board s, monotonic s (first)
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
        if self._missed:
            s |= Status.OVERRUN
        return int(s)

    @property
    def next_tick_s(self) -> float | None:
        """``time.monotonic()`` of the next wall-clock tick, None while the host paces the
        board (lockstep) or before the session."""
        return self._next_tick if self._pacing else None

    # sending ----------------------------------------------------------------------------
    def _send(self, msg) -> bool:
        """Encode and send ``msg`` through the faults; True if it was a SAMPLE lost to one."""
        data = msg.encode(self.seq)
        self.seq = (self.seq + 1) & 0xFFFF
        if not self.faults.specs:
            self._write([(msg.TYPE, data)])
            return False
        chunks, lost = self.faults.tx(data, msg.TYPE, self.board_time_us)
        self._write(chunks)
        return lost

    def _write(self, chunks: list[tuple[int, bytes]]) -> None:
        if chunks:
            self.port.write(b"".join(data for _, data in chunks))
            self.samples_sent += sum(t == MsgType.SAMPLE for t, _ in chunks)

    def _error(self, code: ErrorCode, text: str = "") -> None:
        self.errors_sent.append(int(code))
        self._send(ErrorMessage(int(code), text[:48]))

    def _hello_ack(self) -> None:
        self._send(HelloAck(self.protocol_version, self.board_id, self.firmware_version,
                            self.sample_period_us, round(self.dac.range_v * 1e3),
                            self.dac.bits, BoardKind.EMULATOR))

    # receiving --------------------------------------------------------------------------
    def step(self, *, clock: bool = True) -> int:
        """Handle the frames waiting on the port and, free running with ``clock``, the
        ticks due by the wall clock (``clock=False``: tick by hand with :meth:`tick`).

        Returns the number of valid frames handled (plus the ticks made for COMMANDs a
        fault took, in lockstep).
        """
        n = self.port.in_waiting
        handled = 0
        if n:
            data = self.port.read(n)
            if self.faults.has_rx:
                handled = self._receive_with_faults(data)
            else:
                for frame in self.decoder.feed(data):
                    self._handle(frame)
                    handled += 1
        if clock and self._update_pacing():
            now = time.monotonic()
            period = self.sample_period_us * 1e-6
            while now >= self._next_tick and self._pacing:
                # Late by more than a tick (this process was descheduled): the rig does
                # not wait, so the sim runs the missed ticks, but only the newest sample
                # goes out, flagged OVERRUN, as a real board that missed ticks would.
                self.tick(send=self.lockstep or now < self._next_tick + period)
                self._next_tick += period
                if self.lockstep:  # the host paces the board again once the fault ends
                    self._update_pacing()
        return handled

    def _update_pacing(self) -> bool:
        """Whether the wall clock paces the board now (free running; in lockstep, only
        while a delay holds frames or the cable is pulled: the host cannot pace it)."""
        if not self.session or self._next_tick is None:
            self._pacing = False
        elif not self.lockstep:
            self._pacing = True
        else:
            own = self.faults.holding or self.faults.disconnected(self.board_time_us) is not None
            if own and not self._pacing:  # start one period from now, not from the HELLO
                self._next_tick = time.monotonic() + self.sample_period_us * 1e-6
            self._pacing = own
        return self._pacing

    def _receive_with_faults(self, data: bytes) -> int:
        """Split the bytes into frames at the delimiters, so that the rx faults can take or
        damage a whole frame before the decoder sees it (as on the wire)."""
        buf = self._rx_buf
        buf += data
        handled = 0
        while (cut := buf.find(0)) >= 0:
            chunk = bytes(buf[: cut + 1])
            del buf[: cut + 1]
            if cut == 0:
                continue  # an empty frame (a sender's leading 0x00)
            chunk, acted = self.faults.rx(chunk, self.board_time_us)
            if chunk is not None:
                for frame in self.decoder.feed(chunk):
                    self._handle(frame)
                    handled += 1
            if acted in ("drop", "corrupt") and self.lockstep and self.session:
                self._lockstep_tick()  # the board's clock runs without the COMMAND
                handled += 1
        if len(buf) > 4 * MAX_ENCODED_LEN:  # no delimiter in sight: the decoder counts it
            self.decoder.feed(bytes(buf))
            buf.clear()
        return handled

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
        self._apply(ValveCommand.safe(), "host")
        if self._streamed and self._own_sim:
            self._new_rig()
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
        self._next_tick = None  # the stream starts with the session's first COMMAND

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

    def _new_sim(self) -> SimBackend:
        return SimBackend(self._board_config, **self._sim_options)

    def _new_rig(self) -> None:
        """A session after one that ran starts from the rig's initial state: the leg
        re-homed and dropped as at power-up, board time from 0 (the emulated board powers
        its rig anew; a real board's clock runs on, which the host allows for)."""
        self.sim.close()
        self.sim = self._new_sim()
        self.sim.configure()
        self.sim.activate()
        self._streamed = False

    def _on_command(self, seq: int, msg: Command) -> None:
        self._streamed = True
        if self._next_tick is None:  # the first of the session: start streaming
            self._next_tick = time.monotonic() + self.sample_period_us * 1e-6
        self.cmd_seq_echo = seq
        self.last_cmd_time_us = self.board_time_us
        self._cmd_since_sample = True
        self.commands_received += 1
        self.max_abs_code[0] = max(self.max_abs_code[0], abs(msg.hip_code))
        self.max_abs_code[1] = max(self.max_abs_code[1], abs(msg.knee_code))
        wanted = msg.to_valve(self.scaling) if msg.arm else ValveCommand.safe()
        cause = "host"
        if wanted.armed and self.latched & LATCHED:
            now = self.board_time_us
            if self._last_refusal_us is None or now - self._last_refusal_us >= 100_000:
                self._last_refusal_us = now
                self._error(ErrorCode.ARM_REFUSED, "latched fault: send FAULT_RESET")
            wanted, cause = ValveCommand.safe(), "latched"
        self._apply(wanted, cause)
        if self.lockstep:
            self._lockstep_tick()

    def _apply(self, command: ValveCommand, cause: str) -> None:
        """Put ``command`` in effect; an armed -> disarmed change is recorded with its
        ``cause`` (``host``, ``watchdog`` or ``latched``)."""
        if self.command.armed and not command.armed:
            self.disarms.append({"board_time_s": self.board_time_us * 1e-6,
                                 "monotonic_s": time.monotonic(), "cause": cause})
        elif command.armed and not self.command.armed:
            self.arms.append({"board_time_s": self.board_time_us * 1e-6,
                              "monotonic_s": time.monotonic()})
        self.command = command

    # one sample period ------------------------------------------------------------------
    def _lockstep_tick(self) -> None:
        """One lockstep tick, and at once another for each SAMPLE a fault lost: a real
        board would send the next one a period later, and the host waits for it."""
        self.tick()
        while self._tx_lost:
            self.tick()

    def tick(self, *, send: bool = True) -> Sample:
        """Advance the sim one tick with the command in effect, run the watchdog, send
        the SAMPLE (and return it, as sent: after freeze/range faults). ``send=False``:
        a tick the board missed; the next SAMPLE carries ``OVERRUN``."""
        if (self.last_cmd_time_us is not None
                and self.board_time_us - self.last_cmd_time_us >= self.watchdog_timeout_us):
            if self.watchdog_trip is None:
                self.watchdog_trip = (self.board_time_us * 1e-6, time.monotonic())
            self.latched |= Status.WATCHDOG_TRIPPED
            self._apply(ValveCommand.safe(), "watchdog")
        self.sim.write(self.command)
        now = self.board_time_us
        raw = self.sim.read()
        truth = self.sim.truth()
        r = self.theta_range
        r[0], r[1] = min(r[0], truth.hip_rad), max(r[1], truth.hip_rad)
        r[2], r[3] = min(r[2], truth.knee_rad), max(r[3], truth.knee_rad)
        sample = Sample(now & 0xFFFFFFFF, self.cmd_seq_echo, raw.hip_counts, raw.knee_counts,
                        raw.stringpot_counts, raw.accel_counts, self.status)
        if self.faults.specs:
            sample = self.faults.sample(sample, now)
        self.ticks += 1
        if not send:
            self.missed_ticks += 1
            self._missed = True
            return sample
        self._cmd_since_sample = False
        self._missed = False
        self._dropped_seen = self.decoder.counters.dropped
        self._tx_lost = self._send(sample)
        return sample

    # record -----------------------------------------------------------------------------
    def report(self) -> dict:
        """The board's record of the run, JSON-able (keys: docs/emulator.md).

        Times: board seconds (``*_board_s``, ``board_time_s``) and ``time.monotonic()``
        seconds (``*_monotonic_s``); angles in rad; codes in DAC counts.
        """
        r = self.theta_range
        finite = r[0] <= r[1]
        trip = self.watchdog_trip
        return {
            "faults": self.faults.report(),
            "disarms": list(self.disarms),
            "arms": list(self.arms),
            "commands": {"received": self.commands_received,
                         "max_abs_hip_code": self.max_abs_code[0],
                         "max_abs_knee_code": self.max_abs_code[1]},
            "dac": {"range_v": self.dac.range_v, "bits": self.dac.bits},
            "truth": {"theta1_min_rad": r[0] if finite else None,
                      "theta1_max_rad": r[1] if finite else None,
                      "theta2_min_rad": r[2] if finite else None,
                      "theta2_max_rad": r[3] if finite else None},
            "samples_sent": self.samples_sent,
            "ticks": self.ticks, "missed_ticks": self.missed_ticks,
            "board_time_s": self.board_time_us * 1e-6,
            "watchdog_tripped": trip is not None,
            "watchdog_trip_board_s": None if trip is None else trip[0],
            "watchdog_trip_monotonic_s": None if trip is None else trip[1],
            "lockstep": self.lockstep,
            "decoder": self.decoder.counters.as_dict(),
        }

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
