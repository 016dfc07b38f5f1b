"""A sweep's spec file: what to vary, over which seeds and scenarios, what to collect.

::

    [sweep]
    base_config = "my-rig.toml"      # optional, relative to this file; default: the defaults
    seeds = [1, 2, 3, 4, 5]          # default: [run.seed]
    figures = ["rms_period_error_s"] # default: every figure of the run summary
    plot = "rms_period_error_s"      # the figure plotted against the swept keys
    log = false                      # true: an MCAP log per point, under RESULTS/logs

    [run]                            # every point's run (each key optional)
    hops = 40                        # or duration_s = 20.0 (default: run.duration_s)
    demand = "random:0.38:0.57"
    ground = "hard"
    treadmill_speed_m_s = 0.0
    at = ["20:ground=soft"]
    variant = "foot-stiffness-30"    # a rig variant (drivers/sim/variants.py)

    [grid]                           # every combination of these config overrides
    controller.hop.law = ["paper", "model"]
    controller.hop.kp_v_per_s = [20.0, 30.0, 40.0]

    [[points]]                       # and/or a list of override sets
    "controller.hop.kp_v_per_s" = 25.0

    [[scenarios]]                    # optional: [run] keys per scenario, with a name
    name = "soft"
    ground = "soft"

Every point's config (base, variant, overrides) is built and validated here, before any
run starts, so a bad key or value is one line naming the spec; the task a worker gets is
the whole config as TOML text (:mod:`hopper_rt.sweep.task`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hopper_rt.config import Config, dump_config, load_config, with_overrides
from hopper_rt.config.loader import read_toml
from hopper_rt.demand import DemandError, parse_demand, parse_event
from hopper_rt.errors import ConfigError
from hopper_rt.sweep.task import FIGURES

SWEEP_KEYS = ("base_config", "seeds", "figures", "plot", "log")
RUN_KEYS = ("hops", "duration_s", "demand", "ground", "treadmill_speed_m_s", "at", "variant")
TABLES = ("sweep", "run", "grid", "points", "scenarios")
DEFAULT_PLOT = "rms_period_error_s"
MAX_POINTS = 100_000
#: load_spec reports its progress this often, in override sets checked.
PROGRESS_EVERY_SETS = 200
MAX_SEED = 2**63 - 1  # what a row's JSON keeps as an integer


class SweepSpecError(ConfigError):
    """The spec file cannot be swept (one line naming the file and what is wrong)."""


@dataclass(frozen=True)
class SweepPoint:
    """One run of the sweep.

    Attributes
    ----------
    index : int
        Its place in the spec's order (scenarios, then override sets, then seeds).
    key : str
        What identifies it across runs of the sweep (``--resume``): its overrides,
        scenario and seed as canonical JSON.
    overrides : dict
        Dotted config key -> value.
    scenario : str
    seed : int
    run : dict
        The run keys (``[run]`` with the scenario's on top, the variant taken out).
    config_toml : str
        The whole resolved config (base, variant, overrides).
    """

    index: int
    key: str
    overrides: dict[str, Any]
    scenario: str
    seed: int
    run: dict[str, Any]
    config_toml: str


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated spec: its points and what to collect."""

    path: Path
    points: list[SweepPoint]
    swept_keys: list[str]
    figures: list[str]
    plot: str
    log: bool
    scenarios: list[str] = field(default_factory=list)


def _fail(path: Path, text: str) -> SweepSpecError:
    return SweepSpecError(f"{path}: {text}")


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    """``{"controller": {"hop": {"law": x}}}`` and ``{"controller.hop.law": x}`` alike."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def _unknown(path: Path, where: str, keys, allowed) -> None:
    extra = sorted(set(keys) - set(allowed))
    if extra:
        raise _fail(path, f"{where}: unknown key {extra[0]!r}; allowed: {', '.join(allowed)}")


def _read(path: Path) -> dict[str, Any]:
    data = read_toml(path, SweepSpecError, "sweep spec file")
    _unknown(path, "top level", data, TABLES)
    for name in ("sweep", "run", "grid"):
        if not isinstance(data.get(name, {}), dict):
            raise _fail(path, f"[{name}] must be a table")
    for name in ("points", "scenarios"):
        value = data.get(name, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise _fail(path, f"{name} must be an array of tables ([[{name}]])")
    return data


def _seeds(path: Path, value: Any, default: int) -> list[int]:
    if value is None:
        return [default]
    if (not isinstance(value, list) or not value
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= MAX_SEED
                       for s in value)):
        raise _fail(path, f"[sweep] seeds = {value!r}: must be a non-empty list of integers "
                          f"0 to {MAX_SEED}")
    if len(set(value)) != len(value):
        raise _fail(path, f"[sweep] seeds = {value!r}: a seed is listed twice")
    return list(value)


def _figures(path: Path, sweep: dict) -> tuple[list[str], str]:
    figures = sweep.get("figures", list(FIGURES))
    if not isinstance(figures, list) or not figures or not all(
            isinstance(f, str) for f in figures):
        raise _fail(path, "[sweep] figures: must be a non-empty list of figure names")
    if len(set(figures)) != len(figures):
        raise _fail(path, f"[sweep] figures = {figures!r}: a figure is listed twice")
    for name in figures:
        if name not in FIGURES:
            raise _fail(path, f"[sweep] figures: unknown figure {name!r}; the run summary "
                              f"has: {', '.join(FIGURES)}")
    plot = sweep.get("plot", DEFAULT_PLOT if DEFAULT_PLOT in figures else figures[0])
    if plot not in figures:
        raise _fail(path, f"[sweep] plot = {plot!r}: must be one of the collected figures "
                          f"({', '.join(figures)})")
    return list(figures), plot


def _check_run(path: Path, where: str, run: dict) -> None:
    """The run keys' types and ranges (the demand and events parsed as ``run`` would)."""
    if "hops" in run and "duration_s" in run:
        raise _fail(path, f"{where}: hops and duration_s: give one (a run stops at either)")
    hops = run.get("hops")
    if hops is not None and (not isinstance(hops, int) or isinstance(hops, bool)
                             or not 1 <= hops <= 100_000):
        raise _fail(path, f"{where} hops = {hops!r}: must be an integer 1-100000")
    for key, low, high in (("duration_s", 0.001, 86_400.0),
                           ("treadmill_speed_m_s", -5.0, 5.0)):
        value = run.get(key)
        if value is not None and (not isinstance(value, int | float) or isinstance(value, bool)
                                  or not math.isfinite(value) or not low <= value <= high):
            raise _fail(path, f"{where} {key} = {value!r}: must be a number {low:g} to {high:g}")
    if run.get("ground", "hard") not in ("hard", "soft"):
        raise _fail(path, f"{where} ground = {run['ground']!r}: must be 'hard' or 'soft'")
    try:
        if "demand" in run:
            if not isinstance(run["demand"], str):
                raise DemandError("must be a string, e.g. 'random:0.38:0.57'")
            parse_demand(run["demand"], seed=0, hops=10, step_hops=3, random_hold=1,
                         start_hops=3)
        at = run.get("at", [])
        if not isinstance(at, list) or not all(isinstance(a, str) for a in at):
            raise DemandError("at: must be a list of 'HOP:KEY=VALUE' strings")
        for event in at:
            parse_event(event)
    except DemandError as err:
        raise _fail(path, f"{where}: {err}") from err


def _scenarios(path: Path, data: dict) -> list[tuple[str, dict]]:
    base = dict(data.get("run", {}))
    _unknown(path, "[run]", base, RUN_KEYS)
    listed = data.get("scenarios") or [{"name": "default"}]
    out, names = [], set()
    for i, table in enumerate(listed):
        where = f"[[scenarios]] {i + 1}"
        _unknown(path, where, table, ("name", *RUN_KEYS))
        name = table.get("name")
        if not isinstance(name, str) or not name or name in names:
            raise _fail(path, f"{where}: needs a name of its own (name = \"...\")")
        names.add(name)
        run = {**base, **{k: v for k, v in table.items() if k != "name"}}
        demand = run.get("demand")
        if isinstance(demand, str) and demand.lower().endswith(".csv"):
            # Found as base_config is, beside the spec; sent absolute, for any worker.
            run["demand"] = str((path.parent / demand).absolute())
        if "hops" in table:
            run.pop("duration_s", None)
        if "duration_s" in table:
            run.pop("hops", None)
        _check_run(path, f"[run] of scenario {name!r}" if data.get("scenarios") else "[run]",
                   run)
        out.append((name, run))
    return out


def _override_sets(path: Path, data: dict,
                   runs_each: int) -> tuple[list[dict[str, Any]], list[str]]:
    """The override sets (the grid's combinations, then the listed points) and the swept
    keys; ``runs_each``: the points each set makes (scenarios × seeds), so the size is
    refused before the grid is expanded (8 keys × 10 values grew 4.5 GB first)."""
    grid = _flatten(data.get("grid", {}))
    listed = [_flatten(p) for p in data.get("points", [])]
    if "run.seed" in grid or any("run.seed" in p for p in listed):
        raise _fail(path, "run.seed: a point's seed is [sweep] seeds (every point runs once "
                          "per seed), not an override")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise _fail(path, f"[grid] {key} = {values!r}: must be a non-empty list of values")
    n_grid = math.prod(len(values) for values in grid.values()) if grid else 0
    total = (n_grid + len(listed) or 1) * runs_each
    if total > MAX_POINTS:
        raise _fail(path, f"{total} points: at most {MAX_POINTS} in one sweep")
    combos = [dict(zip(grid, values, strict=True))
              for values in itertools.product(*grid.values())] if grid else []
    sets = combos + listed
    keys = list(grid) + [k for p in listed for k in p if k not in grid]
    return (sets or [{}]), list(dict.fromkeys(keys))


def _config(path: Path, base: Config, variant: str | None, overrides: dict,
            label: str) -> Config:
    from drivers.sim.variants import VARIANTS
    from drivers.sim.variants import variant as find_variant

    cfg = base
    if variant is not None:
        try:
            cfg = find_variant(variant).config(cfg)
        except (KeyError, ValueError) as err:
            names = ", ".join(v.name for v in VARIANTS)
            raise _fail(path, f"variant {variant!r}: unknown; known: {names}") from err
    try:
        return with_overrides(cfg, overrides, source=f"{path}: {label}")
    except ConfigError as err:
        raise SweepSpecError(str(err)) from err


def _key(overrides: dict, scenario: str, seed: int, config_toml: str, run: dict) -> str:
    """A point's identity for ``--resume``: what it varies, readable, and a digest of
    everything it runs with (the whole config and the run keys), so a point whose base
    config, variant or run keys changed since its row was written is run again."""
    digest = hashlib.sha256(json.dumps([config_toml, run], sort_keys=True).encode())
    return json.dumps({"overrides": overrides, "scenario": scenario, "seed": seed,
                       "run": digest.hexdigest()[:16]}, sort_keys=True)


def load_spec(path: str | Path,
              progress: Callable[[int, int], None] | None = None) -> SweepSpec:
    """Read and validate a spec file (see the module docstring); ``progress(done, total)``
    hears of the override sets checked every :data:`PROGRESS_EVERY_SETS` (a config is
    validated for each: 2,000 took 31 s without a word).

    Raises
    ------
    SweepSpecError
        One line naming the file and what is wrong with it.
    ConfigError
        The base config file is unusable (one line naming it).
    """
    path = Path(path)
    data = _read(path)
    sweep = data.get("sweep", {})
    _unknown(path, "[sweep]", sweep, SWEEP_KEYS)
    base_file = sweep.get("base_config")
    if base_file is not None and not isinstance(base_file, str):
        raise _fail(path, "[sweep] base_config: must be a path (a string)")
    base = load_config(None if base_file is None else path.parent / base_file)
    seeds = _seeds(path, sweep.get("seeds"), base.run.seed)
    figures, plot = _figures(path, sweep)
    log = sweep.get("log", False)
    if not isinstance(log, bool):
        raise _fail(path, f"[sweep] log = {log!r}: must be true or false")
    scenarios = _scenarios(path, data)
    sets, swept = _override_sets(path, data, len(scenarios) * len(seeds))
    points: list[SweepPoint] = []
    seen: dict[str, int] = {}
    checked, to_check = 0, len(scenarios) * len(sets)
    for name, run in scenarios:
        variant = run.get("variant")
        for n, overrides in enumerate(sets):
            if progress is not None and checked and checked % PROGRESS_EVERY_SETS == 0:
                progress(checked, to_check)
            checked += 1
            label = f"override set {n + 1} of scenario {name!r}"
            toml = dump_config(_config(path, base, variant, overrides, label))
            keys = {k: v for k, v in run.items() if k != "variant"}
            for seed in seeds:
                key = _key(overrides, name, seed, toml, keys)
                if key in seen:
                    raise _fail(path, f"{label}, seed {seed}: the same run as point "
                                      f"{seen[key]} (listed twice)")
                seen[key] = len(points)
                points.append(SweepPoint(len(points), key, dict(overrides), name, seed, keys,
                                         toml))
    return SweepSpec(path, points, swept, figures, plot, log, [n for n, _ in scenarios])
