"""The serial backend over pyserial's ``loop://`` against a scripted board.

``LoopBoard`` sits behind ``loop://``: it decodes what the host writes (the host's own
frames are not echoed back) and answers with the frames each test scripts, so every byte
the host sends and every frame it receives is known: the handshake and COMMANDs bit for
bit, and each link-health rule (bad-frame bursts, sequence gaps, stale samples, COMMANDs
not echoed, latched board faults, a board restart, link loss) one by one.
"""

from __future__ import annotations

import dataclasses
import struct
import time

import pytest

serial = pytest.importorskip("serial")

from drivers.base import ValveCommand  # noqa: E402
from drivers.errors import DriverError  # noqa: E402
from drivers.scaling import Scaling  # noqa: E402
from drivers.serial.backend import LinkFault, SerialBackend  # noqa: E402
from drivers.serial.protocol import (  # noqa: E402
    HOST_TO_BOARD,
    PROTOCOL_VERSION,
    Command,
    Configure,
    FaultReset,
    FrameDecoder,
    Hello,
    HelloAck,
    MsgType,
    Sample,
    Status,
    encode_frame,
)
from hopper_rt.config import load_config  # noqa: E402

CONFIG = load_config()
LINK = CONFIG.serial


class LoopBoard:
    """A scripted board behind ``loop://`` (see the module docstring).

    Each COMMAND is answered by :meth:`reply` (default: one good SAMPLE echoing it);
    ``auto = False`` leaves the answering to the test.
    """

    def __init__(self, monkeypatch) -> None:
        self.host_bytes = bytearray()
        self.frames = []
        self.decoder = FrameDecoder(HOST_TO_BOARD)
        self.seq = 0
        self.board_us = 0
        self.auto = True
        self.ignore = 0  # COMMANDs to leave unanswered
        self.armed: dict[int, bool] = {}  # COMMAND seq -> its arm flag
        real = serial.serial_for_url

        def open_port(url, **kwargs):
            port = real(url, **kwargs)
            self._inject = port.write
            port.write = self._host_wrote
            return port

        monkeypatch.setattr(serial, "serial_for_url", open_port)

    def _host_wrote(self, data) -> int:
        self.host_bytes += data
        for frame in self.decoder.feed(bytes(data)):
            self.frames.append(frame)
            if frame.type in (MsgType.HELLO, MsgType.CONFIGURE):
                if frame.type == MsgType.HELLO:
                    self.seq = 0
                self.send(HelloAck(PROTOCOL_VERSION, 0xB0A2D001, 0x0100, 1000, 10_000, 16))
            elif frame.type == MsgType.COMMAND:
                self.armed[frame.seq] = Command.unpack(frame.payload).arm == 1
                if self.ignore:
                    self.ignore -= 1  # lost on the way: no answer
                elif self.auto:
                    self.sample(echo=frame.seq)
        return len(data)

    def send(self, msg, *, seq: int | None = None) -> bytes:
        wire = msg.encode(self.seq if seq is None else seq)
        self.seq = (self.seq if seq is None else seq) + 1 & 0xFFFF
        self._inject(wire)
        return wire

    def sample(self, *, echo: int, status: int | None = None, dt_us: int = 1000,
               seq: int | None = None) -> bytes:
        """A SAMPLE echoing COMMAND ``echo``; ``status`` by default ARMED as that COMMAND
        said, as a real board reports it."""
        if status is None:
            status = Status.ARMED if self.armed.get(echo, False) else 0
        self.board_us += dt_us  # the board's u32 clock wraps
        return self.send(Sample(self.board_us & 0xFFFFFFFF, echo, 1000, -2000, 32768, 2048,
                                status), seq=seq)

    def last_command_seq(self) -> int:
        return [f for f in self.frames if f.type == MsgType.COMMAND][-1].seq


@pytest.fixture
def board(monkeypatch):
    return LoopBoard(monkeypatch)


def _active(**overrides) -> SerialBackend:
    """An active backend on ``loop://``. The stale-sample rule compares wall-clock ages
    with 4 ms, which a busy machine's scheduler can exceed between any two lines of a
    test: it is off unless a test asks for it (the one that tests it does)."""
    overrides.setdefault("stale_age_s", 0.0)
    backend = SerialBackend(CONFIG, port="loop://", **overrides)
    backend.configure()
    backend.activate()
    return backend


def test_the_handshake_and_commands_bit_for_bit(board):
    backend = _active()
    period = round(1e6 / CONFIG.loop.rate_hz)
    expected = (b"\x00" + Hello(PROTOCOL_VERSION).encode(0)
                + Configure(round(LINK.watchdog_timeout_s * 1e6), period).encode(1)
                + FaultReset().encode(2))
    assert bytes(board.host_bytes) == expected  # no COMMAND yet: the watchdog waits
    assert backend.board.board_id == 0xB0A2D001
    raw = backend.read()  # nothing streamed: a null, disarmed COMMAND asks for a SAMPLE
    assert bytes(board.host_bytes) == expected + Command(0, 0, 0).encode(3)
    assert (raw.board_time_us, raw.hip_counts, raw.knee_counts) == (1000, 1000, -2000)
    before = len(board.host_bytes)
    backend.write(ValveCommand(2.5, -1.0, armed=True))
    scaling = Scaling(CONFIG.rig.scaling)
    assert bytes(board.host_bytes[before:]) == Command(
        scaling.dac_code(2.5), scaling.dac_code(-1.0), 1).encode(4)
    before = len(board.host_bytes)
    backend.write(ValveCommand(2.5, -1.0, armed=False))  # disarmed: null codes, arm 0
    assert bytes(board.host_bytes[before:]) == Command(0, 0, 0).encode(5)
    backend.read()  # the newest of the two SAMPLEs waiting: it echoes COMMAND 5
    assert backend.link_stats["stale"] == 1
    rtt = backend.rtt
    assert len(rtt) == 2 and 0 < rtt.percentile(0.0) <= rtt.max_us < 1e6
    backend.close()


def test_nobody_on_loop_is_one_line(monkeypatch):
    with pytest.raises(DriverError) as info:
        SerialBackend(CONFIG, port="loop://", handshake_timeout_s=0.01,
                      hello_attempts=2).configure()
    msg = str(info.value)
    assert "\n" not in msg and "no HELLO_ACK" in msg and "loop://" in msg
    assert "2 HELLO(s)" in msg


def test_an_unknown_option_is_one_line():
    with pytest.raises(DriverError, match="serial: unknown option"):
        SerialBackend(CONFIG, port="loop://", timeout=1)


class HostClock:
    """The backend's clock, injected: 10 µs per reading (a test's few hundred readings
    stay far inside a 100 ms window, and a wait for the board's echo still ends), plus
    what a test adds with :meth:`advance`. A bad-frame window on the wall clock would let
    a busy machine's pause between two lines of a test split a burst."""

    def __init__(self) -> None:
        self.t = 1000.0

    def monotonic(self) -> float:
        self.t += 1e-5
        return self.t

    def advance(self, s: float) -> None:
        self.t += s


@pytest.fixture
def host_clock(monkeypatch) -> HostClock:
    import types

    import drivers.serial.backend as backend_module

    clock = HostClock()
    monkeypatch.setattr(backend_module, "time",
                        types.SimpleNamespace(monotonic=clock.monotonic, sleep=time.sleep))
    return clock


def _corrupt(wire: bytes) -> bytes:
    body = bytearray(wire)
    body[5] ^= 0x40 if body[5] != 0x40 else 0x41  # a byte inside the COBS body
    return bytes(body)


def test_isolated_bad_frames_are_tolerated_a_burst_is_a_fault(board, host_clock):
    backend = _active()
    backend.read()
    board.auto = False
    for _ in range(LINK.bad_frame_limit - 1):  # one corrupt frame before each good one
        backend.write(ValveCommand.safe())
        board._inject(_corrupt(Sample(0, 0, 0, 0, 0, 0, 0).encode(999)))
        board.sample(echo=board.last_command_seq())
        backend.read()
    stats = backend.link_stats
    assert stats["bad_crc"] + stats["bad_cobs"] == LINK.bad_frame_limit - 1
    backend.write(ValveCommand.safe())
    board._inject(_corrupt(Sample(0, 0, 0, 0, 0, 0, 0).encode(999)))
    board.sample(echo=board.last_command_seq())
    with pytest.raises(LinkFault, match=f"burst of bad frames: {LINK.bad_frame_limit} within"):
        backend.read()
    backend.close()


def test_a_sequence_gap_counts_its_lost_frames(board, host_clock):
    backend = _active()
    backend.read()
    board.auto = False
    backend.write(ValveCommand.safe())
    board.sample(echo=board.last_command_seq(), seq=board.seq + LINK.bad_frame_limit - 1)
    raw = backend.read()
    stats = backend.link_stats
    assert stats["lost"] == LINK.bad_frame_limit - 1 and stats["seq_gaps"] == 1
    assert raw.seq == LINK.bad_frame_limit  # the extended sequence counts the lost ones
    backend.write(ValveCommand.safe())
    board.sample(echo=board.last_command_seq(), seq=board.seq + 1)
    with pytest.raises(LinkFault, match="burst of bad frames"):
        backend.read()


@pytest.mark.parametrize("lockstep", [False, True])
def test_a_lockstep_board_counts_bad_frames_on_board_time(board, host_clock, lockstep):
    """A lockstep board's clock is this host's pace: bad frames one board tick apart are
    one burst however long this host was descheduled between them (here 10 s); against
    a free-running board the wall clock's window has moved on by then. Nor is a lockstep
    board's SAMPLE ever stale."""
    backend = _active(lockstep=lockstep)
    assert backend.lockstep is lockstep
    backend.read()
    board.auto = False
    for k in range(LINK.bad_frame_limit):
        backend.write(ValveCommand.safe())
        board._inject(_corrupt(Sample(0, 0, 0, 0, 0, 0, 0).encode(999)))
        board.sample(echo=board.last_command_seq())
        if k < LINK.bad_frame_limit - 1:
            backend.read()
    host_clock.advance(10.0)
    if lockstep:
        with pytest.raises(LinkFault, match=f"burst of bad frames: {LINK.bad_frame_limit}"):
            backend.read()
    else:
        backend.read()  # tolerated: one bad frame within the window's 100 ms
    stale = SerialBackend(CONFIG, port="loop://", lockstep=True, stale_age_s=0.004)
    assert stale.link.stale_age_s == 0.0


def test_a_stale_sample_is_a_fault(board, monkeypatch):
    """The host's clock is injected: a busy machine cannot make the warm-up stale, and the
    16 ms the sample waits are exactly 16 ms."""
    import types

    import drivers.serial.backend as backend_module

    now = [1000.0]
    fake = types.SimpleNamespace(monotonic=lambda: now[0], sleep=time.sleep)
    monkeypatch.setattr(backend_module, "time", fake)
    backend = _active(stale_age_s=LINK.stale_age_s)
    for _ in range(20):  # the best latency: immediate
        backend.read()
        backend.write(ValveCommand.safe())
        now[0] += 0.001  # one tick of host time per board tick
    board.auto = False
    now[0] += 4 * LINK.stale_age_s  # the board's clock says 1 ms passed; 16 ms did
    board.sample(echo=board.last_command_seq())
    with pytest.raises(LinkFault, match=r"stale sample: \d+\.\d ms old when used"):
        backend.read()


def test_commands_the_board_never_echoes_are_a_fault(board):
    backend = _active()
    backend.read()
    board.auto = False
    echo = board.last_command_seq()
    for k in range(LINK.cmd_loss_limit):
        backend.write(ValveCommand.safe())
        board.sample(echo=echo)  # the board applies none of them
        if k < LINK.cmd_loss_limit - 1:
            backend.read()
    with pytest.raises(LinkFault, match=f"none of our last {LINK.cmd_loss_limit} COMMANDs"):
        backend.read()


def test_a_latched_board_fault_is_a_fault(board):
    backend = _active()
    backend.read()
    board.auto = False
    backend.write(ValveCommand.safe())
    board.sample(echo=board.last_command_seq(), status=Status.WATCHDOG_TRIPPED)
    with pytest.raises(LinkFault, match="the board reports WATCHDOG_TRIPPED"):
        backend.read()


def test_a_board_restart_is_a_fault(board):
    backend = _active()
    backend.read()
    board.auto = False
    backend.write(ValveCommand.safe())
    board.send(HelloAck(PROTOCOL_VERSION, 0xB0A2D001, 0x0100, 1000, 10_000, 16), seq=0)
    with pytest.raises(LinkFault, match="restarted its session"):
        backend.read()


def test_link_loss_within_the_link_timeout(board):
    backend = _active(link_timeout_s=0.01)
    backend.read()
    board.auto = False
    backend.write(ValveCommand.safe())
    with pytest.raises(LinkFault, match="within 10 ms") as info:
        backend.read()
    assert "link lost" in str(info.value) and "\n" not in str(info.value)


def test_the_link_record_carries_the_counters(board):
    backend = _active()
    for _ in range(10):
        backend.read()
        backend.write(ValveCommand.safe())
    record = backend.link_record()
    assert record.samples == 10 and record.bad_frames == 0 and record.lost_frames == 0
    assert record.t_s == pytest.approx(0.010)
    assert 0 < record.rtt_p50_us <= record.rtt_p99_us <= record.rtt_max_us
    again = backend.link_record()  # latencies are per window
    assert again.samples == 10 and again.rtt_max_us != again.rtt_max_us  # NaN: none


def test_close_repeats_the_safe_command_until_the_board_confirms(board):
    backend = _active()
    backend.read()
    backend.write(ValveCommand(1.0, 1.0, armed=True))
    backend.read()
    board.ignore = 3  # the close's first safe COMMANDs are lost
    before = len([f for f in board.frames if f.type == MsgType.COMMAND])
    backend.close()
    assert backend.disarm_confirmed is True
    safe = [f for f in board.frames if f.type == MsgType.COMMAND][before:]
    assert len(safe) == 4 and all(f.payload == Command(0, 0, 0).pack() for f in safe)


def test_close_gives_up_after_the_watchdog_timeout(board):
    backend = _active(watchdog_timeout_s=0.02)
    backend.read()
    board.auto = False  # the board is gone
    t0 = time.monotonic()
    backend.close()
    waited = time.monotonic() - t0
    assert backend.disarm_confirmed is False
    assert waited >= 0.02  # the board's watchdog has acted by then


def test_what_was_streamed_before_the_first_tick_is_not_this_runs_data(board):
    """Between the handshake and the loop's first tick the board streams on; a full
    buffer can cut frames. The first read keeps the newest SAMPLE, counts nothing bad."""
    backend = _active()
    for _ in range(3 * LINK.bad_frame_limit):
        board._inject(_corrupt(Sample(0, 0, 0, 0, 0, 0, 0).encode(999)))
        board.sample(echo=0)
    raw = backend.read()
    assert raw.board_time_us == board.board_us  # the newest
    backend.write(ValveCommand.safe())
    backend.read()
    assert backend.link_stats["stale"] == 0


def test_a_corrupt_frame_counts_once_though_it_leaves_a_gap(board):
    """A damaged SAMPLE with a real sequence number is dropped, and the next one shows a
    gap of one: one bad frame, not two, so limit - 1 of them are still tolerated."""
    backend = _active()
    backend.read()
    board.auto = False
    for _ in range(LINK.bad_frame_limit - 1):
        backend.write(ValveCommand.safe())
        seq = board.seq
        board._inject(_corrupt(Sample(board.board_us, 0, 0, 0, 0, 0, 1).encode(seq)))
        board.seq += 1
        board.sample(echo=board.last_command_seq())
        backend.read()
    stats = backend.link_stats
    assert stats["dropped"] == stats["lost"] == LINK.bad_frame_limit - 1


def test_superseded_samples_keep_the_sequence_count(board):
    backend = _active()
    first = backend.read()
    board.auto = False
    backend.write(ValveCommand.safe())
    for _ in range(4):
        board.sample(echo=board.last_command_seq())
    raw = backend.read()
    assert raw.seq == first.seq + 4 and backend.link_stats["stale"] == 3


def test_the_rtt_histogram_percentiles():
    from drivers.serial.health import RttHistogram

    hist = RttHistogram()
    for us in range(1, 1001):  # 1..1000 µs
        hist.add(float(us))
    assert hist.percentile(0.5) == pytest.approx(500, abs=10)
    assert hist.percentile(0.99) == pytest.approx(990, abs=10)
    assert hist.max_us == 1000.0 and len(hist) == 1000
    hist.add(5e6)  # beyond the last bin: counted, and the maximum
    assert hist.max_us == 5e6 and hist.percentile(1.0) == 5e6


def test_the_board_clock_is_extended_past_its_32_bit_wrap(board):
    """71.6 min into a run the board's u32 microseconds wrap: the samples' time goes on
    (64 bits), so the phase timing and the freeze checks keep working."""
    board.board_us = (1 << 32) - 3000
    backend = _active()
    times = [backend.read().board_time_us]
    for _ in range(6):
        backend.write(ValveCommand(0.0, 0.0, armed=True))
        times.append(backend.read().board_time_us)
    assert times == [(1 << 32) - 2000 + 1000 * k for k in range(7)]  # past 2**32
    assert times[-1] > 1 << 32
    backend.close()


def test_a_board_clock_that_goes_backwards_is_a_fault(board):
    board.board_us = 100_000
    backend = _active()
    backend.read()
    board.auto = False
    backend.write(ValveCommand(0.0, 0.0, armed=True))
    board.board_us -= 5000  # 4 ms before the last sample: not a wrap
    board.sample(echo=board.last_command_seq())
    with pytest.raises(LinkFault, match="clock went backwards"):
        backend.read()
    backend.close()


def test_damage_counts_increments_not_running_totals():
    from drivers.serial.health import DamageCounter

    c = DamageCounter()
    assert c.new(500, 0, 400) == 500  # 20 s of tolerated garbage: dropped, no gaps
    assert [c.new(500, k, 1) for k in range(1, 5)] == [1, 1, 1, 1]  # then 4 lost frames
    # A damaged frame that kept its sequence number ends a read: the gap is the next's.
    assert c.new(501, 4, 0) == 1 and c.new(501, 5, 1) == 0
    assert c.new(502, 6, 1) == 1  # damaged, then a good frame in the same read
    assert c.new(503, 8, 1) == 2  # one damaged (explained) and one lost beyond it


def test_tolerated_garbage_long_ago_does_not_hide_later_losses(board):
    """Before: the burst rule compared max(dropped, lost) totals, so N bad frames ridden
    out earlier hid the next N lost frames."""
    backend = _active()
    backend.read()
    board.auto = False
    for _ in range(LINK.bad_frame_limit - 1):  # tolerated: below the limit
        backend.write(ValveCommand.safe())
        board._inject(b"\x00\x07garbage\x00")
        board.sample(echo=board.last_command_seq())
        backend.read()
    assert backend.link_stats["dropped"] == LINK.bad_frame_limit - 1
    time.sleep(2 * LINK.bad_frame_window_s)  # the window moves past them
    backend.write(ValveCommand.safe())
    board.sample(echo=board.last_command_seq(), seq=board.seq + LINK.bad_frame_limit)
    with pytest.raises(LinkFault, match=f"burst of bad frames: {LINK.bad_frame_limit} within"):
        backend.read()
    backend.close()


def test_the_last_line_says_what_is_known_of_the_valves(board):
    """A board that never confirmed the safe state is not reported "nulled and disarmed"."""
    from drivers.mock import MockBackend

    backend = _active(watchdog_timeout_s=0.02)
    backend.read()
    board.auto = False  # the board is gone
    backend.close()
    text = backend.safe_state_text(None)
    assert text == ("safe command not confirmed by the board; its watchdog nulls and "
                    "disarms the valves within 20 ms of the last COMMAND")
    other = MockBackend(CONFIG)
    assert other.safe_state_text(None) == "valves nulled and disarmed"
    assert "could not be written" in other.safe_state_text(OSError("x"))


def test_the_hello_ack_answering_configure_is_version_checked(board, monkeypatch):
    """Before, only the first HELLO_ACK's protocol version was checked."""
    acks = []
    real = board.send

    def send(msg, *, seq=None):
        if isinstance(msg, HelloAck):
            acks.append(msg)
            if len(acks) == 2:  # the answer to CONFIGURE
                msg = dataclasses.replace(msg, protocol_version=PROTOCOL_VERSION + 1)
        return real(msg, seq=seq)

    monkeypatch.setattr(board, "send", send)
    wrong = PROTOCOL_VERSION + 1
    with pytest.raises(DriverError, match=rf"protocol version mismatch: .* speaks v{wrong}"):
        _active()


@pytest.mark.parametrize("armed_command", [False, True])
def test_an_armed_bit_that_contradicts_the_command_is_a_fault(board, armed_command):
    """Before, the ARMED bit was never compared with what was commanded."""
    backend = _active()
    backend.read()
    board.auto = False
    backend.write(ValveCommand(1.0, 1.0, armed=True) if armed_command else ValveCommand.safe())
    wrong = 0 if armed_command else Status.ARMED
    board.sample(echo=board.last_command_seq(), status=wrong)
    with pytest.raises(LinkFault, match=r"the board reports (ARMED|disarmed) though the COMMAND"):
        backend.read()
    backend.close()


def test_a_version_1_board_is_named_not_timed_out(board, monkeypatch):
    """A v1 board's HELLO_ACK (11 bytes, no DAC fields, v1 header) passes the decoder as a
    foreign handshake frame: the host names the version instead of timing out on a frame
    it cannot parse (or assuming a ±10 V DAC)."""
    v1_ack = struct.pack("<BIHI", 1, 0xB0A2D001, 0x0100, 1000)

    def send(msg, *, seq=None):
        if isinstance(msg, HelloAck):
            board._inject(encode_frame(MsgType.HELLO_ACK, 0, v1_ack, version=1))
            return b""
        return LoopBoard.send(board, msg, seq=seq)

    monkeypatch.setattr(board, "send", send)
    with pytest.raises(DriverError, match=r"protocol version mismatch: .* speaks v1, this "
                                          rf"host v{PROTOCOL_VERSION}"):
        _active(handshake_timeout_s=0.05, hello_attempts=2)


def test_a_hello_ack_repeated_for_a_repeated_hello_is_not_taken_for_configures(board,
                                                                                monkeypatch):
    """A slow board (the emulator rebuilding its rig for a new session) answers a HELLO
    the host already repeated: its second HELLO_ACK (sequence 0) came where the answer to
    CONFIGURE was awaited, and the real answer then looked like a board restart."""
    real = board.send

    def send(msg, *, seq=None):
        if isinstance(msg, HelloAck) and seq is None and board.seq == 0:
            real(msg, seq=0)  # the answer to a HELLO, twice: the host had sent two
            board.seq = 0
        return real(msg, seq=seq)

    monkeypatch.setattr(board, "send", send)
    backend = _active()
    raw = backend.read()  # no "restarted its session": the duplicate was skipped
    assert raw.board_time_us == 1000
