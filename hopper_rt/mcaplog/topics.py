"""The log topics and what is derived from a record dataclass: binary layout, JSON Schema.

A topic is a name and a record dataclass (:class:`Topic`). Everything else comes from the
dataclass, in one place (:func:`layout_of`), so a field added to a record shows up in the
ring buffer, the file and its schema at once:

- the binary layout the control loop packs into the shared-memory ring: little-endian
  :mod:`struct`, ``int`` -> ``q`` (int64), ``float`` -> ``d`` (float64), ``bool`` -> ``?``,
  ``str`` -> a fixed 240-byte UTF-8 field (:data:`STR_BYTES`), cut at a character boundary
  and NUL-padded;
- the JSON Schema (draft-07, which every common validator compiles by default) of the
  topic's MCAP channel, shaped for what viewers parse (Foxglove, Lichtblick, PlotJuggler):
  an object whose properties are the fields, no others, each of ONE JSON type
  (``integer``, ``number``, ``boolean``, ``string``); ``title`` the record's class name;
  each property a ``title`` (the field name with its unit) and a ``description``: the
  record docstring's text for that field plus the unit read from the field name's suffix
  (:func:`unit_of`). An ``int`` field with named values (``phase``: FLIGHT, STANCE; the
  dataclass field's ``metadata={"enum": {0: "FLIGHT", ...}}``) lists them as ``oneOf`` of
  ``const`` and ``title``.

Floats may be NaN (``HopRecord.error_s`` of hop 0): JSON has no NaN, so a non-finite float
is left out of its message, and float fields are not ``required``;
:func:`~hopper_rt.mcaplog.info.read_messages` turns an absent float back into NaN (and the
``null`` of logs written before this rule).

The record types are imported lazily where they pull in heavy modules: ``/sim/truth``'s
:class:`~drivers.sim.backend.SimTruth` lives next to MuJoCo, which neither the loop on the
real rig nor the writer process needs (the writer receives plain :class:`Layout` data).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import math
import re
import struct
import typing
from collections.abc import Iterable
from dataclasses import dataclass

import orjson

from drivers.base import RawSample
from hopper_rt.mcaplog.errors import LogError
from hopper_rt.records import (
    CommandRecord,
    EventRecord,
    HopRecord,
    ModelRecord,
    StateRecord,
    TimingRecord,
)

END_METADATA = "hopper-rt.log"  #: name of the metadata record the writer adds at the end
DEFAULT_CHUNK_SIZE = 256 * 1024  #: bytes of messages a chunk holds before compression

STR_BYTES = 240  #: bytes of a ``str`` field in the binary layout (UTF-8, NUL-padded)
JSON_SCHEMA_DIALECT = "http://json-schema.org/draft-07/schema#"

_STRUCT_CODES = {int: "q", float: "d", bool: "?", str: f"{STR_BYTES}s"}
_KINDS = {int: "int", float: "float", bool: "bool", str: "str"}
_JSON_TYPES = {"int": "integer", "float": "number", "bool": "boolean", "str": "string"}
_SPHINX_ROLE = re.compile(r":[a-z]+:`~?(?:[\w.]*\.)?([^`]+)`")

# Field-name suffix -> unit, longest first (the project's convention: units in the names).
_UNIT_SUFFIXES = (
    ("_n_s_m", "N·s/m"), ("_m3_s", "m³/s"), ("_rad_s2", "rad/s²"), ("_m_s2", "m/s²"),
    ("_v_per_s", "V/s"), ("_rad_s", "rad/s"), ("_m_s", "m/s"), ("_n_m", "N/m"),
    ("_counts", "counts"), ("_rad", "rad"), ("_deg", "deg"), ("_hz", "Hz"), ("_pa", "Pa"),
    ("_us", "µs"), ("_ns", "ns"), ("_ms", "ms"), ("_s", "s"), ("_m", "m"), ("_n", "N"),
    ("_v", "V"),
)
# The few names whose unit is not in a suffix.
_UNIT_NAMES = {"v_c": "V"}


def unit_of(field_name: str) -> str | None:
    """The unit a field name carries (``hip_speed_m_s`` -> ``"m/s"``), or None."""
    if field_name in _UNIT_NAMES:
        return _UNIT_NAMES[field_name]
    for suffix, unit in _UNIT_SUFFIXES:
        if field_name.endswith(suffix) and len(field_name) > len(suffix):
            return unit
    return None


@dataclass(frozen=True, slots=True)
class LoopStatsRecord:
    """Loop timing over one window of about a second (``/loop``), computed by the writer
    process from the loop's per-tick :class:`~hopper_rt.records.TimingRecord`.

    Attributes
    ----------
    ticks : int
        Ticks in the window.
    window_s : float
        From the window's first tick to its last (log time).
    overruns : int
        Overruns counted during the window.
    overruns_total : int
        Overruns counted since the start.
    lateness_p50_us : float
        Median lateness of the window's ticks (start of a tick's work after its deadline).
    lateness_p99_us : float
        99th percentile of the window's tick lateness.
    lateness_max_us : float
        Largest tick lateness of the window.
    compute_p50_us : float
        Median compute time of the window's ticks (read, control, write, log hand-off).
    compute_p99_us : float
        99th percentile of the window's tick compute time.
    compute_max_us : float
        Longest tick compute time of the window.
    dropped : int
        Log records the ring buffer dropped (full) during the window.
    dropped_total : int
        Log records dropped since the start.
    """

    ticks: int
    window_s: float
    overruns: int
    overruns_total: int
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_max_us: float
    compute_p50_us: float
    compute_p99_us: float
    compute_max_us: float
    dropped: int
    dropped_total: int


@dataclass(frozen=True, slots=True)
class Layout:
    """What the ring and the writer need to know of a record type: plain, picklable data.

    Attributes
    ----------
    title : str
        The record's class name (the schema's name and title).
    fields : tuple of str
        Field names, in order.
    kinds : tuple of str
        ``"int"``, ``"float"``, ``"bool"`` or ``"str"`` per field.
    fmt : str
        The :mod:`struct` format of the payload (little-endian, no padding).
    size : int
        Payload bytes.
    schema : bytes
        The JSON Schema, serialized.
    """

    title: str
    fields: tuple[str, ...]
    kinds: tuple[str, ...]
    fmt: str
    size: int
    schema: bytes

    @property
    def str_indices(self) -> tuple[int, ...]:
        """Positions of the ``str`` fields."""
        return tuple(i for i, k in enumerate(self.kinds) if k == "str")


FOXGLOVE_LOG = "foxglove.Log"  #: the schema name Foxglove's Log panel shows
#: foxglove.Log levels, and the level of each event kind (others: INFO).
LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
EVENT_LEVELS = {"phase": 1, "warning": 3, "operator": 3, "overrun": 3, "fault": 4}


def event_log_message(log_time_ns: int, t_s: float, kind: str, text: str) -> dict:
    """An ``/events`` record as a ``foxglove.Log`` message: ``timestamp`` = its log time,
    ``level`` from its kind, ``name`` = the kind, ``message`` = the text; ``t_s`` (board
    time) kept, left out when not finite like every float."""
    message = {"timestamp": {"sec": log_time_ns // 1_000_000_000,
                             "nsec": log_time_ns % 1_000_000_000},
               "level": EVENT_LEVELS.get(kind, 2), "message": text, "name": kind,
               "file": "", "line": 0}
    if math.isfinite(t_s):
        message["t_s"] = t_s
    return message


def foxglove_log_schema() -> dict:
    """The JSON Schema of ``/events`` messages: ``foxglove.Log`` and ``t_s``."""
    def text(title: str, description: str, kind: str = "string") -> dict:
        return {"title": title, "type": kind, "description": description}

    levels = [{"const": v, "title": k} for k, v in LOG_LEVELS.items()]
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": FOXGLOVE_LOG,
        "description": "Something that happened during the run (foxglove.Log).",
        "type": "object",
        "properties": {
            "timestamp": {
                "title": "timestamp", "type": "object",
                "description": "The event's log time (board time since the first tick).",
                "properties": {
                    "sec": text("sec (s)", "Whole seconds. Unit: s.", "integer"),
                    "nsec": text("nsec (ns)", "Nanoseconds past sec. Unit: ns.", "integer"),
                },
                "required": ["sec", "nsec"], "additionalProperties": False,
            },
            "level": {**text("level", "Severity: DEBUG for phase changes, WARNING for "
                                      "warnings, operator stops and overruns, ERROR for "
                                      "faults, INFO otherwise.", "integer"),
                      "oneOf": levels},
            "message": text("message", "One line of text saying what happened. At most "
                                       f"{STR_BYTES} bytes of UTF-8."),
            "name": text("name", "The event's kind: phase, fault, operator, scenario, "
                                 "overrun, warning or info."),
            "file": text("file", "Source file (always empty)."),
            "line": text("line", "Source line (always 0).", "integer"),
            "t_s": text("t_s (s)", "Board time of the event. Unit: s. Absent when not "
                                   "finite.", "number"),
        },
        "required": ["timestamp", "level", "message", "name", "file", "line"],
        "additionalProperties": False,
    }


@dataclass(frozen=True, slots=True)
class Topic:
    """One log topic: its name and the record dataclass its messages hold.

    Parameters
    ----------
    name : str
        The MCAP topic, e.g. ``"/state"``.
    record_type : type or str
        A frozen dataclass of ``int``/``float``/``bool``/``str`` fields, or
        ``"module:Class"`` naming one (imported on first use).
    rate : str
        How often it is written: ``"tick"``, ``"hop"``, ``"1 Hz"``, ``"event"``.
    optional : bool
        Not every run has it (``/sim/truth``: sim only).
    internal : bool
        Handed to the writer process but not written to the file (``/loop/tick``: the
        writer turns it into the 1 Hz ``/loop`` statistics).
    shape : str or None
        A well-known message shape the writer gives the records instead of their own
        (``"foxglove.Log"`` for ``/events``); the ring carries the record as it is.
    """

    name: str
    record_type: type | str
    rate: str = "tick"
    optional: bool = False
    internal: bool = False
    shape: str | None = None

    @property
    def record_class(self) -> type:
        """The record dataclass (imported now if it was given by name)."""
        if isinstance(self.record_type, type):
            return self.record_type
        return _import_class(self.record_type, self.name)

    @property
    def layout(self) -> Layout:
        """The derived binary layout and JSON Schema (see the module docstring); a
        shaped topic has the shape's schema."""
        layout = layout_of(self.record_class)
        if self.shape == FOXGLOVE_LOG:
            layout = dataclasses.replace(layout, title=FOXGLOVE_LOG,
                                         schema=orjson.dumps(foxglove_log_schema()))
        return layout

    def json_schema(self) -> dict:
        """The JSON Schema of the topic's messages."""
        return orjson.loads(self.layout.schema)


def _import_class(target: str, topic: str) -> type:
    module_name, _, class_name = target.partition(":")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as err:
        raise LogError(f"topic {topic}: cannot import its record type {target} ({err})") from err
    return cls


@functools.cache
def layout_of(cls: type) -> Layout:
    """Binary layout and JSON Schema of a record dataclass (cached per class).

    Raises
    ------
    LogError
        ``cls`` is not a dataclass, or a field is not ``int``, ``float``, ``bool`` or ``str``.
    """
    if not dataclasses.is_dataclass(cls):
        raise LogError(f"{cls!r} is not a dataclass; log records are dataclasses")
    hints = typing.get_type_hints(cls)
    names, kinds, codes = [], [], []
    for f in dataclasses.fields(cls):
        tp = hints.get(f.name)
        if tp not in _KINDS:
            raise LogError(
                f"{cls.__name__}.{f.name} is {tp!r}; log record fields are int, float, bool "
                "or str"
            )
        names.append(f.name)
        kinds.append(_KINDS[tp])
        codes.append(_STRUCT_CODES[tp])
    fmt = "<" + "".join(codes)
    enums = {f.name: dict(f.metadata["enum"]) for f in dataclasses.fields(cls)
             if "enum" in f.metadata}
    schema = json_schema_of(cls.__name__, cls.__doc__ or "", names, kinds, enums)
    return Layout(cls.__name__, tuple(names), tuple(kinds), fmt, struct.calcsize(fmt),
                  orjson.dumps(schema))


def json_schema_of(title: str, doc: str, names: list[str], kinds: list[str],
                   enums: dict[str, dict[int, str]] | None = None) -> dict:
    """The JSON Schema (draft-07) of a record with these fields (rules: module docstring).

    Parameters
    ----------
    title : str
        The record's name.
    doc : str
        Its numpydoc docstring: the summary line becomes the schema's description, the
        ``Attributes`` entries the fields' descriptions.
    names, kinds : list of str
        Field names and kinds (``"int"``, ``"float"``, ``"bool"``, ``"str"``).
    enums : dict, optional
        Field name -> {value: name} for ``int`` fields with named values.
    """
    enums = enums or {}
    docs = {k: _plain(v) for k, v in _attribute_docs(doc).items()}
    properties = {}
    for name, kind in zip(names, kinds, strict=True):
        text = docs.get(name, "").rstrip(".")
        parts = [f"{text}." if text else ""]
        unit = unit_of(name)
        if unit:
            parts.append(f"Unit: {unit}.")
        if kind == "float":
            parts.append("Absent when not finite (NaN or an infinity: JSON has neither).")
        elif kind == "str":
            parts.append(f"At most {STR_BYTES} bytes of UTF-8.")
        prop = {"title": f"{name} ({unit})" if unit else name,
                "type": _JSON_TYPES[kind],
                "description": " ".join(p for p in parts if p)}
        if name in enums:
            prop["oneOf"] = [{"const": value, "title": label}
                             for value, label in sorted(enums[name].items())]
        properties[name] = prop
    summary = _plain(" ".join(inspect.cleandoc(doc).split("\n\n")[0].split()))
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": title,
        "description": summary,
        "type": "object",
        "properties": properties,
        "required": [n for n, k in zip(names, kinds, strict=True) if k != "float"],
        "additionalProperties": False,
    }


def _plain(text: str) -> str:
    """Docstring text without reST markup: ``:class:`~a.B``` -> B, double backticks ->
    single."""
    return _SPHINX_ROLE.sub(r"\1", text).replace("``", "`")


_ENTRY = re.compile(r"^(?P<names>[A-Za-z_][\w, ]*?)\s*:\s*\S")


def _attribute_docs(doc: str) -> dict[str, str]:
    """Field name -> description from a numpydoc ``Attributes`` section."""
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, str] = {}
    try:
        start = next(i for i, line in enumerate(lines[:-1])
                     if line.strip() == "Attributes" and set(lines[i + 1].strip()) == {"-"})
    except StopIteration:
        return out
    current: list[str] = []
    text: list[str] = []

    def close() -> None:
        for n in current:
            out[n] = " ".join(text)

    for i in range(start + 2, len(lines)):
        line = lines[i]
        if i + 1 < len(lines) and line.strip() and set(lines[i + 1].strip()) == {"-"}:
            break  # the next section
        if line and not line[0].isspace():
            m = _ENTRY.match(line)
            if m:
                close()
                current = [n.strip() for n in m.group("names").split(",") if n.strip()]
                text = []
                continue
        if line.strip() and current:
            text.append(line.strip())
    close()
    return out


# --- The project's topic table ---------------------------------------------------------

#: Topic groups the writer puts in chunks of their own (by name; the rest: the first):
#: the control topics replay and plot read (raw samples, commands, hops, events, loop
#: statistics), then the per-tick estimate and the sim's truth, the bulk of the bytes.
CHUNK_GROUPS: tuple[tuple[str, ...], ...] = ((), ("/state",), ("/sim/truth",))


def chunk_group(topic: str) -> int:
    """The index in :data:`CHUNK_GROUPS` of ``topic``'s group."""
    for i, names in enumerate(CHUNK_GROUPS):
        if topic in names:
            return i
    return 0


SENSORS_RAW = Topic("/sensors/raw", RawSample)
STATE = Topic("/state", StateRecord)
COMMAND = Topic("/command", CommandRecord)
LOOP = Topic("/loop", LoopStatsRecord, rate="1 Hz")
LOOP_TICK = Topic("/loop/tick", TimingRecord, internal=True)
HOP = Topic("/hop", HopRecord, rate="hop")
EVENTS = Topic("/events", EventRecord, rate="event", shape=FOXGLOVE_LOG)
MODEL = Topic("/controller/model", ModelRecord, rate="hop")
SIM_TRUTH = Topic("/sim/truth", "drivers.sim.backend:SimTruth", optional=True)
LINK = Topic("/loop/link", "drivers.serial.health:LinkRecord", rate="1 Hz", optional=True)

TOPICS: tuple[Topic, ...] = (SENSORS_RAW, STATE, COMMAND, LOOP, LOOP_TICK, HOP, EVENTS,
                             MODEL, SIM_TRUTH, LINK)
"""Every topic of the project; ``/loop/tick`` is internal, ``/sim/truth`` and
``/loop/link`` are a backend's (:data:`BACKEND_TOPICS`)."""

#: The topics a backend adds when it declares them (:attr:`drivers.base.Backend.topics`).
BACKEND_TOPICS: tuple[str, ...] = (SIM_TRUTH.name, LINK.name)


def run_topics(backend_topics: Iterable[str] = (), *, sim: bool = False,
               link: bool = False) -> tuple[Topic, ...]:
    """The topics of one run: all of :data:`TOPICS` but the backends' own
    (:data:`BACKEND_TOPICS`), of which those the backend declares
    (:attr:`drivers.base.Backend.topics`) or asked for by ``sim`` (``/sim/truth``) and
    ``link`` (``/loop/link``).

    Raises
    ------
    ValueError
        A declared topic that is not one of :data:`BACKEND_TOPICS` (its record type and
        schema live here, so a backend names one of them).
    """
    wanted = set(backend_topics)
    unknown = sorted(wanted - set(BACKEND_TOPICS))
    if unknown:
        raise ValueError(f"backend topic {unknown[0]!r} is not one of "
                         f"{', '.join(BACKEND_TOPICS)}")
    wanted |= {SIM_TRUTH.name} if sim else set()
    wanted |= {LINK.name} if link else set()
    return tuple(t for t in TOPICS if t.name not in BACKEND_TOPICS or t.name in wanted)


def record_json(record) -> bytes:
    """A record dataclass as its channel's JSON message: non-finite floats left out, as
    the schema says (the writer process does the same on its own fast path)."""
    message = {f.name: getattr(record, f.name) for f in dataclasses.fields(record)}
    for name, value in list(message.items()):
        if isinstance(value, float) and not math.isfinite(value):
            del message[name]
    return orjson.dumps(message)


def encode_str(text: str) -> bytes:
    """``text`` as at most :data:`STR_BYTES` bytes of UTF-8, cut at a character boundary."""
    data = text.encode("utf-8", "replace")
    if len(data) <= STR_BYTES:
        return data
    cut = STR_BYTES
    while cut > 0 and (data[cut] & 0xC0) == 0x80:  # a continuation byte: back up
        cut -= 1
    return data[:cut]


def decode_str(data: bytes) -> str:
    """The text of a packed ``str`` field (NUL padding removed)."""
    return data.rstrip(b"\0").decode("utf-8", "replace")
