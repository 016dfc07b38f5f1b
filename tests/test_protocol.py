"""The I/O board serial protocol: framing, CRC, messages, the streaming decoder."""

from __future__ import annotations

import itertools
import re
from binascii import crc_hqx
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import RawSample, ValveCommand
from drivers.errors import DriverError
from drivers.scaling import Scaling
from drivers.serial import protocol as p
from drivers.serial.protocol import (
    BOARD_TO_HOST,
    HOST_TO_BOARD,
    Command,
    Configure,
    ErrorMessage,
    FaultReset,
    Frame,
    FrameDecoder,
    Hello,
    HelloAck,
    MsgType,
    ProtocolError,
    Sample,
    Status,
    cobs_decode,
    cobs_encode,
    crc16,
    encode_frame,
)
from hopper_rt.config import load_config

SCALING = Scaling(load_config().rig.scaling)
DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
FAST = settings(max_examples=150, deadline=None)

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
i16 = st.integers(-(2**15), 2**15 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)

messages = st.one_of(
    st.builds(Hello, u8),
    st.builds(HelloAck, u8, u32, u16, u32, u16, u8, u8),
    st.builds(Sample, u32, u16, i32, i32, u16, i16, u16),
    st.builds(Command, i16, i16, st.integers(0, 1)),
    st.builds(Configure, u32, u32),
    st.just(FaultReset()),
    st.builds(
        ErrorMessage,
        u8,
        st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=p.MAX_ERROR_TEXT),
    ),
)
wire_frames = st.builds(lambda m, seq: m.encode(seq), messages, u16)


def chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    bounds = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(bounds)]


def feed_all(decoder: FrameDecoder, chunks: list[bytes]) -> list[Frame]:
    out: list[Frame] = []
    for chunk in chunks:
        out += decoder.feed(chunk)
    return out


def assert_valid(frame: Frame) -> None:
    raw = cobs_decode(frame.encode()[:-1])
    assert crc_hqx(raw[:-2], 0xFFFF) == int.from_bytes(raw[-2:], "little")
    assert raw[4:-2] == frame.payload
    frame.message()  # a yielded frame always decodes


# --- COBS and CRC --------------------------------------------------------------------------


def test_crc_is_ccitt_false():
    assert crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize(
    ("raw", "encoded"),
    [
        (b"", b"\x01"),
        (b"\x00", b"\x01\x01"),
        (b"\x00\x00", b"\x01\x01\x01"),
        (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
        (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
        (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
        (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
    ],
)
def test_cobs_known_vectors(raw, encoded):
    assert cobs_encode(raw) == encoded
    assert cobs_decode(encoded) == raw


@FAST
@given(st.binary(max_size=1200))
def test_cobs_round_trip_no_zero_bounded_overhead(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(data) + 1 <= len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


@pytest.mark.parametrize("bad", [b"\x00", b"\x05\x01\x02", b"\x02", b"\x03\x01\x00"])
def test_cobs_decode_rejects_invalid(bad):
    with pytest.raises(ProtocolError):
        cobs_decode(bad)


def test_protocol_error_is_a_driver_error():
    assert issubclass(ProtocolError, DriverError)


# --- Messages --------------------------------------------------------------------------------


@FAST
@given(messages, u16)
def test_every_message_round_trips(msg, seq):
    wire = msg.encode(seq)
    assert wire.endswith(b"\x00") and 0 not in wire[:-1]
    assert len(wire) <= p.MAX_ENCODED_LEN + 1
    (frame,) = FrameDecoder().feed(wire)
    assert (frame.type, frame.seq, frame.version) == (msg.TYPE, seq, p.PROTOCOL_VERSION)
    assert frame.message() == msg
    assert type(msg).unpack(msg.pack()) == msg
    assert frame.encode() == wire


@pytest.mark.parametrize(
    ("msg", "wire_len"),
    [
        (Hello(), 9),
        (HelloAck(2, 7, 0x0102, 1000, 10_000, 16, 1), 23),
        (Command(0, 0, 0), 13),
        (Configure(), 16),
        (FaultReset(), 8),
        (Sample(0, 0, 0, 0, 0, 0, 0), 28),
        (ErrorMessage(1, ""), 9),
        (ErrorMessage(1, "x" * p.MAX_ERROR_TEXT), 57),
    ],
)
def test_wire_lengths_match_the_budget_table(msg, wire_len):
    assert len(msg.encode(1)) == wire_len


def test_sample_to_and_from_raw_sample():
    s = Sample(123456, 41, 1000, -2000, 2048, -16, int(Status.ARMED | Status.CMD_STALE))
    raw = s.to_raw(42)
    assert raw == RawSample(123456, 42, 1000, -2000, 2048, -16, 0x11)
    assert Sample.from_raw(raw, cmd_seq_echo=41) == s
    (frame,) = FrameDecoder().feed(Sample.from_raw(raw, 41).encode(raw.seq))
    assert frame.message().to_raw(frame.seq) == raw


def test_command_to_and_from_valve_command():
    cmd = Command.from_valve(ValveCommand(1.0, -2.5, True), SCALING)
    assert (cmd.hip_code, cmd.knee_code, cmd.arm) == (
        SCALING.dac_code(1.0),
        SCALING.dac_code(-2.5),
        1,
    )
    back = cmd.to_valve(SCALING)
    assert back.armed
    assert abs(back.hip_v - 1.0) <= SCALING.dac_lsb_v / 2 + 1e-12
    assert abs(back.knee_v + 2.5) <= SCALING.dac_lsb_v / 2 + 1e-12
    assert Command.from_valve(ValveCommand(50.0, -50.0, False), SCALING) == Command(
        32767, -32768, 0
    )
    assert Command.from_valve(ValveCommand.safe(), SCALING) == Command(0, 0, 0)


@pytest.mark.parametrize(
    "call",
    [
        lambda: Command(0, 0, 2).pack(),
        lambda: Command(40000, 0, 1).pack(),
        lambda: Sample(-1, 0, 0, 0, 0, 0, 0).pack(),
        lambda: ErrorMessage(1, "x" * (p.MAX_ERROR_TEXT + 1)).pack(),
        lambda: ErrorMessage(300, "").pack(),
        lambda: encode_frame(MsgType.SAMPLE, 70000, b""),
        lambda: encode_frame(300, 0, b""),
        lambda: encode_frame(MsgType.ERROR, 0, b"x" * (p.MAX_PAYLOAD + 1)),
        lambda: Sample.unpack(b"\x00" * 3),
        lambda: p.decode_message(Frame(1, 0x55, 0, b"")),
        lambda: FrameDecoder().feed("text"),  # type: ignore[arg-type]
        lambda: FrameDecoder(accept={0x55}),
    ],
)
def test_misuse_raises_protocol_error(call):
    with pytest.raises(ProtocolError):
        call()


# --- The worked example in docs/protocol.md ----------------------------------------------------


def _doc_hex(label: str) -> bytes:
    m = re.search(rf"^{label}\s*:\s*([0-9a-f ]+)$", DOC.read_text(), re.MULTILINE)
    assert m, f"no '{label} :' line in {DOC}"
    return bytes.fromhex(m.group(1))


def test_worked_example_matches_the_doc():
    sample = Sample(123456, 41, 1000, -2000, 2048, -16, int(Status.ARMED))
    wire = sample.encode(42)
    assert wire == _doc_hex("wire")
    raw = _doc_hex("raw")
    assert cobs_decode(wire[:-1]) == raw
    assert int.from_bytes(raw[-2:], "little") == crc16(raw[:-2]) == 0xD593
    (frame,) = FrameDecoder(BOARD_TO_HOST).feed(_doc_hex("wire"))
    assert frame.message() == sample and frame.seq == 42


# --- The streaming decoder: counters -----------------------------------------------------------


def _raw_frame(version, msg_type, seq, payload) -> bytes:
    raw = bytes([version, msg_type]) + seq.to_bytes(2, "little") + payload
    return raw + crc16(raw).to_bytes(2, "little")


def _wire(raw: bytes) -> bytes:
    return cobs_encode(raw) + b"\x00"


V = p.PROTOCOL_VERSION
SAMPLE_PAYLOAD = Sample(1, 2, 3, 4, 5, 6, 0).pack()


@pytest.mark.parametrize(
    ("wire", "counter"),
    [
        (b"\x05\x01\x02\x00", "bad_cobs"),
        (_wire(b"\x01\x80\x00"), "bad_length"),
        (_wire(_raw_frame(V, 0x80, 0, SAMPLE_PAYLOAD)[:-1] + b"\x00"), "bad_crc"),
        (_wire(_raw_frame(V, 0x55, 0, b"")), "unknown_type"),
        (_wire(_raw_frame(V, MsgType.COMMAND, 0, Command(0, 0, 1).pack())), "unknown_type"),
        (_wire(_raw_frame(V + 1, MsgType.SAMPLE, 0, SAMPLE_PAYLOAD)), "bad_version"),
        (_wire(_raw_frame(V, MsgType.SAMPLE, 0, SAMPLE_PAYLOAD[:-1])), "bad_length"),
        (_wire(_raw_frame(V, MsgType.ERROR, 0, b"")), "bad_length"),
        (b"\x01" * (p.MAX_ENCODED_LEN + 1) + b"\x00", "bad_length"),
    ],
)
def test_each_kind_of_bad_frame_is_dropped_and_counted(wire, counter):
    dec = FrameDecoder(BOARD_TO_HOST)
    good = Sample(9, 9, 9, 9, 9, 9, 0).encode(7)
    assert [f.seq for f in dec.feed(wire + good)] == [7]
    counts = dec.counters.as_dict()
    assert counts[counter] == 1
    assert dec.counters.dropped == 1 and dec.counters.frames == 1


def test_bad_arm_value_is_dropped_on_the_board_side():
    dec = FrameDecoder(HOST_TO_BOARD)
    bad = _wire(_raw_frame(V, MsgType.COMMAND, 0, b"\x00\x00\x00\x00\x02"))
    assert dec.feed(bad) == []
    assert dec.counters.bad_value == 1


def test_handshake_frames_pass_with_another_version():
    dec = FrameDecoder(BOARD_TO_HOST)
    ack = _wire(_raw_frame(7, MsgType.HELLO_ACK, 0, HelloAck(7, 1, 2, 1000, 10_000, 16).pack()))
    (frame,) = dec.feed(ack)
    assert frame.version == 7 and frame.message().protocol_version == 7


def test_overlong_garbage_is_skipped_to_the_next_delimiter():
    dec = FrameDecoder()
    good = Sample(1, 1, 1, 1, 1, 1, 0).encode(3)
    frames = []
    for _ in range(50):  # 5000 bytes without a delimiter, in chunks
        frames += dec.feed(b"\x7f" * 100)
    assert len(dec._buf) <= p.MAX_ENCODED_LEN
    frames += dec.feed(b"\x7f\x00" + good)
    assert [f.seq for f in frames] == [3]
    assert dec.counters.bad_length == 1


def test_sequence_gaps_wrap_and_resets():
    dec = FrameDecoder()
    s = Sample(0, 0, 0, 0, 0, 0, 0)
    for seq in (65534, 65535, 0, 3, 4):  # 1, 2 missing across the wrap
        dec.feed(s.encode(seq))
    assert dec.counters.lost == 2 and dec.counters.seq_resets == 0
    dec.feed(s.encode(1))  # backwards: the sender restarted
    assert dec.counters.seq_resets == 1
    dec.feed(s.encode(2))
    assert dec.counters.lost == 2
    dec.feed(HelloAck(2, 1, 1, 1000, 10_000, 16).encode(500))  # handshake re-bases, no count
    dec.feed(s.encode(501))
    assert (dec.counters.lost, dec.counters.seq_resets) == (2, 1)


def test_empty_frames_between_delimiters_are_ignored():
    dec = FrameDecoder()
    good = FaultReset().encode(1)
    assert len(dec.feed(b"\x00\x00" + good + b"\x00\x00")) == 1
    assert dec.counters.dropped == 0


# --- The streaming decoder: properties -------------------------------------------------------


@FAST
@given(st.binary(max_size=600), st.lists(st.integers(0, 10_000), max_size=20))
def test_random_bytes_never_raise_nor_yield_bad_frames(data, cuts):
    dec = FrameDecoder()
    for frame in feed_all(dec, chunked(data, cuts)):
        assert_valid(frame)


@FAST
@given(
    st.lists(wire_frames, min_size=1, max_size=8),
    st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 7)), max_size=12),
    st.lists(st.integers(0, 10_000), max_size=8),
    st.lists(st.integers(0, 10_000), max_size=20),
)
def test_corrupted_truncated_concatenated_frames(frames, flips, cuts_trunc, cuts):
    stream = bytearray(b"".join(frames))
    for pos, bit in flips:
        stream[pos % len(stream)] ^= 1 << bit
    for cut in cuts_trunc:  # truncation: delete a span
        a = cut % len(stream)
        del stream[a : a + cut % 9]
        if not stream:
            break
    dec = FrameDecoder()
    out = feed_all(dec, chunked(bytes(stream), cuts))
    for frame in out:
        assert_valid(frame)
    assert dec.counters.frames == len(out)
    if not flips and not cuts_trunc:
        assert [f.encode() for f in out] == frames
        assert dec.counters.dropped == 0


@FAST
@given(
    st.lists(st.tuples(wire_frames, st.binary(max_size=80)), min_size=1, max_size=8),
    st.lists(st.integers(0, 10_000), max_size=20),
)
def test_valid_frames_mixed_with_garbage_are_all_recovered(pairs, cuts):
    # Garbage ends in a delimiter, so it cannot merge with the next frame.
    stream = b"".join(g + b"\x00" + f for f, g in pairs)
    dec = FrameDecoder()
    out = feed_all(dec, chunked(stream, cuts))
    for frame in out:
        assert_valid(frame)
    wires = [f.encode() for f in out]
    it = iter(wires)
    assert all(any(w == f for w in it) for f, _ in pairs)  # every frame, in order
    assert dec.counters.frames == len(out)


@FAST
@given(st.lists(wire_frames, min_size=1, max_size=6), st.data())
def test_dropped_frames_are_counted(frames, data):
    bad = data.draw(st.lists(st.integers(0, len(frames) - 1), unique=True))
    stream = bytearray()
    for k, frame in enumerate(frames):
        if k in bad:  # corrupt one payload/CRC byte; the frame stays delimited
            raw = bytearray(cobs_decode(frame[:-1]))
            raw[-1] ^= 0xA5
            frame = cobs_encode(bytes(raw)) + b"\x00"
        stream += frame
    dec = FrameDecoder()
    out = dec.feed(bytes(stream))
    assert len(out) == len(frames) - len(bad)
    assert dec.counters.bad_crc == len(bad) == dec.counters.dropped
