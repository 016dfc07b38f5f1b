"""Load, merge and validate TOML configuration.

The defaults are the TOML files of the repository's ``configs/`` folder, which the wheel
ships as ``hopper_rt/configs``: every default lives there and nowhere else. A user file
given with ``--config`` overrides any subset of keys. Every value is checked against its
field declaration, and the first problem is reported as one line naming the file, the
key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from dataclasses import fields, is_dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from hopper_rt.config.schema import Config
from hopper_rt.errors import ConfigError
from hopper_rt.inputs import MAX_DEPTH, TOML_MAX_BYTES, InputFileError, check_depth, read_bounded

Sources = dict[str, str]  # dotted key -> the file that set it


def default_config_dir() -> Path:
    """The folder of default TOML files (installed package data, or the source tree)."""
    try:
        return Path(str(resources.files("hopper_rt.configs")))
    except ModuleNotFoundError:  # a source checkout used without installing
        return Path(__file__).resolve().parents[2] / "configs"


def default_files() -> list[Path]:
    """The default TOML files, in load order (by name; calibration files excluded)."""
    return sorted(
        p for p in default_config_dir().glob("*.toml") if not p.name.startswith("calibration")
    )


def read_toml(path: Path, error: type[ConfigError] = ConfigError,
              what: str = "config file") -> dict[str, Any]:
    """Parse one TOML file, wrapping every failure into a one-line ``error`` that names
    the file (``what`` says what kind of file was expected)."""
    try:
        text = read_bounded(path, TOML_MAX_BYTES).decode("utf-8")
    except FileNotFoundError as err:
        raise error(f"{path}: no such {what}") from err
    except OSError as err:
        raise error(f"{path}: cannot read: {err.strerror}") from err
    except InputFileError as err:
        raise error(f"{path}: {err}; a {what} must be a regular file of at most "
                    f"{TOML_MAX_BYTES:,} bytes") from err
    except UnicodeDecodeError as err:
        raise error(f"{path}: not valid TOML: not UTF-8 text (byte {err.start})") from err
    try:
        doc = tomllib.loads(text)
        check_depth(doc)
    except InputFileError as err:
        raise error(f"{path}: {err}") from err
    except RecursionError as err:
        raise error(f"{path}: nested more than {MAX_DEPTH} levels deep (at most "
                    f"{MAX_DEPTH} allowed)") from err
    except tomllib.TOMLDecodeError as err:
        raise error(f"{path}: not valid TOML: {err}") from err
    return doc


def _merge(base: dict, over: dict, source: str, sources: Sources, prefix: str = "") -> None:
    for key, value in over.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value, source, sources, dotted + ".")
        else:
            base[key] = value
            _mark(value, source, sources, dotted)


def _mark(value: Any, source: str, sources: Sources, dotted: str) -> None:
    sources[dotted] = source
    if isinstance(value, dict):
        for key, sub in value.items():
            _mark(sub, source, sources, f"{dotted}.{key}")


def _show(value: Any) -> str:
    """A value as the user wrote it in TOML (``true``, not Python's ``True``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "{...}"
    return repr(value)


def _build(cls: type, table: Any, key: str, sources: Sources) -> Any:
    where = sources.get(key, "defaults")
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: {key} = {_show(table)}: must be a table [{key}]")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    for name in table:
        if name not in names:
            allowed = ", ".join(sorted(names))
            raise ConfigError(
                f"{sources.get(f'{key}.{name}', where)}: unknown key {key}.{name}; "
                f"allowed in [{key}]: {allowed}"
            )
    values = {}
    for f in fields(cls):
        dotted = f"{key}.{f.name}"
        if f.name not in table:
            if f.default is not dataclasses.MISSING:  # a backend's own table's default
                values[f.name] = f.default
                continue
            raise ConfigError(f"{where}: missing key {dotted}")
        raw = table[f.name]
        if is_dataclass(hints[f.name]):
            values[f.name] = _build(hints[f.name], raw, dotted, sources)
            continue
        check = f.metadata["check"]
        if not check.accepts(raw):
            raise ConfigError(
                f"{sources.get(dotted, where)}: {dotted} = {_show(raw)}: must be {check.allowed()}"
            )
        values[f.name] = check.convert(raw)
    obj = cls(**values)
    for name, message in getattr(obj, "problems", lambda: ())():
        dotted = f"{key}.{name}"
        shown = _show(table[name])
        raise ConfigError(f"{sources.get(dotted, where)}: {dotted} = {shown}: {message}")
    return obj


def build_table(cls: type, table: dict[str, Any], key: str, sources: Sources) -> Any:
    """The dataclass ``cls`` from one table, validated as a config file's is (a backend's
    own ``[backends.NAME]``): unknown keys, values out of range and missing keys without a
    default are one line naming ``sources[dotted key]`` (or ``sources[key]``).

    Raises
    ------
    ConfigError
    """
    return _build(cls, table, key, sources)


def _backend_tables(data: Any, sources: Sources) -> dict[str, dict[str, Any]]:
    """``[backends]``: a table of tables, one per backend, kept as read (each backend's
    settings dataclass checks its own when the backend is opened)."""
    where = sources.get("backends", "defaults")
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: backends = {_show(data)}: must be a table of "
                          "[backends.NAME] tables")
    for name, table in data.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{sources.get(f'backends.{name}', where)}: backends.{name} = "
                              f"{_show(table)}: must be a table [backends.{name}]")
    return {name: dict(table) for name, table in data.items()}


def _tables(merged: dict[str, Any], sources: Sources) -> Config:
    """The Config of merged data: each table validated, ``[backends]`` kept as read."""
    backends = _backend_tables(merged.pop("backends", {}), sources)
    hints = typing.get_type_hints(Config)
    values = {}
    for f in fields(Config):
        if f.name == "backends":
            continue
        if f.name not in merged:
            raise ConfigError(f"defaults: missing table [{f.name}]")
        values[f.name] = _build(hints[f.name], merged[f.name], f.name, sources)
    return Config(**values, backends=backends)


def load_config(override: Path | str | tuple | list | None = None) -> Config:
    """Resolve the configuration: the defaults, then ``override`` on top (one file, or
    several applied in order: a profile, then the user's file).

    Raises
    ------
    ConfigError
        With one line naming the file, the key, the value and what is allowed.
    """
    overrides = [] if override is None else (
        list(override) if isinstance(override, tuple | list) else [override])
    return _resolve([(read_toml(Path(path)), str(path)) for path in overrides])


def config_from_text(text: str, where: str) -> Config:
    """A config from TOML text (any subset of keys over the defaults, or a whole dumped
    config), validated as a file would be; ``where`` names it in errors.

    Raises
    ------
    ConfigError
        Not TOML, or a key or value a config file may not have (one line).
    """
    try:
        data = tomllib.loads(text)
        check_depth(data)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{where}: not valid TOML: {err}") from err
    except (InputFileError, RecursionError) as err:
        raise ConfigError(f"{where}: nested more than {MAX_DEPTH} levels deep") from err
    return _resolve([(data, where)])


def config_from_data(data: dict[str, Any], where: str) -> Config:
    """A config from parsed TOML (``tomllib.loads``'s dict), validated as a file would
    be; ``where`` names it in errors (a log's metadata: no temporary file to name)."""
    return _resolve([(data, where)])


def _resolve(layers: list[tuple[dict[str, Any], str]]) -> Config:
    """The defaults with each ``(data, source)`` layer merged on top, in order, validated."""
    merged: dict[str, Any] = {}
    sources: Sources = {}
    for path in default_files():
        _merge(merged, read_toml(path), str(path), sources)
    for data, source in layers:
        _merge(merged, data, source, sources)
    names = {f.name for f in fields(Config)}
    for name in merged:
        if name not in names:
            raise ConfigError(
                f"{sources[name]}: unknown table [{name}]; allowed: {', '.join(sorted(names))}"
            )
    return _tables(merged, sources)


def with_overrides(config: Config, overrides: dict[str, Any],
                   source: str = "override") -> Config:
    """``config`` with dotted keys replaced (``{"rig.foot.damping_n_s_m": 63.0}``),
    validated as a file would be.

    Raises
    ------
    ConfigError
        For an unknown key or a value out of its range, naming ``source``.
    """
    merged = config_to_dict(config)
    sources: Sources = {}
    for dotted, value in overrides.items():
        *tables, name = dotted.split(".")
        table = merged
        for key in tables:
            table = table.get(key) if isinstance(table, dict) else None
            if not isinstance(table, dict):
                raise ConfigError(f"{source}: unknown table [{'.'.join(tables)}] in {dotted}")
        if name not in table:
            raise ConfigError(f"{source}: unknown key {dotted}")
        table[name] = value
        sources[dotted] = source
    return _tables(merged, sources)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def config_to_dict(config: Any) -> dict[str, Any]:
    """The config as plain TOML-ready data (tuples become lists); a Config without any
    ``[backends.NAME]`` table has no ``backends`` key (its dump is as it always was)."""
    data = _plain(dataclasses.asdict(config))
    if isinstance(config, Config) and not data.get("backends"):
        data.pop("backends", None)
    return data


def dump_config(config: Any) -> str:
    """The config as TOML text; loading it back gives an equal config."""
    return tomli_w.dumps(config_to_dict(config))
