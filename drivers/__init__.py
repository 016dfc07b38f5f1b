"""Device interfaces and the backend registry.

As in python-can, there is one abstract interface (:class:`~drivers.base.Backend`) and the
backends are chosen by name. The registry maps each name to a ``"module:Class"`` string
and imports a backend only when it is asked for, so ``import drivers`` stays cheap and a
backend's heavy or optional dependencies (MuJoCo for ``sim``, pyserial for ``serial``) are
needed only by those who use it::

    from drivers import open_backend

    with open_backend("sim", config) as rig:   # configured and active
        raw = rig.read()
        rig.write(ValveCommand(1.0, -0.5, armed=True))
    # closed: valves nulled and disarmed
"""

from __future__ import annotations

import importlib
import inspect
from typing import TYPE_CHECKING, Any

from drivers.base import Backend, RawSample, ValveCommand
from drivers.errors import DriverError, LifecycleError, UnknownBackendError

if TYPE_CHECKING:
    from hopper_rt.config.schema import Config

__all__ = [
    "BACKENDS",
    "BUILTIN_BACKENDS",
    "ENTRY_POINT_GROUP",
    "RIG_BACKENDS",
    "Backend",
    "DriverError",
    "LifecycleError",
    "RawSample",
    "UnknownBackendError",
    "ValveCommand",
    "backend_class",
    "backend_names",
    "backend_settings",
    "check_options",
    "is_simulated",
    "open_backend",
]

#: The entry-point group a backend of another package registers in (as python-can's
#: ``can.interface``): ``NAME = "module:Class"`` under
#: ``[project.entry-points."hopper_rt.backends"]`` in its pyproject.toml. This package
#: registers its own there too.
ENTRY_POINT_GROUP = "hopper_rt.backends"

#: The backends shipped here: their names are theirs, whatever another package registers.
BUILTIN_BACKENDS: dict[str, str] = {
    "mock": "drivers.mock:MockBackend",
    "serial": "drivers.serial.backend:SerialBackend",
    "sim": "drivers.sim.backend:SimBackend",
}


def _registered() -> dict[str, str]:
    """The built-in backends, then every other one registered under
    :data:`ENTRY_POINT_GROUP` by an installed distribution (read from its metadata, not
    imported)."""
    from importlib.metadata import entry_points

    found = dict(BUILTIN_BACKENDS)
    for entry in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        found.setdefault(entry.name, entry.value)
    return found


BACKENDS: dict[str, str] = _registered()
"""Backend name -> ``"module:Class"``; the module is imported on first use."""

#: The backends a user drives from the command line: the rig's two, then any another
#: package registered; ``mock`` (scripted samples, recorded commands) is the tests'
#: virtual backend, registered for them but not offered as a rig.
RIG_BACKENDS: tuple[str, ...] = ("sim", "serial", *sorted(
    name for name in BACKENDS if name not in BUILTIN_BACKENDS))


def is_simulated(name: str) -> bool:
    """Whether the backend registered as ``name`` declares itself a simulated plant
    (:class:`~drivers.capabilities.SimulatedPlant`): nothing physical moves, so it may run
    lockstep, unlogged or in parallel workers. False for a name not registered or not
    importable (opening it says why)."""
    from drivers.capabilities import SimulatedPlant, provides

    try:
        return provides(backend_class(name), SimulatedPlant)
    except DriverError:
        return False


def backend_names() -> list[str]:
    """The registered backend names, sorted."""
    return sorted(BACKENDS)


def backend_class(name: str) -> type[Backend]:
    """The backend class registered as ``name``, importing its module now.

    Raises
    ------
    UnknownBackendError
        No backend of that name; the message lists the known ones.
    DriverError
        The backend's module (or one it needs) cannot be imported, or does not define a
        :class:`Backend` of the registered name.
    """
    try:
        target = BACKENDS[name]
    except KeyError:
        known = ", ".join(backend_names())
        raise UnknownBackendError(f"unknown driver {name!r}; known: {known}") from None
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        missing = err.name or module_name
        raise DriverError(
            f"driver {name!r} is unavailable: cannot import {missing!r} ({err})"
        ) from err
    cls = getattr(module, class_name, None)
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise DriverError(f"driver {name!r}: {target} is not a Backend class")
    return cls


def _own_fields(cls: type[Backend]) -> set[str]:
    """The fields of the backend's own settings table (none without one)."""
    import dataclasses

    return ({f.name for f in dataclasses.fields(cls.settings_type)}
            if cls.settings_type is not None else set())


def check_options(name: str, options: dict[str, Any]) -> type[Backend]:
    """The class of backend ``name``, once its constructor (or its own settings table,
    :attr:`~drivers.base.Backend.settings_type`) takes ``options``.

    Raises
    ------
    DriverError
        One line naming the options it does not take, and those it does.
    """
    cls = backend_class(name)
    own = _own_fields(cls)
    rest = {key: value for key, value in options.items() if key not in own}
    if cls.settings_type is not None:
        rest["settings"] = None
    signature = inspect.signature(cls)
    try:
        signature.bind(None, **rest)
    except TypeError:
        params = signature.parameters.values()
        takes = sorted(own) + [p.name for p in params if p.name not in ("config", "settings")
                               and (p.kind is p.KEYWORD_ONLY
                                    or p.kind is p.POSITIONAL_OR_KEYWORD)]
        unknown = sorted(set(options) - set(takes))
        raise DriverError(f"driver {name!r} takes no option "
                          f"{', '.join(map(repr, unknown)) or '(as given)'}; its options: "
                          f"{', '.join(takes) or 'none'}") from None
    return cls


def backend_settings(cls: type[Backend], name: str, config: Config,
                     options: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """``(settings, other options)``: the backend's own settings dataclass built from
    ``[backends.NAME]`` with the options its fields name on top, validated as any config
    table is (one line naming the key, where it came from and what is allowed).

    Raises
    ------
    ConfigError
    """
    from hopper_rt.config.loader import build_table

    own = _own_fields(cls)
    key = f"backends.{name}"
    table = dict(config.backends.get(name, {}))
    sources = {key: f"the config's [{key}]"}
    sources |= {f"{key}.{k}": f"the config's [{key}]" for k in table}
    for option, value in options.items():
        if option in own:
            table[option] = value
            sources[f"{key}.{option}"] = f"--driver-option {option}"
    rest = {k: v for k, v in options.items() if k not in own}
    return build_table(cls.settings_type, table, key, sources), rest


def open_backend(name: str, config: Config, **options: Any) -> Backend:
    """Construct the backend ``name`` for ``config`` (not yet configured or activated).

    Parameters
    ----------
    name : str
        A registered backend name (see :func:`backend_names`).
    config : Config
        The resolved configuration.
    **options
        Backend-specific keyword arguments (e.g. ``samples=`` for ``mock``); for a backend
        with its own settings table, its fields too (over ``[backends.NAME]``).

    Returns
    -------
    Backend
        In the ``created`` state; use it as a context manager to configure, activate and
        finally close it.

    Raises
    ------
    DriverError
        An option the backend does not take; a ``[backends.NAME]`` table for a backend
        that declares none.
    ConfigError
        A value its own settings table does not allow.
    """
    cls = check_options(name, options)
    if cls.settings_type is None:
        if name in config.backends:
            raise DriverError(f"[backends.{name}]: the {name} backend has no table of its "
                              "own (its options come from --driver-option)")
        return cls(config, **options)
    settings, rest = backend_settings(cls, name, config, options)
    return cls(config, settings=settings, **rest)
