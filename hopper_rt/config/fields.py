"""Field declarations for the config dataclasses: type, allowed range and unit in one place.

A config dataclass declares each field with one of the helpers below; the loader reads
the metadata to check every value it loads and to say, in one line, what is allowed.
This package's tables take no default here: they live in the TOML files of
``configs/``. A backend's own table (``[backends.NAME]``, another package's) has no file
there, so its settings dataclass gives each field its ``default=``: its one place.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field
from typing import Any


@dataclass(frozen=True)
class Check:
    """What one config value may be.

    Attributes
    ----------
    kind : str
        ``"float"``, ``"int"``, ``"bool"``, ``"str"`` or ``"float_list"``.
    gt, ge, lt, le : float or None
        Bounds (exclusive ``gt``/``lt``, inclusive ``ge``/``le``); for a list, on each item.
    choices : tuple of str, optional
        The allowed strings.
    min_items : int
        Shortest allowed list.
    unit : str
        Unit, for messages and ``--help`` text.
    """

    kind: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] = ()
    min_items: int = 0
    unit: str = ""

    def allowed(self) -> str:
        """A short phrase saying what is allowed, e.g. ``a number > 0 and <= 1 (s)``."""
        if self.kind == "bool":
            return "true or false"
        if self.kind == "str":
            if not self.choices:
                return "a string without NUL characters"
            return "one of " + ", ".join(repr(c) for c in self.choices)
        noun = {"float": "a number", "int": "a whole number"}.get(self.kind)
        if noun is None:
            noun = (f"a list of at least {self.min_items} numbers, each" if self.min_items
                    else "a list of numbers")
        bounds = [
            f"{op} {value:g}"
            for op, value in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le))
            if value is not None
        ]
        text = noun + (" " + " and ".join(bounds) if bounds else "")
        return text + (f" ({self.unit})" if self.unit else "")

    def accepts(self, value: Any) -> bool:
        """Whether ``value`` (as read from TOML) is allowed."""
        if self.kind == "bool":
            return isinstance(value, bool)
        if self.kind == "str":
            return (isinstance(value, str) and "\0" not in value
                    and (not self.choices or value in self.choices))
        if self.kind == "float_list":
            return (
                isinstance(value, list)
                and len(value) >= self.min_items
                and all(self._number_ok(v, integral=False) for v in value)
            )
        return self._number_ok(value, integral=self.kind == "int")

    def _number_ok(self, value: Any, integral: bool) -> bool:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if integral and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        return not (
            (self.gt is not None and not value > self.gt)
            or (self.ge is not None and not value >= self.ge)
            or (self.lt is not None and not value < self.lt)
            or (self.le is not None and not value <= self.le)
        )

    def convert(self, value: Any) -> Any:
        """The value as the dataclass holds it (floats as float, lists as tuples)."""
        if self.kind == "float":
            return float(value)
        if self.kind == "float_list":
            return tuple(float(v) for v in value)
        return value


def _declare(check: Check, doc: str, default: Any = MISSING) -> Any:
    return field(default=default, metadata={"check": check, "doc": doc})


def number(doc: str, *, unit: str = "", gt=None, ge=None, lt=None, le=None,
           default: Any = MISSING) -> Any:
    """A finite float field."""
    return _declare(Check("float", gt=gt, ge=ge, lt=lt, le=le, unit=unit), doc, default)


def integer(doc: str, *, unit: str = "", gt=None, ge=None, lt=None, le=None,
            default: Any = MISSING) -> Any:
    """A whole-number field."""
    return _declare(Check("int", gt=gt, ge=ge, lt=lt, le=le, unit=unit), doc, default)


def flag(doc: str, *, default: Any = MISSING) -> Any:
    """A boolean field."""
    return _declare(Check("bool"), doc, default)


def choice(doc: str, *choices: str, default: Any = MISSING) -> Any:
    """A string field restricted to ``choices``."""
    return _declare(Check("str", choices=choices), doc, default)


def text(doc: str, *, default: Any = MISSING) -> Any:
    """A free string field."""
    return _declare(Check("str"), doc, default)


def numbers(doc: str, *, unit: str = "", min_items: int = 1, gt=None, ge=None, lt=None,
            le=None) -> Any:
    """A list of finite floats, held as a tuple."""
    check = Check("float_list", gt=gt, ge=ge, lt=lt, le=le, min_items=min_items, unit=unit)
    return _declare(check, doc)


def describe_key(root: type, key: str) -> tuple[str, str] | None:
    """``(doc, unit)`` of the dotted config ``key`` (``controller.hop.kp_v_per_s``) under
    the dataclass ``root``; None when it names no declared field."""
    import dataclasses
    import typing

    cls = root
    *tables, name = key.split(".")
    for table in tables:
        if not dataclasses.is_dataclass(cls):
            return None
        cls = typing.get_type_hints(cls).get(table)
    if cls is None or not dataclasses.is_dataclass(cls):
        return None
    found = next((f for f in dataclasses.fields(cls) if f.name == name), None)
    if found is None or "doc" not in found.metadata:
        return None
    check = found.metadata.get("check")
    return found.metadata["doc"], check.unit if check is not None else ""
