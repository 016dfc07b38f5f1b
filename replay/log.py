"""Opening a hopper-rt run log for replay: checks, the rebuilt run, the recorded ticks.

:func:`open_run_log` checks that a file is an MCAP log made by a compatible hopper-rt
with the topics replay needs, and rebuilds what the run was made of from its metadata: the
resolved :class:`~hopper_rt.config.schema.Config` (the ``config.toml`` text, a full
config), the demand schedule (exactly as :func:`hopper_rt.run.execute` built it), the
scenario events and the initial belt speed. :meth:`RunLog.ticks` then yields the recorded
``/sensors/raw`` samples with the ``/command`` of the same tick (both logged every tick
with the same log time), in tick order. A file cut short is read up to its last complete
chunk; :attr:`RunLog.warnings` says so in one line once the stream reached the cut.

Every problem is a one-line :class:`~hopper_rt.mcaplog.LogError` (or the config loader's
:class:`~hopper_rt.errors.ConfigError`), never a traceback.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path

from drivers.base import RawSample
from hopper_rt import __version__
from hopper_rt.config import load_config
from hopper_rt.config.loader import config_from_data, read_toml
from hopper_rt.config.schema import Config
from hopper_rt.demand import DemandError, DemandSchedule, ScenarioEvent, parse_demand, parse_event
from hopper_rt.errors import HopperError
from hopper_rt.inputs import MAX_DEPTH, InputFileError, check_depth
from hopper_rt.mcaplog import LogError, log_info, read_messages
from hopper_rt.mcaplog.decode import record_from_json
from hopper_rt.mcaplog.errors import one_line
from hopper_rt.records import HopRecord, ModelRecord

RAW, COMMAND, HOP, EVENTS = "/sensors/raw", "/command", "/hop", "/events"
MODEL = "/controller/model"
REQUIRED_TOPICS = (RAW, COMMAND)
RUN_METADATA = "hopper-rt"
_RAW_FIELDS = ("board_time_us", "seq", "hip_counts", "knee_counts", "stringpot_counts",
               "accel_counts", "status")


def major_version(version: str) -> str:
    """The major part of a version string (``"0.1.0"`` -> ``"0"``)."""
    m = re.match(r"\s*(\d+)", version)
    return m.group(1) if m else version.strip()


def _merge(base: dict, over: dict) -> None:
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = value


def config_from_toml(text: str, override: Path | str | None = None, *,
                     where: str = "log") -> Config:
    """A :class:`Config` from a full config's TOML text, with ``override`` (a TOML file of
    any subset of keys) merged on top. A config without ``controller.hop.law`` (a log
    from before the model law) ran the paper law, and gets it; one without
    ``controller.phase.detector`` (from before the onset detector) dated its touchdowns at
    the crossing tick, and gets that; one without ``controller.model.envelope`` gave the
    model law the lookup's envelope, and gets that.

    Raises
    ------
    ConfigError
        The override file is not a valid config (one line naming it), or the log's text
        is not one.
    LogError
        The log's config text is not TOML.
    """
    try:
        data = tomllib.loads(text)
        check_depth(data)
    except tomllib.TOMLDecodeError as err:
        raise LogError(f"{where}: its config metadata is not valid TOML: {one_line(err)}") from err
    except (InputFileError, RecursionError) as err:
        raise LogError(f"{where}: its config metadata is nested more than {MAX_DEPTH} levels "
                       "deep") from err
    hop = data.get("controller", {}).get("hop")
    if isinstance(hop, dict):
        # Logs made before the hop law was configurable ran the paper law; today's
        # default (the model law) would not replay them.
        hop.setdefault("law", "paper")
    phase = data.get("controller", {}).get("phase")
    if isinstance(phase, dict):
        # Logs made before the onset detector dated each touchdown at its crossing tick.
        phase.setdefault("detector", "threshold")
    model = data.get("controller", {}).get("model")
    if isinstance(model, dict):
        # ... and gave the model law the lookup's envelope.
        model.setdefault("envelope", "lookup")
    source = f"{where}: its config metadata"
    if override is not None:
        load_config(override)  # the override's own problems, named by its file
        _merge(data, read_toml(Path(override)))
        source += f" with {override} on top"
    return config_from_data(data, source)


#: What a log's run metadata may say, as `hopper-rt run` accepts it: (low, high) for the
#: run's hops, its duration (s), its seed and its treadmill speed (m/s).
RUN_LIMITS = {"hops": (1, 100_000), "duration_s": (0.001, 86_400.0),
              "seed": (0, 2**63 - 1), "treadmill_speed_m_s": (-5.0, 5.0)}


def run_value(run: dict[str, str], key: str, default=None):
    """The run metadata's ``key`` as a number within :data:`RUN_LIMITS` (an int for hops
    and seed), or ``default`` when it is absent or empty.

    Raises
    ------
    DemandError
        A value that is not such a number (a log is data: ``hops = 1e11`` tried to
        allocate 248 GiB, ``duration_s = 86400`` ran for minutes, seed ``abc`` raised).
    """
    text = run.get(key, "")
    if text in ("", None):
        return default
    lo, hi = RUN_LIMITS[key]
    integer = isinstance(lo, int) and isinstance(hi, int)
    try:
        value = int(text) if integer else float(text)
    except (TypeError, ValueError):
        value = None
    if value is None or not (lo <= value <= hi):  # NaN fails the compare too
        kind = "a whole number" if integer else "a number"
        raise DemandError(f"run metadata {key} = {str(text)[:40]!r}: must be {kind} in "
                          f"{lo:g}..{hi:g}")
    return value


def _limits(cfg: Config, run: dict[str, str]) -> int:
    """The hops :func:`hopper_rt.run.execute` sized the demand schedule for."""
    hops = run_value(run, "hops")
    if hops is not None:
        return hops
    seconds = run_value(run, "duration_s", cfg.run.duration_s)
    max_ticks = round(seconds * cfg.loop.rate_hz)
    return math.ceil(max_ticks / 1000 / 0.3)


def build_demand(cfg: Config, run: dict[str, str]) -> DemandSchedule:
    """The run's demand schedule, as :func:`hopper_rt.run.execute` built it: from the
    schedule the log carries (``demand_schedule``), or, for a log from before it did, from
    the demand spec when that is self-contained (a period, ``steps:``, ``random:``). A
    log is data: a file path it names is never opened.

    Raises
    ------
    DemandError
        The schedule is malformed, or an older log names a demand file.
    """
    spec = run.get("demand") or cfg.run.demand
    stored = run.get("demand_schedule")
    if stored is not None:
        return _stored_schedule(stored, spec)
    if spec.lower().endswith(".csv"):
        raise DemandError(f"its demand is a file ({spec!r}) and it does not carry the "
                          "schedule itself (made before logs did): replay does not open "
                          "paths a log names")
    seed = run_value(run, "seed", cfg.run.seed)
    return parse_demand(spec, seed=seed, hops=_limits(cfg, run) + 10,
                        step_hops=cfg.run.step_hops, random_hold=cfg.run.random_hold_hops,
                        start_hops=cfg.run.start_hops)


def _stored_schedule(text: str, spec: str) -> DemandSchedule:
    try:
        doc = json.loads(text)
        values = tuple(float(v) for v in doc["values"])
        hold, start = doc["hold"], doc["start_hops"]
    except (ValueError, TypeError, KeyError) as err:
        raise DemandError(f"demand_schedule metadata is not a schedule: {err}") from err
    ok = (values and all(math.isfinite(v) and 0.05 <= v <= 5.0 for v in values)
          and isinstance(hold, int) and hold >= 1 and isinstance(start, int) and start >= 0)
    if not ok:
        raise DemandError("demand_schedule metadata: periods must be 0.05-5 s, hold >= 1, "
                          "start_hops >= 0")
    return DemandSchedule(values, hold, start, spec)


def build_events(run: dict[str, str]) -> tuple[ScenarioEvent, ...]:
    text = run.get("events", "")
    return tuple(parse_event(item) for item in text.split(",") if item.strip())


@dataclass(slots=True)  # not frozen: one a tick (see hopper_rt.records)
class Tick:
    """One recorded tick: its log time, the raw sample fed in and the command logged."""

    t_ns: int
    raw: RawSample
    command: dict


@dataclass
class RunLog:
    """A hopper-rt log opened for replay (see :func:`open_run_log`).

    Attributes
    ----------
    path : str
    complete : bool
        False: cut short, read up to its last complete chunk.
    metadata : dict
        All metadata records by name.
    run : dict
        The ``hopper-rt`` metadata record.
    config_toml : str
        The resolved config the run used, as TOML.
    config : Config
        Rebuilt from ``config_toml`` (plus the override asked for).
    demand : DemandSchedule
    events : tuple of ScenarioEvent
    belt_speed_m_s : float
        Treadmill speed at the start.
    topics : dict of str to int
        Messages per topic (for a cut file: before the cut).
    hops, phase_events, models : list
        Filled while :meth:`ticks` runs: the recorded ``/hop`` messages, the ``/events``
        messages of kind ``phase`` and the ``/controller/model`` messages.
    warnings : list of str
        One line each (a cut file, ticks that could not be paired).
    """

    path: str
    complete: bool
    metadata: dict[str, dict[str, str]]
    run: dict[str, str]
    config_toml: str
    config: Config
    demand: DemandSchedule
    events: tuple[ScenarioEvent, ...]
    belt_speed_m_s: float
    topics: dict[str, int]
    problem: str | None = None
    hops: list[dict] = field(default_factory=list)
    phase_events: list[dict] = field(default_factory=list)
    models: list[dict] = field(default_factory=list)
    end_events: list[tuple[int, str]] = field(default_factory=list)  # fault/stop: (t, text)
    warnings: list[str] = field(default_factory=list)

    def _collect(self, per_topic: dict) -> None:
        """A batch's ``/hop`` records, phase events and how the run ended."""
        hops = per_topic.get(HOP)
        if hops:
            for msg in hops[1]:  # checked as records, kept as the dicts compared
                record_from_json(HopRecord, msg, f"{self.path}: /hop message {len(self.hops)}")
                self.hops.append(msg)
        models = per_topic.get(MODEL)
        if models:
            for msg in models[1]:
                record_from_json(ModelRecord, msg,
                                 f"{self.path}: {MODEL} message {len(self.models)}")
                self.models.append(msg)
        events = per_topic.get(EVENTS)
        if events:
            for t_ns, msg in zip(*events, strict=True):
                if msg.get("kind") == "phase":
                    self.phase_events.append(msg)
                elif msg.get("kind") in ("fault", "operator"):  # how the run ended
                    self.end_events.append((t_ns, msg.get("text", "")))

    def ticks(self) -> Iterator[Tick]:
        """The recorded ticks in order; ``/hop`` and phase ``/events`` are collected on the
        way (:attr:`hops`, :attr:`phase_events`)."""
        self.hops.clear()
        self.phase_events.clear()
        self.models.clear()
        self.end_events.clear()
        messages = read_messages(self.path, (RAW, COMMAND, HOP, EVENTS, MODEL))
        raw_fields = itemgetter(*_RAW_FIELDS)
        pairs = _Pairing()
        for per_topic, _ in messages.batches():
            self._collect(per_topic)
            for t_ns, r, c in pairs.add(per_topic.get(RAW), per_topic.get(COMMAND)):
                yield Tick(t_ns, RawSample(*raw_fields(r)), c)
        unpaired = pairs.finish()
        self.problem = messages.problem
        if unpaired:
            self.warnings.append(f"{self.path}: {unpaired} /sensors/raw or /command messages "
                                 "without their pair (dropped records?) were skipped")
        if not self.complete:
            why = (self.problem or "no summary").removeprefix(f"{self.path}: ")
            self.warnings.append(f"{self.path}: cut short ({why}); replayed the ticks up to "
                                 "the last complete chunk")


class _Pairing:
    """Each ``/sensors/raw`` sample with the ``/command`` of the same log time, a chunk's
    batch at a time. A chunk may close between a tick's sample and its command (full, or
    at a timed flush): what is left of one batch waits for the next. A message whose pair
    never comes (a dropped record) is counted and skipped."""

    def __init__(self) -> None:
        self.raw_t: list[int] = []
        self.raw: list[dict] = []
        self.command_t: list[int] = []
        self.command: list[dict] = []
        self.unpaired = 0

    def add(self, raw, command) -> Iterator[tuple[int, dict, dict]]:
        """The pairs complete with this batch's ``(times, messages)`` of each topic."""
        if raw:
            self.raw_t += raw[0]
            self.raw += raw[1]
        if command:
            self.command_t += command[0]
            self.command += command[1]
        rt, ct = self.raw_t, self.command_t
        n = min(len(rt), len(ct))
        if rt[:n] == ct[:n]:  # the usual chunk: the same ticks in both, in order
            i = j = n
            yield from zip(rt[:n], self.raw[:n], self.command[:n], strict=True)
        else:
            i, j = yield from self._merge()
        del self.raw_t[:i], self.raw[:i], self.command_t[:j], self.command[:j]

    def _merge(self):
        """Pairs by log time, skipping a message older than the other topic's next (each
        topic's times rise); returns how far each list was used."""
        rt, ct = self.raw_t, self.command_t
        i = j = 0
        while i < len(rt) and j < len(ct):
            if rt[i] == ct[j]:
                yield rt[i], self.raw[i], self.command[j]
                i += 1
                j += 1
            elif rt[i] < ct[j]:
                i += 1
                self.unpaired += 1
            else:
                j += 1
                self.unpaired += 1
        return i, j

    def finish(self) -> int:
        """How many messages went unpaired, counting those still waiting at the end."""
        return self.unpaired + len(self.raw_t) + len(self.command_t)


def open_run_log(path: str | os.PathLike, config_override: Path | str | None = None,
                 calibration: Path | str | None = None, warn=None) -> RunLog:
    """Open and check a hopper-rt log and rebuild its run (see the module docstring).

    Raises
    ------
    LogError
        Not an MCAP file, not made by hopper-rt, an incompatible version, missing topics,
        unusable metadata (one line each).
    ConfigError, CalibrationFileError
        The override or calibration file is unusable (one line).
    """
    name = os.fspath(path)
    # LogError: missing, not MCAP, ... The chunks are checked as the ticks read them (a
    # damaged one is a LogError naming it then): a replay with a hole would not be the run.
    info = log_info(name, verify=False, faults=False)
    run = info.metadata.get(RUN_METADATA)
    if run is None:
        raise LogError(f"{name}: not a hopper-rt log (no hopper-rt metadata)")
    version = run.get("version", "")
    if major_version(version) != major_version(__version__):
        raise LogError(f"{name}: made by hopper-rt {version or '(unknown version)'}, this is "
                       f"{__version__}: replay needs the same major version")
    missing = [t for t in REQUIRED_TOPICS if t not in info.topics]
    if missing:
        raise LogError(f"{name}: not replayable: missing topic{'s' if len(missing) > 1 else ''} "
                       f"{', '.join(missing)}")
    toml = info.metadata.get("config", {}).get("toml")
    if not toml:
        raise LogError(f"{name}: no config metadata (config.toml): cannot rebuild the controller")
    try:
        cfg = config_from_toml(toml, config_override, where=name)
        if calibration is not None:
            from hopper_rt.calibration.file import apply_calibration
            cfg = apply_calibration(cfg, calibration, warn=warn)
        demand = build_demand(cfg, run)
        events = build_events(run)
        belt = run_value(run, "treadmill_speed_m_s", 0.0)
        for key in ("hops", "duration_s", "seed"):
            run_value(run, key)  # each checked here, before any command uses it
    except (DemandError, ValueError) as err:
        raise LogError(f"{name}: cannot rebuild the run from its metadata: {one_line(err)}") \
            from err
    except HopperError:
        raise
    return RunLog(name, info.complete, info.metadata, dict(run), toml, cfg, demand, events,
                  belt, dict(info.topics), info.problem)

