"""``hopper-rt bench serial``: 60 hops over the serial link against ``--driver sim``.

The same seed and demands (``run.seed``, ``run.demand``), both in real time: first
``run --driver sim``, then ``run --driver serial`` against a free-running board emulator
(forked, on a pseudo-terminal) with the rig's link limits (``configs/serial.toml``; with
``HOPPER_BENCH_SERIAL_PROFILE=emulator``, ``configs/profiles/emulator.toml``). Reports both
RMS period errors and their ratio, the link's counters and the COMMAND round trip
p50/p99 (sent -> first SAMPLE echoing it: the board applies a COMMAND at its next tick,
so up to one period of the round trip is the board's sampling, not the link).

``HOPPER_BENCH_SERIAL_HOPS`` sets the hops (default 60); ``--repeat`` the pairs of runs
(each pair about 70 s). A serial run cut short by a fault (a scheduler pause that stops
host and emulated board together, seen as a stale sample or a link timeout) is counted,
named in the notes, and run again.
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import tempfile
from pathlib import Path

from hopper_rt.bench import BenchResult
from hopper_rt.bench.faults import emulator_config, emulator_process

HOPS = int(os.environ.get("HOPPER_BENCH_SERIAL_HOPS", "60"))
PROFILE = os.environ.get("HOPPER_BENCH_SERIAL_PROFILE", "rig")
ATTEMPTS = 4  # serial runs of one pair, at most, until one is not cut short by a fault


def _serial_run(cfg, folder: Path):
    from hopper_rt.run import RunOptions, execute

    with emulator_process(cfg, folder) as link:
        return execute(cfg, RunOptions(driver="serial", hops=HOPS, log_path=folder / "s.mcap",
                                       print_hops=False, driver_options={"port": str(link)}))


def _median_error_ms(summary) -> float:
    errors = [abs(h.error_s) for h in summary.loop.hop_records[6:]
              if math.isfinite(h.error_s)]
    return statistics.median(errors) * 1e3 if errors else math.nan


def bench_serial(repeat: int) -> BenchResult:
    """``repeat`` pairs of runs (sim, then serial); every pair is reported, and the
    medians over the pairs: one scheduler pause of the VM can wreck one hop of a run, so
    a single pair says little."""
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    cfg = emulator_config() if PROFILE == "emulator" else load_config()
    # The limits chosen here hold against the emulator too (not its profile's).
    cfg = dataclasses.replace(cfg, serial=dataclasses.replace(cfg.serial,
                                                              emulator_timing=False))
    figures: dict[str, float] = {"hops": HOPS, "pairs": repeat}
    notes, pairs, faults = [], [], []
    with tempfile.TemporaryDirectory(prefix="hopper-serial-") as tmp:
        for k in range(repeat):
            folder = Path(tmp) / str(k)
            folder.mkdir()
            sim = execute(cfg, RunOptions(driver="sim", hops=HOPS,
                                          log_path=folder / "sim.mcap", print_hops=False))
            for attempt in range(ATTEMPTS):
                serial = _serial_run(cfg, folder)
                if serial.fault is None:
                    break
                # A scheduler pause of the VM stopped host and emulated board together
                # (a stale sample): the fault path worked; say so and run it again.
                faults.append(f"pair {k}, attempt {attempt}: {serial.fault} after "
                              f"{serial.hops} hops")
            pairs.append((sim, serial))
            link = serial.link
            notes.append(
                f"pair {k}: RMS period error sim {sim.tracking.rms_error_s * 1e3:.1f} ms, "
                f"serial {serial.tracking.rms_error_s * 1e3:.1f} ms (median |error| "
                f"{_median_error_ms(sim):.1f} / {_median_error_ms(serial):.1f} ms, max "
                f"{sim.tracking.max_error_s * 1e3:.0f} / "
                f"{serial.tracking.max_error_s * 1e3:.0f} ms); faults {sim.fault!r} / "
                f"{serial.fault!r}; link {link['samples']} samples, {link['dropped']} bad "
                f"frames ({link['bad_crc']} CRC), {link['lost']} lost in {link['seq_gaps']} "
                f"gaps, {link['stale']} superseded, round trip p50 "
                f"{_us(link['rtt_p50_us'])}, p99 {_us(link['rtt_p99_us'])}, max "
                f"{_us(link['rtt_max_us'])}")
    # Medians over the pairs whose serial run went the distance.
    done = [p for p in pairs if p[1].fault is None] or pairs
    figures["pairs_completed"] = sum(p[1].fault is None for p in pairs)
    ratios = [b.tracking.rms_error_s / a.tracking.rms_error_s for a, b in done]
    sims, serials = [p[0] for p in done], [p[1] for p in done]
    figures["sim_rms_period_error_ms_median"] = _med(s.tracking.rms_error_s * 1e3 for s in sims)
    figures["serial_rms_period_error_ms_median"] = _med(
        s.tracking.rms_error_s * 1e3 for s in serials)
    figures["serial_over_sim_rms_ratio_median"] = statistics.median(ratios)
    figures["sim_median_abs_error_ms"] = _med(_median_error_ms(s) for s in sims)
    figures["serial_median_abs_error_ms"] = _med(_median_error_ms(s) for s in serials)
    for key in ("samples", "dropped", "bad_crc", "lost", "seq_gaps", "stale", "cmd_stale",
                "link_resets"):
        figures[f"link_{key}_total"] = sum(s.link[key] for s in serials)
    figures["rtt_p50_us_median"] = _med(s.link["rtt_p50_us"] for s in serials)
    figures["rtt_p99_us_median"] = _med(s.link["rtt_p99_us"] for s in serials)
    figures["rtt_max_us_max"] = max((s.link["rtt_max_us"] or math.nan for s in serials),
                                    default=math.nan)
    figures["serial_runs_faulted"] = len(faults)
    notes += [f"faulted (run again): {f}" for f in faults]
    notes.append(f"low latency: {serials[0].link['low_latency']}; link limits: {PROFILE}")
    return BenchResult("serial", figures, notes)


def _med(values) -> float:
    """Median of the values that exist (None or NaN: a run without round trips)."""
    kept = [v for v in values if v is not None and v == v]
    return statistics.median(kept) if kept else math.nan


def _us(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.0f} us"
