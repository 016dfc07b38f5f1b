"""The I/O board's serial protocol (spec: ``docs/protocol.md``).

Wire format of one frame::

    COBS( header | payload | crc16_le ) 0x00

    header  = version u8, type u8, seq u16      (little-endian, ``<BBH``)
    crc16   = binascii.crc_hqx(header + payload, 0xFFFF)   (CRC-16/CCITT-FALSE)

:func:`encode_frame` builds one frame; :class:`FrameDecoder` turns a byte stream, in
whatever chunks it arrives, into :class:`Frame` objects, dropping and counting every
damaged one. The message dataclasses (:class:`Hello`, :class:`HelloAck`, :class:`Sample`,
:class:`Command`, :class:`Configure`, :class:`FaultReset`, :class:`ErrorMessage`) pack and unpack
the payloads; :class:`Sample` and :class:`Command` convert to and from
:class:`~drivers.base.RawSample` and :class:`~drivers.base.ValveCommand`.

Errors: only :class:`ProtocolError` (a :class:`~drivers.errors.DriverError`), and only for
misuse (a field out of range, a payload too long, feeding a ``str``). Bad bytes on the wire
never raise: the decoder counts them in :attr:`FrameDecoder.counters`.
"""

from __future__ import annotations

import struct
from binascii import crc_hqx
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag
from typing import TYPE_CHECKING, ClassVar

from drivers.base import RawSample, ValveCommand
from drivers.errors import DriverError

if TYPE_CHECKING:
    from drivers.scaling import Scaling

__all__ = [
    "BOARD_TO_HOST",
    "DAC_BITS_RANGE",
    "DAC_FULL_SCALE_V_RANGE",
    "DEFAULT_SAMPLE_PERIOD_US",
    "DEFAULT_WATCHDOG_TIMEOUT_US",
    "HOST_TO_BOARD",
    "LATCHED",
    "MAX_ENCODED_LEN",
    "MAX_ERROR_TEXT",
    "MAX_PAYLOAD",
    "PROTOCOL_VERSION",
    "REFERENCE_DAC_BITS",
    "REFERENCE_DAC_FULL_SCALE_V",
    "BoardKind",
    "Command",
    "Configure",
    "Counters",
    "ErrorCode",
    "ErrorMessage",
    "FaultReset",
    "Frame",
    "FrameDecoder",
    "Hello",
    "HelloAck",
    "Message",
    "MsgType",
    "ProtocolError",
    "Sample",
    "Status",
    "cobs_decode",
    "cobs_encode",
    "crc16",
    "decode_message",
    "encode_frame",
    "seq_distance",
]

PROTOCOL_VERSION = 2  # v2: HELLO_ACK states the board's DAC scale
DEFAULT_WATCHDOG_TIMEOUT_US = 20_000
#: What a board can state in HELLO_ACK: a full scale of ±0.001..65.535 V (u16 mV) in 8..16
#: bits (COMMAND carries i16 codes).
DAC_FULL_SCALE_V_RANGE = (0.001, 65.535)
DAC_BITS_RANGE = (8, 16)
#: The reference board's valve DACs (and the emulator's default): ±10 V in 16 bits.
REFERENCE_DAC_FULL_SCALE_V = 10.0
REFERENCE_DAC_BITS = 16
DEFAULT_SAMPLE_PERIOD_US = 1_000
MAX_ERROR_TEXT = 48  # bytes of ASCII text in an ERROR
MAX_PAYLOAD = 1 + MAX_ERROR_TEXT  # the longest payload (ERROR)
_HEADER = struct.Struct("<BBH")
_CRC = struct.Struct("<H")
HEADER_LEN = _HEADER.size
CRC_LEN = _CRC.size
_MIN_RAW = HEADER_LEN + CRC_LEN
_MAX_RAW = HEADER_LEN + MAX_PAYLOAD + CRC_LEN
#: The longest COBS-encoded frame, delimiter not counted.
MAX_ENCODED_LEN = _MAX_RAW + 1 + _MAX_RAW // 254


class ProtocolError(DriverError):
    """The protocol API was misused (a field out of range, a payload too long, ...)."""


class MsgType(IntEnum):
    """Frame types: host→board below 0x80, board→host from 0x80."""

    HELLO = 0x01
    COMMAND = 0x02
    CONFIGURE = 0x03
    FAULT_RESET = 0x04
    SAMPLE = 0x80
    HELLO_ACK = 0x81
    ERROR = 0x82


HOST_TO_BOARD = frozenset({MsgType.HELLO, MsgType.COMMAND, MsgType.CONFIGURE, MsgType.FAULT_RESET})
BOARD_TO_HOST = frozenset({MsgType.SAMPLE, MsgType.HELLO_ACK, MsgType.ERROR})
#: Types whose layout is frozen across protocol versions (accepted with any header version).
_HANDSHAKE = frozenset({MsgType.HELLO, MsgType.HELLO_ACK})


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


# --- COBS and CRC ------------------------------------------------------------------------


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (canonical form; no delimiter, the result has no 0x00)."""
    out = bytearray()
    segments = bytes(data).split(b"\x00")
    last = len(segments) - 1
    for k, seg in enumerate(segments):
        while len(seg) >= 254:
            out.append(0xFF)
            out += seg[:254]
            seg = seg[254:]
            if not seg and k == last:
                return bytes(out)
        out.append(len(seg) + 1)
        out += seg
    return bytes(out)


def _cobs_decode(data) -> bytes | None:
    """COBS-decode; None if ``data`` is not a valid encoding (never raises)."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        j = i + code
        if code == 0 or j > n:
            return None
        out += data[i + 1 : j]
        if code != 0xFF and j < n:
            out.append(0)
        i = j
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """COBS-decode one encoded block (delimiter stripped).

    Raises
    ------
    ProtocolError
        If ``data`` is not a valid COBS encoding (or contains a 0x00).
    """
    out = None if 0 in data else _cobs_decode(data)
    if out is None:
        raise ProtocolError(f"invalid COBS encoding: {bytes(data).hex(' ')}")
    return out


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF): ``binascii.crc_hqx(data, 0xFFFF)``."""
    return crc_hqx(data, 0xFFFF)


def seq_distance(seq: int, expected: int) -> int:
    """Frames skipped between ``expected`` and ``seq`` (mod 2**16)."""
    return (seq - expected) & 0xFFFF


# --- Frames ------------------------------------------------------------------------------


def encode_frame(
    msg_type: int, seq: int, payload: bytes = b"", *, version: int = PROTOCOL_VERSION
) -> bytes:
    """One frame on the wire: COBS(header | payload | CRC16-LE) followed by 0x00.

    Raises
    ------
    ProtocolError
        If a header field is out of range or the payload is longer than MAX_PAYLOAD.
    """
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes > {MAX_PAYLOAD}")
    try:
        raw = _HEADER.pack(version, msg_type, seq) + payload
    except (struct.error, TypeError) as err:
        raise ProtocolError(
            f"bad frame header (version={version!r}, type={msg_type!r}, seq={seq!r}): {err}"
        ) from err
    raw += _CRC.pack(crc_hqx(raw, 0xFFFF))
    return cobs_encode(raw) + b"\x00"


@dataclass(frozen=True, slots=True)
class Frame:
    """One valid frame as received: header fields and the raw payload."""

    version: int
    type: int
    seq: int
    payload: bytes

    def encode(self) -> bytes:
        """The frame's bytes on the wire (delimiter included)."""
        return encode_frame(self.type, self.seq, self.payload, version=self.version)

    def message(self) -> Message:
        """The payload decoded into its message dataclass."""
        return decode_message(self)


@dataclass(slots=True)
class Counters:
    """What a :class:`FrameDecoder` accepted and dropped."""

    frames: int = 0  # valid frames returned
    bad_cobs: int = 0  # not a valid COBS encoding
    bad_crc: int = 0  # CRC mismatch
    bad_length: int = 0  # too short, too long, or wrong payload length for its type
    bad_version: int = 0  # header version != ours (HELLO/HELLO_ACK excepted)
    unknown_type: int = 0  # type unknown or not expected in this direction
    bad_value: int = 0  # a field value outside its defined set (e.g. arm not 0/1)
    lost: int = 0  # frames missing according to sequence gaps
    seq_resets: int = 0  # sequence went backwards (sender restarted): re-based

    @property
    def dropped(self) -> int:
        """Every frame dropped, whatever the reason."""
        return (
            self.bad_cobs
            + self.bad_crc
            + self.bad_length
            + self.bad_version
            + self.unknown_type
            + self.bad_value
        )

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class FrameDecoder:
    """Streaming decoder: bytes in, in any chunking; valid :class:`Frame` objects out.

    Parameters
    ----------
    accept : iterable of int, optional
        Frame types accepted (default: every known type); others count as unknown_type.
        A host uses :data:`BOARD_TO_HOST`, a board (emulator) :data:`HOST_TO_BOARD`.
    version : int
        The protocol version spoken; other versions are dropped (bad_version), except
        HELLO and HELLO_ACK, whose layout is the same in every version.
    """

    __slots__ = ("_accept", "_buf", "_expected", "_skip", "_version", "counters")

    def __init__(self, accept=None, *, version: int = PROTOCOL_VERSION) -> None:
        self._accept = frozenset(MsgType) if accept is None else frozenset(accept)
        if not self._accept <= frozenset(MsgType):
            raise ProtocolError(f"unknown frame types in accept: {set(self._accept)}")
        self._version = version
        self._buf = bytearray()
        self._skip = False  # inside an over-long frame: discard up to the next 0x00
        self._expected: int | None = None
        self.counters = Counters()

    def reset(self) -> None:
        """Forget buffered bytes and the sequence baseline (counters are kept)."""
        self._buf.clear()
        self._skip = False
        self._expected = None

    def rebase(self) -> None:
        """Forget the sequence baseline only: the next frame starts a new count (frames a
        full buffer threw away before it are not a gap)."""
        self._expected = None

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes; return the frames completed by them, in order.

        Raises
        ------
        ProtocolError
            Only if ``data`` is not bytes-like (misuse), never for bad bytes.
        """
        if not isinstance(data, bytes | bytearray | memoryview):
            raise ProtocolError(f"feed() needs bytes, not {type(data).__name__}")
        if self._skip:
            cut = bytes(data).find(0)
            if cut < 0:
                return []
            data = data[cut + 1 :]
            self._skip = False
        buf = self._buf
        buf += data
        frames: list[Frame] = []
        if 0 in data:
            parts = buf.split(b"\x00")
            self._buf = buf = parts.pop()
            for part in parts:
                if part:
                    frame = self._decode(part)
                    if frame is not None:
                        frames.append(frame)
        if len(buf) > MAX_ENCODED_LEN:
            self.counters.bad_length += 1
            buf.clear()
            self._skip = True
        return frames

    def _decode(self, part) -> Frame | None:
        c = self.counters
        if len(part) > MAX_ENCODED_LEN:
            c.bad_length += 1
            return None
        raw = _cobs_decode(part)
        if raw is None:
            c.bad_cobs += 1
            return None
        n = len(raw)
        if n < _MIN_RAW:
            c.bad_length += 1
            return None
        if crc_hqx(raw[:-2], 0xFFFF) != raw[-2] | raw[-1] << 8:
            c.bad_crc += 1
            return None
        version, msg_type, seq = _HEADER.unpack_from(raw)
        if msg_type not in self._accept:
            c.unknown_type += 1
            return None
        if version != self._version and msg_type not in _HANDSHAKE:
            c.bad_version += 1
            return None
        plen = n - _MIN_RAW
        fixed = _PAYLOAD_LEN[msg_type]
        if version != self._version:
            fixed = -1  # a foreign handshake frame: only its first byte (version) is ours
        if (plen != fixed) if fixed >= 0 else not (1 <= plen <= MAX_PAYLOAD):
            c.bad_length += 1
            return None
        payload = raw[HEADER_LEN:-2]
        if msg_type == MsgType.COMMAND and payload[4] > 1:
            c.bad_value += 1
            return None
        # Sequence: re-based on the first frame and on every handshake frame.
        expected = self._expected
        if expected is not None and msg_type not in _HANDSHAKE:
            gap = (seq - expected) & 0xFFFF
            if gap:
                if gap < 0x8000:
                    c.lost += gap
                else:
                    c.seq_resets += 1
        self._expected = (seq + 1) & 0xFFFF
        c.frames += 1
        return Frame(version, msg_type, seq, payload)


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


def decode_message(frame: Frame) -> Message:
    """The message dataclass of a frame's payload.

    Raises
    ------
    ProtocolError
        If the frame's type is unknown or its payload does not fit the type (a frame
        from :class:`FrameDecoder` always fits).
    """
    cls = _MESSAGES.get(frame.type)
    if cls is None:
        raise ProtocolError(f"unknown frame type 0x{frame.type:02x}")
    return cls.unpack(frame.payload)
