"""Plots of the Section 3 studies (Figs. 3-7) from their JSON data, drawn with matplotlib."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display is needed or wanted

import matplotlib.pyplot as plt

from hopper_rt.atomic import atomic_output

_TITLES = {
    3: "Fig. 3: next apex height against previous, Eq. 6 vs model (a)",
    4: "Fig. 4: fixed analytic gains, model (a)",
    5: "Fig. 5: adaptive gains from a poor start, model (a)",
    6: "Fig. 6: constant demand, model (b), soft ground for a while",
    7: "Fig. 7: random demand, model (b), soft ground for a while",
}


def plot_return_map(data: dict, path: Path) -> None:
    """Fig. 3: analytic (lines) and simulated (markers) return maps per actuator speed."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    x = data["previous_height"]
    for i, curve in enumerate(data["curves"]):
        colour = f"C{i}"
        ax.plot(x, curve["analytic"], "-", color=colour, label=f"q = {curve['q']:g} m/s")
        ax.plot(x, curve["simulated"], "x", color=colour, ms=4)
    # The colour says the speed; the style, which is which (one entry each, not per q).
    ax.plot([], [], "-", color="grey", label="line: Eq. 6 (analytic)")
    ax.plot([], [], "x", color="grey", label="crosses: model (a) (simulated)")
    ax.plot(x, x, ":", color="grey", lw=0.8, label="no change")
    ax.set_xlabel("previous apex height h_n (m)")
    ax.set_ylabel("next apex height h_n+1 (m)")
    ax.set_title(_TITLES[3], fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    _save(fig, path)


def plot_tracking(data: dict, path: Path) -> None:
    """Figs. 4-7: demanded (dashes) and achieved (crosses) apex heights, gains below."""
    hops = data["hops"]
    n = [h["n"] for h in hops]
    fig, (ax, ax_k) = plt.subplots(2, 1, figsize=(8.2, 5.6), sharex=True,
                                   gridspec_kw={"height_ratios": [2, 1]})
    demanded = [(h["n"], h["demand"]) for h in hops if h["demand"] is not None]
    # A dash per hop, and the legend shows a dash too (hlines' legend entry is a line).
    ax.plot([k for k, _ in demanded], [d for _, d in demanded], ls="none", marker="_",
            ms=12, mew=1.5, color="k", label="demand")
    ax.plot(n, [h["height"] for h in hops], "rx", label="achieved")
    _shade_soft(ax, hops)
    _shade_soft(ax_k, hops)
    ax.set_ylabel("apex height (m)")
    ax.set_title(_TITLES[data["figure"]], fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # off the data
    ax.grid(alpha=0.3)
    ax_k.step(n, [h["k1"] for h in hops], where="post", label="K1 (K_a)")
    ax_k.step(n, [h["k2"] for h in hops], where="post", label="K2 (K_b)")
    ax_k.set_xlabel("hop n")
    ax_k.set_ylabel("gain (m^0.5/s)")
    ax_k.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax_k.grid(alpha=0.3)
    _save(fig, path)


def _shade_soft(ax, hops: list[dict]) -> None:
    """Shade the hops whose height came from a stance on soft ground."""
    soft = [h["n"] + 1 for h in hops if h["ground"] == "soft" and h["q"] is not None]
    if soft:
        ax.axvspan(min(soft) - 0.5, max(soft) + 0.5, color="tab:blue", alpha=0.1,
                   label="soft ground")


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    with atomic_output(path) as fh:  # never through a planted symlink
        fig.savefig(fh, format="png", dpi=120)
    plt.close(fig)


def plot_figure(data: dict, path: Path) -> None:
    """Draw one study's JSON ``data`` to ``path`` (PNG)."""
    if data["figure"] == 3:
        plot_return_map(data, path)
    else:
        plot_tracking(data, path)
