"""The sweep's plot: the chosen figure against the swept keys.

The x axis is the first swept key whose values are all numbers (a gain, a stiffness);
every other swept key and the scenario make the series (``law = paper``). Each point is
the mean over the seeds, its bar the seeds' range, and each seed a faint dot. With no
numeric key the combinations are categories on the x axis; with no swept key, the seeds.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

from hopper_rt.atomic import atomic_output
from hopper_rt.sweep.spec import SweepSpec


def _numeric(values) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _axes(spec: SweepSpec, rows: list[dict]) -> tuple[str | None, list[str]]:
    """The x key (None: categories) and the keys that make the series."""
    keys = list(spec.swept_keys)
    x = next((k for k in keys if _numeric([r.get(k) for r in rows])), None)
    series = [k for k in keys if k != x]
    if len(spec.scenarios) > 1:
        series.insert(0, "scenario")
    return x, series


#: The period-error figures, in words (a plot shows them in ms).
FIGURE_WORDS = {
    "rms_period_error_s": "RMS period error, all hops",
    "max_period_error_s": "largest period error, all hops",
    "rms_period_error_unsaturated_s": "RMS period error, hops not saturated",
    "max_period_error_unsaturated_s": "largest period error, hops not saturated",
    "rms_period_error_unconstrained_s": "RMS period error, hops neither saturated nor "
                                        "prepared",
    "rms_period_error_true_contacts_s": "RMS period error, all hops, on the sim's true "
                                        "contacts",
}


def figure_axis(figure: str) -> tuple[str, float]:
    """A figure's axis label in words with its unit, and the scale to that unit (a
    period error in ms; another time in s; counts as they are)."""
    if figure in FIGURE_WORDS:
        return f"{FIGURE_WORDS[figure]} (ms)", 1e3
    words = figure.removesuffix("_s").replace("_", " ")
    return (f"{words} (s)", 1.0) if figure.endswith("_s") else (words, 1.0)


def key_axis(key: str) -> str:
    """A swept key's axis label: what it is, with its unit, then the key itself."""
    from hopper_rt.config.fields import describe_key
    from hopper_rt.config.schema import Config

    found = describe_key(Config, key)
    if found is None:
        return key
    doc, unit = found
    return f"{doc}{f' ({unit})' if unit else ''}\n[{key}]"


def _label(row: dict, keys: list[str]) -> str:
    return ", ".join(f"{k.rsplit('.', 1)[-1]} = {row.get(k)}" for k in keys) or "all"


def plot_sweep(spec: SweepSpec, rows: list[dict], folder: Path) -> Path | None:
    """Draw ``spec.plot`` against the swept keys into ``folder/FIGURE.png``; None when
    no row has that figure (every point failed)."""
    figure = spec.plot
    rows = [r for r in rows if r.get("error") is None
            and isinstance(r.get(figure), int | float) and math.isfinite(r[figure])]
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x_key, series_keys = _axes(spec, rows)
    if x_key is None and not spec.swept_keys:
        x_key = "seed"
    y_label, scale = figure_axis(figure)
    categories: dict[str, int] = {}
    groups: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        if x_key is None:
            x = categories.setdefault(_label(row, spec.swept_keys), len(categories))
        else:
            x = float(row[x_key])
        groups[_label(row, series_keys)][x].append(float(row[figure]) * scale)
    fig, ax = plt.subplots(figsize=(7, 4.2), layout="constrained")
    for label, by_x in sorted(groups.items()):
        xs = sorted(by_x)
        means = [math.fsum(by_x[x]) / len(by_x[x]) for x in xs]
        low = [m - min(by_x[x]) for m, x in zip(means, xs, strict=True)]
        high = [max(by_x[x]) - m for m, x in zip(means, xs, strict=True)]
        line = ax.errorbar(xs, means, yerr=[low, high], marker="o", capsize=3, label=label)
        for x in xs:
            ax.plot([x] * len(by_x[x]), by_x[x], ".", color=line[0].get_color(), alpha=0.35)
    if x_key is None:
        ax.set_xticks(list(categories.values()), list(categories), rotation=20, ha="right")
    ax.set_xlabel(key_axis(x_key) if x_key else ", ".join(spec.swept_keys))
    ax.set_ylabel(y_label)
    seeds = len({r["seed"] for r in rows})
    ax.set_title(f"{spec.path.name}: {y_label}\nmean of {seeds} seed(s); bar: their range; "
                 "dot: each seed", fontsize=9)
    if len(groups) > 1:
        ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)
    out = Path(folder) / f"{figure}.png"
    with atomic_output(out) as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return out
