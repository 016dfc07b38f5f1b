"""``hopper-rt bench sim-fidelity``: the sim against the paper's rig, fitted or validated.

Two of the sim's quantities are fitted, each to one target; everything else is either
taken from the paper or from physics, and the paper's other figures *validate* it:

========================  ==========================================================
fitted                    ``rig.foot.stiffness_n_m``: the first passive bounce from
                          0.15 m lasts NOTES' 0.133 s; ``rig.foot.damping_n_s_m``:
                          3.5 V settles to Eq. 20's period for it, 0.472 s
derived                   ``controller.stance.hip_feedforward``: the kinematic ratio of
                          rod speeds that keeps the foot under the hip
validated                 rod speed, Eq. 20 at other commands, stance time, Fig. 12's
                          soft-ground shift, Fig. 14's period-height pairs, the
                          ballistic height, Fig. 16's sign
========================  ==========================================================

Each row of the table: the quantity, the paper's figure, the sim's, how the sim's was
measured, and whether it was fitted or is a validation (and whether that validation
holds). A validation that misses is reported as it is.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from hopper_rt.bench import BenchResult

#: Eq. 20's period for V_c = 3.5 V, the damping's fit target (s).
FIT_PERIOD_S = 0.472
FIT_V = 3.5
MAP_V = (2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0)
BELT_SPEEDS_M_S = (0.37, 0.71)


def eq20(period_s: float) -> float:
    """Eq. 20, the paper's hard-ground map ``f_ss(T)``, V."""
    t = period_s
    return 437.12 * t**3 - 517.4 * t**2 + 210.08 * t - 26.36


def eq20_period(v_c: float) -> float:
    """The period Eq. 20 gives a command (its rising branch over 0.35-0.65 s), s."""
    return brentq(lambda t: eq20(t) - v_c, 0.35, 0.65)


def _row(quantity: str, paper: str, sim: str, how: str, status: str) -> dict[str, str]:
    return {"quantity": quantity, "paper": paper, "sim": sim, "how": how, "status": status}


def _verdict(ok: bool) -> str:
    return "validated: holds" if ok else "validated: misses"


def _fitted_rows(cfg, drop, fit_point, ratio) -> list[dict[str, str]]:
    from drivers.sim.fidelity import STANCE_RATIO_SPREAD

    return [
        _row("first passive bounce", "0.133 s (NOTES: 18 kg on the foot)",
             f"{drop.stance_s[0]:.3f} s", "valves at null, dropped from 0.15 m",
             f"fitted: rig.foot.stiffness_n_m = {cfg.rig.foot.stiffness_n_m:g}"),
        _row("steady period at 3.5 V", f"{FIT_PERIOD_S} s (Eq. 20)",
             f"{fit_point.period_s:.4f} s", "constant V_c, mean of hops 16-30",
             f"fitted: rig.foot.damping_n_s_m = {cfg.rig.foot.damping_n_s_m:g}"),
        _row("stance hip feed-forward", "not described",
             f"{cfg.controller.stance.hip_feedforward:g} V/V (kinematics: {ratio.mean:.2f}, "
             f"{ratio.touchdown:.2f} to {ratio.liftoff:.2f})",
             "rod-speed ratio keeping the foot under the hip over a 3.5 V stance",
             "derived" if abs(cfg.controller.stance.hip_feedforward - ratio.mean)
             <= STANCE_RATIO_SPREAD else "derived: off the kinematics"),
    ]


def _map_rows(hard, soft) -> list[dict[str, str]]:
    rows = []
    for v in (3.0, 4.0, 5.0):
        p = hard[v]
        miss = v - eq20(p.period_s)
        rows.append(_row(f"map at {v:g} V", f"T = {eq20_period(v):.3f} s (Eq. 20)",
                         f"T = {p.period_s:.3f} s (V_c - f_ss = {miss:+.2f} V)",
                         "constant V_c on hard ground", _verdict(abs(miss) < 0.5)))
    contact = [hard[v].contact_s for v in (3.0, 4.0, 5.0)]
    rows.append(_row("steady stance (contact) time", "about 0.13-0.14 s (Sec. 4.1)",
                     f"{min(contact):.3f}-{max(contact):.3f} s at 3-5 V",
                     "foot contact force > 1 N, whole stances only",
                     _verdict(min(contact) >= 0.12 and max(contact) <= 0.145)))
    shift = [soft[v].period_s - hard[v].period_s for v in (3.0, 4.0, 5.0)]
    rows.append(_row("soft ground (Fig. 12)", "the map moves with the ground",
                     f"periods {1e3 * min(shift):+.0f} to {1e3 * max(shift):+.0f} ms at 3-5 V: "
                     "a higher V_c for the same period",
                     "the same commands on the padded floor preset",
                     _verdict(max(shift) < -0.005)))
    return rows


def _height_rows(hard) -> list[dict[str, str]]:
    pts = sorted(hard.values(), key=lambda p: p.period_s)
    periods = np.array([p.period_s for p in pts])
    heights = np.array([p.height_m for p in pts])
    rows = []
    for t, h_paper in ((0.38, 0.077), (0.57, 0.237)):
        h = float(np.interp(t, periods, heights))
        rows.append(_row(f"hop height at T = {t} s", f"{h_paper} m (Fig. 14)",
                         f"{h:.3f} m ({100 * (h / h_paper - 1):+.0f} %)",
                         "the map's heights, interpolated in period",
                         _verdict(abs(h / h_paper - 1) < 0.15)))
    ratio = [p.height_m / (9.81 * (p.period_s - p.contact_s) ** 2 / 8.0) - 1 for p in pts]
    ballistic = [p.height_m / p.ballistic_height_m() - 1 for p in pts]
    rows.append(_row("height against g (T - t_s)^2 / 8", "equal (NOTES, Fig. 14)",
                     f"{100 * min(ratio):+.0f} to {100 * max(ratio):+.0f} %; with the lift-off "
                     f"rise {100 * min(ballistic):+.1f} to {100 * max(ballistic):+.1f} %",
                     "hip apex above touchdown; the hip lifts off higher than it lands",
                     "validated: misses (asymmetric hop)" if max(ratio) > 0.05
                     else "validated: holds"))
    return rows


def _speed_row(speed) -> dict[str, str]:
    return _row("no-load rod speed at 70 bar", "0.207 m/s (Table 2 rating)",
                f"{speed:.3f} m/s", "knee valve at 10 V, gravity off, leg in the air",
                _verdict(abs(speed / 0.207 - 1) < 0.05))


def _belt_row(offsets) -> dict[str, str]:
    text = ", ".join(f"{o:+.2f} V at {v:g} m/s" for v, o in offsets)
    rising = all(o > 0 for _, o in offsets) and offsets[-1][1] > offsets[0][1]
    return _row("treadmill offset (Fig. 16)", "positive, rising with speed", text,
                "calibrate's offset stage (the product's belt-following controller) "
                "holding 0.472 s", _verdict(rising))


def _belt_offsets(cfg) -> list[tuple[float, float]]:
    from hopper_rt.calibration.procedure import CalibrationSettings, run_calibration

    settings = CalibrationSettings(points_v=(3.0, 3.5, 4.0), speeds_m_s=BELT_SPEEDS_M_S,
                                   transient=False, jobs=1, fit_all=True)
    result = run_calibration(cfg, settings)
    return [(p.speed_m_s, o) for p, o in zip(result.speed, result.offsets_v, strict=True)
            if p.speed_m_s > 0]


def fidelity_table(cfg) -> tuple[list[dict[str, str]], dict[str, float]]:
    """Measure every row (module docstring); returns the rows and the raw figures."""
    from drivers.sim import fidelity

    drop = fidelity.passive_drop(cfg)
    hard = {v: fidelity.hop_at(cfg, v) for v in MAP_V}
    soft = {v: fidelity.hop_at(cfg, v, "soft") for v in (3.0, 4.0, 5.0)}
    ratio = fidelity.stance_rod_ratio(cfg, FIT_V)
    speed = fidelity.cylinder_speed(cfg, "knee", 10.0, supply_pa=7e6).speed_m_s
    offsets = _belt_offsets(cfg)
    rows = [*_fitted_rows(cfg, drop, hard[FIT_V], ratio), _speed_row(speed),
            *_map_rows(hard, soft), *_height_rows(hard), _belt_row(offsets)]
    figures = {"drop_stance1_s": drop.stance_s[0], "knee_no_load_speed_70bar_m_s": speed,
               "stance_rod_ratio_mean": ratio.mean}
    for v, p in hard.items():
        figures[f"map_hard_{v:g}V_period_s"] = p.period_s
        figures[f"map_hard_{v:g}V_height_m"] = p.height_m
        figures[f"map_hard_{v:g}V_contact_s"] = p.contact_s
    for v, p in soft.items():
        figures[f"map_soft_{v:g}V_period_s"] = p.period_s
    for v, o in offsets:
        figures[f"belt_offset_{v:g}_m_s_V"] = o
    return rows, figures


def bench_sim_fidelity(repeat: int) -> BenchResult:
    """The fidelity table (deterministic, so ``repeat`` is not used)."""
    from hopper_rt.config import load_config

    rows, figures = fidelity_table(load_config())
    fitted = sum(r["status"].startswith("fitted") for r in rows)
    held = sum(r["status"] == "validated: holds" for r in rows)
    missed = sum(r["status"].startswith("validated: misses") for r in rows)
    return BenchResult(
        name="sim-fidelity", figures=figures, table=rows,
        notes=[f"{fitted} fitted quantities, each to one target; {held} validations hold, "
               f"{missed} miss (reported as they are)",
               "map: constant stance command (drivers.sim.fidelity.FixedCommandHopper, the "
               "product's stance feed-forward), mean of the hops after 15"],
    )


__all__ = ["bench_sim_fidelity", "eq20", "eq20_period", "fidelity_table"]
