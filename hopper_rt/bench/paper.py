"""``hopper-rt bench paper``: how long the Section 3 studies of ``hopper-rt paper`` take.

Baseline, measured in the same run: integrating the linear stance oscillator of model (a)
with DOP853 (the integrator the studies use) over as many stances as the studies run, with
no events and no model code of ours. The ratio shows what our models, events and
bookkeeping cost on top of the bare integrator.
"""

from __future__ import annotations

import time
from pathlib import Path
from tempfile import TemporaryDirectory

from hopper_rt.bench import BenchResult


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _baseline(stances: int) -> None:
    from scipy.integrate import solve_ivp

    omega, zeta = 28.3, 0.05

    def rhs(t, y):
        return (y[1], -2 * zeta * omega * y[1] - omega * omega * y[0])

    for _ in range(stances):
        solve_ivp(rhs, (0.0, 0.4), (0.0, -1.4), method="DOP853", rtol=1e-10, atol=1e-12)


def bench_paper(repeat: int) -> BenchResult:
    """Time the five studies (with and without plotting) against the bare integrator."""
    from hopper_rt.cli.paper import FIGURES, _run_study
    from hopper_rt.config import load_config
    from hopper_rt.section3.figures import plot_figure

    cfg = load_config().paper

    def studies(plot: bool) -> None:
        with TemporaryDirectory() as tmp:
            for number in FIGURES:
                data = _run_study(number, cfg, cfg.seed, cfg.hops, lambda _: None)
                if plot:
                    plot_figure(data, Path(tmp) / f"fig{number}.png")

    compliant_hops = 2 * cfg.hops  # Figs. 6 and 7
    studies_s = _best(lambda: studies(False), repeat)
    total_s = _best(lambda: studies(True), repeat)
    baseline_s = _best(lambda: _baseline(compliant_hops), repeat)
    return BenchResult(
        name="paper",
        figures={
            "paper_total_s": total_s,
            "studies_s": studies_s,
            "plotting_s": total_s - studies_s,
            "baseline_s": baseline_s,
            "studies_over_baseline_ratio": studies_s / baseline_s,
        },
        notes=[
            f"paper_total_s: Figs. 3-7 with {cfg.hops} hops each, studies and PNG plots "
            "(what `hopper-rt paper` spends, less start-up and JSON)",
            f"baseline_s: {compliant_hops} bare DOP853 solves of a linear stance, "
            "one per compliant-model hop",
            f"best of {repeat} runs each",
        ],
    )
