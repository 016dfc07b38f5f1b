"""The calibration file: what ``hopper-rt calibrate`` writes and ``run`` loads.

Format (TOML, UTF-8), two top-level tables::

    # hopper-rt calibration, written by `hopper-rt calibrate` ...   (comment lines)

    [calibration]                      # metadata: where the numbers come from
    format = 1                         # this layout
    date = "2025-01-31T12:00:00+00:00" # ISO 8601, UTC
    driver = "sim"                     # backend measured on
    ground = "hard"                    # ground it hopped on
    rig_config_hash = "sha256:..."     # of the resolved [rig] and [sim] tables (below)
    software_version = "0.1.0"         # hopper-rt's
    seed = 1                           # sim noise seed
    reference_period_s = 0.472         # the period the speed offset holds
    demanded_period_min_s = 0.38       # the range the lookup was asked to cover
    demanded_period_max_s = 0.57
    max_period_residual_ms = 1.1       # fit quality: max |T_i - f_ss^-1(V_i)|
    rms_period_residual_ms = 0.6
    max_residual_v = 0.03              #   and max |V_i - f_ss(T_i)|
    offset_max_residual_v = 0.3        # of the speed-offset line (absent without one)
    foot_sweep_s = 0.08                # the running foot sweep the speeds ran with (0: none,
                                       #   the foot was dragged; absent without speeds)
    warnings = ["..."]                 # what the run warned about

    [[calibration.steady]]             # one per steady-state point (Fig. 12)
    v_c_v = 4.0                        # command held, V
    period_s = 0.4564                  # steady period: the settled window's mean
    spread_s = 0.0005                  # its standard deviation
    settled = true
    hops = 11                          # periods measured
    settle_hop = 10                    # (absent when unsettled)
    fitted = true                      # in the fit (settled, and within the fitted range)
    residual_v = 0.004                 # (fitted points only)
    period_residual_ms = -0.2
    # fault = "..."                    # (only when the point ended in a fault)

    [[calibration.speed]]              # one per treadmill speed (Fig. 16)
    speed_m_s = 0.37
    v_c_v = 3.41                       # command that held the reference period
    v_c_spread_v = 0.02
    period_s = 0.4724
    spread_s = 0.001
    offset_v = -0.876                  # V_c(v) - V_c(0) (absent when not settled)
    settled = true
    hops = 25
    residual_v = -0.33                 # from the offset line

    [calibration.transient]            # the transient stage (absent when skipped)
    hops = 60                          # dithered hops fitted
    rms_period_residual_ms = 2.3       # of the period quadratic, on those hops
    holdout_period_residual_ms = 2.6   #   and on held-out hops (two-fold split)
    rms_speed_residual_m_s = 0.02      # of the next-touchdown-speed quadratic
    holdout_speed_residual_m_s = 0.025
    rising = true                      # the period rises with V_c and speed (else not
                                       #   written)

    [controller.lookup]                # exactly the config's table: the fitted numbers
    coefficients = [...]               # f_ss, highest power first (a cubic), V/s^k
    period_min_s = 0.394               # valid range: that of the points fitted
    period_max_s = 0.601
    speed_offset_v_per_m_s = -1.05     # offset line: speed_offset_v + slope |v|
    speed_offset_v = -0.16

    [controller.model]                 # the model law's prior (absent without a transient
    prior_period_coefficients = [...]  #   fit): terms 1, V, s, V^2, V s, s^2, max(0, -V),
    prior_speed_coefficients = [...]   #   physical units

Only ``[controller.lookup]`` and ``[controller.model]`` configure anything (of the model
table, only the two prior keys); :func:`calibration_override` gives them as a config
override (``{"controller": {"lookup": {...}, "model": {...}}}``), :func:`apply_calibration`
puts them into a resolved :class:`~hopper_rt.config.schema.Config`. The ``[calibration]``
table is for people and for :func:`check_rig`: the hash is the SHA-256 of
``tomli_w.dumps({"rig": ..., "sim": ...})`` of the resolved config's two tables
(:func:`rig_config_hash`), so a calibration made for another rig (or another sim) is
noticed.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import tomli_w

from drivers import is_simulated
from hopper_rt import __version__
from hopper_rt.config.loader import config_to_dict, default_config_dir, read_toml
from hopper_rt.config.schema import Config
from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.errors import ConfigError, ModelError

FORMAT = 1
LOOKUP_KEYS = ("coefficients", "period_min_s", "period_max_s", "speed_offset_v_per_m_s",
               "speed_offset_v")
MODEL_KEYS = ("prior_period_coefficients", "prior_speed_coefficients")
_REQUIRED_META = ("format", "date", "driver", "ground", "rig_config_hash",
                  "software_version")


class CalibrationFileError(ConfigError):
    """A calibration file is unreadable, malformed or holds values out of range."""


def rig_config_hash(cfg: Config) -> str:
    """``"sha256:<hex>"`` of the resolved ``[rig]`` and ``[sim]`` tables as TOML."""
    text = tomli_w.dumps({"rig": config_to_dict(cfg.rig), "sim": config_to_dict(cfg.sim)})
    return "sha256:" + hashlib.sha256(text.encode("utf-8")).hexdigest()


def _ms(x: float) -> float:
    return x * 1e3


def _clean(table: dict) -> dict:
    """Drop ``None`` values (TOML has no null)."""
    return {k: v for k, v in table.items() if v is not None}


def calibration_document(result, cfg: Config, *, date: _dt.datetime | None = None,
                         ground: str | None = None) -> tuple[dict, dict]:
    """``(lookup, metadata)`` of a :class:`~hopper_rt.calibration.procedure.CalibrationResult`.

    ``lookup`` is the ``[controller.lookup]`` table, ``metadata`` the ``[calibration]``
    table (points included), as :func:`write_calibration` takes them.
    """
    s, fit = result.settings, result.fit
    lookup = result.lookup_values()
    stamp = (date or _dt.datetime.now(_dt.UTC)).isoformat(timespec="seconds")
    seed = cfg.run.seed if s.seed is None else s.seed
    meta: dict[str, Any] = {
        "format": FORMAT, "date": stamp, "driver": s.driver,
        "ground": ground or s.ground or (cfg.sim.ground.initial if is_simulated(s.driver)
                                         else "unspecified"),
        "rig_config_hash": rig_config_hash(cfg), "software_version": __version__,
        "seed": seed, "reference_period_s": s.reference_period_s,
        "demanded_period_min_s": s.demanded_s[0], "demanded_period_max_s": s.demanded_s[1],
        "max_period_residual_ms": _ms(fit.max_abs_period_residual_s),
        "rms_period_residual_ms": _ms(fit.rms_period_residual_s),
        "max_residual_v": fit.max_abs_residual_v,
    }
    if result.offset_fit is not None:
        meta["offset_max_residual_v"] = result.offset_fit.max_abs_residual
    if result.speed:
        meta["foot_sweep_s"] = result.foot_sweep_s or 0.0
    transient = result.transient.fit if result.transient is not None else None
    if transient is not None:
        meta["transient"] = {
            "hops": transient.samples,
            "rms_period_residual_ms": _ms(transient.rms_period_residual_s),
            "holdout_period_residual_ms": _ms(transient.holdout_period_residual_s),
            "rms_speed_residual_m_s": transient.rms_speed_residual_m_s,
            "holdout_speed_residual_m_s": transient.holdout_speed_residual_m_s,
            "rising": transient.rising}
    meta["warnings"] = list(result.warnings)
    in_fit = {v: i for i, v in enumerate(fit.v_c_v)}
    steady = []
    for p in result.steady:
        row = {"v_c_v": p.v_c_v, "period_s": p.period_s, "spread_s": p.spread_s,
               "settled": p.settled, "hops": p.hops, "settle_hop": p.settle_hop,
               "fault": p.fault}
        i = in_fit.get(p.v_c_v) if p.settled else None
        row["fitted"] = i is not None
        if i is not None:
            row["residual_v"] = fit.residuals_v[i]
            row["period_residual_ms"] = _ms(fit.period_residuals_s[i])
        steady.append(_clean(row))
    meta["steady"] = steady
    speed = []
    for p, off in zip(result.speed, result.offsets_v, strict=True):
        row = {"speed_m_s": p.speed_m_s, "v_c_v": p.v_c_v, "v_c_spread_v": p.v_c_spread_v,
               "period_s": p.period_s, "spread_s": p.spread_s, "settled": p.settled,
               "hops": p.hops, "fault": p.fault,
               "offset_v": off if math.isfinite(off) else None}
        if result.offset_fit is not None and math.isfinite(off):
            row["residual_v"] = off - result.offset_fit(p.speed_m_s)
        speed.append(_clean(row))
    if speed:
        meta["speed"] = speed
    return lookup, meta


def _header(meta: dict) -> str:
    return (f"# hopper-rt calibration, written by `hopper-rt calibrate` "
            f"({meta.get('software_version', '?')}) on {meta.get('date', '?')}\n"
            f"# driver {meta.get('driver', '?')}, ground {meta.get('ground', '?')}. "
            "Load with `hopper-rt run --calibration FILE`; only [controller.lookup]\n"
            "# and [controller.model] configure anything, [calibration] says where it comes "
            "from.\n\n")


def write_calibration(path: Path | str, lookup: dict, metadata: dict,
                      model: dict | None = None) -> Path:
    """Write a calibration file (module docstring); returns its path.

    ``lookup`` and ``model`` (the ``[controller.model]`` prior, or None) are checked first
    (:func:`check_lookup`, :func:`check_model`), so a file that is written can be read
    back.
    """
    check_lookup(lookup, str(path))
    controller = {"lookup": {k: lookup[k] for k in LOOKUP_KEYS}}
    if model:
        controller["model"] = check_model(model, str(path))
    doc = {"calibration": metadata, "controller": controller}
    path = Path(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    try:
        path.write_text(_header(metadata) + tomli_w.dumps(doc), encoding="utf-8")
    except OSError as err:
        raise CalibrationFileError(f"{path}: cannot write: {err.strerror or err}") from err
    return path


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def check_lookup(lookup: dict, where: str) -> dict:
    """Validate a ``[controller.lookup]`` table; the values as floats.

    Raises
    ------
    CalibrationFileError
        A key missing or unknown, or a value not a finite number, fewer than two
        coefficients, or ``period_min_s >= period_max_s``.
    """
    if not isinstance(lookup, dict):
        raise CalibrationFileError(f"{where}: [controller.lookup] must be a table")
    for key in lookup:
        if key not in LOOKUP_KEYS:
            raise CalibrationFileError(f"{where}: unknown key controller.lookup.{key}; "
                                       f"allowed: {', '.join(LOOKUP_KEYS)}")
    for key in LOOKUP_KEYS:
        if key not in lookup:
            raise CalibrationFileError(f"{where}: missing key controller.lookup.{key}")
    coeffs = lookup["coefficients"]
    if not (isinstance(coeffs, list | tuple) and len(coeffs) >= 2
            and all(_number(c) for c in coeffs)):
        raise CalibrationFileError(f"{where}: controller.lookup.coefficients = {coeffs!r}: "
                                   "must be a list of at least 2 finite numbers")
    for key in LOOKUP_KEYS[1:]:
        if not _number(lookup[key]):
            raise CalibrationFileError(f"{where}: controller.lookup.{key} = "
                                       f"{lookup[key]!r}: must be a finite number")
    out = {"coefficients": [float(c) for c in coeffs],
           **{k: float(lookup[k]) for k in LOOKUP_KEYS[1:]}}
    if not 0.0 < out["period_min_s"] < out["period_max_s"]:
        raise CalibrationFileError(
            f"{where}: controller.lookup.period_min_s = {out['period_min_s']!r}, "
            f"period_max_s = {out['period_max_s']!r}: need 0 < period_min_s < period_max_s")
    return out


def check_model(model: dict, where: str) -> dict:
    """Validate a calibration's ``[controller.model]`` table (the two prior lists of seven
    finite numbers, or six from before the model's hinge); the values as lists of floats."""
    if not isinstance(model, dict):
        raise CalibrationFileError(f"{where}: [controller.model] must be a table")
    for key in model:
        if key not in MODEL_KEYS:
            raise CalibrationFileError(f"{where}: controller.model.{key} in a calibration "
                                       f"file; allowed: {', '.join(MODEL_KEYS)}")
    out = {}
    for key in MODEL_KEYS:
        value = model.get(key)
        if not (isinstance(value, list | tuple) and len(value) in (6, 7)
                and all(_number(c) for c in value)):
            raise CalibrationFileError(f"{where}: controller.model.{key} = {value!r}: must "
                                       "be a list of 7 finite numbers (6: no hinge)")
        out[key] = [float(c) for c in value]
    return out


def read_model_prior(path: Path | str) -> dict:
    """The calibration file's ``[controller.model]`` prior ({} when it has none),
    validated as :func:`read_calibration` validates the rest."""
    return _read(path)[2]


def read_calibration(path: Path | str) -> tuple[dict, dict]:
    """Read a calibration file: ``(lookup, metadata)``.

    ``lookup`` holds the five ``[controller.lookup]`` values (``coefficients`` a list of
    floats), ``metadata`` the ``[calibration]`` table as written (points included); the
    model law's prior is :func:`read_model_prior`'s.

    Raises
    ------
    CalibrationFileError
        Unreadable, not TOML, not a calibration file (a table missing, or another table
        present), or values out of range: one line naming the file and the key.
    """
    lookup, meta, _ = _read(path)
    return lookup, meta


def _read(path: Path | str) -> tuple[dict, dict, dict]:
    path = Path(path)
    where = str(path)
    doc = read_toml(path, CalibrationFileError, "calibration file")
    extra = sorted(set(doc) - {"calibration", "controller"})
    if extra:
        raise CalibrationFileError(f"{where}: unknown table [{extra[0]}] in a calibration "
                                   "file; allowed: [calibration], [controller.lookup], "
                                   "[controller.model]")
    meta = doc.get("calibration")
    if not isinstance(meta, dict):
        raise CalibrationFileError(f"{where}: no [calibration] table: not a calibration file")
    for key in _REQUIRED_META:
        if key not in meta:
            raise CalibrationFileError(f"{where}: missing key calibration.{key}")
    if meta["format"] != FORMAT:
        raise CalibrationFileError(f"{where}: calibration.format = {meta['format']!r}: "
                                   f"this hopper-rt reads format {FORMAT}")
    controller = doc.get("controller")
    if not isinstance(controller, dict) or "lookup" not in controller:
        raise CalibrationFileError(f"{where}: no [controller.lookup] table")
    if not set(controller) <= {"lookup", "model"}:
        other = sorted(set(controller) - {"lookup", "model"})[0]
        raise CalibrationFileError(f"{where}: [controller.{other}] in a calibration file; "
                                   "only [controller.lookup] and [controller.model] are "
                                   "allowed")
    model = check_model(controller["model"], where) if "model" in controller else {}
    return check_lookup(controller["lookup"], where), meta, model


def calibration_override(path: Path | str) -> dict:
    """The file's ``[controller.lookup]`` (and ``[controller.model]`` prior, when it has
    one) as a config override: ``{"controller": {"lookup": {...}, "model": {...}}}``
    (validated as :func:`read_calibration` does)."""
    lookup, _, model = _read(path)
    return {"controller": {"lookup": lookup, **({"model": model} if model else {})}}


def check_rig(cfg: Config, metadata: dict) -> str | None:
    """A warning line when the file was made for another rig config, else None."""
    made = metadata.get("rig_config_hash")
    now = rig_config_hash(cfg)
    if made != now:
        return (f"the calibration was made for another rig or sim config (hash {made}, "
                f"this config {now}); its lookup may not fit")
    return None


def apply_calibration(cfg: Config, path: Path | str,
                      warn: Callable[[str], None] | None = None) -> Config:
    """``cfg`` with the calibration file's ``[controller.lookup]`` (and its
    ``[controller.model]`` prior, when it has one) in force.

    Checks what the config loader would (finite numbers, the valid range, a usable
    polynomial); ``warn`` is told when the file's rig hash differs from ``cfg``'s.

    Raises
    ------
    CalibrationFileError
        As :func:`read_calibration`, or a lookup the controller cannot use.
    """
    lookup, meta, model = _read(path)
    try:
        SteadyStateLookup(lookup["coefficients"], lookup["period_min_s"],
                          lookup["period_max_s"])
    except ModelError as err:
        raise CalibrationFileError(f"{path}: {err}") from err
    if warn is not None:
        message = check_rig(cfg, meta)
        if message is not None:
            warn(f"{path}: {message}")
    new = dataclasses.replace(cfg.controller.lookup, **{
        **lookup, "coefficients": tuple(lookup["coefficients"])})
    prior = dataclasses.replace(cfg.controller.model,
                                **{k: tuple(v) for k, v in model.items()})
    return dataclasses.replace(cfg, controller=dataclasses.replace(
        cfg.controller, lookup=new, model=prior))


def user_calibration_dir() -> Path:
    """Where ``calibrate`` writes by default and ``run`` looks: the per-user config folder
    (``platformdirs``: ``$XDG_CONFIG_HOME/hopper-rt``, else ``~/.config/hopper-rt`` on
    Linux), the same for a checkout and an installed copy."""
    import platformdirs

    return platformdirs.user_config_path("hopper-rt")


def calibration_folders() -> list[Path]:
    """Where ``run`` looks for a calibration, first to last: the working folder's
    ``configs/`` (a project's own), the user's folder (:func:`user_calibration_dir`), the
    package's config folder (a checkout's ``configs/``)."""
    folders: list[Path] = []
    for folder in (Path.cwd() / "configs", user_calibration_dir(), default_config_dir()):
        if folder.resolve() not in [f.resolve() for f in folders]:
            folders.append(folder)
    return folders


def calibration_name(ground: str | None = None) -> str:
    """``calibration-<ground>.toml`` for a ground, else ``calibration.toml``."""
    return f"calibration-{ground}.toml" if ground else "calibration.toml"


def find_calibration(ground: str | None = None, config_dir: Path | None = None) -> Path | None:
    """The calibration ``run`` uses without ``--calibration``: in each folder of
    :func:`calibration_folders` (or only ``config_dir``), ``calibration-<ground>.toml`` when
    ``ground`` is given and it exists, else ``calibration.toml``; None when there is none.
    (The config loader skips files named ``calibration*``, so they never load as
    defaults.)"""
    folders = [Path(config_dir)] if config_dir is not None else calibration_folders()
    names = ([calibration_name(ground)] if ground else []) + [calibration_name()]
    for folder in folders:
        for name in names:
            if (folder / name).is_file():
                return folder / name
    return None
