"""Fault injection for the I/O board emulator (:mod:`drivers.serial.emulator`).

A fault is written ``KIND[:TARGET]@WHEN[+DURATION][/EVERY][xCOUNT]``, times in seconds of *board*
time (the sim's clock, ``board_time_us / 1e6``)::

    drop@2.0x3              the first 3 SAMPLEs from t = 2.0 s are not sent
    drop:rx@2.0+0.05        every COMMAND received in [2.0, 2.05) s is discarded
    corrupt@0.1+5/0.05      one SAMPLE every 50 ms from 0.1 s to 5.1 s is corrupted
    corrupt@3.1x1           one SAMPLE goes out with one byte flipped (host: bad_crc)
    delay@2.5+0.03          board→host frames from 2.5 s are held 30 ms, then sent at once
    delay:lag@2.5+0.008     from 2.5 s on, every board→host frame leaves 8 ms late
    freeze:accel@2.0        the accelerometer channel holds its value from 2.0 s on
    range:stringpot@2.2+0.1 the string pot reads ADC code 0 (broken wire) for 100 ms
    disconnect@3.0          the cable is pulled at 3.0 s: nothing sent, nothing received
    wrap@1.5                the board's u32 µs counter wraps at 1.5 s (it started 1.5 s
                            short of 2**32): the host must extend it and carry on
    drop@rand+0.1           WHEN drawn uniformly from a window (``rng``, ``window_s``)

:func:`parse_fault` turns the text into a :class:`FaultSpec` (or raises
:class:`FaultSpecError`, one line); a :class:`FaultInjector` applies a list of them to the
emulator's frames and SAMPLE fields, and records when each first acted.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from drivers.serial.protocol import MsgType, ProtocolError, Sample, cobs_decode

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "KINDS",
    "SENSORS",
    "FaultInjector",
    "FaultSpec",
    "FaultSpecError",
    "corrupt_frame",
    "parse_fault",
    "parse_faults",
]

KINDS = ("drop", "corrupt", "delay", "freeze", "range", "disconnect", "wrap")
SENSORS = ("hip", "knee", "stringpot", "accel")
_FORM = "KIND[:TARGET]@WHEN[+DURATION][/EVERY][xCOUNT]"
_DEFAULT_DELAY_S = 0.03
_FIELD = {"hip": "hip_counts", "knee": "knee_counts", "stringpot": "stringpot_counts",
          "accel": "accel_counts"}
_ACCEL_RAIL = 32767  # the i16 rail: a saturated or shorted accelerometer
_TAIL = re.compile(r"(?P<when>[^+x/]*)(?:\+(?P<dur>[^x/]*))?(?:/(?P<every>[^x]*))?"
                   r"(?:x(?P<count>.*))?")


class FaultSpecError(ValueError):
    """A fault spec that does not parse; the message is one line."""


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """One fault, with the defaults of its kind filled in.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    target : str
        ``tx`` (board→host) or ``rx`` (host→board) for drop/corrupt/delay, a sensor of
        :data:`SENSORS` for freeze/range, ``link`` for disconnect, ``clock`` for wrap.
    when_s : float
        Board time the fault starts, s (a ``rand`` WHEN already drawn).
    duration_s : float or None
        How long it lasts, s; None: until the end (or, for drop/corrupt, ``count`` frames).
    count : int or None
        drop/corrupt: at most this many frames; None: every frame within ``duration_s``.
    every_s : float or None
        drop/corrupt: act on one frame, then on none until this many seconds later
        (isolated bad frames at a steady rate); None: on every frame.
    text : str
        The spec as written (for reports).
    """

    kind: str
    target: str
    when_s: float
    duration_s: float | None = None
    count: int | None = None
    text: str = ""
    every_s: float | None = None

    @property
    def start_us(self) -> int:
        """Board time the fault starts, µs."""
        return round(self.when_s * 1e6)

    @property
    def end_us(self) -> int | None:
        """Board time the fault ends (exclusive), µs; None: never."""
        return None if self.duration_s is None else self.start_us + round(self.duration_s * 1e6)

    def covers(self, t_us: int) -> bool:
        """Whether board time ``t_us`` (µs) is inside the fault's time window."""
        end = self.end_us
        return self.start_us <= t_us and (end is None or t_us < end)

    def describe(self) -> str:
        """The spec in canonical form, WHEN resolved (e.g. ``drop:tx@2.347051x3``)."""
        target = "" if self.kind in ("disconnect", "wrap") else f":{self.target}"
        out = f"{self.kind}{target}@{self.when_s}"  # repr: the exact float, round-trips
        if self.duration_s is not None:
            out += f"+{self.duration_s}"
        if self.every_s is not None:
            out += f"/{self.every_s}"
        if self.count is not None:
            out += f"x{self.count}"
        return out


def _bad(text: str, why: str) -> FaultSpecError:
    return FaultSpecError(f"bad fault {text!r}: {why} (form {_FORM})")


def _seconds(text: str, part: str, value: str, *, positive: bool) -> float:
    try:
        s = float(value)
    except ValueError:
        s = math.nan
    if not math.isfinite(s) or s < 0 or (positive and s == 0):
        need = "a number of seconds > 0" if positive else "a number of seconds >= 0 or 'rand'"
        raise _bad(text, f"{part} {value!r} must be {need}")
    return s


def parse_fault(text: str, *, rng: np.random.Generator | None = None,
                window_s: tuple[float, float] | None = None) -> FaultSpec:
    """Parse one fault spec (grammar: the module docstring).

    Parameters
    ----------
    text : str
        The spec, e.g. ``"drop:rx@2.0+0.05"``.
    rng : numpy.random.Generator, optional
        Draws a ``rand`` WHEN (needed only then).
    window_s : (float, float), optional
        ``(lo, hi)`` board-time window of a ``rand`` WHEN, s.

    Returns
    -------
    FaultSpec

    Raises
    ------
    FaultSpecError
        One line naming the bad part and what is allowed.
    """
    text = text.strip()
    head, at, tail = text.partition("@")
    kind, colon, target = head.partition(":")
    if kind not in KINDS:
        raise _bad(text, f"kind {kind!r} is not one of {', '.join(KINDS)}")
    if not at:
        raise _bad(text, "missing '@WHEN'")
    m = _TAIL.fullmatch(tail)
    if m is None:  # a second '+' or 'x' after COUNT, e.g. "x3+1"
        raise _bad(text, f"{tail!r} after '@' is not WHEN[+DURATION][/EVERY][xCOUNT]")
    when_txt, dur_txt, count_txt = m.group("when"), m.group("dur"), m.group("count")
    every_txt = m.group("every")
    if not when_txt:  # "drop@x": the 'x' was read as COUNT's, and WHEN as nothing
        raise _bad(text, f"{tail!r} after '@' does not start with WHEN, a number of "
                         "seconds >= 0 or 'rand'")

    # TARGET, per kind.
    if kind in ("drop", "corrupt"):
        target = target if colon else "tx"
        if target not in ("tx", "rx"):
            raise _bad(text, f"target {target!r} of {kind} must be tx or rx")
    elif kind == "delay":
        target = target if colon else "tx"
        if target not in ("tx", "lag"):
            raise _bad(text, f"target {target!r} of delay must be tx (hold, then burst) or "
                             f"lag (every frame late from WHEN on)")
    elif kind in ("freeze", "range"):
        if target not in SENSORS:
            raise _bad(text, f"{kind} needs a sensor target, one of {', '.join(SENSORS)} "
                             f"(e.g. {kind}:accel@2.0), not {target!r}")
    elif colon:
        raise _bad(text, f"{kind} takes no target, not {target!r}")
    else:
        target = "link" if kind == "disconnect" else "clock"

    # WHEN.
    if when_txt == "rand":
        if rng is None or window_s is None:
            raise _bad(text, "WHEN 'rand' needs a window LO:HI (window_s, --fault-window)")
        lo, hi = window_s
        if not 0 <= lo <= hi:
            raise _bad(text, f"the rand window {lo:g}:{hi:g} must have 0 <= LO <= HI")
        when = round(float(rng.uniform(lo, hi)), 6)  # to the µs: the board's resolution
    else:
        when = _seconds(text, "WHEN", when_txt, positive=False)

    # DURATION and COUNT.
    duration = None if dur_txt is None else _seconds(text, "DURATION", dur_txt, positive=True)
    count = None
    if count_txt is not None:
        if kind not in ("drop", "corrupt"):
            raise _bad(text, f"xCOUNT is for drop and corrupt only, not {kind}")
        if not count_txt.isdigit() or int(count_txt) < 1:
            raise _bad(text, f"COUNT {count_txt!r} must be a whole number >= 1")
        count = int(count_txt)
    every = None
    if every_txt is not None:
        if kind not in ("drop", "corrupt"):
            raise _bad(text, f"/EVERY is for drop and corrupt only, not {kind}")
        every = _seconds(text, "EVERY", every_txt, positive=True)
    if kind == "wrap" and duration is not None:
        raise _bad(text, "wrap takes no +DURATION: the counter wraps once, at WHEN")
    if kind in ("drop", "corrupt") and duration is None and count is None and every is None:
        count = 1
    if kind == "delay" and duration is None:
        duration = _DEFAULT_DELAY_S
    return FaultSpec(kind, target, when, duration, count, text, every)


def parse_faults(texts: Sequence[str], *, rng: np.random.Generator | None = None,
                 window_s: tuple[float, float] | None = None) -> list[FaultSpec]:
    """:func:`parse_fault` on each text, in order (``rand`` draws are made in that order)."""
    return [parse_fault(t, rng=rng, window_s=window_s) for t in texts]


def corrupt_frame(data: bytes) -> bytes:
    """``data`` (one encoded frame, 0x00 delimiter included) with one byte flipped.

    The byte is a COBS *data* byte (not a code byte, not the delimiter) and never becomes
    0x00, so the frame keeps its length and boundaries and the receiver's CRC must fail
    (a CRC-16 catches every single-byte error): ``bad_crc`` rises by exactly one.
    """
    body = bytearray(data)
    codes, i = set(), 0
    while i < len(body) - 1:
        codes.add(i)
        i += body[i] or 1
    data_idx = [j for j in range(len(body) - 1) if j not in codes]
    if not data_idx:  # all code bytes (a frame of zeros): flip a code byte instead
        data_idx = [0]
    j = data_idx[len(data_idx) // 2]
    flipped = body[j] ^ 0x5A
    body[j] = flipped if flipped else body[j] ^ 0xA5
    return bytes(body)


def _frame_type(data: bytes) -> int | None:
    """The type byte of an encoded frame, None if it does not COBS-decode."""
    try:
        raw = cobs_decode(data.rstrip(b"\x00"))
    except ProtocolError:
        return None
    return raw[1] if len(raw) >= 2 else None


@dataclass(slots=True)
class _Record:
    start_board_s: float | None = None
    start_monotonic_s: float | None = None
    frames: int = 0
    frozen: int | None = None  # freeze: the value held
    next_us: int = 0  # /EVERY: board time before which it does not act again, µs


class FaultInjector:
    """Applies a list of :class:`FaultSpec` to the board's traffic (see the module doc).

    The emulator calls :meth:`tx` with each encoded frame it sends, :meth:`rx` with each
    complete encoded frame it receives (before decoding), :meth:`sample` with each SAMPLE
    before encoding, and :meth:`release` to flush delayed frames that are due.

    Parameters
    ----------
    specs : sequence of FaultSpec
    half_turn_counts : int
        Encoder counts of half a turn (``range:hip``/``range:knee`` add this), counts.
    """

    def __init__(self, specs: Sequence[FaultSpec] = (), *, half_turn_counts: int = 8192):
        self.specs = list(specs)
        self.records = [_Record() for _ in self.specs]
        self.half_turn_counts = int(half_turn_counts)
        self.has_rx = any(s.target == "rx" or s.kind == "disconnect" for s in self.specs)
        # (release board time µs, type, frame), in the order they were sent
        self._held: list[tuple[int, int, bytes]] = []

    def _act(self, i: int, t_us: int, frames: int = 1) -> None:
        rec = self.records[i]
        if rec.start_board_s is None:
            rec.start_board_s = t_us * 1e-6
            rec.start_monotonic_s = time.monotonic()
        rec.frames += frames
        every = self.specs[i].every_s
        if every is not None:
            rec.next_us = t_us + round(every * 1e6)

    def _active(self, kind: str, target: str, t_us: int) -> int | None:
        """Index of the first spec of ``kind``/``target`` acting at ``t_us``, else None."""
        for i, s in enumerate(self.specs):
            if (s.kind == kind and s.target == target and s.covers(t_us)
                    and (s.count is None or self.records[i].frames < s.count)
                    and t_us >= self.records[i].next_us):
                return i
        return None

    # board -> host ----------------------------------------------------------------------
    def disconnected(self, t_us: int) -> int | None:
        """Index of the disconnect acting at board time ``t_us`` (µs), else None."""
        return self._active("disconnect", "link", t_us)

    @property
    def holding(self) -> bool:
        """Whether delayed frames are waiting for release."""
        return bool(self._held)

    def release(self, t_us: int) -> list[tuple[int, bytes]]:
        """The held ``(type, frame)`` due at board time ``t_us`` (µs), oldest first."""
        n = 0
        while n < len(self._held) and self._held[n][0] <= t_us:
            n += 1
        if not n:
            return []
        out = [(msg_type, data) for _, msg_type, data in self._held[:n]]
        del self._held[:n]
        cut = self.disconnected(t_us)
        if cut is not None:  # released into a pulled cable
            self._act(cut, t_us, len(out))
            return []
        return out

    def tx(self, data: bytes, msg_type: int,
           t_us: int) -> tuple[list[tuple[int, bytes]], bool]:
        """What to write for one outgoing frame at board time ``t_us`` (µs).

        Returns
        -------
        chunks : list of (int, bytes)
            ``(type, frame)`` to write now, in order (released delayed frames first).
        lost : bool
            True if this frame is a SAMPLE that was dropped or corrupted (a lockstep board
            then ticks again at once, as a free-running one would one period later).
        """
        cut = self.disconnected(t_us)
        if cut is not None:
            self._act(cut, t_us)
            return [], False
        out = self.release(t_us)
        lost = False
        if msg_type == MsgType.SAMPLE:
            i = self._active("drop", "tx", t_us)
            if i is not None:
                self._act(i, t_us)
                return out, True
            i = self._active("corrupt", "tx", t_us)
            if i is not None:
                self._act(i, t_us)
                data, lost = corrupt_frame(data), True
        for i, s in enumerate(self.specs):
            if s.kind == "delay" and s.target == "tx" and s.covers(t_us):
                self._act(i, t_us)
                self._held.append((s.end_us, msg_type, data))
                return out, lost
            if s.kind == "delay" and s.target == "lag" and t_us >= s.start_us:
                self._act(i, t_us)  # DURATION is the added latency, for good
                self._held.append((t_us + round(s.duration_s * 1e6), msg_type, data))
                return out, lost
        out.append((msg_type, data))
        return out, lost

    # host -> board ----------------------------------------------------------------------
    def rx(self, data: bytes, t_us: int) -> tuple[bytes | None, str | None]:
        """One complete received frame (encoded, delimiter included) at ``t_us`` (µs).

        Returns
        -------
        data : bytes or None
            The bytes to decode (maybe corrupted); None: discarded.
        kind : str or None
            ``"drop"``, ``"corrupt"`` or ``"disconnect"`` if a fault acted, else None.
        """
        cut = self.disconnected(t_us)
        if cut is not None:
            self._act(cut, t_us)
            return None, "disconnect"
        drop = self._active("drop", "rx", t_us)
        corrupt = self._active("corrupt", "rx", t_us)
        if (drop is None and corrupt is None) or _frame_type(data) != MsgType.COMMAND:
            return data, None
        if drop is not None:
            self._act(drop, t_us)
            return None, "drop"
        self._act(corrupt, t_us)
        return corrupt_frame(data), "corrupt"

    # sensors ----------------------------------------------------------------------------
    def sample(self, sample: Sample, t_us: int) -> Sample:
        """``sample`` with the freeze/range/wrap faults acting at ``t_us`` (µs) applied."""
        changes: dict[str, int] = {}
        for i, s in enumerate(self.specs):
            if s.kind == "wrap":  # the counter started short of 2**32 by WHEN
                changes["board_time_us"] = (t_us + (1 << 32) - s.start_us) & 0xFFFFFFFF
                if s.covers(t_us):
                    self._act(i, t_us)
                continue
            if s.kind not in ("freeze", "range") or not s.covers(t_us):
                continue
            field = _FIELD[s.target]
            value = changes.get(field, getattr(sample, field))
            rec = self.records[i]
            if s.kind == "freeze":
                if rec.frozen is None:
                    rec.frozen = value
                value = rec.frozen
            elif s.target == "stringpot":
                value = 0  # a broken wiper wire reads the bottom of the ADC
            elif s.target == "accel":
                value = _ACCEL_RAIL
            else:  # an encoder off by half a turn (a slipped coupling, a bad count)
                value += self.half_turn_counts
            changes[field] = value
            self._act(i, t_us)
        return replace(sample, **changes) if changes else sample

    # report -----------------------------------------------------------------------------
    def report(self) -> list[dict]:
        """Per spec: its text, kind, target, resolved WHEN, first action and frame count."""
        return [{"spec": s.text or s.describe(), "kind": s.kind, "target": s.target,
                 "when_s": s.when_s, "start_board_s": r.start_board_s,
                 "start_monotonic_s": r.start_monotonic_s, "frames_affected": r.frames}
                for s, r in zip(self.specs, self.records, strict=True)]
