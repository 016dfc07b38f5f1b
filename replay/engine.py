"""Replay: a fresh controller fed a log's recorded sensor samples, compared with the log.

:func:`replay` rebuilds the run's controller from the log's metadata
(:func:`replay.log.open_run_log`), optionally changed by a config override and/or a
calibration file, feeds it the recorded ``/sensors/raw`` samples in tick order, applies the
run's belt-speed scenario events to ``controller.belt_speed_m_s`` by the run's own
:class:`~hopper_rt.scenario.ScenarioSchedule` (after a tick, in flight, once
``controller.hops`` reached the event's hop; ground events only change the sim and are
skipped in the same order), and
compares every tick's :class:`~hopper_rt.records.CommandRecord` with the recorded
``/command`` bit for bit (float equality with the sign of zero; NaN equals NaN; the log's
JSON round-trips doubles exactly).

Without a change the controller is deterministic, so the report is ``identical`` (with the
tick count: said only when every command is the recording's bit for bit) or names the
first differing tick and field, and, in one line (:mod:`replay.cause`), how: the recorded
start-up constants and environment fields that are not this replay's, the largest
difference in volts, and whether any discrete decision changed. With a change it lists per hop
the recorded and replayed ``V_c`` and its terms, touchdowns and lift-offs that moved, and
how the valve commands differ. Replay is open loop: it shows what the controller would have
commanded on the recorded sensor data, not how the leg would have moved.
"""

from __future__ import annotations

import math
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from hopper_rt.control.controller import HopperController
from hopper_rt.mcaplog.errors import LogError
from hopper_rt.records import CommandRecord, HopRecord
from hopper_rt.scenario import ScenarioSchedule
from replay.cause import Cause, find_cause
from replay.log import RunLog, open_run_log

CAVEAT = ("replay shows what the controller would have commanded on the recorded sensor "
          "data, not how the leg would have moved")
_FLOATS = struct.Struct("<5d")  # a command's float fields, for the bitwise compare
COMMAND_FIELDS = ("hip_v", "knee_v", "armed", "v_c", "hip_ref_rad", "knee_ref_rad", "clamped")
HOP_TERMS = ("touchdown_s", "period_s", "demand_s", "error_s", "next_demand_s", "v_c", "ff_v",
             "p_v", "i_v", "offset_v", "kp_v_per_s", "saturated", "retract_m")
#: Terms a log may predate, with the value its recorder used (no retraction before it).
HOP_TERM_DEFAULTS = {"retract_m": 0.0}


def same(a, b) -> bool:
    """Bit-for-bit equality of two logged values: ``==`` plus the sign of zero; NaN equals
    NaN."""
    if a == b:
        return a != 0 or math.copysign(1.0, a) == math.copysign(1.0, b)
    return a != a and b != b


@dataclass(frozen=True)
class TickDiff:
    """The first tick whose replayed command differs from the recorded one."""

    index: int
    t_ns: int
    field: str
    recorded: object
    replayed: object

    @property
    def t_s(self) -> float:
        return self.t_ns * 1e-9

    def line(self) -> str:
        return (f"replay differs from the recording at tick {self.index} (t = {self.t_s:.3f} s): "
                f"{self.field} recorded {self.recorded!r}, replayed {self.replayed!r}")


@dataclass(frozen=True)
class HopDiff:
    """One hop's decision, recorded and replayed (``None`` where one side has no such
    hop)."""

    hop: int
    recorded: dict | None
    replayed: dict | None

    @property
    def changed(self) -> bool:
        if self.recorded is None or self.replayed is None:
            return True
        return any(not same(self.recorded.get(k, HOP_TERM_DEFAULTS.get(k)), self.replayed[k])
                   for k in HOP_TERMS)


@dataclass(frozen=True)
class MovedEvent:
    """A touchdown or lift-off whose time changed (``None``: it did not happen on that
    side)."""

    what: str
    recorded_s: float | None
    replayed_s: float | None


@dataclass
class ChannelDiff:
    """Absolute differences of one valve command over the replayed ticks, volts."""

    ticks: int = 0
    max_v: float = 0.0
    sum_v: float = 0.0

    def mean_v(self, n: int) -> float:
        return self.sum_v / n if n else 0.0


@dataclass
class ReplayReport:
    """What :func:`replay` found (see the module docstring)."""

    path: str
    config_override: str | None
    calibration: str | None
    complete: bool = True
    ticks: int = 0
    first_diff: TickDiff | None = None
    differing_ticks: int = 0
    fault: str | None = None  # the replayed controller's, when the recording had none
    #: How the recorded run ended at its last tick, when it did by a fault or a stop:
    #: (tick, text, whether the replayed controller reproduced it).
    recorded_end: tuple[int, str, bool] | None = None
    hip: ChannelDiff = field(default_factory=ChannelDiff)
    knee: ChannelDiff = field(default_factory=ChannelDiff)
    v_c_max_v: float = 0.0  # the largest difference of a tick's V_c
    clamp_ticks: int = 0  # ticks whose clamped flag differs
    cause: Cause = field(default_factory=Cause)
    valve_ticks: int = 0  # ticks where hip_v or knee_v differ
    hops: list[HopDiff] = field(default_factory=list)
    moved_events: list[MovedEvent] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    replayed_commands: list[tuple[int, CommandRecord]] = field(default_factory=list, repr=False)
    replayed_hops: list[tuple[int, HopRecord]] = field(default_factory=list, repr=False)

    @property
    def changed(self) -> bool:
        """Replayed with an override or a calibration."""
        return self.config_override is not None or self.calibration is not None

    @property
    def identical(self) -> bool:
        return self.first_diff is None and self.fault is None

    def _end_text(self) -> str:
        if self.recorded_end is None:
            return ""
        tick, text, reproduced = self.recorded_end
        if reproduced:
            return f"; the run's fault at tick {tick} reproduced: {text}"
        return (f"; the run ended at tick {tick} by something outside the controller "
                f"({text}): compared up to there")

    @property
    def ticks_per_s(self) -> float:
        return self.ticks / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def realtime_factor(self) -> float:
        """Replay speed as a multiple of the 1 kHz loop's real time."""
        return self.ticks_per_s / 1000.0

    def summary_line(self) -> str:
        speed = f"{self.ticks_per_s:,.0f} ticks/s ({self.realtime_factor:.1f}x real time)"
        cut = "" if self.complete else " (cut short)"
        if self.fault is not None:
            what = f"replayed controller faulted after {self.ticks} ticks: {self.fault}"
        elif not self.changed:
            what = (f"identical, {self.ticks} ticks{self._end_text()}" if self.identical else
                    f"DIFFERS at tick {self.first_diff.index} "
                    f"(t = {self.first_diff.t_s:.3f} s, {self.first_diff.field}); "
                    f"{self.differing_ticks} of {self.ticks} ticks differ")
        else:
            changed = sum(h.changed for h in self.hops)
            what = (f"{self.ticks} ticks, {changed} of {len(self.hops)} hops changed, "
                    f"valve commands differ on {self.valve_ticks} ticks")
        return f"{self.path}: {what}{cut}; {speed}"

    def lines(self) -> list[str]:
        """The full report, one string per line."""
        out = [self.summary_line()]
        if not self.changed:
            if self.first_diff is not None:
                out.append(self.first_diff.line())
                out.append(self.cause.line())
            elif self.cause.constants:  # identical commands, yet a constant moved
                out.append("note: identical commands, but " + self.cause.line()[7:])
            elif self.cause.unchecked_line() is not None:
                out.append(f"note: {self.cause.unchecked_line()}")
            return out
        changes = (self.config_override, self.calibration)
        out.append(f"changed: {', '.join(x for x in changes if x)}")
        out.append("hop  term        recorded     replayed")
        for h in self.hops:
            if not h.changed:
                continue
            for k in ("v_c", "ff_v", "p_v", "i_v", "offset_v", "touchdown_s"):
                r = "-" if h.recorded is None else _fmt(h.recorded.get(k))
                p = "-" if h.replayed is None else _fmt(h.replayed[k])
                out.append(f"{h.hop:>3}  {k:<10} {r:>11}  {p:>11}")
        for e in self.moved_events:
            out.append(f"moved: {e.what}: recorded {_fmt(e.recorded_s)} s, "
                       f"replayed {_fmt(e.replayed_s)} s")
        n = self.ticks
        out.append(f"valve commands differ on {self.valve_ticks} of {n} ticks: hip max "
                   f"{self.hip.max_v:.4f} V mean {self.hip.mean_v(n):.4f} V, knee max "
                   f"{self.knee.max_v:.4f} V mean {self.knee.mean_v(n):.4f} V")
        out.append(f"note: {CAVEAT}")
        return out

    def as_dict(self) -> dict:
        n = self.ticks
        d = {
            "log": self.path, "complete": self.complete, "config_override": self.config_override,
            "calibration": self.calibration, "ticks": n, "identical": self.identical,
            "first_diff": None if self.first_diff is None else {
                "tick": self.first_diff.index, "t_s": self.first_diff.t_s,
                "field": self.first_diff.field, "recorded": _json(self.first_diff.recorded),
                "replayed": _json(self.first_diff.replayed)},
            "differing_ticks": self.differing_ticks, "fault": self.fault,
            "valve": {"ticks": self.valve_ticks,
                      "hip_max_v": self.hip.max_v, "hip_mean_v": self.hip.mean_v(n),
                      "knee_max_v": self.knee.max_v, "knee_mean_v": self.knee.mean_v(n)},
            "ticks_per_s": _json(self.ticks_per_s), "realtime_factor": _json(self.realtime_factor),
            "wall_s": self.wall_s, "warnings": self.warnings, "cause": self.cause.as_dict(),
        }
        if self.changed:
            d["hops"] = [{"hop": h.hop, "changed": h.changed,
                          "recorded": _jsond(h.recorded), "replayed": _jsond(h.replayed)}
                         for h in self.hops]
            d["moved_events"] = [{"what": e.what, "recorded_s": e.recorded_s,
                                  "replayed_s": e.replayed_s} for e in self.moved_events]
            d["caveat"] = CAVEAT
        return d


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return "nan" if x != x else f"{x:.4f}"
    return str(x)


def _json(x):
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _jsond(d: dict | None) -> dict | None:
    return None if d is None else {k: _json(d.get(k)) for k in HOP_TERMS}


def replay(log_path: str | os.PathLike, config_override: Path | str | None = None,
           calibration: Path | str | None = None, *, keep_records: bool = False,
           warn=None) -> ReplayReport:
    """Replay one log (see the module docstring).

    ``keep_records`` keeps the replayed commands and hop records (with their log times)
    in the report, for writing them out.

    Raises
    ------
    LogError, ConfigError, CalibrationFileError
        One line: the log cannot be replayed at all.
    """
    start = time.perf_counter()
    log = open_run_log(log_path, config_override, calibration, warn=warn)
    report = ReplayReport(log.path, None if config_override is None else str(config_override),
                          None if calibration is None else str(calibration),
                          complete=log.complete)
    controller = HopperController(log.config, log.demand, belt_speed_m_s=log.belt_speed_m_s)
    derived = controller.derived_constants()
    replayed_phase, refusals = _run(log, report, keep_records, controller)
    if report.ticks == 0:  # nothing was compared: "identical" would be a lie
        why = next((text for _, text in log.end_events), "it holds no /sensors/raw")
        raise LogError(f"{log.path}: no tick to replay ({why})")
    report.warnings.extend(log.warnings)
    _compare_hops(log, report)
    _compare_phase_events(log.phase_events, replayed_phase, report)
    report.cause = find_cause(log.metadata, derived, code=not report.identical)
    _count_decisions(log, report, refusals)
    report.wall_s = time.perf_counter() - start
    return report


def _ended(report: ReplayReport, log: RunLog, index: int, tick, fault: str | None) -> None:
    """The recorded run's end at ``tick``: reproduced (the same fault), from outside the
    controller (a link, a log writer, a signal: nothing to reproduce), or not the run's
    (the replay faulted where the recording went on)."""
    if tick.command["armed"]:  # the recording went on
        report.fault = fault
        return
    text = next((t for t_ns, t in log.end_events if t_ns == tick.t_ns), "the safe command")
    if fault is not None and fault != text:
        report.fault = fault  # a fault of its own where the recording had another
        return
    report.recorded_end = (index, text, fault is not None)


def _run(log: RunLog, report: ReplayReport, keep: bool, controller: HopperController
         ) -> tuple[list[tuple[str, float]], dict[int, bool]]:
    """Feed every recorded tick; returns the replayed phase events and, per model update,
    whether the replayed law refused it."""
    due = ScenarioSchedule(log.events).pop_due  # the run's rule for when an event applies
    phase_events: list[tuple[str, float]] = []
    hops: list[tuple[int, HopRecord]] = report.replayed_hops
    commands = report.replayed_commands
    hip, knee = report.hip, report.knee
    step = controller.step
    pack = _FLOATS.pack
    index = 0
    first = None
    differing = valve = clamp = 0
    v_c_max = 0.0
    refusals: dict[int, bool] = {}
    ticks = log.ticks()
    for tick in ticks:
        out = step(tick.raw)
        c = tick.command
        if out.fault is not None or not c["armed"]:
            # The recording's only disarmed command is its last, safe one: the run ended
            # there by a fault or a stop; the replay's own fault must be that one.
            for _ in ticks:  # read on: the tick's /events line comes after its command
                pass
            _ended(report, log, index, tick, out.fault)
            break
        rec = out.command_record
        # Bit for bit: the floats' bytes, then the flags; per field only on a difference.
        if (pack(rec.hip_v, rec.knee_v, rec.v_c, rec.hip_ref_rad, rec.knee_ref_rad)
                != pack(c["hip_v"], c["knee_v"], c["v_c"], c["hip_ref_rad"], c["knee_ref_rad"])
                or rec.armed is not c["armed"] or rec.clamped is not c["clamped"]):
            mine = (rec.hip_v, rec.knee_v, rec.armed, rec.v_c, rec.hip_ref_rad,
                    rec.knee_ref_rad, rec.clamped)
            theirs = (c["hip_v"], c["knee_v"], c["armed"], c["v_c"], c["hip_ref_rad"],
                      c["knee_ref_rad"], c["clamped"])
            bad = [k for k, a, b in zip(COMMAND_FIELDS, theirs, mine, strict=True)
                   if not same(a, b)]
            if bad:
                differing += 1
                if first is None:
                    k = bad[0]
                    first = TickDiff(index, tick.t_ns, k, c[k], getattr(rec, k))
                dh = abs(rec.hip_v - c["hip_v"])
                dk = abs(rec.knee_v - c["knee_v"])
                if dh or dk or "hip_v" in bad or "knee_v" in bad:
                    valve += 1
                if dh:
                    hip.ticks += 1
                    hip.sum_v += dh
                    hip.max_v = max(hip.max_v, dh)
                if dk:
                    knee.ticks += 1
                    knee.sum_v += dk
                    knee.max_v = max(knee.max_v, dk)
                v_c_max = max(v_c_max, abs(rec.v_c - c["v_c"]))
                clamp += rec.clamped is not c["clamped"]
        if out.events:
            phase_events.extend((e.text, e.t_s) for e in out.events if e.kind == "phase")
        if out.hop is not None:
            hops.append((tick.t_ns, out.hop))
        if out.model is not None:
            refusals[out.model.hop] = out.model.refused
        if keep:
            commands.append((tick.t_ns, rec))
        event = due(controller.hops, out.state)
        while event is not None:  # ground events change only the sim: skipped
            if event.key == "belt":
                controller.belt_speed_m_s = float(event.value)
            event = due(controller.hops, out.state)
        index += 1
    ended_in_tick = report.recorded_end is not None  # that tick was compared too
    if not ended_in_tick and report.fault is None and log.end_events:
        # Stopped after its last whole tick (a signal is seen before the next read): the
        # end was not the controller's, and every tick before it was compared.
        report.recorded_end = (index, log.end_events[-1][1], False)
    report.ticks = index + ended_in_tick
    report.first_diff = first
    report.differing_ticks = differing
    report.valve_ticks = valve
    report.v_c_max_v, report.clamp_ticks = v_c_max, clamp
    return phase_events, refusals


def _count_decisions(log: RunLog, report: ReplayReport, refusals: dict[int, bool]) -> None:
    """The cause's size and decisions: the largest command difference in volts, and how
    many phase switches, hop saturations, tick clampings and model refusals differ."""
    cause = report.cause
    cause.max_command_v = max(report.hip.max_v, report.knee.max_v, report.v_c_max_v)
    d = cause.decisions
    d["phase_switches"] = len(report.moved_events)
    d["saturations"] = sum(1 for h in report.hops if h.recorded is None or h.replayed is None
                           or h.recorded.get("saturated") != h.replayed["saturated"])
    d["clampings"] = report.clamp_ticks
    recorded = {int(m["hop"]): bool(m["refused"]) for m in log.models
                if isinstance(m.get("hop"), int) and "refused" in m}
    d["model_refusals"] = sum(1 for n in recorded.keys() | refusals.keys()
                              if recorded.get(n) != refusals.get(n))


def _compare_hops(log: RunLog, report: ReplayReport) -> None:
    recorded = {int(h["hop"]): h for h in log.hops}
    replayed = {rec.hop: {k: getattr(rec, k) for k in HOP_TERMS}
                for _, rec in report.replayed_hops}
    for n in sorted(recorded.keys() | replayed.keys()):
        report.hops.append(HopDiff(n, recorded.get(n), replayed.get(n)))


def _compare_phase_events(recorded: list[dict], replayed: list[tuple[str, float]],
                          report: ReplayReport) -> None:
    mine = dict(replayed)
    theirs = {e["text"]: e["t_s"] for e in recorded}
    for what in sorted(theirs.keys() | mine.keys(), key=lambda w: min(
            theirs.get(w, math.inf), mine.get(w, math.inf))):
        a, b = theirs.get(what), mine.get(what)
        if a is None or b is None or not same(a, b):
            report.moved_events.append(MovedEvent(what, a, b))
