"""The hopping controller: raw sample in, valve command out, one tick at a time.

Deterministic and free of I/O (DESIGN.md): it knows nothing of wall time, files or
drivers; the loop feeds it one :class:`~drivers.base.RawSample` per tick and gets back
the command to write and the records to log. The same config, demand schedule and sample
stream give the same commands bit for bit, which is what replay relies on.

Per tick::

    scale -> sensor checks -> phase (accelerometer in, timeout out) -> estimate
    -> encoder/string-pot agreement
    at touchdown: hop decision V_c (lookup + P + I + offset), demand clipped to envelope
    flight or stance joint commands -> safety clamps -> ValveCommand
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from drivers.base import RawSample, ValveCommand
from drivers.scaling import Scaling
from hopper_rt.config.schema import Config
from hopper_rt.control.estimator import StateEstimator
from hopper_rt.control.hop import HopController, HopGains
from hopper_rt.control.law import HopLaw
from hopper_rt.control.leg import LegController
from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.control.model_law import ModelLaw, ModelLawParams
from hopper_rt.control.phase import LIFTOFF, TOUCHDOWN, Onset, PhaseDetector
from hopper_rt.control.safety import FreezeWatch, Safety
from hopper_rt.demand import DemandSchedule
from hopper_rt.records import (
    FLIGHT,
    STANCE,
    CommandRecord,
    EventRecord,
    HopRecord,
    ModelRecord,
    StateRecord,
)

_NO_EVENTS: tuple[EventRecord, ...] = ()


# Slotted, not frozen: built every tick, and a frozen dataclass sets each field through
# object.__setattr__ (1.2 us against 0.26 us for seven fields). Treat as immutable.
@dataclass(slots=True)
class TickOutput:
    """What one tick produced.

    Attributes
    ----------
    command : ValveCommand
        To write now (the safe command when ``fault`` is set).
    state, command_record : StateRecord or None, CommandRecord
        For ``/state`` and ``/command`` (``state`` is None when the sample was rejected).
    hop : HopRecord or None
        Set at a touchdown.
    events : tuple of EventRecord
        Phase changes, clipped demands, the hop law's warnings.
    fault : str or None
        Why the tick ended in the safe state.
    model : ModelRecord or None
        The model law's models, at a touchdown that updated them.
    """

    command: ValveCommand
    state: StateRecord | None
    command_record: CommandRecord
    hop: HopRecord | None
    events: tuple[EventRecord, ...]
    fault: str | None
    model: ModelRecord | None = None


def make_lookup(cfg: Config) -> SteadyStateLookup:
    """The feed-forward of ``controller.lookup`` (Eq. 20 or a calibration's fit)."""
    lk = cfg.controller.lookup
    return SteadyStateLookup(lk.coefficients, lk.period_min_s, lk.period_max_s)


def make_onset(cfg: Config) -> Onset | None:
    """How ``controller.phase`` dates a touchdown: its :class:`Onset` (``detector =
    "onset"``), or None (``"threshold"``: at the crossing tick)."""
    p = cfg.controller.phase
    if p.detector != "onset":
        return None
    rate = cfg.loop.rate_hz
    return Onset(max(2, round(p.onset_window_s * rate)), max(4, round(p.onset_band_s * rate)),
                 p.onset_band_sd, p.onset_floor_m_s2, p.onset_level_hops,
                 p.onset_contact_height_m)


def make_hop_controller(cfg: Config) -> HopLaw:
    """The hop law ``controller.hop.law`` names, built from the config."""
    h, lk, m = cfg.controller.hop, cfg.controller.lookup, cfg.controller.model

    def offset(speed_m_s: float) -> float:
        if speed_m_s == 0.0:
            return 0.0
        return lk.speed_offset_v + lk.speed_offset_v_per_m_s * abs(speed_m_s)

    gains = HopGains(
        kp_v_per_s=h.kp_v_per_s, ki_v_per_s=h.ki_v_per_s, i_limit_v=h.i_limit_v,
        v_c_min_v=h.v_c_min_v, v_c_max_v=h.v_c_max_v, kp_step=h.kp_step,
        kp_min_v_per_s=h.kp_min_v_per_s, kp_max_v_per_s=h.kp_max_v_per_s,
        adapt_kp=h.adapt_kp, integrate_on_steps=h.integrate_on_steps,
    )
    paper = HopController(make_lookup(cfg), gains, speed_offset=offset)
    if h.law == "model":
        # [controller.model] and ModelLawParams share their field names.
        params = ModelLawParams(**{f.name: getattr(m, f.name)
                                   for f in dataclasses.fields(ModelLawParams)})
        return ModelLaw(make_lookup(cfg), params, h.v_c_min_v, h.v_c_max_v,
                        cfg.rig.scaling.accel.g_m_s2, speed_offset=offset,
                        fallback=paper if m.fallback_to_paper else None)
    return paper


class HopperController:
    """The whole controller stack for one run (see the module docstring).

    Parameters
    ----------
    cfg : Config
        The resolved configuration.
    demand : DemandSchedule
        Demanded period per hop.
    belt_speed_m_s : float
        Treadmill speed at the start (the loop updates :attr:`belt_speed_m_s`).
    law : HopLaw, optional
        The hop law, chosen here and kept for the run (the calibration's transient stage
        gives its dithering one); default the one ``controller.hop.law`` names
        (:func:`make_hop_controller`). Its lookup sets the envelope and the first V_c.
    """

    def __init__(self, cfg: Config, demand: DemandSchedule, belt_speed_m_s: float = 0.0,
                 law: HopLaw | None = None):
        dt = 1.0 / cfg.loop.rate_hz
        self.cfg, self.demand = cfg, demand
        self.scaling = Scaling(cfg.rig.scaling)
        self.safety = Safety(cfg.safety, cfg.rig.scaling.dac.range_v)
        self.freeze_watch = FreezeWatch(cfg.safety)
        self._applied = (0.0, 0.0)  # valve volts in effect since the last sample
        self._last_t_s = -math.inf  # the last sample's board time
        self._flight_since_s: float | None = None  # the last lift-off, or the first sample
        self._flight_timeout_s = cfg.safety.flight_timeout_s
        self.estimator = StateEstimator(cfg.rig, cfg.estimator, dt,
                                        cfg.rig.scaling.accel.g_m_s2)
        p = cfg.controller.phase
        self.phase = PhaseDetector(p.touchdown_accel_m_s2, p.stance_timeout_s,
                                   p.flight_lockout_s, make_onset(cfg))
        self.hop_controller = make_hop_controller(cfg) if law is None else law
        self.lookup = self.hop_controller.lookup
        self.envelope = self._envelope(cfg)
        self.leg = LegController(cfg.controller.flight, cfg.controller.stance, cfg.rig, dt,
                                 p.stance_timeout_s)
        g = cfg.rig.geometry
        home = cfg.rig.home
        # Foot bottom below the hip at the home pose, for the touchdown prediction.
        self._home_drop_m = (g.thigh_length_m * math.cos(home.hip_rad)
                             + g.shank_length_m * math.cos(home.hip_rad + home.knee_rad)
                             + g.foot_radius_m)
        self._g = cfg.rig.scaling.accel.g_m_s2
        self.belt_speed_m_s = belt_speed_m_s
        self.hops = 0
        self.retract_m = 0.0  # how short the leg ends this flight (HopRecord.retract_m)
        self._peak_accel_m_s2 = 0.0  # the largest |accelerometer| since the last touchdown
        self.v_c = self.lookup(self._clip(demand.period_s(0))[0])
        # Bound methods of the per-tick calls, looked up once.
        self._scale, self._check_sample = self.scaling.scale, self.safety.check_sample
        self._check_freeze, self._phase_update = self.freeze_watch.check, self.phase.update
        self._phase_record = self.phase.record
        self._estimate = self.estimator.update

    def _envelope(self, cfg: Config) -> tuple[float, float]:
        """The demands the hop law is given, s: the lookup's envelope, or the model law's
        own range (``[controller.model] envelope = "model"``: it judges each hop's reach
        itself, where the lookup's fit range clipped demands the rig reaches)."""
        h, m = cfg.controller.hop, cfg.controller.model
        if isinstance(self.hop_controller, ModelLaw) and m.envelope == "model":
            return (m.demand_min_s, m.demand_max_s)  # ordered: the config checks it
        return self.lookup.envelope(h.v_c_min_v, h.v_c_max_v)

    def derived_constants(self) -> dict[str, float]:
        """Every constant derived from the config at start-up, by name: the estimator's
        gains, the leg's and the ZVD's, the envelope, the hop law's (its prior), the
        sensor scaling. The log records them (``derived``); replay derives them again and
        names any that differ (:mod:`hopper_rt.derived`)."""
        s = self.scaling
        return {
            "scaling.encoder_lsb_rad": s.encoder_lsb_rad,
            "scaling.stringpot_lsb_v": s.stringpot_lsb_v, "scaling.dac_lsb_v": s.dac_lsb_v,
            **self.estimator.derived(), **self.leg.derived(),
            "envelope.lo_s": self.envelope[0], "envelope.hi_s": self.envelope[1],
            "home_drop_m": self._home_drop_m, "v_c_start_v": self.v_c,
            **self.hop_controller.derived(),
        }

    def _clip(self, period_s: float) -> tuple[float, bool]:
        return self.lookup.clip(period_s, self.envelope)

    def step(self, raw: RawSample) -> TickOutput:
        """One tick (see the module docstring)."""
        s = self._scale(raw)
        if s.t_s < self._last_t_s:  # every time-based rule below assumes time goes on
            return self._safe(f"sensor clock went backwards: {s.t_s:.6f} s after "
                              f"{self._last_t_s:.6f} s", None)
        self._last_t_s = s.t_s
        hip_applied, knee_applied = self._applied
        fault = (self._check_sample(s)
                 or self._check_freeze(raw, hip_applied, knee_applied))
        if fault is not None:
            return self._safe(fault, None)
        accel = s.accel_m_s2 if s.accel_m_s2 >= 0.0 else -s.accel_m_s2
        if accel > self._peak_accel_m_s2:
            self._peak_accel_m_s2 = accel
        event = self._phase_update(s.t_s, s.accel_m_s2)
        phase = self.phase.phase
        fault = self._not_hopping(s.t_s, event, phase)
        if fault is not None:
            return self._safe(fault, None)
        state = self._estimate(s, phase)
        # The detector dates a touchdown, and reads its speed, from the estimates.
        self._phase_record(state.foot_height_m, state.hip_speed_m_s)
        fault = self.safety.check_state(state.foot_height_m)
        if fault is not None:
            return self._safe(fault, state)
        hop, events, model = None, _NO_EVENTS, None
        if event == TOUCHDOWN:
            hop, events, model = self._touchdown(s.t_s, self.phase.touchdown_s,
                                                 -self.phase.onset_speed())
        elif event == LIFTOFF:
            self.leg.shaper_reset(s.theta1_rad)
            events = (EventRecord(s.t_s, "phase", f"lift-off, hop {self.hops - 1}"),)
        belt = self.belt_speed_m_s
        if phase == STANCE:
            joint = self.leg.stance(s.theta1_rad, s.theta2_rad, self.v_c,
                                    s.t_s - self.phase.touchdown_s, belt)
        elif belt != 0.0:
            joint = self.leg.flight(s.theta1_rad, s.theta2_rad,
                                    self._time_to_touchdown(state), belt, self.retract_m)
        elif self.retract_m != 0.0:
            joint = self.leg.flight(s.theta1_rad, s.theta2_rad, retract_m=self.retract_m)
        else:
            joint = self.leg.flight(s.theta1_rad, s.theta2_rad)
        try:
            hip_v, knee_v, clamped = self.safety.clamp(joint.hip_v, joint.knee_v,
                                                       s.theta1_rad, s.theta2_rad)
        except ValueError as err:
            return self._safe(str(err), state)
        command = ValveCommand(hip_v, knee_v, True)
        self._applied = (hip_v, knee_v)
        record = CommandRecord(hip_v, knee_v, True, self.v_c, joint.hip_ref_rad,
                               joint.knee_ref_rad, clamped)
        return TickOutput(command, state, record, hop, events, None, model)

    def _not_hopping(self, t_s: float, event, phase: int) -> str | None:
        """No touchdown ``flight_timeout_s`` after the last lift-off (or the start)."""
        if self._flight_since_s is None or event == LIFTOFF:
            self._flight_since_s = t_s
        if (phase != FLIGHT or not self._flight_timeout_s
                or t_s - self._flight_since_s <= self._flight_timeout_s):
            return None
        return (f"no touchdown for {t_s - self._flight_since_s:.1f} s (limit "
                f"{self._flight_timeout_s:g} s, safety.flight_timeout_s): the leg is not "
                "hopping (resting, held or lifted?)")

    def _time_to_touchdown(self, state: StateRecord) -> float:
        """Ballistic prediction: when the foot, held at the home pose (less the flight's
        retraction), meets the ground (s from now; 0 if it should be there already)."""
        h = state.hip_height_m - self._home_drop_m + self.retract_m
        v = state.hip_speed_m_s
        if h <= 0.0:
            return 0.0
        return (v + math.sqrt(v * v + 2.0 * self._g * h)) / self._g

    def _touchdown(self, t_s: float, touchdown_s: float, speed_m_s: float
                   ) -> tuple[HopRecord, tuple[EventRecord, ...], ModelRecord | None]:
        """Decide, at this tick's time ``t_s``, the stance that began at ``touchdown_s``;
        ``speed_m_s`` is the downward hip speed then."""
        demand, clipped = self._clip(self.demand.period_s(self.hops))
        following = self._clip(self.demand.period_s(self.hops + 1))[0]
        law = self.hop_controller
        hop = law.on_touchdown(touchdown_s, demand, self.belt_speed_m_s, speed_m_s, following,
                               self._peak_accel_m_s2)
        self._peak_accel_m_s2 = 0.0
        if clipped:
            hop = dataclasses.replace(hop, demand_clipped=True)
        self.v_c, self.retract_m = hop.v_c, hop.retract_m
        events = [EventRecord(t_s, "phase", f"touchdown, hop {self.hops}")]
        if clipped:
            asked = self.demand.period_s(self.hops)
            events.append(EventRecord(
                t_s, "warning", f"hop {self.hops}: demand {asked:.3f} s clipped to "
                f"{demand:.3f} s (envelope {self.envelope[0]:.3f}-{self.envelope[1]:.3f} s)"))
        events.extend(law.events)
        self.hops += 1
        return hop, tuple(events), law.model_record

    def _safe(self, fault: str, state: StateRecord | None) -> TickOutput:
        self._applied = (0.0, 0.0)
        record = CommandRecord(0.0, 0.0, False, self.v_c, math.nan, math.nan, True)
        return TickOutput(ValveCommand.safe(), state, record, None, _NO_EVENTS, fault)
