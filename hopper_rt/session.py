"""One session on a backend: log writer, backend, controller and loop, in the safe order.

::

    log writer started -> backend configured and activated -> the loop ticks
    -> backend closed (valves nulled and disarmed) -> its last words logged -> log closed

The log starts first, so a bad log path fails before any valve moves and a backend that
does not start is said in the log; the backend closes before the log, so the log holds
the safe command and what is known of the valves afterwards. ``hopper-rt run`` (and with
it sweep points and ``replay --sim``) and every calibration stage open their sessions
here; only what they do with the loop differs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers import backend_class, open_backend
from drivers.base import Backend
from drivers.capabilities import LinkHealth, SimulatedPlant, provides
from drivers.errors import DriverError, LifecycleError
from hopper_rt.config.schema import Config
from hopper_rt.control.controller import HopperController, TickOutput
from hopper_rt.demand import ScenarioEvent
from hopper_rt.instrument import ContactWatch
from hopper_rt.loop import ControlLoop, Sink
from hopper_rt.mcaplog import LogError, LogStats
from hopper_rt.records import EventRecord
from hopper_rt.scenario import ScenarioSchedule

__all__ = ["BackendPlan", "NoLog", "Session", "SessionEnd"]


@dataclass(frozen=True)
class BackendPlan:
    """Which backend a session opens, and the session's facts it is told.

    Attributes
    ----------
    driver : str
        The registered backend name.
    options : dict
        The backend's own options (``--driver-option``).
    seed : int
        The run's seed (a simulated plant's noise).
    ground : str or None
        The ground at the start (a simulated plant's; None: its config's).
    belt_speed_m_s : float or None
        The belt speed at the start, m/s (a simulated plant's; None: its config's).
    lockstep : bool
        No deadline: the backend is opened with its ``lockstep_options()``.
    """

    driver: str
    options: dict = field(default_factory=dict)
    seed: int = 0
    ground: str | None = None
    belt_speed_m_s: float | None = None
    lockstep: bool = False

    @property
    def simulated(self) -> bool:
        """The backend declares itself a simulated plant."""
        return provides(backend_class(self.driver), SimulatedPlant)

    def open(self, cfg: Config) -> Backend:
        """The backend, constructed (not yet configured)."""
        cls = backend_class(self.driver)
        options = dict(self.options)
        if provides(cls, SimulatedPlant):
            options.update(seed=self.seed, ground=self.ground,
                           belt_speed_m_s=self.belt_speed_m_s)
        if self.lockstep:  # what the backend needs to wait for the loop
            lockstep = cls.lockstep_options()
            if lockstep is None:
                raise DriverError(f"--fast: the {self.driver} backend cannot run lockstep "
                                  "(its plant moves on wall-clock time)")
            options = lockstep | options
        return open_backend(self.driver, cfg, **options)


class NoLog(Sink):
    """The writer of a session that keeps no log (a sim study's point that asked for
    none): records go nowhere, nothing can be lost, and closing gives empty stats."""

    path = ""
    stats = None

    def start(self) -> NoLog:
        return self

    def close(self, timeout_s: float = 0.0) -> LogStats:
        return LogStats("", ended="closed")


@dataclass
class SessionEnd:
    """How a session ended, once closed.

    Attributes
    ----------
    close_error : Exception or None
        Closing the backend failed (its safe command may not have gone out).
    safe_state : str
        What is known of the valves, for the operator's last line.
    link : dict
        A linked backend's summary (``LinkHealth.link_summary()``), else {}.
    stats : LogStats
        The log's.
    log_fault : str or None
        The log writer failed: one line (the run's summary still comes).
    """

    close_error: Exception | None = None
    safe_state: str = "valves nulled and disarmed"
    link: dict = field(default_factory=dict)
    stats: LogStats | None = None
    log_fault: str | None = None


class _AfterTick:
    """``after_tick``: a simulated plant's truth to the log (when it is logged) and to the
    contact watch that judges the touchdown detector; the scenario's events applied."""

    def __init__(self, backend: Backend, controller: HopperController, writer: Sink,
                 events: tuple[ScenarioEvent, ...], log_truth: bool) -> None:
        self.backend, self.controller, self.writer = backend, controller, writer
        self.schedule = ScenarioSchedule(events)
        simulated = provides(backend, SimulatedPlant)
        self.truth = backend.truth if simulated else None
        self.log_truth = log_truth and simulated
        #: A simulated plant's true contact onsets, to judge the touchdown detector by.
        self.contacts = ContactWatch() if simulated else None
        self.first_t_ns: int | None = None  # the session's first sample, board time

    def __call__(self, out: TickOutput, t_ns: int) -> None:
        if self.first_t_ns is None:
            self.first_t_ns = t_ns
        if self.truth is not None:
            # Sampled after the tick's step: stamped with its own sim time (a period after
            # the tick's sample), so a viewer lines it up with /state where it belongs.
            truth = self.truth()
            force = getattr(truth, "foot_force_n", None)
            if force is not None:
                self.contacts.update(truth.t_s, force,
                                     getattr(truth, "foot_height_m", math.nan))
            if self.log_truth:
                self.writer.log("/sim/truth", round(truth.t_s * 1e9), truth)
        event = self.schedule.pop_due(self.controller.hops, out.state)
        while event is not None:
            self._apply(event, out.state.t_s, t_ns)
            event = self.schedule.pop_due(self.controller.hops, out.state)

    def _apply(self, event: ScenarioEvent, t_s: float, t_ns: int) -> None:
        if event.key == "ground":
            self.backend.set_ground(event.value)
        elif event.key == "belt":
            self.backend.set_belt_speed(event.value)
            self.controller.belt_speed_m_s = float(event.value)
        self.writer.log("/events", t_ns, EventRecord(
            t_s, "scenario", f"hop {event.hop}: {event.key} = {event.value}"))


class Session:
    """A context manager: on entry the log, the backend and the loop, in that order; on
    exit (however the block ended) the backend closed, then the log (:attr:`end`).

    Parameters
    ----------
    cfg : Config
        The session's configuration.
    plan : BackendPlan
        The backend to open.
    controller : HopperController
        The controller, its hop law chosen (``law=``).
    writer : Sink
        The log writer, not yet started (:class:`NoLog`: none).
    events : tuple of ScenarioEvent
        Scenario events to apply (a simulated plant's).
    log_truth : bool
        Log a simulated plant's truth on ``/sim/truth`` every tick.
    keep_timings : bool
        Keep every tick's lateness and compute time (``LoopResult``).
    say : callable, optional
        Told the backend's notes meant for the operator.
    on_log_started : callable, optional
        Called with the writer once it runs (the live view's address).
    """

    def __init__(self, cfg: Config, plan: BackendPlan, controller: HopperController,
                 writer: Sink, *, events: tuple[ScenarioEvent, ...] = (),
                 log_truth: bool = False, keep_timings: bool = False,
                 say: Callable[[str], None] | None = None,
                 on_log_started: Callable[[Sink], None] | None = None) -> None:
        self.cfg, self.plan, self.controller, self.writer = cfg, plan, controller, writer
        self.events, self.log_truth, self.keep_timings = events, log_truth, keep_timings
        self.say, self.on_log_started = say, on_log_started
        self.backend = plan.open(cfg)  # constructed only: nothing moves yet
        self.end: SessionEnd | None = None
        self.after_tick: _AfterTick | None = None
        self.loop: ControlLoop | None = None

    @property
    def t_s(self) -> float:
        """The board time of the session's last sample, s (0 before any)."""
        try:
            return self.backend.latest().board_time_us * 1e-6
        except LifecycleError:
            return 0.0

    def __enter__(self) -> Session:
        writer, backend = self.writer, self.backend
        writer.start()
        try:
            if self.on_log_started is not None:
                self.on_log_started(writer)
            try:
                backend.__enter__()  # configure and activate (it closes itself if that fails)
            except Exception as err:  # the log says why it holds no tick
                writer.log("/events", 0, EventRecord(0.0, "fault", f"the {self.plan.driver} "
                                                     f"backend did not start: {err}"))
                raise
            for text, tell_operator in backend.startup_notes():  # what it connected to
                writer.log("/events", 0, EventRecord(0.0, "info", text))
                if tell_operator and self.say is not None:
                    self.say(text)
            self.after_tick = _AfterTick(backend, self.controller, writer, self.events,
                                         self.log_truth)
            self.loop = ControlLoop(backend, self.controller, self.cfg.loop, writer,
                                    realtime=not self.plan.lockstep,
                                    after_tick=self.after_tick,
                                    keep_timings=self.keep_timings)
        except BaseException:
            self._close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._close()

    def log(self, kind: str, text: str) -> None:
        """An ``/events`` line at the session's last sample time."""
        t_s = self.t_s
        self.writer.log("/events", round(t_s * 1e9), EventRecord(t_s, kind, text))

    def _close(self) -> None:
        """The backend closed (valves nulled and disarmed), its last words logged, then
        the log closed; once."""
        if self.end is not None:
            return
        end = self.end = SessionEnd()
        try:
            backend = self.backend
            try:
                backend.close()
            except DriverError as err:  # e.g. a pulled cable: the board's watchdog acts
                end.close_error = err
                self.log("fault", f"closing the {backend.name} backend failed: {err}")
            end.link = backend.link_summary() if provides(backend, LinkHealth) else {}
            end.safe_state = backend.safe_state_text(end.close_error)
            confirmed = backend.disarm_confirmed
            if confirmed is not None:  # the board's word on the safe state, after close()
                self.log("info", "the board confirmed valves null and disarmed" if confirmed
                         else "the board did not confirm the safe state: its watchdog "
                         "nulls and disarms the valves")
        finally:
            end.stats, end.log_fault = _close_log(self.writer)


def _close_log(writer: Sink) -> tuple[LogStats, str | None]:
    """Finish the log; its stats and, if the writer failed, why (a one-line fault that
    must not replace the run's summary). A writer found dead or stalled is not waited
    for long: what it wrote is kept for `hopper-rt log recover`."""
    stalled = writer.health() is not None
    try:
        return writer.close(timeout_s=2.0 if stalled else 10.0), None
    except LogError as err:
        return writer.stats or LogStats(str(writer.path), ended="error"), str(err)
