"""The payloads of the I/O board's serial protocol (spec: ``docs/protocol.md``, section 4):
the message dataclasses, the status and error codes they carry, and the DAC scale limits.

The message dataclasses (:class:`Hello`, :class:`HelloAck`, :class:`Sample`,
:class:`Command`, :class:`Configure`, :class:`FaultReset`, :class:`ErrorMessage`) pack and unpack
the payloads; :class:`Sample` and :class:`Command` convert to and from
:class:`~drivers.base.RawSample` and :class:`~drivers.base.ValveCommand`. The framing
(:func:`~drivers.serial.framing.encode_frame`) is in :mod:`drivers.serial.framing`; frames
become messages through :func:`drivers.serial.protocol.decode_message`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag
from typing import TYPE_CHECKING, ClassVar

from drivers.base import RawSample, ValveCommand
from drivers.serial.framing import (
    MAX_ERROR_TEXT,
    MAX_PAYLOAD,
    PROTOCOL_VERSION,
    MsgType,
    ProtocolError,
    encode_frame,
)

if TYPE_CHECKING:
    from drivers.scaling import Scaling

__all__ = [
    "DAC_BITS_RANGE",
    "DAC_FULL_SCALE_V_RANGE",
    "DEFAULT_SAMPLE_PERIOD_US",
    "DEFAULT_WATCHDOG_TIMEOUT_US",
    "LATCHED",
    "REFERENCE_DAC_BITS",
    "REFERENCE_DAC_FULL_SCALE_V",
    "BoardKind",
    "Command",
    "Configure",
    "ErrorCode",
    "ErrorMessage",
    "FaultReset",
    "Hello",
    "HelloAck",
    "Message",
    "Sample",
    "Status",
]

DEFAULT_WATCHDOG_TIMEOUT_US = 20_000
#: What a board can state in HELLO_ACK: a full scale of ±0.001..65.535 V (u16 mV) in 8..16
#: bits (COMMAND carries i16 codes).
DAC_FULL_SCALE_V_RANGE = (0.001, 65.535)
DAC_BITS_RANGE = (8, 16)
#: The reference board's valve DACs (and the emulator's default): ±10 V in 16 bits.
REFERENCE_DAC_FULL_SCALE_V = 10.0
REFERENCE_DAC_BITS = 16
DEFAULT_SAMPLE_PERIOD_US = 1_000


class Status(IntFlag):
    """SAMPLE status flags (u16). Latched bits stay set until FAULT_RESET."""

    ARMED = 1 << 0  # valve drivers enabled
    WATCHDOG_TRIPPED = 1 << 1  # latched: no valid COMMAND within the watchdog timeout
    ADC_FAULT = 1 << 2  # latched: string-pot ADC failed to convert / out of range
    ENCODER_FAULT = 1 << 3  # latched: encoder line break or counter error
    CMD_STALE = 1 << 4  # no valid COMMAND since the previous SAMPLE
    ACCEL_FAULT = 1 << 5  # latched: accelerometer did not answer
    RX_ERROR = 1 << 6  # the board dropped a received frame since the previous SAMPLE
    OVERRUN = 1 << 7  # the board missed a sample tick since the previous SAMPLE


LATCHED = Status.WATCHDOG_TRIPPED | Status.ADC_FAULT | Status.ENCODER_FAULT | Status.ACCEL_FAULT


class ErrorCode(IntEnum):
    """ERROR codes (u8)."""

    VERSION_MISMATCH = 0x01
    UNKNOWN_TYPE = 0x02
    BAD_LENGTH = 0x03
    BAD_VALUE = 0x04
    NOT_READY = 0x05
    NOT_ALLOWED = 0x06
    ARM_REFUSED = 0x07


# --- Messages ----------------------------------------------------------------------------


class _Message:
    """Base of the message dataclasses: a fixed ``struct`` layout per type."""

    __slots__ = ()
    TYPE: ClassVar[MsgType]
    STRUCT: ClassVar[struct.Struct]

    def pack(self) -> bytes:
        """The payload bytes."""
        try:
            return self.STRUCT.pack(*self._fields())
        except struct.error as err:
            raise ProtocolError(f"{type(self).__name__}: field out of range: {err}") from err

    def _fields(self) -> tuple:
        return tuple(getattr(self, f.name) for f in fields(self))  # type: ignore[arg-type]

    @classmethod
    def unpack(cls, payload: bytes):
        """The message of a payload.

        Raises
        ------
        ProtocolError
            If the payload length does not match the message's layout.
        """
        try:
            return cls(*cls.STRUCT.unpack(payload))
        except struct.error as err:
            raise ProtocolError(
                f"{cls.__name__}: payload of {len(payload)} bytes, needs {cls.STRUCT.size}"
            ) from err

    def encode(self, seq: int) -> bytes:
        """This message as one frame on the wire, with sequence number ``seq``."""
        return encode_frame(self.TYPE, seq, self.pack())


@dataclass(frozen=True, slots=True)
class Hello(_Message):
    """HELLO, host→board: opens a session, states the host's protocol version."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<B")
    protocol_version: int = PROTOCOL_VERSION


@dataclass(frozen=True, slots=True)
class HelloAck(_Message):
    """HELLO_ACK, board→host: the board's version, identity, sample period and DAC scale.

    The DAC scale is the board's: COMMAND code ``c`` drives ``c * full_scale / 2**(bits-1)``
    volts, ``-2**(bits-1) <= c < 2**(bits-1)`` (docs/protocol.md, COMMAND). The host does
    not assume it: it refuses a board whose scale differs from ``rig.scaling.dac``.
    """

    TYPE: ClassVar[MsgType] = MsgType.HELLO_ACK
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<BIHIHBB")
    protocol_version: int
    board_id: int
    firmware_version: int  # major << 8 | minor
    sample_period_us: int
    dac_full_scale_mv: int  # ± output at full scale, mV
    dac_bits: int  # codes span ±2**(dac_bits-1); at most 16 (i16 in COMMAND)
    board_kind: int = 0  # BoardKind: the rig's I/O board, or the emulator

    @property
    def dac_range_v(self) -> float:
        """The board's DAC output range, ±volts."""
        return self.dac_full_scale_mv * 1e-3


class BoardKind(IntEnum):
    """HELLO_ACK ``board_kind`` (u8): what answers on the link."""

    RIG = 0  # the rig's I/O board
    EMULATOR = 1  # hopper-rt emulate: a sim behind a pseudo-terminal, on the host's machine


@dataclass(frozen=True, slots=True)
class Sample(_Message):
    """SAMPLE, board→host: one tick of raw readings."""

    TYPE: ClassVar[MsgType] = MsgType.SAMPLE
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<IHiiHhH")
    board_time_us: int
    cmd_seq_echo: int  # sequence number of the last valid COMMAND the board applied
    hip_counts: int
    knee_counts: int
    stringpot_counts: int
    accel_counts: int
    status: int

    def _fields(self) -> tuple:
        return (
            self.board_time_us,
            self.cmd_seq_echo,
            self.hip_counts,
            self.knee_counts,
            self.stringpot_counts,
            self.accel_counts,
            self.status,
        )

    def to_raw(self, seq: int, board_time_us: int | None = None) -> RawSample:
        """The :class:`RawSample` of this SAMPLE; ``seq`` is the frame's sequence number,
        ``board_time_us`` the board time extended past its 32-bit wrap (default: as sent)."""
        return RawSample(
            self.board_time_us if board_time_us is None else board_time_us,
            seq,
            self.hip_counts,
            self.knee_counts,
            self.stringpot_counts,
            self.accel_counts,
            self.status,
        )

    @classmethod
    def from_raw(cls, raw: RawSample, cmd_seq_echo: int = 0) -> Sample:
        """The SAMPLE of a :class:`RawSample` (its frame seq is ``raw.seq & 0xFFFF``)."""
        return cls(
            raw.board_time_us & 0xFFFFFFFF,
            cmd_seq_echo,
            raw.hip_counts,
            raw.knee_counts,
            raw.stringpot_counts,
            raw.accel_counts,
            raw.status,
        )


@dataclass(frozen=True, slots=True)
class Command(_Message):
    """COMMAND, host→board: the two valve DAC codes and the arm output."""

    TYPE: ClassVar[MsgType] = MsgType.COMMAND
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<hhB")
    hip_code: int
    knee_code: int
    arm: int  # 0 = disarm (valves nulled), 1 = arm

    def _fields(self) -> tuple:
        return (self.hip_code, self.knee_code, self.arm)

    def pack(self) -> bytes:
        if self.arm not in (0, 1):
            raise ProtocolError(f"Command.arm must be 0 or 1, not {self.arm!r}")
        return _Message.pack(self)

    @classmethod
    def from_valve(cls, command: ValveCommand, scaling: Scaling) -> Command:
        """The COMMAND of a :class:`ValveCommand` (volts → DAC codes)."""
        return cls(
            scaling.dac_code(command.hip_v),
            scaling.dac_code(command.knee_v),
            1 if command.armed else 0,
        )

    def to_valve(self, scaling: Scaling) -> ValveCommand:
        """The :class:`ValveCommand` of this COMMAND (DAC codes → volts)."""
        return ValveCommand(
            scaling.dac_volts(self.hip_code), scaling.dac_volts(self.knee_code), self.arm == 1
        )


@dataclass(frozen=True, slots=True)
class Configure(_Message):
    """CONFIGURE, host→board: watchdog timeout and sample period, µs."""

    TYPE: ClassVar[MsgType] = MsgType.CONFIGURE
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<II")
    watchdog_timeout_us: int = DEFAULT_WATCHDOG_TIMEOUT_US
    sample_period_us: int = DEFAULT_SAMPLE_PERIOD_US


@dataclass(frozen=True, slots=True)
class FaultReset(_Message):
    """FAULT_RESET, host→board: clear the latched status bits (empty payload)."""

    TYPE: ClassVar[MsgType] = MsgType.FAULT_RESET
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<")


@dataclass(frozen=True, slots=True)
class ErrorMessage(_Message):
    """ERROR, board→host: a code and a short ASCII text (at most MAX_ERROR_TEXT bytes)."""

    TYPE: ClassVar[MsgType] = MsgType.ERROR
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<B")
    code: int
    text: str = ""

    def pack(self) -> bytes:
        text = self.text.encode("ascii", "replace")
        if len(text) > MAX_ERROR_TEXT:
            raise ProtocolError(f"ERROR text of {len(text)} bytes > {MAX_ERROR_TEXT}")
        if not 0 <= self.code <= 0xFF:
            raise ProtocolError(f"ERROR code {self.code!r} is not a u8")
        return bytes((self.code,)) + text

    @classmethod
    def unpack(cls, payload: bytes) -> ErrorMessage:
        if not 1 <= len(payload) <= MAX_PAYLOAD:
            raise ProtocolError(f"ERROR: payload of {len(payload)} bytes")
        return cls(payload[0], bytes(payload[1:]).decode("ascii", "replace"))


Message = Hello | HelloAck | Sample | Command | Configure | FaultReset | ErrorMessage

_MESSAGES: dict[int, type] = {
    cls.TYPE: cls for cls in (Hello, HelloAck, Sample, Command, Configure, FaultReset, ErrorMessage)
}
#: Payload length per type; -1 = variable (ERROR: 1..MAX_PAYLOAD).
_PAYLOAD_LEN: dict[int, int] = {
    t: (-1 if cls is ErrorMessage else cls.STRUCT.size) for t, cls in _MESSAGES.items()
}

