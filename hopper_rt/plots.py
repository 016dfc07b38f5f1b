"""``hopper-rt plot``: a run's hops as the paper's Figs. 13-14, and a window of ticks."""

from __future__ import annotations

import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only

import matplotlib.pyplot as plt

from hopper_rt.atomic import atomic_output
from hopper_rt.errors import HopperError
from hopper_rt.mcaplog import log_info, read_messages
from hopper_rt.mcaplog.decode import record_from_json
from hopper_rt.records import CommandRecord, EventRecord, HopRecord, StateRecord

#: When the asked window starts past the log's end (a short run), its last this-many s.
FALLBACK_WINDOW_S = 2.0
#: The per-tick topics plot draws only within its window.
TICK_TOPICS = ("/state", "/command")
TICK_RECORDS = {"/state": StateRecord, "/command": CommandRecord}
#: A scenario event the plot marks: ``hop 12: ground = soft``.
_SCENARIO = re.compile(r"hop (\d{1,9}): ")


def load_run(path: Path, window_s: tuple[float, float] | None) -> dict:
    """The ``/hop`` records, ``/state``/``/command`` within ``window_s`` (seconds from the
    log's first sample; a window past the log's end becomes its last
    ``FALLBACK_WINDOW_S``, one running past it ends there, and ``window_s`` in the result
    says which), and the ground changes (``/events`` ``scenario``: hop, text). Of
    ``/state`` only the chunks that overlap the window are read. A message that is not
    the record of its topic is a :class:`LogError` naming it."""
    info = log_info(path, verify=False, faults=False)
    # Time counts from the first sample: start-up events are stamped 0, and a real
    # board's clock (or an emulated one past its wrap) starts anywhere.
    first, last = info.samples_ns or (info.start_ns or 0, info.end_ns or 0)
    t0 = first
    end_s = (last - t0) * 1e-9
    if window_s is not None:
        window_s = _within(window_s, end_s)
    window_ns = None if window_s is None else (t0 + round(window_s[0] * 1e9),
                                               t0 + round(window_s[1] * 1e9))
    hops, ticks, grounds = [], [], []
    msgs = read_messages(path, ["/hop", "/state", "/command", "/events"],
                         window_ns=window_ns, window_topics=TICK_TOPICS)
    for topic, t_ns, msg in msgs:
        if topic == "/hop":
            hops.append(record_from_json(HopRecord, msg, f"{path}: /hop message {len(hops)}"))
        elif topic == "/events":
            event = record_from_json(EventRecord, msg, f"{path}: /events message at "
                                                       f"{t_ns * 1e-9:.3f} s")
            if event.kind == "scenario" and _SCENARIO.match(event.text):
                grounds.append(event.text)
        elif window_s is not None:
            record = TICK_RECORDS[topic]
            ticks.append((topic, (t_ns - t0) * 1e-9, record_from_json(
                record, msg, f"{path}: {topic} message at {t_ns * 1e-9:.3f} s")))
    return {"hops": hops, "ticks": ticks, "complete": msgs.complete, "window_s": window_s,
            "end_s": end_s, "scenario": grounds}


def _within(window_s: tuple[float, float], end_s: float) -> tuple[float, float]:
    """``window_s`` moved back into a log that ends at ``end_s``."""
    lo, hi = window_s
    if lo >= end_s:
        return max(0.0, end_s - FALLBACK_WINDOW_S), end_s
    return lo, min(hi, end_s)


def plot_run(path: Path, out: Path, window_s: tuple[float, float]) -> tuple[int, str | None]:
    """Draw the run at ``path`` to ``out`` (PNG); returns the number of hops drawn and a
    note when the window was moved (a run shorter than the window's start) or there was
    no hop to draw."""
    data = load_run(path, window_s)
    if not data["hops"] and not data["ticks"]:
        state = "complete" if data["complete"] else "damaged or cut short"
        raise HopperError(f"{path}: nothing to draw: no hop and no sample in it (the log is "
                          f"{state}; `hopper-rt log info` says what it holds)")
    notes = []
    if data["window_s"][0] != window_s[0]:  # (an end past the log's is only cut short)
        lo, hi = data["window_s"]
        notes.append(f"the window {window_s[0]:g}:{window_s[1]:g} s is past the log's end "
                     f"({data['end_s']:.2f} s): showing {lo:.2f}:{hi:.2f} s")
    scored = [h for h in data["hops"] if math.isfinite(h.period_s)]
    if not scored:
        notes.append("no hop completed in this log: the hop panels are empty")
    fig, (ax_t, ax_v, ax_w) = plt.subplots(
        3, 1, figsize=(8.0, 8.5), gridspec_kw={"height_ratios": [2, 1, 2]})
    ax_v.sharex(ax_t)  # hop k is the same x in both panels
    _periods(ax_t, data["hops"])
    ax_t.set_title(f"{path.name}: demanded and achieved hop periods", fontsize=9)
    _stance_commands(ax_v, data["hops"])
    for text in data["scenario"]:  # "hop 12: ground = soft": from that hop on
        hop = int(_SCENARIO.match(text)[1])
        for ax in (ax_t, ax_v):
            ax.axvline(hop - 0.5, color="tab:green", lw=0.8, ls="--")
        ax_t.annotate(text.split(": ", 1)[1][:40], (hop - 0.5, 1.0),
                      xycoords=("data", "axes fraction"), fontsize=7, color="tab:green",
                      va="top", rotation=90)
    if not scored:
        for ax in (ax_t, ax_v):
            ax.set_xlim(-0.5, 0.5 + max((h.hop for h in data["hops"]), default=0))
            ax.text(0.5, 0.5, "no hop completed", transform=ax.transAxes, ha="center",
                    va="center", color="grey")
    _window(ax_w, data["ticks"], data["window_s"])
    fig.tight_layout()
    with atomic_output(out) as fh:  # never through a planted symlink
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return len(scored), "; ".join(notes) or None


def _periods(ax, hops: list[HopRecord]) -> None:
    """Demanded and achieved period per hop; a hop whose stance command was saturated
    circled (record ``k`` scores hop ``k - 1``, whose command record ``k - 1`` holds)."""
    saturated = {h.hop for h in hops if h.saturated}
    hops = [h for h in hops if math.isfinite(h.period_s)]
    n = [h.hop - 1 for h in hops]
    ax.step(n, [h.demand_s for h in hops], where="mid", color="k", lw=1.2, label="demanded")
    ax.plot(n, [h.period_s for h in hops], "rx", label="achieved")
    sat = [h for h in hops if h.hop - 1 in saturated]
    ax.plot([h.hop - 1 for h in sat], [h.period_s for h in sat], "o", mfc="none",
            color="tab:orange", ms=9, label="V_c saturated")
    ax.set_xlabel("hop")
    ax.set_ylabel("hop period (s)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def _stance_commands(ax, hops: list[HopRecord]) -> None:
    """Each hop's stance command from its own touchdown (hop 0's too: its record has no
    period yet)."""
    ax.step([h.hop for h in hops], [h.v_c for h in hops], where="post", label="V_c")
    sat = [h for h in hops if h.saturated]
    ax.plot([h.hop for h in sat], [h.v_c for h in sat], "o", color="tab:orange",
            label="saturated")
    ax.set_xlabel("hop")
    ax.set_ylabel("stance command V_c (V)")
    if hops:
        ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)


def _window(ax, ticks: list, window_s: tuple[float, float]) -> None:
    cmd = [(t, m) for topic, t, m in ticks if topic == "/command"]
    state = [(t, m) for topic, t, m in ticks if topic == "/state"]
    ax.plot([t for t, _ in cmd], [m.hip_v for _, m in cmd], label="hip valve (V)")
    ax.plot([t for t, _ in cmd], [m.knee_v for _, m in cmd], label="knee valve (V)")
    ax.fill_between([t for t, _ in state], -10, 10,
                    where=[m.phase == 1 for _, m in state], color="grey", alpha=0.2,
                    step="mid", label="stance")
    ax.set_xlim(*window_s)
    ax.set_ylim(-10.5, 10.5)
    ax.set_xlabel("time from the first sample (s)")
    ax.set_ylabel("valve command (V)")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
