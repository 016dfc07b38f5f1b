"""The fit: bounded least squares over the segment sims, a few starts, then what the data
can and cannot tell apart.

Each evaluation runs every segment on a sim built with the candidate parameters, the
segments fanned out over the executor (one task per candidate and group of segments, so a
Jacobian's eight candidates keep every worker busy). :func:`scipy.optimize.least_squares`
(trust-region reflective, bounded) is given that Jacobian by forward differences computed
in one parallel round. After the best start converges, the cluster-robust covariance of
the data's Jacobian at the optimum (one cluster per segment: :func:`_covariance`) gives
each parameter's interval and the correlations; a parameter the data does not pin down
(:func:`to_fix`) is fixed at its prior and the rest fitted again, until none is left.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from hopper_rt.config import Config, with_overrides
from hopper_rt.identify.parameters import Parameter
from hopper_rt.identify.recording import Recording, Segment
from hopper_rt.identify.residuals import (
    SETTLE_TICKS,
    SignalErrors,
    data_residuals,
    signal_errors,
)
from hopper_rt.identify.simulate import Simulated, simulate_segments

#: Forward-difference step in ``z``: 0.5 % of a scale parameter (MuJoCo's contact makes the
#: traces a little rough at finer steps).
DIFF_STEP = 5.0e-3
#: A parameter is identified when a 10 % change of it, the others refitted, costs at least
#: this many hops' misfit at the optimum (see :func:`to_fix`).
SEEN_MIN = 10.0
#: Beyond this correlation with a fitted parameter, one not identified is said to be not
#: told apart from it.
CORRELATED = 0.9
#: The optimiser's scale of ``z``: its first trust region is this wide (a 10 % change), so a
#: parameter the prior's Jacobian barely sees cannot leap across its range in the first
#: step and leave the others to fit round it (seen: the seal friction x2.5, a local
#: minimum worse than the truth's).
X_SCALE = 0.1
#: How much tighter the priors are in the first phase of the first start (see fit_free).
PRIOR_TIGHTNESS = 10.0
#: Function evaluations per start (each iteration costs one, plus a Jacobian).
MAX_NFEV = 25


@dataclass(frozen=True)
class Group:
    """The segments of one recording and the config they are simulated on."""

    recording: Recording
    base: Config
    segments: list[Segment]


@dataclass
class Problem:
    """What is fitted to what (see the module docstring)."""

    groups: list[Group]
    params: tuple[Parameter, ...]
    priors: np.ndarray
    jobs: int = 1
    evaluations: int = 0

    @property
    def segments(self) -> list[Segment]:
        return [s for g in self.groups for s in g.segments]

    def config(self, group: Group, z: np.ndarray) -> Config:
        ground = group.recording.ground
        overrides = {p.config_key(ground): p.value(float(zi), float(prior))
                     for p, zi, prior in zip(self.params, z, self.priors, strict=True)}
        return with_overrides(group.base, overrides, source="identify candidate")


@dataclass
class Trial:
    """One start's result."""

    start: np.ndarray
    z: np.ndarray
    cost: float
    evaluations: int
    message: str


@dataclass
class Fitted:
    """The fit's outcome over the parameters left free."""

    z: np.ndarray
    cost: float
    sd: np.ndarray
    correlation: np.ndarray
    trials: list[Trial] = field(default_factory=list)
    cost_of_10pc: np.ndarray = field(default_factory=lambda: np.zeros(0))
    misfit_per_hop: float = 0.0


def simulate(problem: Problem, executor, zs: list[np.ndarray]) -> list[list[Simulated]]:
    """Every segment at each candidate ``z``: one list (in segment order) per candidate."""
    tasks = []
    per = max(1, math.ceil(2 * problem.jobs / max(1, len(zs) * len(problem.groups))))
    for zi, z in enumerate(zs):
        for g in problem.groups:
            cfg = problem.config(g, z)
            size = max(1, math.ceil(len(g.segments) / per))
            for k in range(0, len(g.segments), size):
                future = executor.submit(simulate_segments, cfg, g.recording.ground,
                                         g.recording.belt_speed_m_s, g.segments[k:k + size])
                tasks.append((zi, future))
    out: list[list[Simulated]] = [[] for _ in zs]
    for zi, future in tasks:
        out[zi].extend(future.result())
    problem.evaluations += len(zs)
    return out


class _Objective:
    """The residual and its Jacobian for least_squares, the last residual kept (the
    optimiser asks for the Jacobian at the point it has just evaluated)."""

    def __init__(self, problem: Problem, executor, free: np.ndarray, z_fixed: np.ndarray,
                 progress: Callable[[str], None], label: str,
                 prior_tightness: float = 1.0) -> None:
        self.problem, self.executor = problem, executor
        self.free, self.z_fixed = free, z_fixed
        self.progress, self.label = progress, label
        self.sd = np.array([p.prior_sd for p in problem.params])[free] / prior_tightness
        self.last: tuple[bytes, np.ndarray] | None = None
        self.best = math.inf
        self.started = time.monotonic()

    def full(self, x: np.ndarray) -> np.ndarray:
        z = self.z_fixed.copy()
        z[self.free] = x
        return z

    def _rows(self, sims: list[Simulated], x: np.ndarray) -> np.ndarray:
        return np.concatenate((data_residuals(self.problem.segments, sims), x / self.sd))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        r = self._rows(simulate(self.problem, self.executor, [self.full(x)])[0], x)
        self.last = (x.tobytes(), r)
        cost = 0.5 * float(np.dot(r, r))
        self.best = min(self.best, cost)
        self.progress(f"{self.label}: evaluation {self.problem.evaluations}, cost "
                      f"{cost:.4g} (best {self.best:.4g}), "
                      f"{time.monotonic() - self.started:.0f} s")
        return r

    def jacobian(self, x: np.ndarray, *_args) -> np.ndarray:
        if self.last is None or self.last[0] != x.tobytes():
            self(x)
        r0 = self.last[1]
        _lows, highs = self.bounds()
        steps = [(-DIFF_STEP if x[i] + DIFF_STEP > highs[i] else DIFF_STEP)
                 for i in range(len(x))]
        points = []
        for i, h in enumerate(steps):
            xi = x.copy()
            xi[i] += h
            points.append(xi)
        sims = simulate(self.problem, self.executor, [self.full(p) for p in points])
        cols = [(self._rows(s, p) - r0) / h for s, p, h in zip(sims, points, steps,
                                                                strict=True)]
        return np.column_stack(cols)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        params = [p for p, f in zip(self.problem.params, self.free, strict=True) if f]
        return np.array([p.low for p in params]), np.array([p.high for p in params])


def starts(problem: Problem, free: np.ndarray, count: int) -> list[np.ndarray]:
    """The prior, then points a quarter of the way to alternating bounds (deterministic,
    so a fit is repeatable)."""
    params = [p for p, f in zip(problem.params, free, strict=True) if f]
    out = [np.zeros(len(params))]
    for k in range(1, count):
        x = np.array([0.25 * (p.high if (i + k) % 2 else p.low) for i, p in
                      enumerate(params)])
        out.append(x)
    return out


def _solve(objective: _Objective, x0: np.ndarray):
    lows, highs = objective.bounds()
    return least_squares(objective, np.clip(x0, lows + 1e-9, highs - 1e-9),
                         jac=objective.jacobian, bounds=(lows, highs), method="trf",
                         x_scale=X_SCALE, max_nfev=MAX_NFEV, xtol=1e-4, ftol=1e-6)


def fit_free(problem: Problem, executor, free: np.ndarray, z_fixed: np.ndarray,
             starting: list[np.ndarray], progress: Callable[[str], None],
             round_label: str, tight_first: bool = False) -> Fitted:
    """Least squares over the ``free`` parameters from each start; the best kept, with its
    intervals and correlations.

    ``tight_first``: the first start goes in two phases, the priors ``PRIOR_TIGHTNESS``
    times tighter and then as they are, from where the first phase ended. The parameters
    the logs see clearly move in the first phase as if the priors were not there; the
    weakly seen ones are held near their priors until the clear ones have found their
    place, instead of moving first to fit round the others' errors (seen without it: the
    seal friction x2.5, a local minimum worse than the truth's)."""
    trials, best, best_z = [], None, None
    for k, x0 in enumerate(starting):
        label = f"{round_label}, start {k + 1}/{len(starting)}"
        before = problem.evaluations
        if k == 0 and tight_first:
            held = _Objective(problem, executor, free, z_fixed, progress,
                              f"{label} (priors held tight)", PRIOR_TIGHTNESS)
            x0 = _solve(held, x0).x
        objective = _Objective(problem, executor, free, z_fixed, progress, label)
        result = _solve(objective, x0)
        trials.append(Trial(x0, objective.full(result.x), float(result.cost),
                            problem.evaluations - before, str(result.message)))
        if best is None or result.cost < best.cost:
            best, best_z = result, trials[-1].z
    sizes = [4 * (len(seg.measured) - SETTLE_TICKS) + 3 for seg in problem.segments]
    sd, corr = _covariance(best.jac, best.fun, len(best.x), sizes)
    jd = best.jac[:-len(best.x)]
    profile = 0.5 * 0.1**2 / np.clip(np.diag(np.linalg.pinv(jd.T @ jd)), 1e-300, None)
    return Fitted(best_z, float(best.cost), sd, corr, trials, profile,
                  float(best.cost) / len(problem.segments))


def _covariance(jac: np.ndarray, r: np.ndarray, p: int,
                sizes: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviations and correlations of the free parameters from the data rows of
    the Jacobian at the optimum (the last ``p`` rows are the priors').

    Cluster-robust ("sandwich") with one cluster per segment: ``A⁻¹ B A⁻¹``, ``A = JᵀJ``,
    ``B = Σ_s J_sᵀ r_s r_sᵀ J_s``. A trace's errors are far from independent from tick to
    tick (a start state a little off leaves the same error for a whole flight), so the
    textbook ``s² (JᵀJ)⁻¹``, which counts every tick as a new measurement, would claim
    intervals hundreds of times too narrow; the segments are independent of each other.
    """
    jd, rd = jac[:-p], r[:-p]
    a_inv = np.linalg.pinv(jd.T @ jd)
    b = np.zeros((p, p))
    start = 0
    for size in sizes:
        g = jd[start:start + size].T @ rd[start:start + size]
        b += np.outer(g, g)
        start += size
    n = len(sizes)
    cov = a_inv @ b @ a_inv * (n / max(1, n - p))  # small-sample correction
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr[~np.isfinite(corr)] = 0.0
    return sd, corr


def to_fix(params: list[Parameter], fitted: Fitted) -> dict[str, str]:
    """The free parameters the logs do not pin down, each with why: a 10 % change of it,
    the others refitted, costs less than ``SEEN_MIN`` hops' misfit at the optimum. Such a
    parameter is found mostly by the model's own errors (each segment's start state, a
    little off), not by the rig, so its fitted value is not the rig's. Where it is
    correlated beyond ``CORRELATED`` with a parameter that is pinned down, the two are
    not told apart, and the reason says so (that one is kept, this one fixed)."""
    why: dict[str, str] = {}
    seen = fitted.cost_of_10pc / max(fitted.misfit_per_hop, 1e-300)
    for i, p in enumerate(params):
        if seen[i] >= SEEN_MIN:
            continue
        partners = [(abs(fitted.correlation[i, j]), params[j].name)
                    for j in range(len(params)) if j != i and seen[j] >= SEEN_MIN]
        r, partner = max(partners, default=(0.0, ""))
        apart = (f"; not told apart from {partner} (r = {r:.2f}), which is fitted"
                 if r > CORRELATED else "")
        why[p.name] = (f"not identified: 10 % of it, the others refitted, costs "
                       f"{seen[i]:.2g} hops' misfit (at least {SEEN_MIN:g} needed){apart}")
    return why


def errors_at(problem: Problem, executor, z: np.ndarray) -> tuple[SignalErrors, list]:
    sims = simulate(problem, executor, [z])[0]
    return signal_errors(problem.segments, sims), sims
