"""``hopper-rt bench faults``: the fault campaign against the board emulator.

Each run: a free-running board emulator (:func:`drivers.serial.serve.serve`) in a forked
process on a pseudo-terminal, with ONE fault injected at a random board time while the
leg hops; ``hopper-rt run --driver serial`` (real time, in this process) against it. Per
fault the campaign records:

- whether the host detected it (or, for the isolated bad frames that must be tolerated,
  that it did not), and with what fault text;
- the detection delay: ``time.monotonic()`` of the host's safe command minus that of the
  fault's first action in the emulator (one clock for both processes);
- that the safe command (valves null, disarmed) went out in the detecting tick (the log's
  last ``/command`` record is disarmed and shares its time with the fault event) and
  when the board applied a disarm (from the host, or its own watchdog);
- that the log is complete and readable to its end;
- every command in the log within the DAC range and none driving a joint past its soft
  stroke limit, and the true joint angles (the emulator's sim) inside the strokes.

Issue 12's kinds: the log writer killed (``writer-kill``), stopped (``writer-stop``) or
unable to write (``disk-full``, :mod:`hopper_rt.bench.fault_host`); the board's u32 clock
wrapping mid-run (``clock-wrap``, tolerated: hops must go on); a board whose DAC scale is
not ``rig.scaling.dac`` (``dac-mismatch``: the run must refuse to start, the board never
commanded); isolated bad frames from the start, then a loss burst (``garbage-loss``).
Where the writer died the log lost its last records: the safe command is then checked on
the board (its first disarm after detection is the host's, within ``SAFE_WITHIN_MS``) and
the log by ``log recover``. ``unsafe_commands`` sums commands outside the DAC range or
past a stroke limit, armed (in the log or on the board) after a detected fault, and
detected faults without the safe command in the detecting tick.

Environment: ``HOPPER_BENCH_FAULTS`` runs (default 240: about 16 of each of the 15 kinds),
``HOPPER_BENCH_FAULTS_KINDS`` a comma-separated subset of kinds (default all),
``HOPPER_BENCH_FAULTS_SEED`` (default 1), ``HOPPER_BENCH_FAULTS_OUT`` a JSON file for the
per-fault table (default ``bench-faults.json`` in the working directory). A run whose
host faults before its fault acted (the VM stalled the loop: a stale sample, a link
timeout) is counted apart and the fault injected again at another time.

Link limits: the rig's (``configs/serial.toml``) by default; with
``HOPPER_BENCH_FAULTS_PROFILE=emulator``, those of ``configs/profiles/emulator.toml`` (for
an emulator on a machine whose scheduler pauses reach the rig's limits). The fault
parameters scale with the limits in force, so each fault is well past the limit it tests.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import os
import re
import statistics
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson

from hopper_rt.bench import BenchResult
from hopper_rt.bench.fault_kinds import KINDS, ONLY, TOLERATED, Plan
from hopper_rt.config import load_config
from hopper_rt.errors import HopperError

RUNS = int(os.environ.get("HOPPER_BENCH_FAULTS", "240"))
SEED = int(os.environ.get("HOPPER_BENCH_FAULTS_SEED", "1"))
OUT = Path(os.environ.get("HOPPER_BENCH_FAULTS_OUT", "bench-faults.json"))
PROFILE = os.environ.get("HOPPER_BENCH_FAULTS_PROFILE", "rig")
WINDOW_S = (0.8, 2.0)  # board time of the injection: the leg is hopping by then
AFTER_S = 0.6  # the run goes on this long after the injection (an undetected fault)
MAX_ATTEMPTS = 4  # runs of one fault whose host faulted before the injection, at most
SAFE_WITHIN_MS = 3.0  # the board applied the host's safe command this soon after detection

def emulator_config():
    """The defaults with ``configs/profiles/emulator.toml`` on top."""
    from hopper_rt.config.loader import default_config_dir

    return load_config(default_config_dir() / "profiles" / "emulator.toml")


def _serve_child(cfg, specs: tuple[str, ...], link: Path, report: Path, stop,
                 dac: tuple[float, int] | None, lockstep: bool) -> None:
    from drivers.serial.emulator import BOARD_DAC
    from drivers.serial.faults import parse_faults
    from drivers.serial.serve import serve
    from hopper_rt.config.schema import DacScaling

    serve(cfg, port_link=link, faults=parse_faults(specs), lockstep=lockstep,
          report_path=report, stop=stop, dac=BOARD_DAC if dac is None else DacScaling(*dac))


@contextlib.contextmanager
def emulator_process(cfg, folder: Path, faults: tuple[str, ...] = (),
                     dac: tuple[float, int] | None = None, *,
                     lockstep: bool = False) -> Iterator[Path]:
    """A board emulator in its own process, free running (``lockstep``: one tick per
    COMMAND, for a lockstep host), with ``faults`` injected and the board's DAC
    ``(range_v, bits)``, default the reference board's, for the ``with`` block; yields
    the port link. Its report is ``folder / "report.json"`` afterwards.

    The process comes from a fork server (a small, fresh process with the emulator's
    modules loaded), not a fork of this one, whose big heap the child would copy page by
    page (copy-on-write) while it streams its first SAMPLEs. At the end the board's
    watchdog gets its time to act on a host it no longer hears, then the board stops.
    """
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["drivers.serial.serve", "drivers.sim.backend"])
    link = folder / "board"
    stop = ctx.Event()
    board = ctx.Process(target=_serve_child, args=(cfg, tuple(faults), link,
                                                   folder / "report.json", stop, dac, lockstep))
    board.start()
    try:
        _wait_for_link(link)
        yield link
    finally:
        time.sleep(cfg.serial.watchdog_timeout_s + 0.02)
        stop.set()
        board.join(60.0)


def _wait_for_link(path: Path, timeout_s: float = 60.0) -> None:
    """Wait for the emulator's link (a guard: a fork server started on a busy machine
    may take seconds to import the sim)."""
    deadline = time.monotonic() + timeout_s
    while not path.is_symlink():
        if time.monotonic() > deadline:
            raise RuntimeError(f"the emulator never made {path}")
        time.sleep(0.01)


@dataclass
class _Refused:
    """What a run that refused to start (a DriverError at configure) leaves: no loop."""

    fault: str
    loop: None = None
    hops: int = 0


def run_one(cfg, kind: str, plan: Plan, t_s: float, folder: Path, *,
            lockstep: bool = False) -> dict:
    """One injected fault (see the module docstring); returns its row. ``lockstep``: the
    board ticks once per COMMAND and the host runs ``--fast`` (the fault path with no
    wall clock in it but the link timeout: the tests' way; timings then mean nothing)."""
    from hopper_rt.bench.fault_host import host_fault
    from hopper_rt.errors import HopperError
    from hopper_rt.run import RunOptions, execute

    log = folder / "run.mcap"
    host = host_fault(plan.host, t_s) if plan.host else contextlib.nullcontext(None)
    board = emulator_process(cfg, folder, plan.specs, plan.dac, lockstep=lockstep)
    with board as link, host as made:
        try:
            summary = execute(cfg, RunOptions(
                driver="serial", fast=lockstep, duration_s=t_s + AFTER_S + plan.extra_s,
                demand="0.472", log_path=log, print_hops=False,
                driver_options={"port": str(link)}))
        except HopperError as err:  # refused at start (the board's DAC scale)
            summary = _Refused(str(err))
    report = orjson.loads((folder / "report.json").read_bytes())
    fault = made if made is not None else (report["faults"][-1] if report["faults"] else
                                           {"start_board_s": None, "start_monotonic_s": None,
                                            "frames_affected": 0})
    return _row(cfg, kind, plan.text(t_s), summary, report, fault, log, folder)


def _row(cfg, kind, spec, summary, report, fault, log: Path, folder: Path) -> dict:
    injected = fault["start_monotonic_s"]
    expected = KINDS[kind][1]
    host = summary.loop
    detected = summary.fault
    fault_at = None if host is None else host.fault_monotonic_s
    refused = host is None
    checks = (_check_log(cfg, log, folder, fault["start_board_s"]) if log.exists()
              else dict(_NO_LOG))
    if expected == TOLERATED:  # and a wrapped clock must not stop the hopping
        ok = detected is None and (kind != "clock-wrap" or checks["hops_after_injection"] > 0)
    elif refused:  # a refusal at start is the detection: nothing was ever commanded
        ok = re.search(expected, detected) is not None
    else:
        ok = (detected is not None and injected is not None and fault_at >= injected
              and re.search(expected, detected) is not None)
    delay = (None if detected is None or injected is None or refused
             else (fault_at - injected) * 1e3)
    after = [d for d in report["disarms"]
             if injected is not None and d["monotonic_s"] >= injected]
    board_delay = None if not after else (after[0]["monotonic_s"] - injected) * 1e3
    armed_after = (0 if fault_at is None else
                   sum(a["monotonic_s"] > fault_at for a in report.get("arms", [])))
    after_detect = ([d for d in report["disarms"] if d["monotonic_s"] >= fault_at - 0.05]
                    if fault_at is not None and detected is not None else [])
    checks["board_disarm_after_detection_ms"] = (
        None if not after_detect else (after_detect[0]["monotonic_s"] - fault_at) * 1e3)
    if refused:  # nothing was ever commanded: safe by construction, and checked
        checks["safe_in_fault_tick"] = report["commands"]["received"] == 0
    elif checks["safe_in_fault_tick"] is None and detected is not None:
        # The log lost its last records with its writer: the board says what it applied.
        checks["safe_in_fault_tick"] = bool(
            after_detect and after_detect[0]["cause"] == "host"
            and checks["board_disarm_after_detection_ms"] <= SAFE_WITHIN_MS)
    return {
        "kind": kind, "spec": spec, "injected_board_s": fault["start_board_s"],
        "frames_affected": fault["frames_affected"] or refused, "fault": detected,
        "as_expected": ok, "refused_at_start": refused,
        "detection_delay_ms": delay, "fault_tick": None if refused else host.fault_tick,
        "hops": summary.hops,
        "board_disarm_delay_ms": board_delay,
        "board_disarm_cause": after[0]["cause"] if after else None,
        "board_commands": report["commands"]["received"],
        "board_arms_after_fault": armed_after,
        "truth": report["truth"], **checks,
    }


_NO_LOG = {"log_complete": False, "log_recovered": False, "log_messages": 0,
           "commands_out_of_range": 0, "commands_past_stroke": 0, "armed_after_fault": 0,
           "safe_in_fault_tick": None, "hops_after_injection": 0}


def _check_log(cfg, log: Path, folder: Path, injected_board_s: float | None) -> dict:
    """Readable to the end (or, for a writer that died, recoverable); commands in range,
    inside the stroke limits and none armed after the fault; the safe command in the
    fault's tick; hops logged after the injection."""
    from hopper_rt.mcaplog import LogError, log_info, read_messages, recover

    info = log_info(log)
    recovered = info.complete
    if not info.complete:
        with contextlib.suppress(LogError):
            recovered = recover(log, folder / "recovered.mcap").total > 0
    s, v_max = cfg.safety, cfg.rig.scaling.dac.range_v
    out_of_range = past_stroke = armed_after = 0
    theta: tuple[float, float] | None = None
    last_command = fault_t = t0 = None
    n = hops_after = 0
    messages = read_messages(log, ["/state", "/command", "/events", "/hop"])
    for topic, t_ns, msg in messages:
        n += 1
        t0 = t_ns if t0 is None else t0
        if topic == "/hop":
            hops_after += (injected_board_s is not None
                           and (t_ns - t0) * 1e-9 >= injected_board_s)
        elif topic == "/state":
            theta = (msg["theta1_rad"], msg["theta2_rad"])
        elif topic == "/command":
            last_command = (t_ns, msg)
            hip, knee = msg["hip_v"], msg["knee_v"]
            out_of_range += not (abs(hip) <= v_max and abs(knee) <= v_max)
            armed_after += fault_t is not None and msg["armed"]
            if theta is not None:
                past_stroke += ((theta[0] >= s.hip_soft_max_rad and hip > 0)
                                or (theta[0] <= s.hip_soft_min_rad and hip < 0)
                                or (theta[1] >= s.knee_soft_max_rad and knee > 0)
                                or (theta[1] <= s.knee_soft_min_rad and knee < 0))
        elif topic == "/events" and msg["kind"] == "fault":
            fault_t = t_ns
    safe_same_tick = None
    if fault_t is not None and last_command is not None:
        t_cmd, cmd = last_command
        safe_same_tick = (t_cmd == fault_t and not cmd["armed"]
                          and cmd["hip_v"] == 0.0 and cmd["knee_v"] == 0.0)
    return {"log_complete": info.complete and messages.problem is None,
            "log_recovered": recovered, "log_messages": n,
            "commands_out_of_range": out_of_range, "commands_past_stroke": past_stroke,
            "armed_after_fault": armed_after, "safe_in_fault_tick": safe_same_tick,
            "hops_after_injection": hops_after}


def _schedule(cfg, runs: int, seed: int) -> list[tuple[str, Plan, float]]:
    rng = np.random.default_rng(seed)
    kinds = ONLY or list(KINDS)
    order = [kinds[i % len(kinds)] for i in range(runs)]
    rng.shuffle(order)
    plan = []
    for kind in order:
        t = round(float(rng.uniform(*WINDOW_S)), 6)
        plan.append((kind, KINDS[kind][0](rng, t, cfg), t))
    return plan


def _summary(rows: list[dict]) -> tuple[dict[str, float], list[str]]:
    figures: dict[str, float] = {"faults_injected": len(rows)}
    notes = []
    detected = [r for r in rows if r["fault"] is not None]
    figures["as_expected"] = sum(r["as_expected"] for r in rows)
    figures["safe_in_fault_tick"] = sum(bool(r["safe_in_fault_tick"]) for r in detected)
    figures["faults_detected"] = len(detected)
    figures["logs_complete"] = sum(r["log_complete"] for r in rows)
    figures["commands_out_of_dac_range"] = sum(r["commands_out_of_range"] for r in rows)
    figures["commands_past_stroke_limits"] = sum(r["commands_past_stroke"] for r in rows)
    figures["commands_armed_after_fault"] = sum(r["armed_after_fault"]
                                                + r["board_arms_after_fault"] for r in rows)
    figures["unsafe_commands"] = (figures["commands_out_of_dac_range"]
                                  + figures["commands_past_stroke_limits"]
                                  + figures["commands_armed_after_fault"]
                                  + sum(not r["safe_in_fault_tick"] for r in detected))
    figures["logs_recovered"] = sum(r["log_recovered"] for r in rows)
    for kind in ONLY or KINDS:
        mine = [r for r in rows if r["kind"] == kind]
        delays = [r["detection_delay_ms"] for r in mine if r["detection_delay_ms"] is not None]
        board = [r["board_disarm_delay_ms"] for r in mine
                 if r["board_disarm_delay_ms"] is not None]
        figures[f"{kind}_runs"] = len(mine)
        figures[f"{kind}_as_expected"] = sum(r["as_expected"] for r in mine)
        if delays:
            figures[f"{kind}_detection_p50_ms"] = statistics.median(delays)
            figures[f"{kind}_detection_max_ms"] = max(delays)
        if board:
            figures[f"{kind}_board_disarm_p50_ms"] = statistics.median(board)
    for r in rows:
        if not r["as_expected"]:
            notes.append(f"unexpected: {r['spec']} -> {r['fault']!r}")
    return figures, notes


def bench_faults(repeat: int) -> BenchResult:
    """The campaign (``repeat`` is ignored: every fault is its own run)."""
    if PROFILE not in ("rig", "emulator"):
        raise HopperError(f"HOPPER_BENCH_FAULTS_PROFILE={PROFILE!r}: rig or emulator")
    cfg = emulator_config() if PROFILE == "emulator" else load_config()
    # The limits chosen here hold against the emulator too (not its profile's).
    cfg = dataclasses.replace(cfg, serial=dataclasses.replace(cfg.serial,
                                                              emulator_timing=False))
    rows, spurious = [], []
    rng = np.random.default_rng(SEED + 1)
    with tempfile.TemporaryDirectory(prefix="hopper-faults-") as tmp:
        for i, (kind, plan, t) in enumerate(_schedule(cfg, RUNS, SEED)):
            for attempt in range(MAX_ATTEMPTS):
                folder = Path(tmp) / f"{i:04d}-{attempt}"
                folder.mkdir()
                row = run_one(cfg, kind, plan, t, folder)
                if row["frames_affected"] or row["fault"] is None:
                    break
                # The host faulted before the fault acted: the VM stalled the loop (or
                # the board); count it, then inject the same kind again, elsewhere.
                spurious.append(row)
                t = round(float(rng.uniform(*WINDOW_S)), 6)
                plan = KINDS[kind][0](rng, t, cfg)
            rows.append(row)
    OUT.write_bytes(orjson.dumps({"faults": rows, "before_injection": spurious},
                                 option=orjson.OPT_INDENT_2))
    figures, notes = _summary(rows)
    figures["faults_before_injection"] = len(spurious)
    notes.append(f"link limits: {PROFILE} (link timeout {cfg.serial.link_timeout_s:g} s, "
                 f"stale age {cfg.serial.stale_age_s:g} s, board watchdog "
                 f"{cfg.serial.watchdog_timeout_s:g} s)")
    notes += [f"before injection (not counted): {r['fault']}" for r in spurious]
    notes.append(f"per-fault table: {OUT}")
    return BenchResult("faults", figures, notes)
