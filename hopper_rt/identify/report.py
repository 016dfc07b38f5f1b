"""What ``identify`` hands back: the twin as a TOML overlay for ``--config``, and the report
(text, JSON) of how well each parameter is known and how well the twin fits."""

from __future__ import annotations

import math
import os
import time

import tomli_w

from hopper_rt import __version__
from hopper_rt.atomic import atomic_output
from hopper_rt.identify.procedure import NOT_ASKED, Identification, ParameterResult
from hopper_rt.identify.residuals import NAMES

#: How the report says each residual, with its unit conversion.
_SHOWN = {"hip_rad": ("hip encoder", 1e3, "mrad"), "knee_rad": ("knee encoder", 1e3, "mrad"),
          "beam_rad": ("string pot (beam)", 1e3, "mrad"),
          "accel_m_s2": ("accelerometer", 1.0, "m/s^2"),
          "stance_s": ("first stance's centre", 1e3, "ms"),
          "next_stance_s": ("second stance's centre", 1e3, "ms"),
          "period_s": ("period", 1e3, "ms")}


def _value(p: ParameterResult) -> str:
    return f"{p.value:.6g} {p.parameter.unit}"


def _interval(p: ParameterResult) -> str:
    if p.fixed == NOT_ASKED:
        return "not asked for (--params): your config's value"
    if p.fixed is not None:
        return "fixed at the prior"
    low, high = p.interval
    if not (math.isfinite(low) and math.isfinite(high)):
        return "interval n/a"
    return f"95 %: {low:.4g} .. {high:.4g}"


def lines(result: Identification, twin_path: str | None) -> list[str]:
    """The report as text, a line each."""
    out = [f"identify: {result.segments} hop segments of {', '.join(result.logs)} "
           f"({result.ground} ground), {result.evaluations} segment-set simulations in "
           f"{result.elapsed_s:.0f} s"]
    out.append(f"  {'parameter':<18}{'prior':>12}{'twin':>14}  {'vs prior':<9} how well known")
    for p in result.params:
        out.append(f"  {p.parameter.name:<18}{p.prior:>12.5g}{p.value:>14.6g}  "
                   f"{p.parameter.relative(p.value, p.prior):<9} {_interval(p)}")
        if p.fixed and p.fixed != NOT_ASKED:
            out.append(f"  {'':<20}{p.fixed}")
    strong = [(a, b, c) for (a, b), c in result.correlations.items() if abs(c) > 0.7]
    if strong:
        out.append("  correlated (|r| > 0.7) among the fitted: "
                   + "; ".join(f"{a} ~ {b} {c:+.2f}" for a, b, c in strong))
    out.append(f"  {'residual, RMS':<22}{'prior':>10}{'twin':>10}")
    for name in NAMES:
        label, k, unit = _SHOWN[name]
        out.append(f"  {label:<22}{result.before.rms[name] * k:>10.3f}"
                   f"{result.after.rms[name] * k:>10.3f} {unit}")
    out.append(f"  cost {result.cost_before:.4g} -> {result.cost_after:.4g}; "
               + "; ".join(result.rounds))
    if twin_path:
        out.append(f"  twin: {twin_path} (use it with --config; check it with "
                   f"`hopper-rt replay --sim --config {twin_path} LOG` on another log)")
    return out


def as_dict(result: Identification, twin_path: str | None) -> dict:
    def num(x: float) -> float | None:
        return x if math.isfinite(x) else None

    return {
        "logs": result.logs, "ground": result.ground, "twin": twin_path,
        "segments": result.segments, "evaluations": result.evaluations,
        "elapsed_s": result.elapsed_s,
        "parameters": [{"name": p.parameter.name, "key": p.key, "unit": p.parameter.unit,
                        "prior": p.prior, "value": p.value, "sd_z": num(p.sd_z),
                        "interval_95": [num(x) for x in p.interval], "fixed": p.fixed}
                       for p in result.params],
        "correlations": [{"a": a, "b": b, "r": c} for (a, b), c in
                         result.correlations.items()],
        "residual_rms_prior": {k: num(v) for k, v in result.before.rms.items()},
        "residual_rms_twin": {k: num(v) for k, v in result.after.rms.items()},
        "cost_prior": result.cost_before, "cost_twin": result.cost_after,
        "rounds": result.rounds,
        "starts": [{"round": r, "cost": c, "evaluations": n} for r, c, n in result.trials],
    }


def overlay(result: Identification) -> dict:
    """Every candidate's key at the twin's value (the fixed ones at their priors, so the
    twin does not inherit what a log's own config says)."""
    doc: dict = {}
    for p in result.params:
        *tables, name = p.key.split(".")
        table = doc
        for t in tables:
            table = table.setdefault(t, {})
        table[name] = p.value
    return doc


def twin_text(result: Identification) -> str:
    """The overlay as TOML, with a header saying where it came from and how each value
    was found."""
    head = [f"# A sim twin of the rig that recorded {', '.join(result.logs)}",
            f"# made by `hopper-rt identify` (hopper-rt {__version__}) on "
            f"{time.strftime('%Y-%m-%d %H:%M', time.gmtime())} UTC from {result.segments} hop "
            "segments; use it as --config (over your own config, as identify's prior was).",
            "# Each parameter, as found (fitted: value against the prior and its 95 % "
            "interval; fixed: why):"]
    for p in result.params:
        how = p.fixed or f"fitted, {p.parameter.relative(p.value, p.prior)} the prior " \
                         f"{p.prior:.6g}, {_interval(p)}"
        head.append(f"#   {p.key} = {p.value:.6g}: {how}")
    return "\n".join(head) + "\n\n" + tomli_w.dumps(overlay(result))


def write_twin(result: Identification, path: str | os.PathLike) -> None:
    with atomic_output(path) as fh:
        fh.write(twin_text(result).encode("utf-8"))
