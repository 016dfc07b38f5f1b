"""One dataclass per log record: what the loop produces and the log stores.

Each record's fields are plain ``int``, ``float``, ``bool`` or ``str``; the logger derives
from them both the binary layout it hands to the writer process and the JSON schema of
the record's MCAP channel, so a field added here shows up everywhere at once. Units are in
the field names.
"""

from __future__ import annotations

from dataclasses import dataclass

FLIGHT = 0  #: StateRecord.phase: foot in the air
STANCE = 1  #: StateRecord.phase: foot on the ground


@dataclass(frozen=True, slots=True)
class StateRecord:
    """The estimated state of one tick (``/state``).

    Attributes
    ----------
    t_s : float
        Sample time on the board's clock.
    phase : int
        0 flight, 1 stance.
    beam_rad, theta1_rad, theta2_rad : float
        Scaled beam angle and relative joint angles.
    hip_height_m, hip_speed_m_s : float
        Hip joint height above the ground surface and its vertical speed (filtered).
    foot_x_m, foot_z_m : float
        Foot contact point relative to the hip joint (x forward, z up).
    foot_height_m : float
        Bottom of the foot above the ground surface (negative: pad compressed).
    leg_length_m : float
        Hip joint to foot contact point.
    theta1_rate_rad_s, theta2_rate_rad_s : float
        Filtered joint rates.
    accel_m_s2 : float
        Scaled accelerometer reading (specific force, up).
    """

    t_s: float
    phase: int
    beam_rad: float
    theta1_rad: float
    theta2_rad: float
    hip_height_m: float
    hip_speed_m_s: float
    foot_x_m: float
    foot_z_m: float
    foot_height_m: float
    leg_length_m: float
    theta1_rate_rad_s: float
    theta2_rate_rad_s: float
    accel_m_s2: float


@dataclass(frozen=True, slots=True)
class CommandRecord:
    """What was written to the valves this tick (``/command``).

    Attributes
    ----------
    hip_v, knee_v : float
        Valve commands after the safety clamps, volts.
    armed : bool
        The arm/enable output.
    v_c : float
        The stance command of the current hop, volts.
    hip_ref_rad, knee_ref_rad : float
        The joint references the controller tracked (shaped, for the hip).
    clamped : bool
        A safety clamp (DAC range or soft stroke limit) changed a command this tick.
    """

    hip_v: float
    knee_v: float
    armed: bool
    v_c: float
    hip_ref_rad: float
    knee_ref_rad: float
    clamped: bool


@dataclass(frozen=True, slots=True)
class TimingRecord:
    """How one tick went, for the ``/loop`` statistics.

    Attributes
    ----------
    lateness_s : float
        Start of the tick's work after its deadline.
    compute_s : float
        Read, control, write and log hand-off.
    overruns : int
        Overruns counted so far.
    """

    lateness_s: float
    compute_s: float
    overruns: int


@dataclass(frozen=True, slots=True)
class HopRecord:
    """One hop, decided at its touchdown (``/hop``).

    Hop ``n`` starts at touchdown ``n``; ``period_s`` is the hop that just ended
    (touchdown ``n-1`` to ``n``) and ``demand_s`` what was asked of it; ``next_demand_s``
    is what the stance starting now aims for, and ``v_c`` its command with its terms
    ``v_c = ff_v + p_v + i_v + offset_v`` (before saturation).

    Attributes
    ----------
    hop : int
        Touchdown count, from 0.
    touchdown_s : float
        Touchdown time on the board's clock.
    period_s, demand_s, error_s : float
        Last hop's period, its demand and ``demand_s - period_s`` (NaN for hop 0).
    next_demand_s : float
        Demanded period of the hop this stance launches (after envelope clipping).
    v_c, ff_v, p_v, i_v, offset_v : float
        Stance command and its feed-forward, proportional, integral and speed-offset
        terms, volts.
    kp_v_per_s, ki_v_per_s : float
        Gains used.
    saturated : bool
        ``v_c`` hit its limit (the model law: or the demand was out of its reach).
    demand_clipped : bool
        The demand was limited to the performance envelope.
    touchdown_speed_m_s : float
        Estimated downward hip speed at this touchdown (the model law's hop state).
    predicted_period_s : float
        The period the law expects of the hop starting now (NaN: the paper law has no
        model).
    law : str
        The hop law that decided: ``paper`` or ``model``.
    reachable : bool
        The law judged ``next_demand_s`` reachable within the ``V_c`` limits from this
        touchdown speed (the paper law, which has no model: its sum did not saturate).
    prepared : bool
        The model law's preview chose ``v_c`` to set up the next hop's demand (``p_v`` is
        its change to the one-hop solution ``ff_v``).
    """

    hop: int
    touchdown_s: float
    period_s: float
    demand_s: float
    error_s: float
    next_demand_s: float
    v_c: float
    ff_v: float
    p_v: float
    i_v: float
    offset_v: float
    kp_v_per_s: float
    ki_v_per_s: float
    saturated: bool
    demand_clipped: bool
    touchdown_speed_m_s: float = float("nan")
    predicted_period_s: float = float("nan")
    law: str = "paper"
    reachable: bool = True
    prepared: bool = False


@dataclass(frozen=True, slots=True)
class ModelRecord:
    """The model law's models after a hop updated them (``/controller/model``).

    Both are quadratics in the stance command ``V`` (volts, without the treadmill offset)
    and the downward touchdown speed ``s`` (m/s), with coefficients in physical units for
    the terms ``1, V, s, V², V s, s²`` (``c0`` .. ``c5``).

    Attributes
    ----------
    hop : int
        The touchdown at which the update was made (it closed hop ``hop - 1``).
    t_s : float
        Its time on the board's clock.
    residual_s : float
        Measured minus predicted period of the hop just closed, before the update.
    weight : float
        The weight the update gave that hop (below 1: Huber down-weighted a wild hop).
    refused : bool
        The updated period model did not rise with ``V`` and ``s``: both models were
        put back to the prior (the coefficients below are the prior's).
    period_c0, period_c1, period_c2, period_c3, period_c4, period_c5 : float
        Period model: s, s/V, s/(m/s), s/V², s/(V m/s), s/(m/s)².
    speed_c0, speed_c1, speed_c2, speed_c3, speed_c4, speed_c5 : float
        Next touchdown speed model: m/s, m/s/V, 1, m/s/V², 1/V, s/m.
    """

    hop: int
    t_s: float
    residual_s: float
    weight: float
    refused: bool
    period_c0: float
    period_c1: float
    period_c2: float
    period_c3: float
    period_c4: float
    period_c5: float
    speed_c0: float
    speed_c1: float
    speed_c2: float
    speed_c3: float
    speed_c4: float
    speed_c5: float


@dataclass(frozen=True, slots=True)
class EventRecord:
    """Something that happened (``/events``).

    Attributes
    ----------
    t_s : float
        Board time of the event.
    kind : str
        ``phase``, ``fault``, ``operator``, ``scenario``, ``overrun``, ``warning`` or
        ``info``.
    text : str
        One line saying what.
    """

    t_s: float
    kind: str
    text: str
