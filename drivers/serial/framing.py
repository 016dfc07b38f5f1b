"""The byte layer of the I/O board's serial protocol (spec: ``docs/protocol.md``, section 2):
the frame header, COBS, the CRC and :func:`encode_frame`, with the frame types
(:class:`MsgType`) and :class:`ProtocolError`.

Wire format of one frame::

    COBS( header | payload | crc16_le ) 0x00

    header  = version u8, type u8, seq u16      (little-endian, ``<BBH``)
    crc16   = binascii.crc_hqx(header + payload, 0xFFFF)   (CRC-16/CCITT-FALSE)

The streaming decoder (:class:`~drivers.serial.protocol.FrameDecoder`) is in
:mod:`drivers.serial.protocol`, the payloads in :mod:`drivers.serial.messages`.
"""

from __future__ import annotations

import struct
from binascii import crc_hqx
from enum import IntEnum

from drivers.errors import DriverError

__all__ = [
    "BOARD_TO_HOST",
    "CRC_LEN",
    "HEADER_LEN",
    "HOST_TO_BOARD",
    "MAX_ENCODED_LEN",
    "MAX_ERROR_TEXT",
    "MAX_PAYLOAD",
    "PROTOCOL_VERSION",
    "MsgType",
    "ProtocolError",
    "cobs_decode",
    "cobs_encode",
    "crc16",
    "encode_frame",
    "seq_distance",
]

PROTOCOL_VERSION = 2  # v2: HELLO_ACK states the board's DAC scale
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

