"""``hopper-rt plot``: a run's hops as the paper's Figs. 13-14, and a window of ticks."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only

import matplotlib.pyplot as plt

from hopper_rt.atomic import atomic_output
from hopper_rt.errors import HopperError
from hopper_rt.mcaplog import log_info, read_messages

#: When the asked window starts past the log's end (a short run), its last this-many s.
FALLBACK_WINDOW_S = 2.0
#: The per-tick topics plot draws only within its window.
TICK_TOPICS = ("/state", "/command")


def load_run(path: Path, window_s: tuple[float, float] | None) -> dict:
    """The ``/hop`` records, ``/state``/``/command`` within ``window_s`` (seconds from the
    log's first message; a window past the log's end becomes its last
    ``FALLBACK_WINDOW_S``, and ``window_s`` in the result says which), and the ground
    changes (``/events`` ``scenario``: hop, text). Of ``/state`` only the chunks that
    overlap the window are read."""
    info = log_info(path, verify=False, faults=False)
    t0 = info.start_ns or 0
    end_s = (info.end_ns - t0) * 1e-9 if info.end_ns is not None else 0.0
    if window_s is not None and window_s[0] > end_s:
        window_s = (max(0.0, end_s - FALLBACK_WINDOW_S), end_s)
    window_ns = None if window_s is None else (t0 + round(window_s[0] * 1e9),
                                               t0 + round(window_s[1] * 1e9))
    hops, ticks, grounds = [], [], []
    msgs = read_messages(path, ["/hop", "/state", "/command", "/events"],
                         window_ns=window_ns, window_topics=TICK_TOPICS)
    for topic, t_ns, msg in msgs:
        if topic == "/hop":
            hops.append(msg)
        elif topic == "/events":
            if msg["kind"] == "scenario":
                grounds.append(msg["text"])
        elif window_s is not None:
            ticks.append((topic, (t_ns - t0) * 1e-9, msg))
    return {"hops": hops, "ticks": ticks, "complete": msgs.complete, "window_s": window_s,
            "end_s": end_s, "scenario": grounds}


def plot_run(path: Path, out: Path, window_s: tuple[float, float]) -> tuple[int, str | None]:
    """Draw the run at ``path`` to ``out`` (PNG); returns the number of hops drawn and a
    note when the window was moved (a run shorter than the window's start)."""
    data = load_run(path, window_s)
    if not data["hops"] and not data["ticks"]:
        state = "complete" if data["complete"] else "damaged or cut short"
        raise HopperError(f"{path}: nothing to draw: no hop and no sample in it (the log is "
                          f"{state}; `hopper-rt log info` says what it holds)")
    note = None
    if data["window_s"] != window_s:
        lo, hi = data["window_s"]
        note = (f"the window {window_s[0]:g}:{window_s[1]:g} s is past the log's end "
                f"({data['end_s']:.2f} s): showing {lo:.2f}:{hi:.2f} s")
    hops = [h for h in data["hops"] if h["period_s"] == h["period_s"]]
    fig, (ax_t, ax_v, ax_w) = plt.subplots(
        3, 1, figsize=(8.0, 8.5), gridspec_kw={"height_ratios": [2, 1, 2]})
    ax_v.sharex(ax_t)  # hop k is the same x in both panels
    n = [h["hop"] - 1 for h in hops]  # each record scores the hop before it
    ax_t.step(n, [h["demand_s"] for h in hops], where="mid", color="k", lw=1.2,
              label="demanded")
    ax_t.plot(n, [h["period_s"] for h in hops], "rx", label="achieved")
    sat = [h for h, prev in zip(hops[1:], hops, strict=False) if prev["saturated"]]
    ax_t.plot([h["hop"] - 1 for h in sat], [h["period_s"] for h in sat], "o", mfc="none",
              color="tab:orange", ms=9, label="V_c saturated")
    ax_t.set_xlabel("hop")
    ax_t.set_ylabel("hop period (s)")
    ax_t.set_title(f"{path.name}: demanded and achieved hop periods", fontsize=9)
    ax_v.step([h["hop"] for h in hops], [h["v_c"] for h in hops], where="post")
    ax_v.plot([h["hop"] for h in hops if h["saturated"]],
              [h["v_c"] for h in hops if h["saturated"]], "o", color="tab:orange")
    ax_v.set_xlabel("hop")
    ax_v.set_ylabel("V_c (V)")
    for text in data["scenario"]:  # "hop 12: ground = soft": from that hop on
        hop = int(text.split(":")[0].split()[1])
        for ax in (ax_t, ax_v):
            ax.axvline(hop - 0.5, color="tab:green", lw=0.8, ls="--")
        ax_t.annotate(text.split(": ", 1)[1], (hop - 0.5, 1.0), xycoords=("data", "axes fraction"),
                      fontsize=7, color="tab:green", va="top", rotation=90)
    ax_t.legend(fontsize=8)
    ax_t.grid(alpha=0.3)
    ax_v.grid(alpha=0.3)
    _window(ax_w, data["ticks"], data["window_s"])
    fig.tight_layout()
    with atomic_output(out) as fh:  # never through a planted symlink
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return len(hops), note


def _window(ax, ticks: list, window_s: tuple[float, float]) -> None:
    cmd = [(t, m) for topic, t, m in ticks if topic == "/command"]
    state = [(t, m) for topic, t, m in ticks if topic == "/state"]
    ax.plot([t for t, _ in cmd], [m["hip_v"] for _, m in cmd], label="hip valve (V)")
    ax.plot([t for t, _ in cmd], [m["knee_v"] for _, m in cmd], label="knee valve (V)")
    ax.fill_between([t for t, _ in state], -10, 10,
                    where=[m["phase"] == 1 for _, m in state], color="grey", alpha=0.2,
                    step="mid", label="stance")
    ax.set_xlim(*window_s)
    ax.set_ylim(-10.5, 10.5)
    ax.set_xlabel("time from start of log (s)")
    ax.set_ylabel("valve command (V)")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
