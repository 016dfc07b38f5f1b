"""Device interfaces and the backend lifecycle shared by every backend.

A *backend* (the simulated rig, the serial I/O board) provides all four device kinds of
the rig: two joint encoders, the string potentiometer on the beam, the accelerometer above
the hip and the servo-valve DAC. It hands them out as small device objects
(:class:`Encoders`, :class:`StringPot`, :class:`Accelerometer`, :class:`ValveDac`) and, for
the control loop, as one :class:`RawSample` per tick: one transaction per tick is what a
serial link can afford.

Lifecycle (after ros2_control's hardware components)::

    created --configure()--> configured --activate()--> active
    active --deactivate()--> configured;  any state --close()--> closed

``read()`` and ``write()`` are allowed only while active. ``close()`` commands the valves
to null and disarms them first whenever the backend was configured, even after an error;
using the backend as a context manager configures and activates it on entry and closes it
on exit (also when entry itself fails). Errors of a backend's
transport or model are wrapped into :class:`~drivers.errors.DriverError`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import Enum
from typing import Any, ClassVar, Self

from drivers.errors import DriverError, LifecycleError


# Slotted, not frozen: built every tick, and a frozen dataclass sets each field through
# object.__setattr__ (1.2 us against 0.26 us for seven fields). Treat as immutable.
@dataclass(slots=True)
class RawSample:
    """One tick of raw readings, exactly as the devices give them.

    Attributes
    ----------
    board_time_us : int
        Time stamp of the sampling instant on the I/O board's clock (the serial backend
        extends the board's 32-bit clock past its wrap).
    seq : int
        Sample sequence number, increasing from sample to sample (the sim and mock
        backends wrap it at 2**32).
    hip_counts : int
        Hip joint encoder reading: the thigh's angle θ1 relative to the hip body.
    knee_counts : int
        Knee joint encoder reading: the shank's angle θ2 relative to the thigh.
    stringpot_counts : int
        ADC reading of the string potentiometer that measures the beam angle.
    accel_counts : int
        Raw accelerometer reading along the hip body's vertical axis.
    status : int
        Backend status flags as a bit set (see each backend's docs); 0 when all is well.
    """

    board_time_us: int
    seq: int
    hip_counts: int
    knee_counts: int
    stringpot_counts: int
    accel_counts: int
    status: int = 0


# Slotted, not frozen: built every tick, and a frozen dataclass sets each field through
# object.__setattr__ (1.2 us against 0.26 us for seven fields). Treat as immutable.
@dataclass(slots=True)
class ValveCommand:
    """What the servo-valve DAC is told for one tick.

    Attributes
    ----------
    hip_v, knee_v : float
        Valve command voltages, volts (the DAC range is ±10 V).
    armed : bool
        The arm/enable output: False nulls the valve drivers whatever the voltages.
    """

    hip_v: float
    knee_v: float
    armed: bool

    @staticmethod
    def safe() -> ValveCommand:
        """Valves at null, disarmed: the safe state."""
        return ValveCommand(0.0, 0.0, False)


class State(Enum):
    CREATED = "created"
    CONFIGURED = "configured"
    ACTIVE = "active"
    CLOSED = "closed"


# --- Device interfaces ------------------------------------------------------------------


class _Device:
    def __init__(self, backend: Backend) -> None:
        self._backend = backend


class Encoders(_Device):
    """The two joint encoders (hip θ1, knee θ2)."""

    def counts(self) -> tuple[int, int]:
        """Latest hip and knee counts."""
        s = self._backend.latest()
        return s.hip_counts, s.knee_counts


class StringPot(_Device):
    """The string potentiometer on the beam angle."""

    def counts(self) -> int:
        """Latest ADC counts."""
        return self._backend.latest().stringpot_counts


class Accelerometer(_Device):
    """The accelerometer above the hip (vertical axis of the hip body)."""

    def counts(self) -> int:
        """Latest raw reading."""
        return self._backend.latest().accel_counts


class ValveDac(_Device):
    """The servo-valve DAC: two channels (hip, knee) in volts plus the arm output."""

    def set(self, hip_v: float, knee_v: float, *, armed: bool) -> None:
        """Command both valves (volts) and the arm output for this tick."""
        self._backend.write(ValveCommand(hip_v, knee_v, armed))

    def null(self) -> None:
        """Valves to null and disarmed."""
        self._backend.write(ValveCommand.safe())


# --- Backend -----------------------------------------------------------------------------


class Backend(ABC):
    """Base of every backend: the lifecycle, the device views and the safe close.

    Subclasses implement ``_configure``, ``_activate``, ``_read``, ``_write``,
    ``_deactivate`` and ``_close``; the public methods check the lifecycle state and
    wrap what goes wrong into :class:`DriverError`.
    """

    name: str = "base"
    #: The plant moves on wall-clock time (a rig, a board): a stalled loop leaves its last
    #: command acting, so ``loop.max_lateness_s`` applies, and a lockstep (``--fast``) run
    #: is refused. False for a plant stepped once a tick (the sim, a played-back log),
    #: which a stall only pauses.
    plant_on_wall_clock: ClassVar[bool] = True
    #: The capabilities this backend implements (protocols of :mod:`drivers.capabilities`):
    #: the session asks :func:`drivers.capabilities.provides`, never the attributes.
    provides: ClassVar[tuple[type, ...]] = ()
    #: The log topics this backend adds to a run's (names of
    #: :data:`hopper_rt.mcaplog.topics.BACKEND_TOPICS`: ``/sim/truth``, ``/loop/link``).
    topics: ClassVar[tuple[str, ...]] = ()
    #: The backend's own config table, ``[backends.NAME]`` (a frozen dataclass declared
    #: with :mod:`hopper_rt.config.fields`, each field with its ``default=``), or None.
    #: ``open_backend`` builds it from the table with ``--driver-option``'s of its fields
    #: on top, validated as any config table is, and passes it as ``settings=``.
    settings_type: ClassVar[type | None] = None
    #: After ``close()``: whether the hardware confirmed the valves null and disarmed
    #: (None: this backend cannot tell; the serial board answers a last HELLO).
    disarm_confirmed: bool | None = None

    def __init__(self) -> None:
        self.state = State.CREATED
        self._latest: RawSample | None = None
        self.last_command = ValveCommand.safe()
        self.encoders = Encoders(self)
        self.string_pot = StringPot(self)
        self.accelerometer = Accelerometer(self)
        self.valves = ValveDac(self)

    # what the session asks of every backend -------------------------------------------
    @classmethod
    def lockstep_options(cls) -> dict[str, Any] | None:
        """The constructor options of a lockstep run (no deadline: the plant waits for the
        loop), or None when this backend cannot run one."""
        return None

    def startup_notes(self) -> list[tuple[str, bool]]:
        """Lines for the log's ``/events`` once the backend is active (what it connected
        to), each with whether the operator should see it on the terminal too."""
        return []

    def safe_state_text(self, close_error: Exception | None) -> str:
        """What is known of the valves after ``close()``: said as it is, not as hoped."""
        if close_error is not None:
            return "the safe command could not be written: check the valves"
        return "valves nulled and disarmed"

    # lifecycle ---------------------------------------------------------------------
    def configure(self) -> None:
        self._require(State.CREATED, "configure")
        self._guarded(self._configure)
        self.state = State.CONFIGURED

    def activate(self) -> None:
        self._require(State.CONFIGURED, "activate")
        self._guarded(self._activate)
        self.state = State.ACTIVE

    # read() and write() run every tick: _require and _guarded written out (two calls
    # fewer each), the same checks and the same wrapping.
    def read(self) -> RawSample:
        """The raw sample of this tick."""
        if self.state is not State.ACTIVE:
            self._require(State.ACTIVE, "read")
        try:
            self._latest = self._read()
        except DriverError:
            raise
        except Exception as err:  # wrap at the boundary, keep the cause
            raise DriverError(f"{self.name}: {type(err).__name__}: {err}") from err
        return self._latest

    def write(self, command: ValveCommand) -> None:
        """Send this tick's valve command."""
        if self.state is not State.ACTIVE:
            self._require(State.ACTIVE, "write")
        try:
            self._write(command)
        except DriverError:
            raise
        except Exception as err:
            raise DriverError(f"{self.name}: {type(err).__name__}: {err}") from err
        self.last_command = command

    def deactivate(self) -> None:
        """Null and disarm the valves, then release what ``activate()`` took."""
        self._require(State.ACTIVE, "deactivate")
        try:
            self._safe_stop()
        finally:
            self.state = State.CONFIGURED
            self._guarded(self._deactivate)

    def close(self) -> None:
        """Null and disarm the valves (whatever happened before), then release.

        From any state: the safe command is sent whenever the backend was configured, then
        ``_deactivate`` (if it was active) and ``_close`` run even if that failed. The
        first failure is raised, the later ones attached to it as notes.
        """
        if self.state is State.CLOSED:
            return
        was = self.state
        self.state = State.CLOSED
        steps = []
        if was in (State.CONFIGURED, State.ACTIVE):
            steps.append(self._safe_stop)
        if was is State.ACTIVE:
            steps.append(lambda: self._guarded(self._deactivate))
        steps.append(lambda: self._guarded(self._close))
        first: DriverError | None = None
        for step in steps:
            try:
                step()
            except DriverError as err:
                if first is None:
                    first = err
                else:
                    first.add_note(f"then, while closing: {err}")
        if first is not None:
            raise first

    def latest(self) -> RawSample:
        """The sample of the last ``read()``."""
        if self._latest is None:
            raise LifecycleError(f"{self.name}: no sample read yet")
        return self._latest

    def __enter__(self) -> Self:
        try:
            if self.state is State.CREATED:
                self.configure()
            if self.state is State.CONFIGURED:
                self.activate()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            self.close()
        except DriverError as close_err:
            if exc is None:
                raise
            # Keep the error that ended the block; say what closing added to it.
            exc.add_note(f"and closing the {self.name} backend failed: {close_err}")
        return False

    # helpers -----------------------------------------------------------------------
    def _safe_stop(self) -> None:
        self._guarded(self._write, ValveCommand.safe())
        self.last_command = ValveCommand.safe()

    def _require(self, state: State, action: str) -> None:
        if self.state is not state:
            raise LifecycleError(
                f"{self.name}: cannot {action} while {self.state.value} "
                f"(needs {state.value})"
            )

    def _guarded(self, fn, *args):
        try:
            return fn(*args)
        except DriverError:
            raise
        except Exception as err:  # wrap at the boundary, keep the cause
            raise DriverError(f"{self.name}: {type(err).__name__}: {err}") from err

    # to implement ------------------------------------------------------------------
    @abstractmethod
    def _configure(self) -> None: ...

    @abstractmethod
    def _activate(self) -> None: ...

    @abstractmethod
    def _read(self) -> RawSample: ...

    @abstractmethod
    def _write(self, command: ValveCommand) -> None: ...

    def _deactivate(self) -> None:  # noqa: B027 - an optional hook, empty by design
        """Optional: release what activate() took."""

    def _close(self) -> None:  # noqa: B027 - an optional hook, empty by design
        """Optional: release what configure() took; it must cope with a configure()
        that failed half-way."""
