"""``hopper-rt plot``: a run's hops as the paper's Figs. 13-14, and a window of ticks."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only

import matplotlib.pyplot as plt

from hopper_rt.mcaplog import read_messages


def load_run(path: Path, window_s: tuple[float, float] | None) -> dict:
    """The ``/hop`` records, and ``/state``/``/command`` within ``window_s`` (seconds from
    the first message)."""
    hops, ticks, t0 = [], [], None
    msgs = read_messages(path, ["/hop", "/state", "/command"])
    for topic, t_ns, msg in msgs:
        t0 = t_ns if t0 is None else t0
        t = (t_ns - t0) * 1e-9
        if topic == "/hop":
            hops.append(msg)
        elif window_s is not None and window_s[0] <= t <= window_s[1]:
            ticks.append((topic, t, msg))
    return {"hops": hops, "ticks": ticks, "complete": msgs.complete}


def plot_run(path: Path, out: Path, window_s: tuple[float, float]) -> int:
    """Draw the run at ``path`` to ``out`` (PNG); returns the number of hops drawn."""
    data = load_run(path, window_s)
    hops = [h for h in data["hops"] if h["period_s"] == h["period_s"]]
    fig, (ax_t, ax_v, ax_w) = plt.subplots(
        3, 1, figsize=(8.0, 8.5), gridspec_kw={"height_ratios": [2, 1, 2]})
    n = [h["hop"] - 1 for h in hops]  # each record scores the hop before it
    ax_t.step(n, [h["demand_s"] for h in hops], where="mid", color="k", lw=1.2,
              label="demanded")
    ax_t.plot(n, [h["period_s"] for h in hops], "rx", label="achieved")
    sat = [h for h, prev in zip(hops[1:], hops, strict=False) if prev["saturated"]]
    ax_t.plot([h["hop"] - 1 for h in sat], [h["period_s"] for h in sat], "o", mfc="none",
              color="tab:orange", ms=9, label="V_c saturated")
    ax_t.set_ylabel("hop period (s)")
    ax_t.set_title(f"{path.name}: demanded and achieved hop periods", fontsize=9)
    ax_t.legend(fontsize=8)
    ax_t.grid(alpha=0.3)
    ax_v.step([h["hop"] for h in hops], [h["v_c"] for h in hops], where="post")
    ax_v.plot([h["hop"] for h in hops if h["saturated"]],
              [h["v_c"] for h in hops if h["saturated"]], "o", color="tab:orange")
    ax_v.set_xlabel("hop")
    ax_v.set_ylabel("V_c (V)")
    ax_v.grid(alpha=0.3)
    _window(ax_w, data["ticks"], window_s)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return len(hops)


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
