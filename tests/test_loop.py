"""ControlLoop against the mock backend and the sim: run lengths, every kind of fault ending
in the safe command within the tick that saw it, signals, and real-time accounting."""

from __future__ import annotations

import dataclasses
import os
import signal
import time

import pytest
from scripted import SCRIPTED_CONFIG

from drivers.base import ValveCommand
from drivers.mock import MockBackend
from drivers.scaling import Scaling
from hopper_rt.control.controller import HopperController
from hopper_rt.control.leg import JointCommand
from hopper_rt.demand import DemandSchedule
from hopper_rt.loop import STOP_SIGNALS, ControlLoop, Sink
from hopper_rt.records import EventRecord, HopRecord, TimingRecord

CFG = SCRIPTED_CONFIG  # scripted, noise-free samples: no frozen-sensor checks
SAFE = ValveCommand(0.0, 0.0, False)
G = CFG.rig.scaling.accel.g_m_s2
SCALING = Scaling(CFG.rig.scaling)
# Real-time runs here must not change the test process's scheduling (as root the loop
# would get SCHED_FIFO and lock all memory): no real-time requests.
# No stall fault from the machine: these tests run real time beside other work.
LOOP = dataclasses.replace(CFG.loop, realtime_priority=0, lock_memory=False, cpu=-1,
                          max_lateness_s=1.0)


class ListSink(Sink):
    """Keeps every record: ``(topic, log_time_ns, record)``."""

    def __init__(self) -> None:
        self.records: list[tuple[str, int, object]] = []

    def log(self, topic, log_time_ns, record) -> None:
        self.records.append((topic, log_time_ns, record))

    def topic(self, name: str) -> list[tuple[int, object]]:
        return [(t, r) for top, t, r in self.records if top == name]

    def events(self, kind: str | None = None) -> list[tuple[int, EventRecord]]:
        return [(t, e) for t, e in self.topic("/events") if kind is None or e.kind == kind]


def constant(period_s: float) -> DemandSchedule:
    return DemandSchedule((period_s,), 1, 0, str(period_s))


def make_loop(backend, *, demand=0.45, realtime=False, loop_cfg=LOOP, after_tick=None,
              keep_timings=False):
    controller = HopperController(CFG, constant(demand))
    sink = ListSink()
    loop = ControlLoop(backend, controller, loop_cfg, sink, realtime=realtime,
                       after_tick=after_tick, keep_timings=keep_timings)
    return loop, controller, sink


def hopping_samples(mock: MockBackend, touchdowns: list[int], ticks: int):
    """Home-pose samples with free fall in flight and a 3 g spike at each touchdown."""
    acc = [0.0] * ticks
    for td in touchdowns:
        acc[td] = 3.0 * G
        acc[td + 1:td + 120] = [G] * 119
    return [dataclasses.replace(mock.home_sample(k), accel_counts=SCALING.accel_counts(a))
            for k, a in enumerate(acc)]


# --- run lengths -----------------------------------------------------------------------------


def test_lockstep_mock_runs_exactly_max_ticks():
    with MockBackend(CFG) as mock:
        loop, _, sink = make_loop(mock)
        result = loop.run(max_ticks=250)
        assert result.ticks == 250 and result.fault is None and result.signal is None
        assert len(mock.commands) == 250 and all(c.armed for c in mock.commands)
        assert mock.calls.count("read") == 250
        assert len(sink.topic("/sensors/raw")) == len(sink.topic("/loop/tick")) == 250
        assert [t for t, _ in sink.topic("/command")] == [k * 1_000_000 for k in range(250)]
        assert result.lateness_ns.tolist() == []  # not kept unless asked
    assert mock.commands[-1] == SAFE  # closing nulled and disarmed


def test_lockstep_sim_runs_exactly_max_ticks_of_sim_time():
    from drivers.sim.backend import SimBackend

    with SimBackend(CFG) as sim:
        loop, _, sink = make_loop(sim)
        result = loop.run(max_ticks=300)
        assert result.ticks == 300 and result.fault is None
        assert sim.data.time == pytest.approx(0.300, abs=1e-9)  # 300 writes of 1 ms each
        assert sim.latest().board_time_us == 299_000  # read before the last write
        assert len(sink.topic("/sim/truth")) == 0  # the loop itself logs no truth


def test_max_hops_stops_at_the_touchdown_that_completes_the_last_hop():
    touchdowns = [100, 500, 900, 1300]
    mock = MockBackend(CFG)
    mock = MockBackend(CFG, samples=hopping_samples(mock, touchdowns, 1500))
    with mock:
        # above the envelope (the model law's, 0.33-0.63 s): clipped
        loop, _, sink = make_loop(mock, demand=0.7)
        result = loop.run(max_hops=2)
        # Two complete hops need three touchdowns (hops 0, 1, 2); the run ends in the tick
        # of the third.
        assert result.fault is None
        assert result.hops == 3 and [h.hop for h in result.hop_records] == [0, 1, 2]
        assert result.ticks == 901 and len(mock.commands) == 901
        assert [t for t, _ in sink.topic("/hop")] == [k * 1_000_000 for k in touchdowns[:3]]
        assert all(isinstance(r, HopRecord) for _, r in sink.topic("/hop"))
        # The clipped demand is a warning on /events at each touchdown (the mock's periods
        # do not follow V_c, so the model law may also warn that it refused its model).
        warnings = [(t, e) for t, e in sink.events("warning") if "clipped" in e.text]
        assert len(warnings) == 3 and all("clipped to 0.630 s" in e.text for _, e in warnings)
        assert [t for t, _ in warnings] == [k * 1_000_000 for k in touchdowns[:3]]


def test_max_hops_on_the_sim():
    from drivers.sim.backend import SimBackend

    with SimBackend(CFG) as sim:
        loop, _, sink = make_loop(sim, demand=0.45)
        result = loop.run(max_hops=3, max_ticks=5000)
        assert result.fault is None and result.hops == 4
        last_raw_t = sink.topic("/sensors/raw")[-1][0]
        assert sink.topic("/hop")[-1][0] == last_raw_t  # stopped in the touchdown's tick
        assert result.ticks == last_raw_t // 1_000_000 + 1
        periods = [h.period_s for h in result.hop_records[1:]]
        assert all(0.40 < p < 0.50 for p in periods)  # measured 0.434-0.452 s


# --- faults: the safe command within the tick, the fault on /events ------------------------

N = 9  # the tick the fault is made to happen in


def _sensor(monkeypatch):
    mock = MockBackend(CFG)
    samples = [mock.home_sample(k) for k in range(40)]
    samples[N] = dataclasses.replace(samples[N], hip_counts=samples[N].hip_counts + 8000)
    loop_backend = MockBackend(CFG, samples=samples)
    return loop_backend, {}, "sensor out of range: theta1 (hip encoder)", N


def _controller_exception(monkeypatch):
    return MockBackend(CFG), {"raise_on": N}, "exception: RuntimeError: boom at tick 9", N


def _read_error(monkeypatch):
    # The (N+1)-th read is tick N's.
    return (MockBackend(CFG, fail_on={"read": N + 1}),
            {}, "mock: OSError: mock: injected failure of read #10", N)


def _write_error(monkeypatch):
    # Tick N's write fails; its command never reaches the valves, the safe one does.
    return (MockBackend(CFG, fail_on={"write": N + 1}), {},
            "mock: OSError: mock: injected failure of write #10", N)


def _non_finite(monkeypatch):
    return MockBackend(CFG), {"nan_on": N}, "non-finite valve command", N


CASES = {"sensor": _sensor, "controller-exception": _controller_exception,
         "read-error": _read_error, "write-error": _write_error, "non-finite": _non_finite}


def _run_fault(kind, monkeypatch):
    backend, how, expected, fault_tick = CASES[kind](monkeypatch)
    with backend:
        loop, controller, sink = make_loop(backend)
        step, ticks = controller.step, []

        def patched(raw):
            k = len(ticks)
            ticks.append(k)
            if k == how.get("raise_on"):
                raise RuntimeError(f"boom at tick {k}")
            if k == how.get("nan_on"):
                monkeypatch.setattr(controller.leg, "flight", lambda t1, t2: JointCommand(
                    float("nan"), 0.0, 0.0, 0.0))
            return step(raw)

        monkeypatch.setattr(controller, "step", patched)
        result = loop.run(max_ticks=40)
        commands = list(backend.commands)
    return result, sink, commands, expected, fault_tick, backend


@pytest.mark.parametrize("kind", list(CASES))
def test_every_fault_writes_the_safe_command_last_in_its_tick(kind, monkeypatch):
    result, sink, commands, expected, fault_tick, backend = _run_fault(kind, monkeypatch)
    assert result.fault is not None and expected in result.fault
    assert "\n" not in result.fault and result.signal is None
    # Ticks 0..N-1 wrote their commands; tick N wrote only the safe one; nothing after.
    assert result.ticks == fault_tick
    assert len(commands) == fault_tick + 1
    assert commands[-1] == SAFE and all(c.armed for c in commands[:-1])
    assert backend.calls.count("read") == fault_tick + 1  # no tick after the fault
    # Logged once on /events, as the last record of the run.
    faults = sink.events("fault")
    assert len(faults) == 1 and faults[0][1].text == result.fault
    assert sink.records[-1][0] == "/events" and sink.records[-1][2] is faults[0][1]
    # No tick's records after the fault's tick.
    # The sample a check rejected is kept; the fault's tick logs its safe command.
    raw_times = [t for t, _ in sink.topic("/sensors/raw")]
    kept = fault_tick + 1 if kind in ("sensor", "non-finite") else fault_tick
    assert raw_times == [k * 1_000_000 for k in range(kept)]
    (_t_cmd, safe), = sink.topic("/command")[-1:]
    assert not safe.armed and safe.hip_v == safe.knee_v == 0.0
    assert result.fault_tick == fault_tick


def test_a_sensor_fault_is_logged_at_its_samples_time(monkeypatch):
    _, sink, _, _, fault_tick, _ = _run_fault("sensor", monkeypatch)
    (t_ns, event), = sink.events("fault")
    assert t_ns == fault_tick * 1_000_000 and event.t_s == pytest.approx(fault_tick * 1e-3)


@pytest.mark.parametrize("kind", ["controller-exception", "read-error", "write-error"])
def test_an_exception_fault_is_not_logged_before_the_ticks_it_followed(kind, monkeypatch):
    _, sink, _, _, _, _ = _run_fault(kind, monkeypatch)
    (t_ns, event), = sink.events("fault")
    last_tick_ns = sink.topic("/sensors/raw")[-1][0]
    assert t_ns >= last_tick_ns and event.t_s >= last_tick_ns * 1e-9


def _every_tick_overruns(monkeypatch, controller) -> None:
    """3 ms of work in a 1 ms period (a busy machine only makes it later)."""
    step = controller.step

    def slow(raw):
        time.sleep(0.003)
        return step(raw)

    monkeypatch.setattr(controller, "step", slow)


def test_an_overrun_burst_is_a_fault_with_the_safe_command_in_that_tick(monkeypatch):
    cfg = dataclasses.replace(LOOP, overrun_burst=3, overrun_window_s=1.0)
    with MockBackend(CFG) as mock:
        loop, controller, sink = make_loop(mock, realtime=True, loop_cfg=cfg)
        _every_tick_overruns(monkeypatch, controller)
        result = loop.run(max_ticks=100)
        commands = list(mock.commands)
    assert result.fault == "overrun burst: 3 overruns within 1 s"
    assert result.overruns == 3 and result.ticks == 3
    # The burst is seen after the third tick's write: three commands, then the safe one.
    assert len(commands) == 4 and commands[-1] == SAFE and all(c.armed for c in commands[:3])
    overruns = sink.events("overrun")
    assert len(overruns) == 1 and "(1 overruns so far)" in overruns[0][1].text  # rate-limited
    (t_ns, fault), = sink.events("fault")
    assert t_ns == 2 * 1_000_000 and fault.text == result.fault
    assert sink.records[-1][2] is fault


class SteppedMock(MockBackend):
    """A mock whose plant is stepped once a tick, as the sim's (a late tick pauses it)."""

    plant_on_wall_clock = False


def test_an_overrun_burst_of_a_plant_stepped_once_a_tick_is_counted_not_a_fault(monkeypatch):
    """Issue 25, case 17: an ordinary user's busy machine (no SCHED_FIFO) ended the Quick
    start's sim run in an overrun burst within a second, in 2 of 3 runs; the sim is not
    harmed by a late tick."""
    cfg = dataclasses.replace(LOOP, overrun_burst=3, overrun_window_s=1.0)
    with SteppedMock(CFG) as mock:
        loop, controller, sink = make_loop(mock, realtime=True, loop_cfg=cfg)
        _every_tick_overruns(monkeypatch, controller)
        result = loop.run(max_ticks=20)
    assert result.fault is None and result.ticks == 20 and result.overruns == 20
    assert sink.events("overrun")  # (logged at most once a second)


def test_missing_real_time_privileges_are_one_line_saying_how_to_grant_them(monkeypatch):
    """Issue 25, case 17: a warning line per privilege, and no word of how to get them."""
    import hopper_rt.loop as loop_module

    monkeypatch.setattr(loop_module, "saved_scheduling", lambda: lambda: None)
    monkeypatch.setattr(loop_module, "request_realtime", lambda cfg: [
        "no SCHED_FIFO priority 80: Operation not permitted",
        "memory not locked (mlockall): Cannot allocate memory"])
    warned = []
    with SteppedMock(CFG) as mock:  # (the config's SCHED_FIFO priority: 80)
        loop, _, sink = make_loop(mock, realtime=True, loop_cfg=CFG.loop)
        result = loop.run(max_ticks=3, warn=warned.append)
    (line,) = warned
    assert line == result.warnings[0] == sink.events("warning")[0][1].text
    assert line.startswith("running without real-time privileges (no SCHED_FIFO priority "
                           "80: Operation not permitted; memory not locked (mlockall): "
                           "Cannot allocate memory): the sim only pauses through a late tick")
    assert "/etc/security/limits.d/hopper-rt.conf with '@GROUP - rtprio 80'" in line
    assert "'@GROUP - memlock unlimited'" in line and "ulimit -r 99 -l unlimited" in line
    assert "\n" not in line


@pytest.mark.parametrize("sig", list(STOP_SIGNALS))
def test_a_stop_signal_ends_the_run_with_the_safe_command(sig):
    sent_at = 7
    before = signal.getsignal(sig)
    with MockBackend(CFG) as mock:
        def after(out, t_ns):
            if t_ns == sent_at * 1_000_000:
                os.kill(os.getpid(), sig)

        loop, _, sink = make_loop(mock, after_tick=after)
        result = loop.run(max_ticks=50)  # returns: the signal does not kill the process
        commands = list(mock.commands)
    name = signal.Signals(sig).name
    assert result.signal == sig and result.fault == f"stopped by {name}"
    assert STOP_SIGNALS[sig] == 128 + sig and STOP_SIGNALS[result.signal] in (130, 143, 129)
    # Seen at the top of the next tick, before its read: ticks 0..7 ran, then the safe one.
    assert result.ticks == sent_at + 1
    assert mock.calls.count("read") == sent_at + 1
    assert len(commands) == sent_at + 2 and commands[-1] == SAFE
    assert all(c.armed for c in commands[:-1])
    (_, event), = sink.events("operator")
    assert event.text == f"stopped by {name}" and sink.records[-1][2] is event
    assert sink.events("fault") == []
    assert signal.getsignal(sig) is before  # the loop's handler is gone again


def test_a_stop_signal_is_not_logged_before_the_ticks_it_followed():
    with MockBackend(CFG) as mock:
        def after(out, t_ns):
            if t_ns == 7_000_000:
                os.kill(os.getpid(), signal.SIGINT)

        loop, _, sink = make_loop(mock, after_tick=after)
        loop.run(max_ticks=50)
    (t_ns, _), = sink.events("operator")
    assert t_ns >= sink.topic("/sensors/raw")[-1][0]


def test_sigterm_on_the_sim_leaves_it_nulled_and_disarmed():
    from drivers.sim.backend import SimBackend

    with SimBackend(CFG) as sim:
        def after(out, t_ns):
            if t_ns == 150 * 1_000_000:
                os.kill(os.getpid(), signal.SIGTERM)

        loop, _, sink = make_loop(sim, after_tick=after)
        result = loop.run(max_ticks=1000)
        assert result.signal == signal.SIGTERM and result.ticks == 151
        assert sim.last_command == SAFE
        assert sim.data.time == pytest.approx(0.152, abs=1e-9)  # the safe write is a tick too
        assert len(sink.events("operator")) == 1


# --- real time ---------------------------------------------------------------------------------


def test_real_time_takes_the_wall_time_and_keeps_timings():
    from drivers.sim.backend import SimBackend

    # No overrun-burst fault: a stall of a shared machine must not fail this test.
    cfg = dataclasses.replace(LOOP, overrun_burst=100_000)
    with SimBackend(CFG) as sim:
        loop, _, sink = make_loop(sim, realtime=True, keep_timings=True, loop_cfg=cfg)
        start = time.perf_counter()
        result = loop.run(max_ticks=200)
        wall = time.perf_counter() - start
    assert result.fault is None and result.ticks == 200 and result.warnings == []
    # 200 deadlines 1 ms apart, the first 1 ms after the start: at least 0.2 s.
    assert wall >= 0.2
    late, compute = result.lateness_ns.tolist(), result.compute_ns.tolist()
    assert len(late) == len(compute) == 200
    assert min(late) >= 0  # a tick never starts before its deadline
    assert min(compute) > 0
    timings = [r for _, r in sink.topic("/loop/tick")]
    assert all(isinstance(r, TimingRecord) for r in timings) and len(timings) == 200
    assert [r.lateness_s for r in timings] == [x * 1e-9 for x in late]
    assert [r.compute_s for r in timings] == [x * 1e-9 for x in compute]
    assert timings[-1].overruns == result.overruns


def test_a_real_time_run_ends_with_the_safe_command_before_anything_slow(monkeypatch):
    """Before: the last armed command stayed while the scheduling was put back (a fork of
    ldconfig with memory locked: 16-21 ms), until the backend's close()."""
    import hopper_rt.loop as loop_module

    order = []
    with MockBackend(CFG) as mock:
        monkeypatch.setattr(loop_module, "saved_scheduling",
                            lambda: lambda: order.append(list(mock.commands)))
        monkeypatch.setattr(loop_module, "request_realtime", lambda cfg: [])
        loop, _, sink = make_loop(mock, realtime=True)
        result = loop.run(max_ticks=5)
        assert result.fault is None and result.ticks == 5
        (at_restore,) = order
        assert len(at_restore) == 6 and at_restore[-1] == SAFE  # safe first, then restore
        assert any("end of run" in e.text for _, e in sink.events("info"))


def test_a_stop_signal_after_the_last_tick_is_not_swallowed(monkeypatch):
    import hopper_rt.loop as loop_module

    with MockBackend(CFG) as mock:
        loop, _, _ = make_loop(mock)
        real = loop_module.ControlLoop._ticks

        def ticks_then_signal(self, result, max_ticks, max_hops):
            real(self, result, max_ticks, max_hops)
            os.kill(os.getpid(), signal.SIGTERM)  # between the last tick and the return

        monkeypatch.setattr(loop_module.ControlLoop, "_ticks", ticks_then_signal)
        result = loop.run(max_ticks=3)
    assert result.signal == signal.SIGTERM


def test_a_failing_warning_callback_still_puts_the_scheduling_back(monkeypatch):
    import hopper_rt.loop as loop_module

    restored = []
    with MockBackend(CFG) as mock:
        monkeypatch.setattr(loop_module, "saved_scheduling",
                            lambda: lambda: restored.append(True))
        monkeypatch.setattr(loop_module, "request_realtime", lambda cfg: ["no SCHED_FIFO"])
        loop, _, _ = make_loop(mock, realtime=True)

        def warn(text):
            raise RuntimeError("the terminal is gone")

        result = loop.run(max_ticks=3, warn=warn)
    assert restored == [True] and result.fault.startswith("exception: RuntimeError")


class HangingMock(MockBackend):
    """A backend whose read() never returns from tick ``hang_at`` on (a hung driver);
    with ``signal_when_hung``, it sends that signal to its own process once it hangs, so
    the signal comes inside the call however slow the machine."""

    hang_at = 3
    signal_when_hung: int | None = None

    def _read(self):
        if self.calls.count("read") > self.hang_at:
            if self.signal_when_hung is not None:
                os.kill(os.getpid(), self.signal_when_hung)
            while True:
                time.sleep(0.01)
        return super()._read()


def test_a_real_time_tick_stuck_in_the_backend_is_a_fault(monkeypatch):
    """Before: a backend call that never returned hung the run with the last command held."""
    import hopper_rt.loop as loop_module

    monkeypatch.setattr(loop_module, "request_realtime", lambda cfg: [])
    cfg = dataclasses.replace(LOOP, stuck_tick_s=0.05)
    with HangingMock(CFG) as mock:
        loop, _, _ = make_loop(mock, realtime=True, loop_cfg=cfg)
        result = loop.run(max_ticks=100)
        assert result.fault == "tick stuck in a backend call for more than 50 ms"
        assert result.ticks <= HangingMock.hang_at + 1 and mock.commands[-1] == SAFE


def test_a_stop_signal_ends_a_backend_call_that_never_returns():
    """Before: SIGTERM only set a flag checked between ticks, so a hung call ignored it."""
    with HangingMock(CFG) as mock:
        mock.signal_when_hung = signal.SIGTERM
        loop, _, _ = make_loop(mock)  # lockstep: no tick watchdog, the signal must do it
        result = loop.run(max_ticks=100)
        assert result.signal == signal.SIGTERM
        assert result.fault == "stopped by SIGTERM inside a backend call"
        assert mock.commands[-1] == SAFE


def test_the_longest_run_of_refused_model_updates_is_counted():
    from hopper_rt.loop import LoopResult

    result = LoopResult()
    for refused in (True, False, True, True, True, False, True):
        result.note_refusal(refused)
    assert result.longest_refusal_hops == 3 and result.model_refusals == 5



class SteppingClock:
    """A nanosecond clock for the loop that moves 20 us a reading, and once jumps."""

    def __init__(self, jump_at_reading: int, jump_ns: int) -> None:
        self.now, self.readings = 0, 0
        self.jump_at, self.jump_ns = jump_at_reading, jump_ns

    def __call__(self) -> int:
        self.readings += 1
        self.now += 20_000
        if self.readings == self.jump_at:
            self.now += self.jump_ns  # the machine stalled here
        return self.now


@pytest.mark.parametrize("stall_ms, faults", [(50, True), (30, False)])
def test_one_long_stall_is_a_fault_with_the_safe_command(stall_ms, faults):
    """Issue 25: a 50 ms stall counted as one overrun, and the run went on (the burst rule
    needs 100 within 1 s). The clock is the test's: no real stall is needed."""
    cfg = dataclasses.replace(LOOP, max_lateness_s=0.04)
    with MockBackend(CFG) as mock:
        controller = HopperController(CFG, constant(0.45))
        sink = ListSink()
        clock = SteppingClock(jump_at_reading=2000, jump_ns=stall_ms * 1_000_000)
        loop = ControlLoop(mock, controller, cfg, sink, realtime=True, clock=clock)
        result = loop.run(max_ticks=100)
        commands = list(mock.commands)
    if faults:
        assert result.fault.startswith(f"the loop stalled: a tick ended {stall_ms - 1}.")
        assert "limit loop.max_lateness_s = 0.04 s" in result.fault
        assert commands[-1] == SAFE and result.ticks < 100
    else:
        assert result.fault is None and result.ticks == 100 and result.overruns == 1


def test_a_stall_of_the_sim_is_no_fault_its_plant_only_pauses():
    """The sim's plant is stepped once a tick: a stall of the loop changes nothing it does
    (the README's real-time `run --driver sim` on a busy machine must not fault on one)."""
    from drivers.sim.backend import SimBackend

    cfg = dataclasses.replace(LOOP, max_lateness_s=0.04)
    with SimBackend(CFG) as sim:
        controller = HopperController(CFG, constant(0.45))
        clock = SteppingClock(jump_at_reading=2000, jump_ns=200_000_000)
        loop = ControlLoop(sim, controller, cfg, ListSink(), realtime=True, clock=clock)
        result = loop.run(max_ticks=50)
    assert result.fault is None and result.ticks == 50 and result.overruns == 1
