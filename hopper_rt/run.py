"""``hopper-rt run``: one run of the loop against a backend, logged to MCAP.

The session (:class:`~hopper_rt.session.Session`) starts the log writer, the backend
and the loop in the safe order and stops them in reverse; this module says what the run
is (its demand, limits and log metadata) and what it did (the summary).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from drivers import backend_class
from hopper_rt.config import dump_config
from hopper_rt.config.schema import Config
from hopper_rt.control.controller import HopperController
from hopper_rt.demand import DemandError, DemandSchedule, ScenarioEvent, parse_demand
from hopper_rt.derived import replay_records
from hopper_rt.instrument import ON_TIME_S, InstrumentStats, instrument
from hopper_rt.loop import STOP_SIGNALS, LoopResult, Sink
from hopper_rt.mcaplog import LogError, LogWriter, run_topics
from hopper_rt.metrics import TrackingStats, tracking
from hopper_rt.provenance import provenance
from hopper_rt.session import BackendPlan, NoLog, Session
from hopper_rt.yardstick import Yardstick

#: Longest a hop may take before a --hops run gives up waiting for it, s.
MAX_HOP_S = 2.0
#: The summary scores hops from this one on (the first hops start the leg hopping).
SCORED_FROM_HOP = 5
#: A demand step is met within a hop when that hop's period is this close, s.
STEP_TOLERANCE_S = 0.010
#: A run this long that made no hop did not do its job (the leg hops within 1.5 s of
#: its start at any demand of the envelope), s.
NO_HOP_AFTER_S = 3.0
#: The exit status of a run that ended without a fault or a signal but made no hop.
NO_HOP_EXIT = 3


@dataclass(frozen=True)
class RunOptions:
    """What the command line asked for; None means the config's default."""

    driver: str = "sim"
    fast: bool = False
    hops: int | None = None
    duration_s: float | None = None
    demand: str | None = None
    #: The schedule itself, instead of parsing ``demand`` (replay --sim: the log's own,
    #: so no path its metadata names is opened); ``demand`` is then only its name.
    schedule: DemandSchedule | None = None
    ground: str | None = None
    treadmill_speed_m_s: float | None = None
    seed: int | None = None
    log_path: Path | None = None
    events: tuple[ScenarioEvent, ...] = ()
    print_hops: bool = True
    keep_timings: bool = False
    driver_options: dict = field(default_factory=dict)
    warn: Callable[[str], None] | None = None
    calibration: dict = field(default_factory=dict)
    live: tuple[str, int] | None = None  # serve the run live (Foxglove WebSocket) here
    #: False: no log at all (a sim study's point that asked for none; never on a rig).
    log: bool = True
    say: Callable[[str], None] | None = None  # informational lines (the live view's URL)


@dataclass
class RunSummary:
    """What a run did, for the summary line, ``--json`` and the tests."""

    driver: str
    clock: str
    log_path: str
    ticks: int
    hops: int
    sim_time_s: float
    tracking: TrackingStats
    overruns: int
    fault: str | None
    exit_code: int
    dropped_records: int
    warnings: list[str]
    timing_us: dict[str, float]
    loop: LoopResult = field(repr=False)
    link: dict = field(default_factory=dict)
    law: str = "paper"
    #: What is known of the valves at the end, for the operator's last line.
    safe_state: str = "valves nulled and disarmed"
    #: CPU time (user + system) the log writer's process spent on this run's file, s.
    writer_cpu_s: float = 0.0
    #: On a simulated plant: the declared touchdowns against its true contacts.
    instrument: InstrumentStats | None = None

    def as_dict(self) -> dict:
        t = self.tracking
        return {
            "driver": self.driver, "clock": self.clock, "law": self.law, "log": self.log_path,
            "ticks": self.ticks, "hops": self.hops, "sim_time_s": self.sim_time_s,
            "rms_period_error_s": _finite(t.rms_error_s),
            "max_period_error_s": _finite(t.max_error_s),
            "rms_period_error_unsaturated_s": _finite(t.rms_error_unsaturated_s),
            "max_period_error_unsaturated_s": _finite(t.max_error_unsaturated_s),
            "scored_hops": t.hops, "saturated_hops": t.saturated_hops,
            "rms_period_error_unconstrained_s": _finite(t.rms_error_unconstrained_s),
            "prepared_hops": t.prepared_hops,
            "demand_steps": t.steps, "steps_within_one_hop": t.steps_within_one_hop,
            "steps_within_two_hops": t.steps_within_two_hops,
            "steps_infeasible_in_one_hop": t.steps_infeasible,
            "steps_feasible_within_one_hop": t.steps_feasible_within_one_hop,
            "steps_prepared": t.steps_prepared, "steps_prepared_met": t.steps_prepared_met,
            "steps_reachable": t.steps_reachable,
            "steps_reachable_within_one_hop": t.steps_reachable_within_one_hop,
            "clipped_hops": t.clipped_hops, "model_refusals": self.loop.model_refusals,
            "longest_refusal_hops": self.loop.longest_refusal_hops,
            "step_tolerance_s": STEP_TOLERANCE_S, "scored_from_hop": SCORED_FROM_HOP,
            "overruns": self.overruns, "fault": self.fault, "exit_code": self.exit_code,
            "dropped_records": self.dropped_records, "warnings": self.warnings,
            "timing_us": self.timing_us, **({"link": self.link} if self.link else {}),
            **_instrument_dict(self.instrument),
        }


def _instrument_dict(i: InstrumentStats | None) -> dict:
    """``run --json``'s figures of the touchdown detector against the sim's truth."""
    if i is None:
        return {}
    return {"touchdown_lag_median_s": _finite(i.lag_median_s),
            "touchdown_lag_min_s": _finite(i.lag_min_s),
            "touchdown_lag_max_s": _finite(i.lag_max_s),
            "touchdowns_on_time": _finite(i.on_time), "touchdowns_on_time_within_s": ON_TIME_S,
            "touchdowns_true": i.touchdowns, "touchdowns_missed": i.missed,
            "touchdowns_made_up": i.made_up,
            "rms_period_error_true_contacts_s": _finite(i.rms_true_error_s),
            "true_contact_scored_hops": i.hops}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def default_log_path(cfg: Config, driver: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")[:-3]
    return Path(cfg.run.log_dir) / f"run-{stamp}-{driver}.mcap"


def _limits(cfg: Config, opts: RunOptions) -> tuple[int | None, int]:
    """``(max_hops, max_ticks)`` of the run."""
    rate = cfg.loop.rate_hz
    if opts.hops is not None:
        return opts.hops, round((opts.hops + cfg.run.start_hops + 2) * MAX_HOP_S * rate)
    duration = opts.duration_s if opts.duration_s is not None else cfg.run.duration_s
    return None, round(duration * rate)


def _metadata(cfg: Config, opts: RunOptions, seed: int, demand: str,
              schedule: DemandSchedule, controller: HopperController) -> dict:
    return {
        "hopper-rt": {
            # The wall-clock anchor (Unix ns when the run was set up: log time 0 is its
            # first tick, a set-up later), the host, the version and its git commit.
            **provenance(),
            "driver": opts.driver, "seed": str(seed),
            "clock": "lockstep" if opts.fast else "realtime", "demand": demand,
            # The schedule itself, so replay never opens a path a log names.
            "demand_schedule": json.dumps({"values": list(schedule.values),
                                           "hold": schedule.hold,
                                           "start_hops": schedule.start_hops}),
            "events": ",".join(f"{e.hop}:{e.key}={e.value}" for e in opts.events),
            "treadmill_speed_m_s": repr(opts.treadmill_speed_m_s or 0.0),
            "ground": opts.ground or cfg.sim.ground.initial,
            "hops": "" if opts.hops is None else str(opts.hops),
            "duration_s": "" if opts.duration_s is None else repr(opts.duration_s),
        },
        "config": {"toml": dump_config(cfg)},
        **({"calibration": dict(opts.calibration)} if opts.calibration else {}),
        # What replay checks first when a command differs: the machine and libraries,
        # and every constant the controller derived at start-up, as exact hex floats.
        **replay_records(controller),
    }


def _percentiles(values) -> dict[str, float]:
    if len(values) < 2:
        return {}
    q = statistics.quantiles(values, n=100, method="inclusive")
    return {"p50": q[49] / 1e3, "p99": q[98] / 1e3, "max": max(values) / 1e3}


def execute(cfg: Config, opts: RunOptions) -> RunSummary:
    """Run the loop as ``opts`` says; returns the summary (faults included, not raised)."""
    seed = cfg.run.seed if opts.seed is None else opts.seed
    max_hops, max_ticks = _limits(cfg, opts)
    spec = opts.demand or cfg.run.demand
    expected_hops = max_hops if max_hops is not None else math.ceil(max_ticks / 1000 / 0.3)
    demand = opts.schedule or parse_demand(
        spec, seed=seed, hops=expected_hops + 10, step_hops=cfg.run.step_hops,
        random_hold=cfg.run.random_hold_hops, start_hops=cfg.run.start_hops)
    plan = BackendPlan(opts.driver, dict(opts.driver_options), seed, opts.ground,
                       opts.treadmill_speed_m_s, lockstep=opts.fast)
    simulated = plan.simulated
    if opts.events and not simulated:
        raise DemandError("--at: scenario events (ground, belt) need --driver sim")
    controller = HopperController(cfg, demand, belt_speed_m_s=opts.treadmill_speed_m_s or 0.0)
    _check_envelope(spec, demand, controller.envelope, opts.warn, _envelope_source(cfg))
    if opts.log:
        path = opts.log_path or default_log_path(cfg, opts.driver)
        writer = _log_writer(cfg, opts, path, _metadata(cfg, opts, seed, spec, demand,
                                                            controller))
    else:
        if not simulated or opts.live is not None:
            raise LogError("a run without a log is for the sim only (a rig run is always "
                           "logged, and the live view serves the log's channels)")
        path, writer = Path(""), NoLog()
    session = Session(cfg, plan, controller, writer, events=opts.events,
                      log_truth=cfg.log.truth and opts.log, keep_timings=opts.keep_timings,
                      say=opts.say, on_log_started=_live_note(opts))
    with session:
        result = session.loop.run(max_ticks=max_ticks, max_hops=max_hops, warn=opts.warn)
        sim_time = session.t_s if result.ticks else 0.0
        # The run's duration counts from its own first sample: a real board's clock does
        # not restart for a new session.
        first_t_ns = session.after_tick.first_t_ns
        run_time = sim_time - (0.0 if first_t_ns is None else first_t_ns * 1e-9)
        no_hop = _report_end(session, controller, result, run_time, opts.warn)
    end = session.end
    if end.close_error is not None:
        result.fault = result.fault or (f"closing the {session.backend.name} backend "
                                        f"failed: {end.close_error}")
    if end.log_fault is not None:  # the summary still comes: the fault is the log's
        result.fault = result.fault or end.log_fault
    exit_code = 0
    if result.signal is not None:
        exit_code = STOP_SIGNALS[result.signal]
    elif result.fault is not None:
        exit_code = 1
    elif no_hop is not None:
        exit_code = NO_HOP_EXIT
    timing = {}
    if opts.keep_timings:
        timing = {f"lateness_{k}": v for k, v in _percentiles(result.lateness_ns).items()}
        timing |= {f"compute_{k}": v for k, v in _percentiles(result.compute_ns).items()}
    return RunSummary(
        driver=opts.driver, clock="lockstep" if opts.fast else "realtime",
        log_path=str(path) if opts.log else "", ticks=result.ticks,
        hops=max(result.hops - 1, 0), sim_time_s=run_time, overruns=result.overruns,
        tracking=tracking(result.hop_records, SCORED_FROM_HOP, STEP_TOLERANCE_S,
                          asked=demand.period_s, yardstick=Yardstick.nominal()),
        fault=result.fault, exit_code=exit_code, dropped_records=end.stats.dropped,
        warnings=result.warnings, timing_us=timing, loop=result, link=end.link,
        law=cfg.controller.hop.law, safe_state=end.safe_state, writer_cpu_s=end.stats.cpu_s,
        instrument=_judge_instrument(session, result, demand),
    )


def _judge_instrument(session: Session, result: LoopResult,
                      demand: DemandSchedule) -> InstrumentStats | None:
    """The touchdowns against a simulated plant's true contacts (None on other backends)."""
    contacts = session.after_tick.contacts if session.after_tick is not None else None
    if contacts is None:
        return None
    return instrument(result.hop_records, contacts.onsets, SCORED_FROM_HOP,
                      asked=demand.period_s)


def _live_note(opts: RunOptions) -> Callable[[Sink], None] | None:
    """Say the live view's address once the writer serves it."""
    if opts.live is None or opts.say is None:
        return None

    def note(writer) -> None:
        from hopper_rt.mcaplog.live import live_url

        opts.say(f"live view: {live_url(opts.live[0], writer.live_port)} (Foxglove: Open "
                 "connection, Foxglove WebSocket)")

    return note


def _report_end(session: Session, controller: HopperController, result: LoopResult,
                run_time_s: float, warn: Callable[[str], None] | None) -> str | None:
    """The run's warnings after its last tick, each in the summary and on the terminal
    (the no-hop one in the log too); the no-hop text, if the run made no hop."""
    def say(text: str, log: bool = False) -> None:
        result.warnings.append(text)
        if log:
            session.log("warning", text)
        if warn is not None:
            warn(text)

    clipped = sum(h.demand_clipped for h in result.hop_records)
    if clipped:  # the lookup's envelope held them back: the user should know
        lo, hi = controller.envelope
        say(f"{clipped} hop demand(s) clipped to the controller's envelope "
            f"{lo:.3f}-{hi:.3f} s")
    no_hop = _no_hop_text(result, run_time_s)
    if no_hop is not None:  # e.g. a plant that cannot lift the leg: not a result
        say(no_hop, log=True)
    for event in session.after_tick.schedule.pending:  # never silently
        say(f"--at {event.hop}:{event.key}={event.value} never applied: the run ended "
            f"after hop {max(result.hops - 1, 0)}")
    return no_hop


def _no_hop_text(result: LoopResult, run_time_s: float) -> str | None:
    """What to say of a run that ran :data:`NO_HOP_AFTER_S` or longer, neither faulted nor
    stopped, and made no hop (``result.hops`` counts touchdowns: one is no hop yet)."""
    if result.fault is not None or result.signal is not None or result.hops > 1:
        return None
    if run_time_s < NO_HOP_AFTER_S:
        return None
    return (f"the run made no hop in its {run_time_s:.1f} s: the leg never completed a "
            "touchdown-to-touchdown cycle (check the config's plant values); exit status "
            f"{NO_HOP_EXIT}")


def _check_envelope(spec: str, demand: DemandSchedule, envelope: tuple[float, float],
                    warn: Callable[[str], None] | None, source: str) -> None:
    """Refuse a schedule whose every period is outside the controller's envelope (each
    hop would be clipped: ``--demand 4.72`` ran a whole run at 0.57 s); say before the
    run, not in the middle of its table, when some are. ``source`` says where the
    envelope comes from."""
    lo, hi = envelope
    outside = sum(1 for v in demand.values if not lo <= v <= hi)
    if outside == len(demand.values):
        raise DemandError(f"--demand {spec}: every period is outside the controller's "
                          f"envelope {lo:.3f}-{hi:.3f} s ({source}); ask within it")
    if outside and warn is not None:
        warn(f"--demand {spec}: {outside} of its {len(demand.values)} periods are outside "
             f"the controller's envelope {lo:.3f}-{hi:.3f} s: those hops are clipped into "
             "it and scored against what was asked")


def _envelope_source(cfg: Config) -> str:
    """Where the controller's envelope comes from, for its messages."""
    m = cfg.controller.model
    if cfg.controller.hop.law == "model" and m.envelope == "model":
        return ("the model law's demand_min_s..demand_max_s, [controller.model]")
    return "what its lookup and V_c limits reach"


def _log_writer(cfg: Config, opts: RunOptions, path: Path, metadata: dict) -> LogWriter:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise LogError(f"{path.parent}: cannot make the log folder: "
                       f"{err.strerror or err}") from err
    return LogWriter(path, metadata, run_topics(backend_class(opts.driver).topics),
                     chunk_size=cfg.log.chunk_size_bytes,
                     flush_interval_s=cfg.log.flush_interval_s, print_hops=opts.print_hops,
                     wait_when_full=opts.fast, stall_s=cfg.log.writer_stall_s,
                     fault_on_drop=cfg.log.on_overflow == "fault", live=opts.live)
