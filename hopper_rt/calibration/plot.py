"""Figures of a calibration, after the paper's Figs. 12 and 16.

Drawn from what :func:`hopper_rt.calibration.file.read_calibration` returns (the lookup and
the metadata with its points), so a file can be plotted again at any time:

- left, Fig. 12: the measured steady points, ``V_c`` against the steady period, with the
  period spread as error bars (unsettled points hollow, settled points left out of the
  fit grey), the fitted lookup over its valid
  range, Eq. 20 for comparison and the demanded range shaded; below it the period
  residuals ``T_i - f_ss^{-1}(V_i)`` in ms against the ±5 ms budget;
- right, Fig. 16: the ``V_c`` offset that held the reference period at each treadmill
  speed and the fitted line.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only

import matplotlib.pyplot as plt
import numpy as np

from hopper_rt.atomic import atomic_output

#: Eq. 20, the paper's hard-ground lookup, for comparison.
EQ20 = (437.12, -517.4, 210.08, -26.36)
EQ20_RANGE_S = (0.38, 0.57)


def plot_calibration(lookup: dict, metadata: dict, out: Path | str,
                     residual_limit_ms: float = 5.0) -> Path:
    """Draw the calibration to ``out`` (PNG); returns the path."""
    fig = plt.figure(figsize=(11.0, 6.5))
    grid = fig.add_gridspec(2, 2, height_ratios=[3, 1], width_ratios=[3, 2])
    ax = fig.add_subplot(grid[0, 0])
    ax_r = fig.add_subplot(grid[1, 0], sharex=ax)
    ax_o = fig.add_subplot(grid[:, 1])
    _lookup(ax, ax_r, lookup, metadata, residual_limit_ms)
    _offsets(ax_o, lookup, metadata)
    fig.suptitle(f"hopper-rt calibration: driver {metadata.get('driver', '?')}, ground "
                 f"{metadata.get('ground', '?')}, {metadata.get('date', '')}", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    with atomic_output(out) as fh:  # never through a planted symlink
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return out


def _lookup(ax, ax_r, lookup: dict, meta: dict, limit_ms: float) -> None:
    pts = meta.get("steady", [])
    finite = [p for p in pts if math.isfinite(p.get("period_s", math.nan))]
    good = [p for p in finite if p.get("settled") and p.get("fitted", True)]
    spare = [p for p in finite if p.get("settled") and not p.get("fitted", True)]
    bad = [p for p in finite if not p.get("settled")]
    lo, hi = meta.get("demanded_period_min_s"), meta.get("demanded_period_max_s")
    if lo is not None and hi is not None:
        ax.axvspan(lo, hi, color="grey", alpha=0.12, label="demanded range")
    if good:
        ax.errorbar([p["period_s"] for p in good], [p["v_c_v"] for p in good],
                    xerr=[p.get("spread_s", 0.0) for p in good], fmt="rx", ms=8, capsize=3,
                    label="measured, fitted")
    if spare:
        ax.errorbar([p["period_s"] for p in spare], [p["v_c_v"] for p in spare],
                    xerr=[p.get("spread_s", 0.0) for p in spare], fmt="x", color="0.5",
                    ms=8, capsize=3, label="measured, not fitted")
    if bad:
        ax.plot([p["period_s"] for p in bad], [p["v_c_v"] for p in bad], "o", mfc="none",
                color="tab:orange", ms=8, label="not settled (not fitted)")
    t = np.linspace(lookup["period_min_s"], lookup["period_max_s"], 300)
    ax.plot(t, np.polyval(lookup["coefficients"], t), "b-", lw=1.5,
            label="fitted f_ss(T) (valid range)")
    t20 = np.linspace(*EQ20_RANGE_S, 300)
    ax.plot(t20, np.polyval(EQ20, t20), "k--", lw=1, label="Eq. 20 (paper, hard ground)")
    ax.set_ylabel("V_c (V)")
    ax.set_title("steady-state lookup (Fig. 12)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    plt.setp(ax.get_xticklabels(), visible=False)
    res = [(p["period_s"], p["period_residual_ms"]) for p in good if "period_residual_ms" in p]
    if res:
        x, y = zip(*res, strict=True)
        ax_r.plot(x, y, "rx")
        ax_r.vlines(x, 0, y, color="r", lw=0.8)
    ax_r.axhline(0.0, color="k", lw=0.8)
    for s in (-limit_ms, limit_ms):
        ax_r.axhline(s, color="grey", ls=":", lw=1)
    worst = meta.get("max_period_residual_ms")
    title = "period residual T - f_ss^-1(V_c)"
    if worst is not None:
        title += f": max {worst:.2f} ms"
    ax_r.set_title(title, fontsize=8)
    ax_r.set_xlabel("steady hop period T (s)")
    ax_r.set_ylabel("period residual (ms)")
    ax_r.grid(alpha=0.3)


def _offsets(ax, lookup: dict, meta: dict) -> None:
    rows = meta.get("speed", [])
    ref = meta.get("reference_period_s", 0.472)
    ax.set_title(f"speed offset holding {ref:.3f} s (Fig. 16)", fontsize=9)
    ax.set_xlabel("treadmill speed (m/s)")
    ax.set_ylabel("V_c offset (V)")
    ax.grid(alpha=0.3)
    got = [r for r in rows if "offset_v" in r]
    if not got:
        ax.text(0.5, 0.5, "no speed offset measured", ha="center", va="center",
                transform=ax.transAxes)
        return
    ax.errorbar([r["speed_m_s"] for r in got], [r["offset_v"] for r in got],
                yerr=[r.get("v_c_spread_v", 0.0) for r in got], fmt="bo", capsize=3,
                label="measured")
    v = np.linspace(0.0, max(r["speed_m_s"] for r in got) * 1.05 or 1.0, 50)
    a, b = lookup["speed_offset_v"], lookup["speed_offset_v_per_m_s"]
    ax.plot(v, a + b * v, "k-", lw=1.2,
            label=f"{_rounded(a, 3):+.3f} V {_rounded(b, 3):+.3f} V s/m × v")
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.legend(fontsize=8)
    sweep = meta.get("foot_sweep_s", 0.0)
    note = (f"foot sweep {sweep * 1e3:.0f} ms before touchdown" if sweep
            else "no foot sweep: the foot is dragged by the belt")
    ax.text(0.02, 0.02, note, fontsize=7, transform=ax.transAxes, color="0.4")


def _rounded(x: float, digits: int) -> float:
    """``x`` to ``digits`` decimals, a negative zero made zero (no "-0.000 V")."""
    return round(x, digits) + 0.0
