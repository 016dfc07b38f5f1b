"""Link health on the host: the rules that turn a failing serial link into a fault.

:class:`LinkMonitor` sees every SAMPLE the host takes, every bad frame the decoder drops
and every COMMAND sent, and answers with a fault text (or None) each time:

- **bad frames**: CRC, COBS, length or version errors and frames lost in a sequence gap
  are counted; an isolated one is tolerated, ``bad_frame_limit`` of them within
  ``bad_frame_window_s`` is a fault;
- **stale**: a SAMPLE's age when the controller gets it, ``now - (board_time + offset)``,
  with ``offset`` the smallest ``arrival - board_time`` of the last ~2 s (the best latency
  seen, which also follows a board crystal that drifts against the host's clock), must not
  exceed ``stale_age_s``;
- **commands not echoed**: the board echoes the ``seq`` of the last COMMAND it applied;
  ``cmd_loss_limit`` of ours sent after the last echoed one is a link that works one way;
- **latched board faults** (watchdog, sensor faults): the board has nulled the valves.

It also keeps the round-trip time of each COMMAND (sent -> first SAMPLE that echoes it),
and the counters that :meth:`LinkMonitor.record` puts on ``/loop/link``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from drivers.serial.protocol import LATCHED, Status
from hopper_rt.config.schema import SerialConfig

__all__ = ["LinkMonitor", "LinkRecord"]

_BLOCK = 256  # samples per block of the windowed minimum ...
_BLOCKS = 8  # ... and blocks kept: the offset is the best of the last ~2 s at 1 kHz
_WRAP_US = 1 << 32


class DamageCounter:
    """New frames lost or damaged, each once, from the decoder's running totals.

    A damaged frame that kept a valid sequence number is dropped now and shows up as a
    gap of one when the next good frame arrives, in the same read or, when it was the
    read's last frame, in the next; garbage with no sequence number is only dropped; a
    lost frame is only a gap. So each read counts its new drops and its new gaps, less the
    gaps that this read's drops, or the last read's when it ended on them, explain. Only
    increments are compared: however much was tolerated before (20 s of garbage), the next
    lost frames count in full.
    """

    __slots__ = ("_carry", "_dropped", "_lost")

    def __init__(self, dropped: int = 0, lost: int = 0) -> None:
        self.rebase(dropped, lost)

    def rebase(self, dropped: int, lost: int) -> None:
        """Start counting from these totals (what came before is not this session's)."""
        self._dropped, self._lost, self._carry = dropped, lost, 0

    def new(self, dropped: int, lost: int, good_frames: int) -> int:
        """Frames lost or damaged since the last call, given the decoder's totals now and
        the good frames this read delivered (none: its drops may be the next read's gap)."""
        d, gaps = dropped - self._dropped, lost - self._lost
        self._dropped, self._lost = dropped, lost
        explained = min(gaps, self._carry + d)
        self._carry = 0 if good_frames else min(d, self._carry + d - explained)
        return d + gaps - explained


class BoardClock:
    """The board's 32-bit microsecond clock (it wraps every 71.6 min) extended to 64 bits.

    A time stamp below the last by more than half the range is the wrap; below it by less
    is the clock going backwards, which no healthy board does (a reset, a corrupted
    counter): :meth:`extend` then returns None, for the caller to fault on.
    """

    __slots__ = ("_last", "_wraps")

    def __init__(self) -> None:
        self._last: int | None = None
        self._wraps = 0

    def extend(self, board_time_us: int) -> int | None:
        """The 64-bit time of a 32-bit stamp, or None if the clock went backwards."""
        last = self._last
        if last is not None and board_time_us < last:
            if last - board_time_us <= _WRAP_US >> 1:
                return None
            self._wraps += 1
        self._last = board_time_us
        return board_time_us + self._wraps * _WRAP_US


@dataclass(frozen=True, slots=True)
class LinkRecord:
    """Serial link counters and latencies (``/loop/link``, about once a second).

    Counters are totals since the session started; latencies cover the last window.

    Attributes
    ----------
    t_s : float
        Board time of the last sample.
    samples : int
        Number of SAMPLEs handed to the controller.
    bad_frames : int
        Number of frames the decoder dropped, for any reason (CRC, COBS, length, version,
        type, value).
    bad_crc : int
        Number of dropped frames that failed the CRC check.
    lost_frames : int
        Number of frames missing according to the sequence numbers.
    seq_gaps : int
        Number of SAMPLEs that arrived right after a gap in the sequence numbers.
    stale : int
        Number of SAMPLEs superseded by a newer one before the controller took them.
    cmd_stale : int
        Number of SAMPLEs in which the board said no COMMAND had arrived since the
        previous one.
    link_resets : int
        Number of board session restarts seen.
    errors : int
        Number of ERROR frames received from the board.
    rtt_p50_us : float
        Median COMMAND round trip (sent to the first SAMPLE echoing it) in the window
        (NaN: none).
    rtt_p99_us : float
        99th percentile of the COMMAND round trips in the window (NaN: none).
    rtt_max_us : float
        Longest COMMAND round trip in the window (NaN: none).
    age_max_us : float
        Largest age of a SAMPLE when the controller got it, in the window (see the module
        docstring).
    """

    t_s: float
    samples: int
    bad_frames: int
    bad_crc: int
    lost_frames: int
    seq_gaps: int
    stale: int
    cmd_stale: int
    link_resets: int
    errors: int
    rtt_p50_us: float
    rtt_p99_us: float
    rtt_max_us: float
    age_max_us: float


class LinkMonitor:
    """The link-health rules of one session (see the module docstring).

    Parameters
    ----------
    cfg : SerialConfig
        The limits.
    """

    def __init__(self, cfg: SerialConfig) -> None:
        self.cfg = cfg
        self._bad: deque[tuple[float, int]] = deque()  # (time s, bad frames) in the window
        self._bad_in_window = 0
        self._blocks: deque[float] = deque(maxlen=_BLOCKS)
        self._block_min = float("inf")
        self._blocks_min = float("inf")  # of the completed blocks
        self._block_n = 0
        self._sent: dict[int, float] = {}  # COMMAND seq -> send time, s
        self._last_cmd_seq: int | None = None
        self._unechoed = 0
        self._last_echo: int | None = None
        self.rtt_hist = RttHistogram()  # every round trip of the session
        self._rtt_window: list[float] = []  # those since the last record(), µs
        self._age_max_s = 0.0

    # inputs -----------------------------------------------------------------------------
    def bad_frames(self, n: int, now_s: float) -> str | None:
        """``n`` bad or lost frames seen at ``now_s``; a fault text on a burst."""
        if n <= 0:
            return None
        bad, window = self._bad, self.cfg.bad_frame_window_s
        bad.append((now_s, n))
        self._bad_in_window += n
        while bad[0][0] < now_s - window:
            self._bad_in_window -= bad.popleft()[1]
        if self._bad_in_window >= self.cfg.bad_frame_limit:
            return (f"serial link: burst of bad frames: {self._bad_in_window} within "
                    f"{window * 1e3:g} ms (limit {self.cfg.bad_frame_limit})")
        return None

    def command_sent(self, seq: int, now_s: float) -> None:
        """A COMMAND with ``seq`` went out at ``now_s``."""
        sent = self._sent
        sent[seq] = now_s
        if len(sent) > 64:  # keep the recent ones only
            del sent[next(iter(sent))]
        self._last_cmd_seq = seq
        self._unechoed += 1

    def sample(self, board_time_us: int, cmd_seq_echo: int, status: int, arrival_s: float,
               now_s: float) -> str | None:
        """The SAMPLE the controller gets now: its age, its echo, its status.
        ``board_time_us`` is the board's clock extended past its 32-bit wrap
        (:class:`BoardClock`)."""
        board_s = board_time_us * 1e-6
        self._offset_update(arrival_s - board_s)
        age = now_s - board_s - self._offset()
        if age > self._age_max_s:
            self._age_max_s = age
        self._echo(cmd_seq_echo, arrival_s)
        if status & LATCHED:
            names = "|".join(f.name for f in Status if f & LATCHED & status)
            return f"serial link: the board reports {names} and has nulled the valves"
        limit = self.cfg.stale_age_s
        if limit > 0.0 and age > limit:
            return (f"serial link: stale sample: {age * 1e3:.1f} ms old when used "
                    f"(limit {limit * 1e3:g} ms)")
        if self._unechoed >= self.cfg.cmd_loss_limit:
            return (f"serial link: the board has applied none of our last {self._unechoed} "
                    f"COMMANDs (limit {self.cfg.cmd_loss_limit})")
        return None

    # helpers ----------------------------------------------------------------------------

    def _offset_update(self, offset_s: float) -> None:
        if offset_s < self._block_min:
            self._block_min = offset_s
        self._block_n += 1
        if self._block_n >= _BLOCK:
            self._blocks.append(self._block_min)
            self._blocks_min = min(self._blocks)
            self._block_min, self._block_n = float("inf"), 0

    def _offset(self) -> float:
        return min(self._block_min, self._blocks_min)

    def _echo(self, echo: int, arrival_s: float) -> None:
        if echo == self._last_echo:
            return
        self._last_echo = echo
        sent = self._sent.pop(echo, None)
        if sent is None:
            return  # not one of our COMMANDs of this session (0 before the first)
        rtt = (arrival_s - sent) * 1e6
        self.rtt_hist.add(rtt)
        self._rtt_window.append(rtt)
        last = self._last_cmd_seq
        self._unechoed = 0 if last is None else (last - echo) & 0xFFFF

    # output -----------------------------------------------------------------------------
    def record(self, t_s: float, counters: dict[str, int]) -> LinkRecord:
        """The ``/loop/link`` record of the window since the last call."""
        window, self._rtt_window = self._rtt_window, []
        p50, p99, worst = percentiles(window)
        age, self._age_max_s = self._age_max_s, 0.0
        return LinkRecord(
            t_s, counters["samples"], counters["dropped"], counters["bad_crc"],
            counters["lost"], counters["seq_gaps"], counters["stale"], counters["cmd_stale"],
            counters["link_resets"], counters["errors"], p50, p99, worst, age * 1e6)


def percentiles(values) -> tuple[float, float, float]:
    """``(p50, p99, max)`` of ``values`` (NaN when empty)."""
    if not len(values):
        nan = float("nan")
        return nan, nan, nan
    ordered = sorted(values)
    n = len(ordered)
    return (ordered[(n - 1) // 2], ordered[min(n - 1, round(0.99 * (n - 1)))], ordered[-1])


class RttHistogram:
    """Round trips of a whole session in 10 µs bins up to 100 ms (and one bin beyond):
    constant memory however long the run, percentiles to 10 µs."""

    BIN_US = 10.0
    BINS = 10_000

    def __init__(self) -> None:
        self.counts = [0] * (self.BINS + 1)
        self.n = 0
        self.max_us = float("nan")

    def __len__(self) -> int:
        return self.n

    def add(self, rtt_us: float) -> None:
        self.counts[min(int(rtt_us / self.BIN_US), self.BINS)] += 1
        self.n += 1
        if not rtt_us <= self.max_us:  # also the first (NaN)
            self.max_us = rtt_us

    def percentile(self, q: float) -> float:
        """The ``q`` quantile (0..1), µs: the middle of its bin (NaN when empty)."""
        if not self.n:
            return float("nan")
        rank, seen = q * (self.n - 1), 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen > rank:  # the overflow bin stands for the largest one seen
                return self.max_us if i == self.BINS else min((i + 0.5) * self.BIN_US,
                                                               self.max_us)
        return self.max_us
