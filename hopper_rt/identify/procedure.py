"""``hopper-rt identify``: from recorded logs to the sim parameters of that rig.

1. Each log is read (:func:`~hopper_rt.identify.recording.load_recording`) and cut into hop
   segments; ``segments_per_log`` of them, evenly spread over the run, are kept.
2. The sim each segment runs on: the rig's own tables from the log (geometry, masses,
   scaling, home pose, rate), the sim's tables from the user's config, and every candidate
   parameter at the user's config's value (its prior), so a log made on a sim does not
   tell the fit its answer.
3. The fit (:mod:`hopper_rt.identify.fit`) from a few starts; the parameters the data
   cannot pin down are fixed at their priors, one round at a time, and the rest refitted.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from hopper_rt.config import Config
from hopper_rt.config.loader import config_from_data, config_to_dict
from hopper_rt.identify.fit import (
    Fitted,
    Group,
    Problem,
    errors_at,
    fit_free,
    starts,
    to_fix,
)
from hopper_rt.identify.parameters import Parameter
from hopper_rt.identify.recording import Recording, load_recording, segments
from hopper_rt.identify.residuals import SignalErrors, data_residuals
from hopper_rt.mcaplog.errors import LogError

#: Segments kept per log by default: enough hops to span the run's stance commands and pin
#: the parameters to a few tenths of a percent (16 left the supply 0.1 % and the friction
#: 5 % off, and the twin's held-out closed loop 0.8 ms above its floor; 32 did no better
#: than 24 on any figure of ``bench identify``), few enough that a fit of eight parameters
#: takes about 3 minutes on two cores.
SEGMENTS_PER_LOG = 24
#: Starts of the first round.
STARTS = 2


@dataclass(frozen=True)
class ParameterResult:
    """One candidate's outcome (SI units; ``sd_z`` in the fit's ``z``)."""

    parameter: Parameter
    key: str
    prior: float
    value: float
    sd_z: float
    fixed: str | None  # why it was fixed at its prior (None: fitted)
    #: What a 10 % change of it (the others refitted) costs, in hops' misfit at the
    #: optimum: how clearly the logs see it (NaN when fixed).
    sensitivity_hops: float = math.nan

    @property
    def interval(self) -> tuple[float, float]:
        """The 95 % interval, from the Jacobian at the optimum (NaN when fixed)."""
        if self.fixed is not None or not math.isfinite(self.sd_z):
            return (math.nan, math.nan)
        z = self.parameter.z_of(self.value, self.prior)
        p = self.parameter
        return (p.value(z - 1.96 * self.sd_z, self.prior),
                p.value(z + 1.96 * self.sd_z, self.prior))


@dataclass
class Identification:
    """What ``identify`` found (see :mod:`hopper_rt.identify.report` for its forms)."""

    logs: list[str]
    ground: str
    params: list[ParameterResult]
    correlations: dict[tuple[str, str], float]
    before: SignalErrors
    after: SignalErrors
    cost_before: float
    cost_after: float
    segments: int
    evaluations: int
    elapsed_s: float
    rounds: list[str] = field(default_factory=list)
    trials: list[tuple[str, float, int]] = field(default_factory=list)
    sample: list[tuple] = field(default_factory=list)  # (segment, prior sim, twin sim)


def _base(log_cfg: Config, prior: Config, params: Sequence[Parameter],
          ground: str) -> Config:
    """The log's rig with the user's sim, and every candidate at its prior."""
    data = config_to_dict(log_cfg)
    data["sim"] = config_to_dict(prior)["sim"]
    for p in params:
        *tables, name = p.config_key(ground).split(".")
        table = data
        for t in tables:
            table = table[t]
        table[name] = p.prior(prior, ground)
    return config_from_data(data, "identify: the log's rig with your config's sim")


def _check(rec: Recording) -> None:
    if rec.events:
        raise LogError(f"{rec.path}: the run changes its ground or belt mid-run (--at): "
                       "identify needs a log on one ground and belt speed")


def _spread(items: list, count: int) -> list:
    if len(items) <= count:
        return items
    return [items[round(i * (len(items) - 1) / (count - 1))] for i in range(count)]


def build_problem(paths: Sequence[str | os.PathLike], prior: Config,
                  candidates: Sequence[Parameter], params: Sequence[Parameter],
                  segments_per_log: int, jobs: int) -> Problem:
    """The recordings read and cut (LogError, one line, for a log that cannot be used)."""
    recordings = [load_recording(p) for p in paths]
    grounds = {r.ground for r in recordings}
    if len(grounds) > 1:
        raise LogError("identify: the logs ran on different grounds ("
                       + ", ".join(sorted(grounds)) + "): fit one ground at a time")
    ground = grounds.pop()
    groups = []
    for i, rec in enumerate(recordings):
        _check(rec)
        segs = segments(rec, i)
        if not segs:
            raise LogError(f"{rec.path}: no hop to fit ({len(rec.touchdowns_s)} touchdowns "
                           f"in {rec.duration_s:.1f} s; identify needs at least "
                           "5 hops with the valves armed)")
        groups.append(Group(rec, _base(rec.config, prior, candidates, ground),
                            _spread(segs, segments_per_log)))
    priors = np.array([p.prior(prior, ground) for p in params])
    return Problem(groups, tuple(params), priors, jobs)


def identify(paths: Sequence[str | os.PathLike], prior: Config,
             candidates: Sequence[Parameter], params: Sequence[Parameter], executor, *,
             jobs: int, segments_per_log: int = SEGMENTS_PER_LOG, start_count: int = STARTS,
             progress: Callable[[str], None] = lambda _: None) -> Identification:
    """Fit ``params`` to the logs (see the module docstring)."""
    began = time.monotonic()
    problem = build_problem(paths, prior, candidates, params, segments_per_log, jobs)
    n = len(params)
    progress(f"identify: {len(problem.segments)} hop segments from {len(paths)} log(s), "
             f"{n} parameters: " + ", ".join(p.name for p in params))
    zero = np.zeros(n)
    before, prior_sims = errors_at(problem, executor, zero)
    cost_before = _cost(problem, prior_sims)
    free = np.ones(n, dtype=bool)
    z = zero.copy()
    fixed: dict[str, str] = {}
    rounds, trials = [], []
    for round_no in range(1, n + 1):
        first = round_no == 1
        x0s = starts(problem, free, start_count) if first else [z[free]]
        fitted = fit_free(problem, executor, free, zero, x0s, progress, f"round {round_no}",
                          tight_first=first)
        z = np.where(free, fitted.z, 0.0)
        trials += [(f"round {round_no}", t.cost, t.evaluations) for t in fitted.trials]
        names = [p for p, f in zip(params, free, strict=True) if f]
        why = to_fix(names, fitted)
        rounds.append(f"round {round_no}: {int(free.sum())} free, cost {fitted.cost:.4g}"
                      + (", fixed " + ", ".join(why) if why else ""))
        if not why:
            break
        fixed.update(why)
        free = np.array([p.name not in fixed for p in params])
        if not free.any():
            fitted = Fitted(np.zeros(0), fitted.cost, np.zeros(0), np.zeros((0, 0)))
            break
    after, twin_sims = errors_at(problem, executor, z)
    return Identification(
        logs=[os.fspath(p) for p in paths], ground=problem.groups[0].recording.ground,
        params=_results(problem, z, free, fitted, fixed) + _unasked(candidates, params, prior,
                                                                    problem),
        correlations=_pairs(problem, free, fitted), before=before, after=after,
        cost_before=cost_before, cost_after=_cost(problem, twin_sims),
        segments=len(problem.segments), evaluations=problem.evaluations,
        elapsed_s=time.monotonic() - began, rounds=rounds, trials=trials,
        # Four segments, spread over the run, for the figure.
        sample=list(zip(problem.segments, prior_sims, twin_sims, strict=True))[::4][:4])


def _cost(problem: Problem, sims) -> float:
    """The data's share of the cost (the priors' left out), to compare prior and twin."""
    r = data_residuals(problem.segments, sims)
    return 0.5 * float(np.dot(r, r))


def _results(problem: Problem, z: np.ndarray, free: np.ndarray, fitted: Fitted,
             fixed: dict[str, str]) -> list[ParameterResult]:
    ground = problem.groups[0].recording.ground
    sd = np.full(len(z), math.nan)
    sd[free] = fitted.sd
    seen = np.full(len(z), math.nan)
    if fitted.misfit_per_hop > 0.0:
        seen[free] = fitted.cost_of_10pc / fitted.misfit_per_hop
    return [ParameterResult(p, p.config_key(ground), float(prior),
                            p.value(float(zi), float(prior)), float(s), fixed.get(p.name),
                            float(h))
            for p, zi, prior, s, h in zip(problem.params, z, problem.priors, sd, seen,
                                          strict=True)]


#: Why a candidate not in ``--params`` is in the twin at its prior.
NOT_ASKED = "not asked for (--params): your config's value"


def _unasked(candidates: Sequence[Parameter], params: Sequence[Parameter], prior: Config,
             problem: Problem) -> list[ParameterResult]:
    """The candidates not fitted, at their priors: the twin names every candidate, so a
    log's own config (a sim's, say) cannot decide any of them in ``replay --sim``."""
    ground = problem.groups[0].recording.ground
    return [ParameterResult(c, c.config_key(ground), c.prior(prior, ground),
                            c.prior(prior, ground), math.nan, NOT_ASKED)
            for c in candidates if c not in params]


def _pairs(problem: Problem, free: np.ndarray, fitted: Fitted) -> dict[tuple[str, str], float]:
    names = [p.name for p, f in zip(problem.params, free, strict=True) if f]
    return {(a, b): float(fitted.correlation[i, j]) for i, a in enumerate(names)
            for j, b in enumerate(names) if j > i}
