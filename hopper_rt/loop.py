"""The soft real-time loop: one tick per control period, the same code in both clocks.

Real time (the default, as on hardware): absolute deadlines on a monotonic clock
(``time.perf_counter_ns``), each tick sleeps until ``spin_s`` before its deadline and then
spins, because a sleep wakes up late by a scheduler quantum. ``gc.freeze()`` after
start-up keeps the collector off the objects that live for the whole run; SCHED_FIFO,
memory locking and CPU pinning are asked for, with one warning line for what the process
is not allowed and how to grant it, and put back when the run ends (a process left
SCHED_FIFO hands the policy to everything it forks or spawns later). Lockstep
(``--fast``, sim only): no waiting, the sim's clock is the only clock; the loop runs as
fast as the sim.

Every tick: read, control, write, hand the records to the log writer (which never blocks),
then account: lateness (start after deadline), compute time, overruns (the work of a tick
ran past the next deadline; counted, logged at most once a second, and
``overrun_burst`` of them within ``overrun_window_s`` is a fault, and so is one tick that
ends more than ``max_lateness_s`` after its deadline: a stall; both only for a backend
whose plant runs on the wall clock, not the sim's). After an overrun the
next deadline is re-aligned to now, so a late loop does not try to catch up with a burst of
back-to-back ticks.

Any fault (a rejected sample, a driver error such as a lost or stale serial link, a
non-finite command, an overrun burst, a stall, an exception, SIGINT, SIGTERM) writes the safe
command in the same tick, logs it on ``/command`` and the fault on ``/events``, and ends
the run; :class:`LoopResult` says why and in which tick. A backend with link statistics
(``link_record()``, the serial one) gets them logged on ``/loop/link`` once a second.
"""

from __future__ import annotations

import contextlib
import gc
import math
import signal
import threading
import time
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.base import Backend, ValveCommand
from drivers.capabilities import LinkHealth, provides
from drivers.errors import DriverError
from hopper_rt.config.schema import LoopConfig
from hopper_rt.control.controller import HopperController, TickOutput
from hopper_rt.mcaplog.errors import WriterLost
from hopper_rt.realtime import privileges_warning, request_realtime, saved_scheduling
from hopper_rt.records import CommandRecord, EventRecord, HopRecord, TimingRecord


class BackendStuck(BaseException):
    """Raised by the loop's own signal handlers into a backend call that must end: a stop
    signal, or the real-time tick watchdog. A BaseException, so that a backend's wrapping
    of its errors into DriverError does not catch it."""

    def __init__(self, reason: str, signum: int | None = None) -> None:
        super().__init__(reason)
        self.reason, self.signum = reason, signum


#: How often the loop asks the log writer whether it is alive and taking records, s.
HEALTH_PERIOD_S = 0.02

#: Signals that stop a run: name -> exit status the command returns (128 + number).
#: The signals that stop a run in the safe state, and the run's exit status for each
#: (128 + the signal, the shell's convention): Ctrl-C, kill, a closed terminal.
STOP_SIGNALS = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129}


@dataclass
class LoopResult:
    """How a run ended.

    Attributes
    ----------
    ticks, hops : int
        Ticks run and touchdowns seen.
    overruns : int
        Ticks whose work ran past the next deadline.
    fault : str or None
        Why the run stopped early, if it did (``None``: it ran to its end).
    fault_tick : int or None
        The tick (0-based) in which the fault was found; the safe command was written in
        the same tick (logged on ``/command``).
    fault_monotonic_s : float or None
        ``time.monotonic()`` just after the safe command was written.
    signal : int or None
        The stop signal, when one ended the run.
    hop_records : list of HopRecord
        Every hop decision, in order.
    model_refusals : int
        Model-law updates whose identified model failed its consistency check.
    longest_refusal_hops : int
        The most hops in a row whose model-law update was refused (how long the law ran
        on its prior alone).
    warnings : list of str
        Real-time privileges the process did not get.
    lateness_ns, compute_ns : array of int
        Per tick, when the loop was asked to keep them (``keep_timings``).
    """

    ticks: int = 0
    hops: int = 0
    overruns: int = 0
    fault: str | None = None
    fault_tick: int | None = None
    fault_monotonic_s: float | None = None
    signal: int | None = None
    hop_records: list[HopRecord] = field(default_factory=list)
    model_refusals: int = 0
    longest_refusal_hops: int = 0
    _refusal_run: int = field(default=0, repr=False)  # the refused updates in a row now
    warnings: list[str] = field(default_factory=list)
    lateness_ns: array = field(default_factory=lambda: array("q"))
    compute_ns: array = field(default_factory=lambda: array("q"))

    def note_refusal(self, refused: bool) -> None:
        """Count one model-law update: :attr:`model_refusals` and
        :attr:`longest_refusal_hops`."""
        self.model_refusals += refused
        self._refusal_run = self._refusal_run + 1 if refused else 0
        self.longest_refusal_hops = max(self.longest_refusal_hops, self._refusal_run)


class Sink:
    """Where a tick's records go: the MCAP writer, or nothing. ``log(topic, t_ns, rec)``;
    ``dropped`` (records lost so far), ``fault_on_drop`` (whether a loss is a fault) and
    ``health()`` (None, or why the record can no longer be kept) let the loop treat the
    record as part of the safety chain."""

    dropped = 0
    fault_on_drop = False

    def log(self, topic: str, log_time_ns: int, record) -> None:  # pragma: no cover
        pass

    def health(self) -> str | None:
        return None


class ControlLoop:
    """Runs a controller against a backend (see the module docstring).

    Parameters
    ----------
    backend : Backend
        Active (configured and activated).
    controller : HopperController
        The controller stack.
    cfg : LoopConfig
        Rate, spin, overrun limits, real-time requests.
    sink : Sink
        Where records go (``LogWriter`` or a stub).
    realtime : bool
        Real-time clock (True) or lockstep (False).
    after_tick : callable, optional
        ``after_tick(output, log_time_ns)`` once per tick after the write: sim truth
        logging and scenario events live there, outside the controller.
    """

    def __init__(self, backend: Backend, controller: HopperController, cfg: LoopConfig,
                 sink: Sink, realtime: bool = True,
                 after_tick: Callable[[TickOutput, int], None] | None = None,
                 keep_timings: bool = False,
                 clock: Callable[[], int] = time.perf_counter_ns) -> None:
        self.backend, self.controller, self.cfg, self.sink = backend, controller, cfg, sink
        self._clock = clock  # ns; the tests' own, so no timing rule needs a slow machine
        self.realtime = realtime
        self.keep_timings = keep_timings
        self.after_tick = after_tick
        self.period_ns = round(1e9 / cfg.rate_hz)
        self.spin_ns = round(cfg.spin_s * 1e9)
        self._stop_signal: int | None = None
        self._in_backend = False  # inside backend.read() or write(): signals end the call
        self._last_t_ns = 0  # log time of the last tick, to stamp a fault found between ticks
        # A linked backend's health (serial), logged on /loop/link once a second.
        self._link_record = backend.link_record if provides(backend, LinkHealth) else None
        self._link_every = max(1, round(cfg.rate_hz))
        self._health_every = max(1, round(cfg.rate_hz * HEALTH_PERIOD_S))

    def run(self, max_ticks: int | None = None, max_hops: int | None = None,
            warn: Callable[[str], None] | None = None, safe_stop: bool = True) -> LoopResult:
        """Run until ``max_ticks`` ticks or ``max_hops`` hops, a fault or a signal.

        ``warn`` is told each real-time privilege the process did not get (before the
        first tick). At the normal end of a real-time run the safe command is written
        first, before anything slow (putting the scheduling back forks, with memory
        locked), unless ``safe_stop`` is False (a calibration point resumes the same loop
        hop by hop); a stop signal that comes after the last tick is recorded, not
        swallowed."""
        result = LoopResult()
        restore_scheduling = lambda: None  # noqa: E731
        previous = {}
        if threading.current_thread() is threading.main_thread():
            previous = {sig: signal.signal(sig, self._on_signal) for sig in STOP_SIGNALS}
        elif self.realtime:  # Python runs signal handlers in the main thread only
            raise RuntimeError("a real-time run must be in the main thread: its stop signals "
                               "and tick watchdog are signal handlers")
        # (A lockstep run in another thread, a Dask worker's, say: stop signals are the
        # worker process's to handle; the sim has no valves to null.)
        if self.realtime:  # the tick watchdog: a backend call stuck past stuck_tick_s
            previous[signal.SIGALRM] = signal.signal(signal.SIGALRM, self._on_alarm)
        try:
            if self.realtime:  # inside the try: a failing warn() still puts it all back
                restore_scheduling = saved_scheduling()
                lacking = request_realtime(self.cfg)
                if lacking:
                    warning = privileges_warning(lacking, self.cfg,
                                                 self.backend.plant_on_wall_clock)
                    result.warnings = [warning]
                    self.sink.log("/events", 0, EventRecord(0.0, "warning", warning))
                    if warn is not None:
                        warn(warning)
            gc.collect()
            gc.freeze()
            self._ticks(result, max_ticks, max_hops)
            if safe_stop and self.realtime and result.fault is None:
                self._safe_stop()  # (lockstep: the backend's close() follows at once)
        except BackendStuck as stuck:
            self._in_backend = False
            if stuck.signum is not None:
                result.signal = stuck.signum
            self._fault(result, stuck.reason, None)
        except WriterLost as lost:  # found waiting for room: the health check's fault
            self._fault(result, str(lost), None)
        except Exception as err:  # a fault like any other: safe state, say why
            self._fault(result, f"exception: {type(err).__name__}: {err}", None)
        finally:
            if self.realtime:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
            if self._stop_signal is not None and result.signal is None:
                result.signal = self._stop_signal  # came after the last tick
            restore_scheduling()
            self._log_link()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            gc.unfreeze()
        return result

    def _safe_stop(self) -> None:
        """A real-time run's normal end: valves nulled and disarmed at once (the backend's
        close() repeats it), said on /events (/command keeps one record per tick)."""
        self.backend.write(ValveCommand.safe())
        self.sink.log("/events", self._last_t_ns, EventRecord(
            self._last_t_ns * 1e-9, "info", "end of run: valves nulled and disarmed"))

    def _on_signal(self, signum, frame) -> None:
        self._stop_signal = signum
        if self._in_backend:  # a call that may never return: end it now
            self._in_backend = False
            raise BackendStuck(f"stopped by {signal.Signals(signum).name} inside a backend "
                               "call", signum)

    def _on_alarm(self, signum, frame) -> None:
        if self._in_backend:
            self._in_backend = False
            raise BackendStuck(f"tick stuck in a backend call for more than "
                               f"{self.cfg.stuck_tick_s * 1e3:g} ms")

    # One long function on purpose: the 1 kHz path is written out, its names bound to
    # locals once, with no helper call a tick (each costs ~0.1 us and they add up).
    def _ticks(self, result: LoopResult, max_ticks: int | None, max_hops: int | None) -> None:
        clock, period, spin = self._clock, self.period_ns, self.spin_ns
        backend, controller, sink = self.backend, self.controller, self.sink
        # A stall leaves the last command acting on a plant that runs on wall-clock time.
        max_late = (round(self.cfg.max_lateness_s * 1e9) if backend.plant_on_wall_clock
                    else math.inf)
        # The same for a burst of overruns: a plant stepped once a tick (the sim) is not
        # harmed by late ticks, which are counted and reported (an ordinary user's
        # machine, busy and without SCHED_FIFO, has bursts: the Quick start must run).
        burst_is_fault = backend.plant_on_wall_clock
        realtime, after = self.realtime, self.after_tick
        keep_late = result.lateness_ns.append if self.keep_timings else None
        keep_compute = result.compute_ns.append if self.keep_timings else None
        bursts: deque[int] = deque()
        window_ns = round(self.cfg.overrun_window_s * 1e9)
        last_overrun_log = -(10**18)
        dropped = sink.dropped  # records lost before this call (a resumed calibration run)
        stuck_s = self.cfg.stuck_tick_s
        deadline = clock() + period
        while True:
            if self._stop_signal is not None:
                name = signal.Signals(self._stop_signal).name
                result.signal = self._stop_signal
                self._fault(result, f"stopped by {name}", None)
                return
            if realtime:
                _wait_until(deadline, spin, clock)
            start = clock()
            if realtime:
                signal.setitimer(signal.ITIMER_REAL, stuck_s)
            self._in_backend = True
            try:
                raw = backend.read()
            except DriverError as err:  # link lost, stale, bad frames: the same tick
                self._in_backend = False
                self._fault(result, str(err), self._rejected(backend))
                return
            self._in_backend = False
            out = controller.step(raw)
            if out.fault is not None:  # keep the sample that was rejected, then stop
                sink.log("/sensors/raw", raw.board_time_us * 1000, raw)
                self._fault(result, out.fault, raw.board_time_us * 1000)
                return
            self._in_backend = True
            try:
                backend.write(out.command)
            except DriverError as err:  # a board that takes nothing: a fault of this tick
                self._in_backend = False
                self._last_t_ns = raw.board_time_us * 1000
                self._fault(result, str(err), self._last_t_ns)
                return
            self._in_backend = False
            if realtime:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
            t_ns = raw.board_time_us * 1000
            self._last_t_ns = t_ns
            sink.log("/sensors/raw", t_ns, raw)
            if out.state is not None:
                sink.log("/state", t_ns, out.state)
            sink.log("/command", t_ns, out.command_record)
            for event in out.events:
                sink.log("/events", t_ns, event)
            if out.hop is not None:
                result.hops += 1
                result.hop_records.append(out.hop)
                sink.log("/hop", t_ns, out.hop)
                if out.model is not None:
                    result.note_refusal(out.model.refused)
                    sink.log("/controller/model", t_ns, out.model)
            if after is not None:
                after(out, t_ns)
            if result.ticks == 0:  # wall time of the first tick, to line the log up with
                sink.log("/events", t_ns, EventRecord(
                    raw.board_time_us * 1e-6, "info",
                    f"first tick at unix time {time.time():.6f} "
                    f"({'real time' if realtime else 'lockstep'})"))
            end = clock()
            late, compute = (start - deadline, end - start) if realtime else (0, end - start)
            result.ticks += 1
            if keep_late is not None:
                keep_late(late)
                keep_compute(compute)
            overran = realtime and end > deadline + period
            if overran:
                result.overruns += 1
                bursts.append(end)
                while bursts and bursts[0] < end - window_ns:
                    bursts.popleft()
                if end - last_overrun_log >= 1_000_000_000:
                    last_overrun_log = end
                    sink.log("/events", t_ns, EventRecord(
                        raw.board_time_us * 1e-6, "overrun",
                        f"tick took {compute / 1e6:.2f} ms, started {late / 1e6:.2f} ms late "
                        f"({result.overruns} overruns so far)"))
                if len(bursts) >= self.cfg.overrun_burst and burst_is_fault:
                    self._fault(result, f"overrun burst: {len(bursts)} overruns within "
                                f"{self.cfg.overrun_window_s:g} s", t_ns)
                    return
                if end - deadline - period > max_late:
                    self._fault(result, f"the loop stalled: a tick ended "
                                f"{(end - deadline - period) / 1e6:.1f} ms after its deadline "
                                f"(limit loop.max_lateness_s = {self.cfg.max_lateness_s:g} s)",
                                t_ns)
                    return
            sink.log("/loop/tick", t_ns, TimingRecord(late * 1e-9, compute * 1e-9,
                                                      result.overruns))
            if result.ticks % self._link_every == 0:
                self._log_link()
            problem = self._record_problem(result.ticks, dropped)
            if problem is not None:  # the leg must not move while its record is lost
                self._fault(result, problem, t_ns)
                return
            if (max_ticks is not None and result.ticks >= max_ticks) or (
                    max_hops is not None and result.hops > max_hops):
                return
            deadline += period
            if overran:
                deadline = max(deadline, clock() + period)

    def _record_problem(self, ticks: int, dropped_before: int) -> str | None:
        """Why the run's record is being lost, or None: records dropped from a full ring
        (when that is a fault), or, every ``HEALTH_PERIOD_S``, a writer that died or
        stalled."""
        sink = self.sink
        if sink.fault_on_drop and sink.dropped != dropped_before:
            return (f"log ring overflowed: {sink.dropped - dropped_before} records dropped "
                    "(the writer cannot keep up; [log] on_overflow = \"drop\" allows it)")
        if ticks % self._health_every == 0:
            return sink.health()
        return None

    def _fault(self, result: LoopResult, reason: str, t_ns: int | None) -> None:
        """Safe state now, then record why (a failing log never hides the fault)."""
        try:
            self.backend.write(ValveCommand.safe())
        except Exception as err:
            reason += f" (and the safe command failed: {err}; closing the backend retries it)"
        result.fault_monotonic_s = time.monotonic()
        result.fault = reason
        result.fault_tick = result.ticks
        kind = "operator" if result.signal is not None else "fault"
        t_ns = self._last_t_ns if t_ns is None else t_ns
        with contextlib.suppress(Exception):
            nan = float("nan")
            self.sink.log("/command", t_ns, CommandRecord(
                0.0, 0.0, False, self.controller.v_c, nan, nan, True))
            self.sink.log("/events", t_ns, EventRecord(t_ns * 1e-9, kind, reason))

    def _rejected(self, backend: Backend) -> int | None:
        """A sample the backend took and then rejected (a stale one) is kept in the log;
        its time stamps the fault. None: there was none (link lost)."""
        try:
            raw = backend.latest()
        except DriverError:
            return None
        t_ns = raw.board_time_us * 1000
        if t_ns <= self._last_t_ns:
            return None
        self.sink.log("/sensors/raw", t_ns, raw)
        return t_ns

    def _log_link(self) -> None:
        if self._link_record is None:
            return
        with contextlib.suppress(Exception):  # statistics never stop the loop
            record = self._link_record()
            if record is not None:
                self.sink.log("/loop/link", round(record.t_s * 1e9), record)


def _wait_until(deadline_ns: int, spin_ns: int, clock) -> None:
    """Sleep until ``spin_ns`` before the deadline, then spin to it."""
    remaining = deadline_ns - spin_ns - clock()
    if remaining > 0:
        time.sleep(remaining * 1e-9)
    while clock() < deadline_ns:
        pass
