"""Fault injection in the board emulator: the spec parser and each fault kind on a real
pseudo-terminal, with a raw host (a FrameDecoder and hand-sent frames).

Deterministic: free running ticked by hand (``lockstep=False``, ``board.tick()``), or
lockstep; board time starts at 0 and a tick is 1 ms, so a fault at 0.005 s acts on the
SAMPLE of the 5th tick.
"""

from __future__ import annotations

import os
import time

import numpy as np
import orjson
import pytest

serial = pytest.importorskip("serial")

from scripted import run_against_emulator  # noqa: E402

from drivers.serial.emulator import BoardEmulator, open_pty  # noqa: E402
from drivers.serial.faults import (  # noqa: E402
    FaultSpec,
    FaultSpecError,
    corrupt_frame,
    parse_fault,
    parse_faults,
)
from drivers.serial.protocol import (  # noqa: E402
    BOARD_TO_HOST,
    HOST_TO_BOARD,
    Command,
    FrameDecoder,
    Hello,
    MsgType,
    Sample,
    Status,
)
from hopper_rt.config import load_config  # noqa: E402

CONFIG = load_config()
#: Longest wait for bytes that must come (a failing test's guard, never a verdict), s.
GUARD_S = 10.0


# --- parser ------------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "expected"), [
    ("drop@2.0x3", ("drop", "tx", 2.0, None, 3)),
    ("drop@2", ("drop", "tx", 2.0, None, 1)),
    ("drop:rx@2.0+0.05", ("drop", "rx", 2.0, 0.05, None)),
    ("drop:tx@1+0.5x2", ("drop", "tx", 1.0, 0.5, 2)),
    ("corrupt@3.1x1", ("corrupt", "tx", 3.1, None, 1)),
    ("corrupt:rx@0.5", ("corrupt", "rx", 0.5, None, 1)),
    ("delay@2.5+0.03", ("delay", "tx", 2.5, 0.03, None)),
    ("delay@2.5", ("delay", "tx", 2.5, 0.03, None)),
    ("freeze:accel@2.0", ("freeze", "accel", 2.0, None, None)),
    ("range:stringpot@2.2+0.1", ("range", "stringpot", 2.2, 0.1, None)),
    ("range:hip@0", ("range", "hip", 0.0, None, None)),
    ("disconnect@3.0", ("disconnect", "link", 3.0, None, None)),
    ("  disconnect@3.0+1.5 ", ("disconnect", "link", 3.0, 1.5, None)),
])
def test_parse_good(text, expected):
    spec = parse_fault(text)
    assert (spec.kind, spec.target, spec.when_s, spec.duration_s, spec.count) == expected
    assert spec.text == text.strip()
    assert parse_fault(spec.describe()) == FaultSpec(*expected, text=spec.describe())


@pytest.mark.parametrize(("text", "why"), [
    ("bogus", "kind 'bogus' is not one of drop, corrupt, delay, freeze, range, disconnect, "
              "wrap"),
    ("drop", "missing '@WHEN'"),
    ("drop:sideways@1", "target 'sideways' of drop must be tx or rx"),
    ("delay:rx@1", "target 'rx' of delay must be tx"),
    ("freeze@1", "freeze needs a sensor target, one of hip, knee, stringpot, accel"),
    ("range:foot@1", "range needs a sensor target"),
    ("disconnect:rx@1", "disconnect takes no target"),
    ("drop@soon", "WHEN 'soon' must be a number of seconds >= 0 or 'rand'"),
    ("drop@-1", "WHEN '-1' must be"),
    ("drop@", "'' after '@' does not start with WHEN, a number of seconds >= 0 or 'rand'"),
    # Issue 25, case 18: said "WHEN '' must be ..." (the 'x' was read as COUNT's).
    ("drop@x", "'x' after '@' does not start with WHEN, a number of seconds >= 0 or 'rand'"),
    ("drop@1+0", "DURATION '0' must be a number of seconds > 0"),
    ("drop@1+abc", "DURATION 'abc' must be"),
    ("drop@1x0", "COUNT '0' must be a whole number >= 1"),
    ("drop@1x2.5", "COUNT '2.5' must be"),
    ("delay@1+0.1x2", "xCOUNT is for drop and corrupt only, not delay"),
    ("freeze:hip@1x2", "xCOUNT is for drop and corrupt only, not freeze"),
    ("drop@rand", "WHEN 'rand' needs a window LO:HI"),
])
def test_parse_bad_is_one_line(text, why):
    with pytest.raises(FaultSpecError) as info:
        parse_fault(text)
    msg = str(info.value)
    assert "\n" not in msg
    assert why in msg
    assert repr(text) in msg and "KIND[:TARGET]@WHEN[+DURATION][/EVERY][xCOUNT]" in msg
    assert isinstance(info.value, ValueError)


def test_parse_rand_is_seeded_and_in_window():
    texts = ["drop@rand", "freeze:accel@rand+0.1", "disconnect@rand"]
    a = parse_faults(texts, rng=np.random.default_rng(7), window_s=(2.0, 3.0))
    b = parse_faults(texts, rng=np.random.default_rng(7), window_s=(2.0, 3.0))
    c = parse_faults(texts, rng=np.random.default_rng(8), window_s=(2.0, 3.0))
    assert a == b and a != c
    assert all(2.0 <= s.when_s <= 3.0 for s in a + c)
    assert len({s.when_s for s in a}) == 3  # each draw is its own
    assert a[1].duration_s == 0.1 and a[1].text == "freeze:accel@rand+0.1"
    assert [parse_fault(s.describe()).when_s for s in a] == [s.when_s for s in a]
    with pytest.raises(FaultSpecError, match="0 <= LO <= HI"):
        parse_fault("drop@rand", rng=np.random.default_rng(0), window_s=(3.0, 2.0))


def test_corrupt_frame_always_fails_the_crc():
    decoder = FrameDecoder(HOST_TO_BOARD)
    frames = [Command(c, -c, 1).encode(s) for s, c in enumerate((0, 1, 255, -256, 32767))]
    frames += [Hello().encode(0), Command(0, 0, 0).encode(0x100)]
    for i, frame in enumerate(frames, 1):
        bad = corrupt_frame(frame)
        assert len(bad) == len(frame) and bad.count(0) == 1 and bad[-1] == 0
        assert sum(x != y for x, y in zip(bad, frame, strict=True)) == 1
        assert decoder.feed(bad) == [] and decoder.counters.bad_crc == i


# --- the emulator with faults ------------------------------------------------------------


class Host:
    """The host end of the pty: hand-sent frames, a raw decoder for what comes back.

    It counts the bytes the board writes, and reads until all of them have come through
    the pty: never until a quiet spell, which a busy machine's late pty delivery stretches
    past any settle time (frames of one tick then showed up with the next)."""

    def __init__(self, name: str, board: BoardEmulator) -> None:
        self.port = serial.serial_for_url(name, timeout=0)
        self.board = board
        self.decoder = FrameDecoder(BOARD_TO_HOST)
        self.seq = 0
        self.written = self.received = 0  # bytes: by the board, through to this end
        write = board.port.write

        def counted(data: bytes) -> int:
            n = write(data)
            self.written += n
            return n

        board.port.write = counted

    def send(self, msg) -> None:
        """Send ``msg`` and let the board handle it (step without the clock)."""
        data = msg.encode(self.seq)
        self.seq = (self.seq + 1) & 0xFFFF
        self.port.write(data)
        self.port.flush()
        guard = time.monotonic() + GUARD_S
        while self.board.port.in_waiting < len(data) and time.monotonic() < guard:
            time.sleep(0.0002)
        self.board.step(clock=False)

    def frames(self) -> list:
        """Every frame the board has written since the last call."""
        out = []
        guard = time.monotonic() + GUARD_S
        while self.received < self.written and time.monotonic() < guard:
            data = self.port.read(self.port.in_waiting or 1)
            if data:
                self.received += len(data)
                out += self.decoder.feed(data)
            else:
                time.sleep(0.0002)
        return out

    def samples(self) -> list[tuple[int, Sample]]:
        return [(f.seq, Sample.unpack(f.payload)) for f in self.frames()
                if f.type == MsgType.SAMPLE]

    def hello(self) -> None:
        self.send(Hello())
        assert [f.type for f in self.frames()] == [MsgType.HELLO_ACK]


@pytest.fixture
def link():
    """``make(faults, lockstep=False) -> (board, host)`` on a fresh pty pair."""
    opened = []

    def make(faults=(), *, lockstep=False, noise=True):
        master, name, slave_fd = open_pty()
        specs = [parse_fault(f) if isinstance(f, str) else f for f in faults]
        board = BoardEmulator(CONFIG, master, lockstep=lockstep, faults=specs)
        if not noise:
            board.sim.set_noise(0.0)
        host = Host(name, board)
        opened.append((master, slave_fd, host))
        host.hello()
        return board, host

    yield make
    for master, slave_fd, host in opened:
        host.port.close()
        master.close()
        os.close(slave_fd)


def _times_ms(samples) -> list[int]:
    return [s.board_time_us // 1000 for _, s in samples]


def test_every_spaces_isolated_bad_frames(link):
    """/EVERY: one frame, then none until EVERY later (a steady rate of garbage, as one
    spec: forty specs would slow every tick of the board)."""
    board, host = link(["drop@0.002+0.008/0.003"])
    for _ in range(12):
        board.tick()
    assert _times_ms(host.samples()) == [1, 3, 4, 6, 7, 9, 10, 11, 12]
    assert board.report()["faults"][0]["frames_affected"] == 3


@pytest.mark.parametrize(("text", "why"), [
    ("freeze:accel@1/0.1", "/EVERY is for drop and corrupt only"),
    ("drop@1+2/0", "EVERY '0' must be a number of seconds > 0"),
])
def test_bad_every_is_one_line(text, why):
    with pytest.raises(FaultSpecError, match=why):
        parse_fault(text)


def test_drop_tx_count(link):
    board, host = link(["drop@0.005x3"])
    for _ in range(12):
        board.tick()
    got = host.samples()
    assert _times_ms(got) == [1, 2, 3, 4, 8, 9, 10, 11, 12]
    seqs = [q for q, _ in got]
    assert seqs[4] - seqs[3] == 4  # exactly 3 sequence numbers missing
    assert host.decoder.counters.lost == 3
    (fault,) = board.report()["faults"]
    assert fault["frames_affected"] == 3 and fault["start_board_s"] == pytest.approx(0.005)
    assert fault["start_monotonic_s"] <= time.monotonic()
    assert board.samples_sent == 9 and board.ticks == 12


def test_drop_tx_duration_lockstep_ticks_through(link):
    """Lockstep: every COMMAND still gets a SAMPLE; the dropped ones leave a gap."""
    board, host = link(["drop@0.003+0.002"], lockstep=True)
    got = []
    for _ in range(6):
        host.send(Command(0, 0, 0))
        got.append(host.samples())
    assert [len(g) for g in got] == [1] * 6  # no COMMAND went unanswered
    assert _times_ms([s for g in got for s in g]) == [1, 2, 5, 6, 7, 8]
    assert host.decoder.counters.lost == 2
    assert board.report()["faults"][0]["frames_affected"] == 2


def test_wrap_makes_the_u32_counter_wrap_at_when(link):
    board, host = link(["wrap@0.004"])
    for _ in range(6):
        board.tick()
    assert [s.board_time_us for _, s in host.samples()] == [
        (1 << 32) - 3000, (1 << 32) - 2000, (1 << 32) - 1000, 0, 1000, 2000]
    (fault,) = board.report()["faults"]
    assert fault["start_board_s"] == pytest.approx(0.004) and fault["frames_affected"] == 3


def test_the_host_carries_on_through_a_wrap(tmp_path):
    """`run --driver serial` (lockstep board) across the board's 32-bit clock wrap: no
    fault, the hops go on after it (before the 64-bit extension the flight lockout stayed
    on and the stance timeout never fired)."""
    from hopper_rt.mcaplog import read_messages

    summary = run_against_emulator(CONFIG, tmp_path / "w.mcap", fast=True,
                                   faults=[parse_fault("wrap@0.5")])
    assert summary.exit_code == 0, summary.fault
    assert summary.hops == 8
    hops = [t for topic, t, _ in read_messages(tmp_path / "w.mcap", ["/hop"])]
    assert sum(t >= (1 << 32) * 1000 for t in hops) >= 5  # log times run on past 2**32 µs
    # Issue 25, case 18: the log's duration and the plot's time count from the first
    # sample (start-up events are stamped 0: `log info` said 4302.54 s, and plot's
    # window 0:2 s held no tick).
    from hopper_rt.mcaplog import log_info
    from hopper_rt.plots import load_run

    info = log_info(tmp_path / "w.mcap")
    assert info.duration_s == pytest.approx(summary.sim_time_s, abs=0.002)
    assert info.duration_s < 10
    assert info.start_ns == 0 and info.samples_ns[0] > 4290e9
    data = load_run(tmp_path / "w.mcap", (0.0, 2.0))
    times = [t for topic, t, _ in data["ticks"] if topic == "/state"]
    assert times[0] == pytest.approx(0.0, abs=0.002)
    assert times[-1] == pytest.approx(2.0, abs=0.002)


def test_corrupt_tx(link):
    board, host = link(["corrupt@0.004"])
    for _ in range(6):
        board.tick()
    got = host.samples()
    assert _times_ms(got) == [1, 2, 3, 5, 6]
    c = host.decoder.counters
    assert c.bad_crc + c.bad_cobs == 1 and c.lost == 1
    assert 4 not in [q for q, _ in got]  # seq 0 was the HELLO_ACK: SAMPLE k has seq k
    assert board.samples_sent == 6  # the damaged one went out on the wire
    assert board.report()["faults"][0]["frames_affected"] == 1


def test_corrupt_tx_lockstep(link):
    _board, host = link(["corrupt@0.002"], lockstep=True)
    for _ in range(3):
        host.send(Command(0, 0, 0))
    got = host.samples()
    assert _times_ms(got) == [1, 3, 4] and host.decoder.counters.bad_crc == 1


def test_freeze(link):
    board, host = link(["freeze:accel@0.005+0.004"])
    host.send(Command(3000, -3000, 1))
    for _ in range(12):
        board.tick()
    samples = [s for _, s in host.samples()]
    assert _times_ms([(0, s) for s in samples]) == list(range(1, 13))
    accel = [s.accel_counts for s in samples]
    pot = [s.stringpot_counts for s in samples]
    assert len(set(accel[4:8])) == 1  # t = 5..8 ms: held
    assert len(set(accel[:5])) > 1 and len(set(accel[8:])) > 1  # noisy before and after
    assert len(set(pot[4:8])) > 1  # the others keep changing
    assert board.report()["faults"][0]["frames_affected"] == 4


@pytest.mark.parametrize(("sensor", "field"), [
    ("stringpot", "stringpot_counts"), ("accel", "accel_counts"),
    ("hip", "hip_counts"), ("knee", "knee_counts"),
])
def test_range(link, sensor, field):
    board, host = link([f"range:{sensor}@0.003+0.002"], noise=False)
    normal = []
    for _ in range(6):
        sent = board.tick()
        truth = board.sim.truth()
        hip, knee = board.scaling.encoder_counts(truth.hip_rad, truth.knee_rad)
        normal.append({"hip_counts": hip, "knee_counts": knee}.get(field))
    values = [getattr(s, field) for _, s in host.samples()]
    assert getattr(sent, field) == values[-1]
    out = {"stringpot_counts": [0, 0], "accel_counts": [32767, 32767]}.get(field)
    if out is None:  # an encoder half a turn (8192 counts of 16384) away from the truth
        out = [normal[2] + 8192, normal[3] + 8192]
        assert [values[i] for i in (0, 1, 4, 5)] == [normal[i] for i in (0, 1, 4, 5)]
    assert values[2:4] == out
    assert out[0] not in (values[1], values[4])
    assert board.report()["faults"][0]["frames_affected"] == 2


def test_disconnect_trips_the_watchdog(link):
    board, host = link(["disconnect@0.005+0.03"])
    host.send(Command(2000, -2000, 1))
    for _ in range(4):
        board.tick()
    assert len(host.samples()) == 4
    for _ in range(40):  # the host keeps commanding: the board hears none of it
        host.send(Command(2000, -2000, 1))
        board.tick()
    got = host.samples()
    assert _times_ms(got) == list(range(35, 45))  # silent from 5 ms to 35 ms
    assert all(s.status & Status.WATCHDOG_TRIPPED and not s.status & Status.ARMED
               for _, s in got)
    report = board.report()
    # Heard: at 0 and 4 ms, before the cable was pulled, and at 35..43 ms, after.
    assert report["commands"]["received"] == 2 + 9
    (disarm,) = report["disarms"]
    assert disarm["cause"] == "watchdog"
    # The last COMMAND heard arrived at 4 ms: the watchdog (20 ms) runs out at 24 ms.
    assert disarm["board_time_s"] == pytest.approx(0.024)
    assert report["watchdog_tripped"] and report["watchdog_trip_board_s"] == pytest.approx(0.024)
    (fault,) = report["faults"]
    assert fault["start_board_s"] == pytest.approx(0.005)
    assert fault["frames_affected"] == 30 + 30  # SAMPLEs not sent + COMMANDs not heard


def test_disconnect_lockstep_runs_the_clock(link):
    """Lockstep: the host cannot pace a board it cannot reach, so the board's clock runs
    by the wall clock and its watchdog trips; the host sees silence."""
    board, host = link(["disconnect@0.002"], lockstep=True)
    host.send(Command(2000, -2000, 1))
    host.send(Command(2000, -2000, 1))  # the tick to 2 ms: its SAMPLE is not sent
    # Until the board's clock is past the watchdog's 20 ms (not for a wall-clock spell:
    # a step that came late would have left it short).
    guard = time.monotonic() + GUARD_S
    while board.board_time_us <= 30_000 and time.monotonic() < guard:
        board.step()
        time.sleep(0.0005)
    assert _times_ms(host.samples()) == [1]
    report = board.report()
    assert report["board_time_s"] > 0.025 and report["watchdog_tripped"]
    assert [d["cause"] for d in report["disarms"]] == ["watchdog"]


def test_delay_releases_a_burst(link):
    board, host = link(["delay@0.005+0.004"])
    bursts = []
    for _ in range(10):
        board.tick()
        bursts.append(_times_ms(host.samples()))
    assert bursts == [[1], [2], [3], [4], [], [], [], [], [5, 6, 7, 8, 9], [10]]
    assert host.decoder.counters.lost == 0  # late, not lost
    assert board.report()["faults"][0]["frames_affected"] == 4


def test_delay_lockstep_holds_then_releases(link):
    board, host = link(["delay@0.002+0.02"], lockstep=True)
    host.send(Command(0, 0, 0))
    assert _times_ms(host.samples()) == [1]
    host.send(Command(0, 0, 0))
    t0 = time.monotonic()
    got = []
    while not got and time.monotonic() < t0 + GUARD_S:
        board.step()
        got = host.samples()
    waited = time.monotonic() - t0
    times = _times_ms(got)
    assert times[0] == 2 and times == list(range(2, 2 + len(times))) and times[-1] >= 22
    assert waited >= 0.015
    # Released: the host paces the board again.
    host.send(Command(0, 0, 0))
    assert _times_ms(host.samples()) == [times[-1] + 1]


def test_drop_rx_is_stale(link):
    board, host = link(["drop:rx@0.003x1"])
    seqs = []
    for _ in range(6):
        seqs.append(host.seq)
        host.send(Command(100, 100, 1))
        board.tick()
    got = [s for _, s in host.samples()]
    stale = [bool(s.status & Status.CMD_STALE) for s in got]
    assert stale == [False, False, False, True, False, False]
    # The COMMAND sent at 3 ms never arrived: the SAMPLE of 4 ms echoes the one before.
    assert got[3].cmd_seq_echo == seqs[2] and got[4].cmd_seq_echo == seqs[4]
    report = board.report()
    assert report["faults"][0]["frames_affected"] == 1
    assert report["commands"]["received"] == 5 and report["decoder"]["lost"] == 1


def test_rx_faults_lockstep_tick_with_cmd_stale(link):
    board, host = link(["drop:rx@0.002x1", "corrupt:rx@0.004x1"], lockstep=True)
    for _ in range(6):
        host.send(Command(0, 0, 0))
    got = [s for _, s in host.samples()]
    assert _times_ms([(0, s) for s in got]) == [1, 2, 3, 4, 5, 6]  # one SAMPLE per COMMAND
    flags = [s.status & (Status.CMD_STALE | Status.RX_ERROR) for s in got]
    assert flags == [0, 0, Status.CMD_STALE, 0, Status.CMD_STALE | Status.RX_ERROR, 0]
    report = board.report()
    assert [f["frames_affected"] for f in report["faults"]] == [1, 1]
    assert report["decoder"]["bad_crc"] == 1 and report["commands"]["received"] == 4


def test_report_keys_and_record(link):
    board, host = link(["drop@9.0"])
    host.send(Command(-5000, 7000, 1))
    for _ in range(3):
        board.tick()
    host.send(Command(0, 0, 0))
    board.tick()
    report = orjson.loads(orjson.dumps(board.report()))  # JSON-able as it is
    assert {"faults", "disarms", "commands", "truth", "samples_sent", "board_time_s",
            "watchdog_tripped", "decoder"} <= set(report)
    assert set(report["faults"][0]) >= {"spec", "kind", "target", "start_board_s",
                                        "start_monotonic_s", "frames_affected"}
    assert report["faults"][0]["start_board_s"] is None  # 9 s never came
    assert [d["cause"] for d in report["disarms"]] == ["host"]
    assert report["disarms"][0]["board_time_s"] == pytest.approx(0.003)
    assert report["commands"] == {"received": 2, "max_abs_hip_code": 5000,
                                  "max_abs_knee_code": 7000}
    t = report["truth"]
    assert t["theta1_min_rad"] <= t["theta1_max_rad"] and t["theta2_min_rad"] <= t["theta2_max_rad"]
    assert report["samples_sent"] == 4 and report["board_time_s"] == pytest.approx(0.004)
    assert not report["watchdog_tripped"] and report["decoder"]["frames"] == 3
    # A HELLO disarms too (cause "host"); the ack goes out through the faults.
    host.send(Command(100, 100, 1))
    host.send(Hello())
    assert [f.type for f in host.frames()][-1] == MsgType.HELLO_ACK
    assert [d["cause"] for d in board.report()["disarms"]] == ["host", "host"]


def test_a_lag_delays_every_frame_from_when_on():
    from drivers.serial.faults import FaultInjector

    injector = FaultInjector([parse_fault("delay:lag@0.002+0.003")])
    sent = {}
    for t_ms in range(1, 12):
        frame = Sample(t_ms * 1000, 0, 0, 0, 0, 0, 0).encode(t_ms)
        out, lost = injector.tx(frame, MsgType.SAMPLE, t_ms * 1000)
        assert not lost
        for _, data in out:
            sent[data] = t_ms
    decoder = FrameDecoder(BOARD_TO_HOST)
    arrivals = {Sample.unpack(f.payload).board_time_us // 1000: sent[data]
                for data in sent for f in decoder.feed(data)}
    assert arrivals[1] == 1  # before WHEN: on time
    assert all(arrivals[k] == k + 3 for k in range(2, 9))  # 3 ms late, for good
    assert parse_fault("delay:lag@1+0.01").target == "lag"
