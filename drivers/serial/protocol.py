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

The code is in three modules, all re-exported here: :mod:`drivers.serial.framing` (the
frame header, COBS, CRC, :func:`encode_frame`, :class:`MsgType`, :class:`ProtocolError`),
:mod:`drivers.serial.messages` (the message dataclasses and their codes) and this one (the
receive side: :class:`Frame`, :class:`Counters`, :class:`FrameDecoder`,
:func:`decode_message`).
"""

from __future__ import annotations

from binascii import crc_hqx
from dataclasses import dataclass, fields

from drivers.serial.framing import (
    _HANDSHAKE,
    _HEADER,
    _MIN_RAW,
    BOARD_TO_HOST,
    CRC_LEN,  # noqa: F401  (re-exported: importable from here before the split)
    HEADER_LEN,
    HOST_TO_BOARD,
    MAX_ENCODED_LEN,
    MAX_ERROR_TEXT,
    MAX_PAYLOAD,
    PROTOCOL_VERSION,
    MsgType,
    ProtocolError,
    _cobs_decode,
    cobs_decode,
    cobs_encode,
    crc16,
    encode_frame,
    seq_distance,
)
from drivers.serial.messages import (
    _MESSAGES,
    _PAYLOAD_LEN,
    DAC_BITS_RANGE,
    DAC_FULL_SCALE_V_RANGE,
    DEFAULT_SAMPLE_PERIOD_US,
    DEFAULT_WATCHDOG_TIMEOUT_US,
    LATCHED,
    REFERENCE_DAC_BITS,
    REFERENCE_DAC_FULL_SCALE_V,
    BoardKind,
    Command,
    Configure,
    ErrorCode,
    ErrorMessage,
    FaultReset,
    Hello,
    HelloAck,
    Message,
    Sample,
    Status,
    _Message,  # noqa: F401  (re-exported, as CRC_LEN)
)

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

# --- Frames ------------------------------------------------------------------------------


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
