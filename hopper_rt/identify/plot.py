"""The identify figure: recorded against prior and twin traces for a few hops, and the
steady map (period against a constant stance command) of the prior sim and of the twin."""

from __future__ import annotations

import os

import numpy as np

from hopper_rt.config import Config, with_overrides
from hopper_rt.identify.procedure import Identification

#: Stance commands of the steady maps, V.
MAP_COMMANDS_V = (2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0)
#: Hops at each command, and those left out while the period settles.
MAP_HOPS, MAP_SETTLE_HOPS = 20, 12


def _steady_point(cfg: Config, v_c: float, ground: str) -> float:
    """The executor's task: the steady period at a constant ``v_c`` (s)."""
    from drivers.sim.fidelity import hop_at

    return hop_at(cfg, v_c, ground, hops=MAP_HOPS, settle_hops=MAP_SETTLE_HOPS).period_s


def steady_maps(result: Identification, prior: Config, executor) -> dict[str, list[float]]:
    """Periods at :data:`MAP_COMMANDS_V` on the prior sim and on the twin."""
    twin = with_overrides(prior, {p.key: p.value for p in result.params}, source="the twin")
    futures = {name: [executor.submit(_steady_point, cfg, v, result.ground)
                      for v in MAP_COMMANDS_V]
               for name, cfg in (("prior", prior), ("twin", twin))}
    return {name: [f.result() for f in fs] for name, fs in futures.items()}


def plot_identification(result: Identification, prior: Config, executor,
                        path: str | os.PathLike) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hopper_rt.atomic import atomic_output

    maps = steady_maps(result, prior, executor)
    hops = result.sample
    fig, axes = plt.subplots(3, max(1, len(hops)), figsize=(4 * max(1, len(hops)), 9),
                             squeeze=False)
    for col, (segment, before, after) in enumerate(hops):
        t = (np.arange(len(segment.measured)) + 1) * 1e-3
        for row, (j, label, k) in enumerate(((2, "beam, mrad", 1e3),
                                             (3, "accelerometer, m/s²", 1.0))):
            ax = axes[row][col]
            ax.plot(t, segment.measured[:, j] * k, color="k", lw=1.0, label="recorded")
            ax.plot(t, before.traces[:, j] * k, color="tab:red", lw=0.8, ls="--",
                    label="prior sim")
            ax.plot(t, after.traces[:, j] * k, color="tab:blue", lw=0.8, label="twin")
            ax.set_ylabel(label)
            ax.set_xlabel(f"s from tick {segment.first}")
        axes[0][col].legend(fontsize=7)
    for ax in axes[2][1:]:
        ax.axis("off")
    ax = axes[2][0]
    for name, style in (("prior", "r--o"), ("twin", "b-o")):
        ax.plot(MAP_COMMANDS_V, maps[name], style, label=f"{name} sim", ms=3)
    ax.set_xlabel("V_c, V (held constant)")
    ax.set_ylabel("steady period, s")
    ax.set_title("steady map")
    ax.legend(fontsize=7)
    fig.suptitle(f"identify: {', '.join(os.path.basename(p) for p in result.logs)}")
    fig.tight_layout()
    with atomic_output(path) as fh:
        fig.savefig(fh, format="png", dpi=90)
    plt.close(fig)
