"""One dataclass per log record: what the loop produces and the log stores.

Each record's fields are plain ``int``, ``float``, ``bool`` or ``str``; the logger derives
from them both the binary layout it hands to the writer process and the JSON schema of
the record's MCAP channel, so a field added here shows up everywhere at once. Units are in
the field names.
"""

from __future__ import annotations

from dataclasses import dataclass, field

FLIGHT = 0  #: StateRecord.phase: foot in the air
STANCE = 1  #: StateRecord.phase: foot on the ground


# Slotted, not frozen: built every tick, and a frozen dataclass sets each field through
# object.__setattr__ (1.2 us against 0.26 us for seven fields). Treat as immutable.
@dataclass(slots=True)
class StateRecord:
    """The estimated state of one tick (``/state``).

    Attributes
    ----------
    t_s : float
        Sample time on the board's clock.
    phase : int
        Gait phase from the touchdown and lift-off detector: 0 flight, 1 stance.
    beam_rad : float
        Scaled beam angle from level, from the string potentiometer.
    theta1_rad : float
        Hip joint angle (θ1) of the thigh relative to the level hip body, from the encoder.
    theta2_rad : float
        Knee joint angle (θ2) of the shank relative to the thigh, from the encoder.
    hip_height_m : float
        Filtered hip joint height above the ground surface (string-pot height corrected
        by the accelerometer in the Kalman filter).
    hip_speed_m_s : float
        Filtered vertical speed of the hip joint (positive up), from the same filter.
    foot_x_m : float
        Forward position of the foot contact point relative to the hip joint.
    foot_z_m : float
        Vertical position of the foot contact point relative to the hip joint (up
        positive, so negative below the hip).
    foot_height_m : float
        Bottom of the foot above the ground surface (negative: pad compressed).
    leg_length_m : float
        Straight-line distance from the hip joint to the foot contact point.
    theta1_rate_rad_s : float
        Hip joint rate: low-pass filtered encoder difference of θ1.
    theta2_rate_rad_s : float
        Knee joint rate: low-pass filtered encoder difference of θ2.
    accel_m_s2 : float
        Scaled accelerometer reading: specific force along the hip body's vertical axis,
        up positive (+g at rest), unfiltered.
    """

    t_s: float
    phase: int = field(metadata={"enum": {FLIGHT: "FLIGHT", STANCE: "STANCE"}})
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


# Slotted, not frozen: built every tick, and a frozen dataclass sets each field through
# object.__setattr__ (1.2 us against 0.26 us for seven fields). Treat as immutable.
@dataclass(slots=True)
class CommandRecord:
    """What was written to the valves this tick (``/command``).

    Attributes
    ----------
    hip_v : float
        Hip valve command after the safety clamps (0 in the safe state).
    knee_v : float
        Knee valve command after the safety clamps (0 in the safe state).
    armed : bool
        The arm/enable output; False (the safe state) nulls the valve drivers.
    v_c : float
        Stance command of the current hop, decided at its touchdown and held on the knee
        valve through the stance.
    hip_ref_rad : float
        Hip angle reference the controller tracked: in flight the shaped home angle (plus
        the foot sweep on a moving belt), in stance the angle that keeps the foot under
        the hip or on its belt path (NaN in the safe state).
    knee_ref_rad : float
        Knee angle reference: in flight the home angle (the sweep's on a moving belt); in
        stance, with the knee valve held at `v_c`, the measured knee angle (NaN in the
        safe state).
    clamped : bool
        A safety clamp (DAC range or soft stroke limit) changed a command this tick; also
        True in the safe state.
    """

    hip_v: float
    knee_v: float
    armed: bool
    v_c: float
    hip_ref_rad: float
    knee_ref_rad: float
    clamped: bool


# Slotted, not frozen: built every tick, and a frozen dataclass sets each field through
# object.__setattr__ (1.2 us against 0.26 us for seven fields). Treat as immutable.
@dataclass(slots=True)
class TimingRecord:
    """How one tick went, for the ``/loop`` statistics.

    Attributes
    ----------
    lateness_s : float
        How late the tick's work started after its deadline (0 in lockstep).
    compute_s : float
        Time the tick's work took: read, control, valve write and log hand-off.
    overruns : int
        Number of overruns counted so far in the run, this tick included.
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
        Touchdown count, from 0: the index of the hop starting at this touchdown.
    touchdown_s : float
        Touchdown time on the board's clock, s: the instant the detector dates it at (its
        onset, before the tick that decided it; ``controller.phase``).
    period_s : float
        Measured period of the hop that just ended, previous touchdown to this one (NaN
        for hop 0).
    demand_s : float
        Period that was demanded of the hop that just ended (NaN for hop 0).
    error_s : float
        Tracking error of the hop that just ended, `demand_s - period_s`, positive when
        the hop was too short (NaN for hop 0).
    next_demand_s : float
        Demanded period of the hop this stance launches (after envelope clipping).
    v_c : float
        Stance command held through the stance starting now, clamped to the command
        limits.
    ff_v : float
        Feed-forward term of `v_c`: the steady-state lookup at the new demand (model law:
        the model's one-hop solution).
    p_v : float
        Proportional term of `v_c`, 0 at hop 0 (model law: the preview's change to
        `ff_v`).
    i_v : float
        Integral term of `v_c`, the gain times the summed errors (0 for the model law).
    offset_v : float
        Treadmill speed offset added to `v_c` for the belt speed (0 without one).
    kp_v_per_s : float
        Proportional gain used for this command, after adaptation (0 for the model law).
    ki_v_per_s : float
        Integral gain used for this command (0 for the model law).
    saturated : bool
        `v_c` hit its limit (the model law: or the demand was out of its reach).
    demand_clipped : bool
        The demand was limited to the performance envelope.
    touchdown_speed_m_s : float
        Estimated downward hip speed at this touchdown's instant, m/s (the model law's hop
        state).
    predicted_period_s : float
        Period the model law expects of the hop starting now with this `v_c` (NaN: the
        paper law has no model).
    law : str
        Name of the hop law that decided: `paper` or `model` (`dither` in calibration
        runs).
    reachable : bool
        The law judged `next_demand_s` reachable within the command limits from this
        touchdown speed (the paper law, which has no model: its sum did not saturate).
    prepared : bool
        The model law's preview chose `v_c` to set up the next hop's demand (`p_v` is its
        change to the one-hop solution `ff_v`).
    retract_m : float
        How much shorter than the home pose the leg is held at the end of the flight of
        the hop starting now, m (the model law's preview; 0: the home pose).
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
    retract_m: float = 0.0


@dataclass(frozen=True, slots=True)
class ModelRecord:
    """The model law's models after a hop updated them (``/controller/model``).

    Both are hinged quadratics in the stance command ``V`` (volts, without the treadmill offset)
    and the downward touchdown speed ``s`` (m/s), with coefficients in physical units for
    the terms ``1, V, s, V², V s, s²`` and the hinge ``max(0, -V)`` (``c0`` .. ``c6``).

    Attributes
    ----------
    hop : int
        Touchdown count at which the update was made (it closed hop `hop - 1`).
    t_s : float
        Time of that touchdown on the board's clock.
    residual_s : float
        Measured minus predicted period of the hop just closed, before the update.
    weight : float
        Dimensionless weight the update gave that hop (below 1: Huber down-weighted a
        wild hop; 0: the hop left the information singular).
    refused : bool
        The updated period model did not rise with V and s (or the update was singular):
        both models were put back to the prior, and the logged coefficients are the prior's.
    period_c0 : float
        Period model's constant coefficient, in s.
    period_c1 : float
        Period model's coefficient of V, in s/V.
    period_c2 : float
        Period model's coefficient of s, in s/(m/s).
    period_c3 : float
        Period model's coefficient of V², in s/V².
    period_c4 : float
        Period model's coefficient of V s, in s/(V m/s).
    period_c5 : float
        Period model's coefficient of s², in s/(m/s)².
    period_c6 : float
        Period model's coefficient of the hinge ``max(0, -V)``, in s/V.
    speed_c0 : float
        Next-touchdown-speed model's constant coefficient, in m/s.
    speed_c1 : float
        Next-touchdown-speed model's coefficient of V, in m/s/V.
    speed_c2 : float
        Next-touchdown-speed model's coefficient of s, dimensionless.
    speed_c3 : float
        Next-touchdown-speed model's coefficient of V², in m/s/V².
    speed_c4 : float
        Next-touchdown-speed model's coefficient of V s, in 1/V.
    speed_c5 : float
        Next-touchdown-speed model's coefficient of s², in s/m.
    speed_c6 : float
        Next-touchdown-speed model's coefficient of the hinge ``max(0, -V)``, in m/s/V.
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
    period_c6: float
    speed_c0: float
    speed_c1: float
    speed_c2: float
    speed_c3: float
    speed_c4: float
    speed_c5: float
    speed_c6: float


@dataclass(frozen=True, slots=True)
class EventRecord:
    """Something that happened (``/events``).

    Attributes
    ----------
    t_s : float
        Board time of the event.
    kind : str
        Category of the event: `phase`, `fault`, `operator`, `scenario`, `overrun`,
        `warning` or `info`.
    text : str
        One line of text saying what happened.
    """

    t_s: float
    kind: str
    text: str
