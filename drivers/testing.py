"""The backend contract kit: what every backend must do, as checks any test suite runs.

A backend of this package or of another one passes the same checks. Give the kit a
factory that makes a fresh backend in the ``created`` state (each check makes its own)::

    import pytest
    from drivers.testing import CONTRACT, check_contract

    @pytest.mark.parametrize("rule", CONTRACT)
    def test_my_backend_keeps_the_contract(rule):
        check_contract(lambda: MyBackend(config, path="rig.mcap"), rule)

Each rule raises :class:`ContractViolation` (an ``AssertionError``) naming what broke.
The rules: the declarations (name, capabilities, topics, lockstep options, its own
table), the lifecycle and its refusals, ticks whose sequence and time move forward, one
interface per device kind (encoders, string pot, accelerometer, valve DAC), the safe state
on every way out (close, deactivate, an error in a ``with`` block), and each declared
capability doing what its protocol says.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
from collections.abc import Callable

from drivers.base import Backend, RawSample, State, ValveCommand
from drivers.capabilities import CAPABILITY_TOPICS, LinkHealth, SimulatedPlant, provides
from drivers.errors import DriverError, LifecycleError

__all__ = ["CONTRACT", "ContractViolation", "check_all", "check_contract"]

Factory = Callable[[], Backend]
#: Ticks each tick-running rule drives.
TICKS = 20
#: A command that moves something, to see that every way out nulls and disarms it.
MOVING = ValveCommand(0.5, -0.5, armed=True)
_SEQ_WRAP = 1 << 32


class ContractViolation(AssertionError):
    """A backend broke a rule of the contract."""


def _require(ok: bool, rule: str, what: str) -> None:
    if not ok:
        raise ContractViolation(f"{rule}: {what}")


def _refused(rule: str, action: str, call: Callable[[], object]) -> None:
    try:
        call()
    except LifecycleError:
        return
    raise ContractViolation(f"{rule}: {action} was allowed (expected LifecycleError)")


def _safe(backend: Backend) -> bool:
    return backend.last_command == ValveCommand.safe()


# --- the rules ----------------------------------------------------------------------------


def declarations(make: Factory) -> None:
    """Name, capabilities (each implemented), their topics, lockstep options."""
    rule = "declarations"
    backend = make()
    cls = type(backend)
    try:
        _require(isinstance(cls.name, str) and cls.name not in ("", "base"), rule,
                 f"name {cls.name!r}: give the backend its registered name")
        _require(isinstance(cls.plant_on_wall_clock, bool), rule,
                 "plant_on_wall_clock must be True or False")
        for capability in cls.provides:
            _require(capability in CAPABILITY_TOPICS, rule,
                     f"provides {capability!r}: not a capability of drivers.capabilities")
            _require(isinstance(backend, capability), rule,
                     f"declares {capability.__name__} but lacks one of its methods")
            topic = CAPABILITY_TOPICS[capability]
            _require(topic in cls.topics, rule, f"declares {capability.__name__} but not "
                     f"its topic {topic} in topics")
        known = {CAPABILITY_TOPICS[c] for c in cls.provides}
        for topic in cls.topics:
            _require(topic in known, rule, f"topic {topic!r}: only a declared capability's "
                     f"topic may be added ({', '.join(sorted(known)) or 'none declared'})")
        lockstep = cls.lockstep_options()
        _require(lockstep is None or isinstance(lockstep, dict), rule,
                 "lockstep_options() must give a dict of constructor options, or None")
        if lockstep:
            try:
                inspect.signature(cls).bind(None, **lockstep)
            except TypeError as err:
                raise ContractViolation(f"{rule}: lockstep_options() {lockstep} are not "
                                        f"constructor options: {err}") from None
        _settings_declared(cls, rule)
        _require(backend.state is State.CREATED, rule, "a new backend must be 'created'")
    finally:
        backend.close()


def _settings_declared(cls: type[Backend], rule: str) -> None:
    """A backend's own table: a frozen dataclass whose every field says its kind, range
    and unit (:mod:`hopper_rt.config.fields`) and has its default."""
    settings = cls.settings_type
    if settings is None:
        return
    _require(dataclasses.is_dataclass(settings) and settings.__dataclass_params__.frozen,
             rule, "settings_type must be a frozen dataclass")
    for f in dataclasses.fields(settings):
        _require("check" in f.metadata, rule, f"settings field {f.name}: declare it with "
                 "hopper_rt.config.fields (its kind, range and unit)")
        _require(f.default is not dataclasses.MISSING, rule,
                 f"settings field {f.name}: give it its default= (no config file has it)")
    _require("settings" in inspect.signature(cls).parameters, rule,
             "a backend with settings_type takes settings= in its constructor")


def lifecycle(make: Factory) -> None:
    """created -> configured -> active -> closed, and each call refused out of turn."""
    rule = "lifecycle"
    backend = make()
    try:
        _refused(rule, "read() before configure()", backend.read)
        _refused(rule, "activate() before configure()", backend.activate)
        backend.configure()
        _require(backend.state is State.CONFIGURED, rule, "configure() did not configure")
        _refused(rule, "write() before activate()", lambda: backend.write(MOVING))
        backend.activate()
        _require(backend.state is State.ACTIVE, rule, "activate() did not activate")
        _require(isinstance(backend.read(), RawSample), rule, "read() must give a RawSample")
    finally:
        backend.close()
    _require(backend.state is State.CLOSED, rule, "close() did not close")
    backend.close()  # a second close is allowed and does nothing
    _refused(rule, "read() after close()", backend.read)
    never = make()
    never.close()  # closing a backend never configured must not fail
    _require(never.state is State.CLOSED, rule, "close() of a created backend")


def ticks(make: Factory) -> None:
    """Samples with integer fields; sequence and board time move forward every tick."""
    rule = "ticks"
    with make() as backend:
        last: RawSample | None = None
        for _ in range(TICKS):
            sample = backend.read()
            for name in ("board_time_us", "seq", "hip_counts", "knee_counts",
                         "stringpot_counts", "accel_counts", "status"):
                value = getattr(sample, name)
                _require(isinstance(value, int) and not isinstance(value, bool), rule,
                         f"{name} = {value!r}: must be an int")
            _require(backend.latest() is sample, rule, "latest() must be the last read()")
            if last is not None:
                step = (sample.seq - last.seq) % _SEQ_WRAP
                _require(0 < step < _SEQ_WRAP // 2, rule,
                         f"seq {last.seq} -> {sample.seq}: must increase")
                _require(sample.board_time_us > last.board_time_us, rule,
                         f"board_time_us {last.board_time_us} -> {sample.board_time_us}: "
                         "must increase")
            backend.write(ValveCommand(0.0, 0.0, armed=True))
            _require(backend.last_command == ValveCommand(0.0, 0.0, armed=True), rule,
                     "last_command must be the last write()")
            last = sample


def devices(make: Factory) -> None:
    """One interface per device kind: the encoders, the string pot and the accelerometer
    read this tick's sample; the valve DAC commands both channels and the arm output."""
    rule = "devices"
    with make() as backend:
        s = backend.read()
        _require(backend.encoders.counts() == (s.hip_counts, s.knee_counts), rule,
                 "encoders.counts() must be the sample's hip and knee counts")
        _require(backend.string_pot.counts() == s.stringpot_counts, rule,
                 "string_pot.counts() must be the sample's")
        _require(backend.accelerometer.counts() == s.accel_counts, rule,
                 "accelerometer.counts() must be the sample's")
        backend.valves.set(MOVING.hip_v, MOVING.knee_v, armed=True)
        _require(backend.last_command == MOVING, rule, "valves.set() must be written")
        backend.valves.null()
        _require(_safe(backend), rule, "valves.null() must null and disarm")


def safe_close(make: Factory) -> None:
    """close() after a moving command leaves the valves nulled and disarmed, and says so."""
    rule = "safe close"
    backend = make()
    with backend:
        backend.read()
        backend.write(MOVING)
    _require(_safe(backend), rule, f"after close() the last command is "
             f"{backend.last_command}, not null and disarmed")
    _require(backend.disarm_confirmed in (None, True, False), rule,
             "disarm_confirmed must be None, True or False")
    for error in (None, DriverError("the cable was pulled")):
        text = backend.safe_state_text(error)
        _require(isinstance(text, str) and text, rule, "safe_state_text() must say something")


def safe_deactivate(make: Factory) -> None:
    """deactivate() nulls and disarms; the backend activates again and reads."""
    rule = "safe deactivate"
    backend = make()
    try:
        backend.configure()
        backend.activate()
        backend.read()
        backend.write(MOVING)
        backend.deactivate()
        _require(backend.state is State.CONFIGURED and _safe(backend), rule,
                 "deactivate() must null and disarm, leaving the backend configured")
        backend.activate()
        backend.read()
    finally:
        backend.close()


def safe_on_error(make: Factory) -> None:
    """An error inside the ``with`` block still closes the backend safely, and the error
    is the one the block raised."""
    rule = "safe on error"
    backend = make()

    class _Boom(Exception):
        pass

    try:
        with backend:
            backend.read()
            backend.write(MOVING)
            raise _Boom
    except _Boom:
        pass
    _require(backend.state is State.CLOSED and _safe(backend), rule,
             "an error in the block must end closed, nulled and disarmed")


def capabilities(make: Factory) -> None:
    """Each declared capability does what its protocol says, while active."""
    rule = "capabilities"
    with make() as backend:
        backend.read()
        backend.write(ValveCommand.safe())
        notes = backend.startup_notes()
        _require(isinstance(notes, list) and all(
            isinstance(n, tuple) and len(n) == 2 and isinstance(n[0], str)
            and isinstance(n[1], bool) for n in notes), rule,
            "startup_notes() must be a list of (text, tell_operator) pairs")
        if provides(backend, SimulatedPlant):
            backend.set_ground("hard")
            backend.set_belt_speed(0.0)
            backend.read()
            t_s = backend.truth().t_s
            _require(isinstance(t_s, float) and math.isfinite(t_s), rule,
                     f"truth().t_s = {t_s!r}: must be a finite time, s")
        if provides(backend, LinkHealth):
            record = backend.link_record()
            _require(record is None or math.isfinite(record.t_s), rule,
                     "link_record() must be None or a record with a finite t_s")
            try:
                json.dumps(backend.link_summary())
            except (TypeError, ValueError) as err:
                raise ContractViolation(f"{rule}: link_summary() is not plain JSON "
                                        f"values: {err}") from None


#: Every rule, by name: parametrize a test over it (see the module docstring).
CONTRACT: dict[str, Callable[[Factory], None]] = {
    "declarations": declarations, "lifecycle": lifecycle, "ticks": ticks,
    "devices": devices, "safe close": safe_close, "safe deactivate": safe_deactivate,
    "safe on error": safe_on_error, "capabilities": capabilities,
}


def check_contract(make: Factory, rule: str) -> None:
    """Check one rule of :data:`CONTRACT` on backends ``make()`` gives."""
    try:
        check = CONTRACT[rule]
    except KeyError:
        raise ValueError(f"no contract rule {rule!r}; the rules: "
                         f"{', '.join(CONTRACT)}") from None
    check(make)


def check_all(make: Factory) -> None:
    """Check every rule of :data:`CONTRACT`, in order; the first broken one raises."""
    for rule in CONTRACT:
        check_contract(make, rule)
