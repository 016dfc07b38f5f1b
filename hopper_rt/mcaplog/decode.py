"""A logged JSON message back into its record, checked field by field.

A log is input like any other: a file edited, damaged or written by another tool can hold
a ``/hop`` message with a field missing, a number as a string, or no object at all.
:func:`record_from_json` turns such a message into one line naming the topic, the
message and the field, instead of a ``TypeError`` deep in a plot or a replay.

The rules follow how the writer encodes records (:mod:`hopper_rt.records`): ``int``,
``float``, ``bool`` and ``str`` fields; a float that was NaN is left out or ``null`` (JSON
has no NaN; the reader gives NaN back); a field with a default may be missing (a log
written before the field existed); a field the record does not know is left out (a log of
a newer version still reads).
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache
from typing import Any, TypeVar

from hopper_rt.mcaplog.errors import LogError

R = TypeVar("R")

#: The JSON types each record field type accepts (bool is an int in Python: not here).
_ACCEPTS = {"float": (int, float), "int": (int,), "bool": (bool,), "str": (str,)}


@cache
def _fields(cls: type) -> tuple[tuple[str, str, bool], ...]:
    """(name, type name, required) of each field of the record class ``cls``."""
    return tuple((f.name, str(f.type), f.default is dataclasses.MISSING
                  and f.default_factory is dataclasses.MISSING)
                 for f in dataclasses.fields(cls))


def record_from_json(cls: type[R], message: Any, where: str) -> R:
    """The record ``cls`` a decoded JSON ``message`` holds.

    Parameters
    ----------
    cls : type
        A record dataclass of :mod:`hopper_rt.records`.
    message : object
        The decoded message.
    where : str
        What to name in an error, e.g. ``"log.mcap: /hop message 3"``.

    Raises
    ------
    LogError
        The message is not an object, lacks a field without a default, or holds a value
        of the wrong type (one line).
    """
    if not isinstance(message, dict):
        raise LogError(f"{where}: is {json_kind(message)}, not an object of the "
                       f"{cls.__name__} fields")
    values = {}
    for name, kind, required in _fields(cls):
        if name not in message:
            if required:
                raise LogError(f"{where}: has no field '{name}' (a {cls.__name__} needs it)")
            continue
        values[name] = _value(message[name], kind, f"{where}: {name}")
    return cls(**values)


def _value(value: Any, kind: str, where: str) -> Any:
    if kind == "float" and value is None:
        return math.nan  # the writer's NaN
    accepted = _ACCEPTS[kind]
    if (isinstance(value, bool) and kind != "bool") or not isinstance(value, accepted):
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise LogError(f"{where} = {shown}: must be {_WORDS[kind]}")
    if kind == "float":
        try:
            value = float(value)  # NaN stays NaN: the reader restores the writer's nulls
        except OverflowError:  # an integer of hundreds of digits
            raise LogError(f"{where}: is beyond a float's range") from None
    return value


def json_kind(value: Any) -> str:
    """What a decoded JSON value is, in JSON's words (``null``, ``an array``, ...)."""
    return _KINDS.get(type(value), type(value).__name__)


_KINDS = {type(None): "null", list: "an array", dict: "an object", str: "a string",
          bool: "true or false", int: "a number", float: "a number"}
_WORDS = {"float": "a number (or null)", "int": "an integer", "bool": "true or false",
          "str": "a string"}
