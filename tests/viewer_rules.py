"""The rules a log's schemas must follow for viewers to load its topics (issue 13, (1)),
written from the rules, not from any viewer's code; and a standard validator on every
message.

- every property has ONE JSON type, a string: ``number``, ``integer``, ``boolean``,
  ``string``, or ``object`` / ``array`` of those (checked recursively);
- a ``number`` property may be absent (a non-finite value is left out), so it is never
  ``required``; every other property is;
- named values are ``oneOf`` entries, each a numeric ``const`` with a ``title``;
- every property has a ``title`` and its own non-empty ``description``, naming the unit
  where the field name carries one, with no reST markup;
- ``$schema`` absent or draft-07 (what validators compile by default).
"""

from __future__ import annotations

import jsonschema
import orjson

from hopper_rt.mcaplog.chunks import indexed_messages
from hopper_rt.mcaplog.scan import Scan, open_log, read_summary, scan_messages
from hopper_rt.mcaplog.topics import unit_of

SCALARS = {"number", "integer", "boolean", "string"}
DIALECTS = {None, "http://json-schema.org/draft-07/schema#",
            "http://json-schema.org/draft-07/schema"}


def check_schema(schema: dict, where: str) -> None:
    """Assert the rules above for one topic's schema."""
    assert schema.get("$schema") in DIALECTS, (where, schema.get("$schema"))
    assert schema.get("type") == "object", where
    _check_object(schema, where)


def _check_object(schema: dict, where: str) -> None:
    props = schema["properties"]
    required = set(schema.get("required", ()))
    assert required <= set(props), where
    descriptions = [p.get("description") for p in props.values()]
    assert len(set(descriptions)) == len(descriptions), f"{where}: shared descriptions"
    for name, prop in props.items():
        here = f"{where}.{name}"
        kind = prop.get("type")
        assert isinstance(kind, str), f"{here}: type {kind!r} is not one type"
        assert kind in SCALARS | {"object", "array"}, here
        assert prop.get("title"), f"{here}: no title"
        text = prop.get("description") or ""
        assert text, f"{here}: no description"
        assert ":class:" not in text and "``" not in text and ":func:" not in text, here
        unit = unit_of(name)
        assert unit is None or unit in text, f"{here}: the unit {unit} is not said"
        assert (kind == "number") != (name in required), (
            f"{here}: a number must be optional (non-finite is left out), the rest required")
        for option in prop.get("oneOf", ()):
            assert isinstance(option.get("const"), int | float), here
            assert option.get("title"), here
        if kind == "object":
            _check_object(prop, here)
        elif kind == "array":
            item = prop["items"]
            assert isinstance(item.get("type"), str), here


def channels_and_messages(path):
    """``(topic, schema dict, message dict)`` of every message of a log, complete or cut,
    read without this project's decoder (raw JSON, as a viewer gets it)."""
    with open_log(path) as f:
        found = read_summary(f)
        if found is not None:
            _, summary = found
            for schema, channel, message in indexed_messages(f, summary):
                yield channel.topic, schema, orjson.loads(message.data)
            return
    for channel, schema, message in scan_messages(Scan(path)):
        yield channel.topic, schema, orjson.loads(message.data)


def check_log(path) -> dict[str, int]:
    """Every channel's schema follows the rules; every message validates against its
    schema with a standard validator (jsonschema, draft-07). Returns messages per topic."""
    validators: dict[str, jsonschema.Draft7Validator] = {}
    counts: dict[str, int] = {}
    for topic, schema, message in channels_and_messages(path):
        validator = validators.get(topic)
        if validator is None:
            assert schema is not None and schema.encoding == "jsonschema", topic
            doc = orjson.loads(schema.data)
            check_schema(doc, f"{path}:{topic}")
            jsonschema.Draft7Validator.check_schema(doc)
            validator = validators[topic] = jsonschema.Draft7Validator(doc)
        errors = list(validator.iter_errors(message))
        assert not errors, (topic, message, errors[0].message)
        counts[topic] = counts.get(topic, 0) + 1
    return counts
