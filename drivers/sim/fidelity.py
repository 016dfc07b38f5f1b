"""Fidelity experiments on the simulated rig: does it behave like the paper's rig?

Each function runs the ``sim`` backend through its public interface and returns what it
measured; the tests assert on them and ``hopper-rt bench sim-fidelity`` reports them.

- :func:`passive_drop`: valves at null, dropped from a height: stance times and decay.
- :func:`cylinder_speed`: a cylinder at full opening with no load: its speed and stops.
- :func:`steady_map`: a constant stance command held over many hops: the steady period.

The hopping experiments use :class:`FixedCommandHopper`, a minimal two-state controller
in the paper's form (flight: P control of both joints to the home pose; stance: the knee
valve at a fixed ``V_c``; touchdown on an accelerometer threshold, lift-off on a stance
timeout). It is test equipment for the sim, not the product's controller.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from drivers.base import ValveCommand
from drivers.scaling import Scaling
from drivers.sim.backend import SimBackend
from hopper_rt.config.schema import Config

#: Contacts closer than this are one stance (the light foot chatters on impact), s.
CONTACT_MERGE_S = 0.02


@dataclass
class DropResult:
    """Passive bounces: per stance its duration (s), and the hip apex after it (m)."""

    stance_s: list[float]
    apex_m: list[float]
    drop_hip_m: float


def _contact_episodes(t: np.ndarray, force: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges of contact, gaps shorter than CONTACT_MERGE_S merged."""
    idx = np.nonzero(force > 1.0)[0]
    if idx.size == 0:
        return []
    episodes, start, prev = [], idx[0], idx[0]
    for i in idx[1:]:
        if t[i] - t[prev] > CONTACT_MERGE_S:
            episodes.append((start, prev))
            start = i
        prev = i
    episodes.append((start, prev))
    return episodes


def passive_drop(cfg: Config, ground: str = "hard", drop_m: float = 0.15,
                 duration_s: float = 3.0) -> DropResult:
    """Drop the leg with the valves armed at null; measure each stance and apex."""
    sim = SimBackend(cfg, ground=ground, drop_height_m=drop_m)
    t, force, hip = [], [], []
    with sim:
        drop_hip = sim.hip_height()
        for _ in range(round(duration_s * cfg.loop.rate_hz)):
            sim.read()
            sim.write(ValveCommand(0.0, 0.0, True))
            t.append(sim.data.time)
            force.append(sim.foot_force())
            hip.append(sim.hip_height())
    t, force, hip = np.array(t), np.array(force), np.array(hip)
    eps = _contact_episodes(t, force)
    # The last episode is the leg coming to rest: not a bounce.
    bounces = [e for e in eps if t[e[1]] < t[-1] - 0.05]
    stance = [float(t[e] - t[s]) + 1.0 / cfg.loop.rate_hz for s, e in bounces]
    apex = [float(hip[a[1]:b[0]].max()) for a, b in itertools.pairwise(eps)]
    return DropResult(stance_s=stance, apex_m=apex, drop_hip_m=drop_hip)


@dataclass
class CylinderRun:
    """A free cylinder driven at one valve command."""

    speed_m_s: float
    max_extension_m: float
    min_extension_m: float
    stroke_m: float


def cylinder_speed(cfg: Config, cylinder: str = "knee", u_volts: float = 10.0,
                   supply_pa: float | None = None, duration_s: float = 0.6) -> CylinderRun:
    """Drive one cylinder with no load (gravity off, leg in the air, the other valve at
    null) for ``duration_s``; its steady speed is the median rate while it travels."""
    if supply_pa is not None:
        hyd = dataclasses.replace(cfg.sim.hydraulics, supply_pa=supply_pa,
                                  relief_pa=max(supply_pa, cfg.sim.hydraulics.relief_pa))
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, hydraulics=hyd))
    sim = SimBackend(cfg, drop_height_m=0.3)
    index = {"hip": 0, "knee": 1}[cylinder]
    command = ValveCommand(u_volts if index == 0 else 0.0, u_volts if index == 1 else 0.0, True)
    ext = []
    with sim:
        sim.model.opt.gravity[:] = 0.0
        for _ in range(round(duration_s * cfg.loop.rate_hz)):
            sim.read()
            sim.write(command)
            ext.append(sim.truth().hip_cyl_m if index == 0 else sim.truth().knee_cyl_m)
    ext = np.array(ext)
    rate = np.diff(ext) * cfg.loop.rate_hz
    stroke = cfg.sim.hydraulics.cylinder.stroke_m
    travelling = (ext[1:] > 0.005) & (ext[1:] < stroke - 0.005)
    speed = float(np.median(rate[travelling])) if travelling.any() else 0.0
    return CylinderRun(speed, float(ext.max()), float(ext.min()), stroke)


# --- Hopping at a fixed stance command -------------------------------------------------


@dataclass
class FixedCommandHopper:
    """Two-state hopping at a fixed stance command (see the module docstring).

    Attributes
    ----------
    v_c : float
        Knee valve command in stance, V.
    kp_v_per_rad : float
        Flight P gain of both joints (and the hip's in stance), V/rad.
    touchdown_accel_m_s2 : float
        Touchdown when the accelerometer reads above this.
    stance_timeout_s : float
        Stance ends this long after touchdown (the paper: about 0.14 s).
    hip_feedforward : float, optional
        Stance hip volts per knee volt, added to the hip's P term that keeps the foot
        under the hip (default ``controller.stance.hip_feedforward``, the product's).
    """

    cfg: Config
    v_c: float
    kp_v_per_rad: float = 40.0
    touchdown_accel_m_s2: float = 15.0
    stance_timeout_s: float = 0.14
    flight_lockout_s: float = 0.05
    touchdowns: list[float] = field(default_factory=list)
    _stance_since: float | None = None
    _flight_since: float = -1.0

    hip_feedforward: float | None = None

    def __post_init__(self) -> None:
        if self.hip_feedforward is None:
            self.hip_feedforward = self.cfg.controller.stance.hip_feedforward
        self.scaling = Scaling(self.cfg.rig.scaling)
        self.home = (self.cfg.rig.home.hip_rad, self.cfg.rig.home.knee_rad)
        g = self.cfg.rig.geometry
        self._l1, self._l2 = g.thigh_length_m, g.shank_length_m

    def foot_under_hip(self, theta2: float) -> float:
        """The hip angle that keeps the foot under the hip for a knee angle (rad)."""
        l1, l2 = self._l1, self._l2
        return math.atan2(-l2 * math.sin(theta2), l1 + l2 * math.cos(theta2))

    @property
    def in_stance(self) -> bool:
        """Whether the harness is in its stance state."""
        return self._stance_since is not None

    def command(self, raw) -> ValveCommand:
        s = self.scaling.scale(raw)
        kp, (hip_home, knee_home) = self.kp_v_per_rad, self.home
        hip_v = kp * (hip_home - s.theta1_rad)
        if self._stance_since is None:
            if (s.accel_m_s2 > self.touchdown_accel_m_s2
                    and s.t_s - self._flight_since > self.flight_lockout_s):
                self._stance_since = s.t_s
                self.touchdowns.append(s.t_s)
        elif s.t_s - self._stance_since > self.stance_timeout_s:
            self._stance_since = None
            self._flight_since = s.t_s
        if self._stance_since is not None:
            # The hip follows the knee so the leg extends straight down: with the hip
            # held, the knee would drag the foot forward against friction and stall.
            target = self.foot_under_hip(s.theta2_rad)
            hip_v = kp * (target - s.theta1_rad) + self.hip_feedforward * self.v_c
            return ValveCommand(hip_v, self.v_c, True)
        return ValveCommand(hip_v, kp * (knee_home - s.theta2_rad), True)


@dataclass
class SimSteadyPoint:
    """The steady hop at one stance command (means over the hops after settling).

    Attributes
    ----------
    v_c : float
        Stance command, V.
    period_s, period_std_s : float
        Touchdown-to-touchdown period (from the accelerometer) and its spread.
    height_m : float
        Hop height: the hip's apex above its height at touchdown.
    contact_s, contact_std_s : float
        Time the foot is on the ground (contact force, chatter merged), whole stances
        only, and its spread.
    liftoff_rise_m : float
        The hip's height at lift-off above its height at the touchdown that follows: the
        leg is still extending as the foot leaves, so a hop is not symmetric.
    pinned_fraction : float
        Share of the stance ticks (after settling) in which a chamber of either cylinder
        sits at the pressure floor or the relief: the cylinders fight the closed chain.
    hops : int
        Touchdowns seen.
    """

    v_c: float
    period_s: float
    period_std_s: float
    height_m: float
    contact_s: float
    hops: int
    contact_std_s: float = math.nan
    liftoff_rise_m: float = math.nan
    pinned_fraction: float = math.nan

    def ballistic_height_m(self, g_m_s2: float = 9.81) -> float:
        """The apex a body in free flight reaches for this hop's flight time
        ``t_f = T - t_contact``, leaving ``liftoff_rise_m`` above where it lands:
        ``t_f = √(2 (h - Δ) / g) + √(2 h / g)``, solved for ``h`` (m). With ``Δ = 0`` it
        is the paper's ``g t_f² / 8``."""
        t_f, rise = self.period_s - self.contact_s, self.liftoff_rise_m
        # √h + √(h - Δ) = t_f √(g / 2) = k  =>  √h = (k² + Δ) / (2 k)
        k = t_f * math.sqrt(g_m_s2 / 2.0)
        return ((k * k + rise) / (2.0 * k)) ** 2


def hop_at(cfg: Config, v_c: float, ground: str = "hard", hops: int = 30,
           settle_hops: int = 15, seed: int | None = None,
           hip_feedforward: float | None = None) -> SimSteadyPoint:
    """Hop at a fixed stance command for ``hops`` touchdowns; average the hops after
    ``settle_hops``. A command too weak to keep hopping gives NaN figures.
    ``hip_feedforward`` is the stance hip command per volt of ``v_c`` (default: the
    product's, ``controller.stance.hip_feedforward``)."""
    sim = SimBackend(cfg, ground=ground, seed=seed, drop_height_m=0.05)
    ctrl = FixedCommandHopper(cfg, v_c, hip_feedforward=hip_feedforward)
    t, hip, force, pinned = [], [], [], []
    with sim:
        for _ in range(round((hops + 2) * cfg.loop.rate_hz)):  # at most 1 s a hop
            sim.write(ctrl.command(sim.read()))
            t.append(sim.data.time)
            hip.append(sim.hip_height())
            force.append(sim.foot_force())
            if ctrl.in_stance and len(ctrl.touchdowns) > settle_hops:
                pinned.append(_chamber_pinned(sim, cfg))
            if len(ctrl.touchdowns) > hops:
                break
    td = np.array(ctrl.touchdowns)
    periods = np.diff(td)[settle_hops:]
    if periods.size < 3:
        return SimSteadyPoint(v_c, math.nan, math.nan, math.nan, math.nan, int(td.size))
    t, hip, force = np.array(t), np.array(hip), np.array(force)
    tick = 1.0 / cfg.loop.rate_hz
    eps = [e for e in _contact_episodes(t, force) if t[e[0]] > td[settle_hops] - 0.01]
    # The run stops a tick after its last touchdown: that contact is cut off, not a stance.
    eps = [e for e in eps if t[e[1]] < t[-1] - CONTACT_MERGE_S]
    contact = [t[e] - t[s] + tick for s, e in eps]
    heights = [hip[a[1]:b[0]].max() - hip[b[0]] for a, b in itertools.pairwise(eps)]
    rises = [hip[a[1]] - hip[b[0]] for a, b in itertools.pairwise(eps)]
    return SimSteadyPoint(v_c, float(periods.mean()), float(periods.std()),
                       float(np.mean(heights)), float(np.mean(contact)), int(td.size),
                       contact_std_s=float(np.std(contact)),
                       liftoff_rise_m=float(np.mean(rises)),
                       pinned_fraction=float(np.mean(pinned)))


#: A chamber this close to the floor (0 gauge) or the relief is pinned there, Pa.
PINNED_MARGIN_PA = 1.0e4


def _chamber_pinned(sim: SimBackend, cfg: Config) -> bool:
    """Whether a chamber of either cylinder sits at the pressure floor or the relief:
    the cylinders are fighting the leg's closed chain (or a stop), not moving it."""
    tr, relief = sim.truth(), cfg.sim.hydraulics.relief_pa
    chambers = (tr.hip_a_pa, tr.hip_b_pa, tr.knee_a_pa, tr.knee_b_pa)
    return any(p < PINNED_MARGIN_PA or p > relief - PINNED_MARGIN_PA for p in chambers)


#: How far (V/V) the configured stance feed-forward may sit from the kinematic mean.
STANCE_RATIO_SPREAD = 0.05


@dataclass(frozen=True)
class RodRatio:
    """The hip-to-knee ratio of rod speeds that keeps the foot under the hip (the
    kinematics only: ``(dL_hip/dθ1)(dθ1/dθ2) / (dL_knee/dθ2)`` along the knee angles of
    a stance), at touchdown, at lift-off, and averaged over the stance's ticks."""

    touchdown: float
    liftoff: float
    mean: float


def stance_rod_ratio(cfg: Config, v_c: float, hops: int = 20) -> RodRatio:
    """:class:`RodRatio` over the steady stances (after 15 hops) at stance command ``v_c``.

    The feed-forward in stance moves the hip valve by this ratio of the knee's command, so
    that both cylinders move as the closed chain (foot held by friction, hip on the beam)
    allows; a valve's rod speed is roughly proportional to its command.
    """
    from drivers.sim.model import moment_arm
    from hopper_rt.kinematics import foot_under_hip

    sim = SimBackend(cfg, drop_height_m=0.05)
    ctrl = FixedCommandHopper(cfg, v_c)
    stances: list[list[float]] = []
    with sim:
        for _ in range(round((hops + 2) * cfg.loop.rate_hz)):
            sim.write(ctrl.command(sim.read()))
            if len(ctrl.touchdowns) > hops:
                break
            if ctrl.in_stance and len(ctrl.touchdowns) > 15:
                if not stances or stances[-1][0] != ctrl.touchdowns[-1]:
                    stances.append([ctrl.touchdowns[-1]])
                stances[-1].append(sim.truth().knee_rad)
        m = sim.model
    d = mujoco.MjData(m)
    g = cfg.rig.geometry
    l1, l2 = g.thigh_length_m, g.shank_length_m

    def ratio(theta2: float) -> float:
        d.qpos[m.joint("hip").qposadr[0]] = foot_under_hip(theta2, l1, l2)
        d.qpos[m.joint("knee").qposadr[0]] = theta2
        e = 1e-6
        turn = (foot_under_hip(theta2 + e, l1, l2) - foot_under_hip(theta2 - e, l1, l2)) / (2 * e)
        return moment_arm(m, d, "hip_cyl", "hip") * turn / moment_arm(m, d, "knee_cyl", "knee")

    knees = [k for st in stances for k in st[1:]]
    return RodRatio(touchdown=float(np.mean([ratio(st[1]) for st in stances])),
                    liftoff=float(np.mean([ratio(st[-1]) for st in stances])),
                    mean=float(np.mean([ratio(k) for k in knees[::3]])))


def steady_map(cfg: Config, commands: list[float], ground: str = "hard",
               hops: int = 30) -> list[SimSteadyPoint]:
    """:func:`hop_at` for each stance command."""
    return [hop_at(cfg, v, ground, hops) for v in commands]
