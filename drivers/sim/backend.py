"""The ``sim`` backend: the simulated rig behind the same interfaces as the hardware.

Lockstep: every ``write()`` holds the command for one control period and advances the
physics by exactly ``steps_per_tick`` MuJoCo steps of ``sim.physics_dt_s`` (at the default
1 kHz and 0.5 ms: two). ``read()`` samples the sensors at the current sim time. Per
physics step, each cylinder's force comes from its chamber pressures and rod speed, MuJoCo
steps the multibody and contact dynamics with that force on the cylinder's tendon, and
the hydraulics integrate over the same step with the new rod position and speed.

Sensor models: encoder quantisation (counts), string-pot noise and ADC quantisation,
accelerometer noise and saturation, DAC range and resolution. All noise comes from one
seeded generator, so the same seed and commands give a bit-identical sensor stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.linalg import expm

from drivers.base import Backend, RawSample, State, ValveCommand
from drivers.capabilities import SimulatedPlant
from drivers.errors import DriverError
from drivers.scaling import Scaling
from drivers.sim import model as rig_model
from drivers.sim.hydraulics import CylinderParams, HydraulicActuator, SupplyParams, ValveParams
from hopper_rt.config.schema import Config, GroundPresetConfig, SimNoiseConfig

STATUS_DISARMED = 0x01  #: RawSample.status bit: the valve drivers are not armed
NORMAL_BLOCK = 1024  #: noise normals drawn per numpy call (see SimBackend._normal)
#: The last warning text MuJoCo gave (its default handler prints it and appends it to
#: MUJOCO_LOG.TXT in the current folder; ours keeps it for the fault's message).
_last_mujoco_warning: list[str] = [""]


def _keep_warning(text: str) -> None:
    _last_mujoco_warning[0] = text.strip()


mujoco.set_mju_user_warning(_keep_warning)


# Slotted, not frozen: built every tick when the truth is logged (a frozen dataclass sets
# each of its 22 fields through object.__setattr__). Treat as immutable.
@dataclass(slots=True)
class SimTruth:
    """Ground truth of the simulated rig, for logging and tests (SI units).

    Attributes
    ----------
    t_s : float
        Sim time.
    hip_height_m : float
        True height of the hip joint above the ground surface at rest (world z).
    hip_speed_m_s : float
        True vertical speed of the hip joint (positive up).
    hip_x_m : float
        Horizontal position of the hip joint (world x).
    foot_height_m : float
        Height of the bottom of the foot above the ground surface (negative: pressed in).
    foot_force_n : float
        Normal contact force on the foot.
    foot_x_m : float
        Horizontal position of the foot sphere's centre (world x).
    foot_speed_x_m_s : float
        Horizontal speed of the foot's lowest point, the contact point (the sphere rolls
        as the shank turns): on the belt in stance, this speed less the belt's is the slip.
    beam_rad : float
        True beam angle from level.
    hip_rad : float
        True hip joint angle θ1, the thigh relative to the hip body.
    knee_rad : float
        True knee joint angle θ2, the shank relative to the thigh.
    foot_spring_m : float
        Compression of the compliant foot pad's spring.
    hip_cyl_m : float
        Rod extension of the hip cylinder from fully retracted.
    knee_cyl_m : float
        Rod extension of the knee cylinder from fully retracted.
    hip_a_pa : float
        Hip cylinder chamber A (cap side, extends it) gauge pressure.
    hip_b_pa : float
        Hip cylinder chamber B (rod side, retracts it) gauge pressure.
    knee_a_pa : float
        Knee cylinder chamber A (cap side, extends it) gauge pressure.
    knee_b_pa : float
        Knee cylinder chamber B (rod side, retracts it) gauge pressure.
    ground_stiffness_n_m : float
        Stiffness of the current ground.
    ground_damping_n_s_m : float
        Damping of the current ground.
    ground : str
        Name of the current ground: `hard`, `soft` or `custom`.
    belt_speed_m_s : float
        Treadmill belt speed (positive: the surface moves towards +x).
    """

    t_s: float
    hip_height_m: float
    hip_speed_m_s: float
    hip_x_m: float
    foot_height_m: float
    foot_force_n: float
    foot_x_m: float
    foot_speed_x_m_s: float
    beam_rad: float
    hip_rad: float
    knee_rad: float
    foot_spring_m: float
    hip_cyl_m: float
    knee_cyl_m: float
    hip_a_pa: float
    hip_b_pa: float
    knee_a_pa: float
    knee_b_pa: float
    ground_stiffness_n_m: float
    ground_damping_n_s_m: float
    ground: str
    belt_speed_m_s: float


@dataclass(frozen=True)
class LegState:
    """A state of the rig to restart the sim from (:meth:`SimBackend.restart`): what the
    rig's sensors measure (angles in rad, rates in rad/s) and the recent valve commands
    (one a tick, oldest first), which set the spools."""

    beam_rad: float
    beam_rate_rad_s: float
    hip_rad: float
    hip_rate_rad_s: float
    knee_rad: float
    knee_rate_rad_s: float
    recent_commands: tuple[ValveCommand, ...]


class AccelMount:
    """An accelerometer on a resonant mount: it rings at touchdown.

    The sensor's deflection ``y`` on a mount of natural frequency ω and damping ratio ζ,
    driven by the body's acceleration ``a``: ``ÿ + 2 ζ ω ẏ + ω² y = -a``; the sensor reads
    ``a + ÿ = -ω² y - 2 ζ ω ẏ`` (m/s²), which is ``a`` at rest and rings after a jump.
    Stepped once a control tick with ``a`` held (exact zero-order-hold discretisation).
    """

    def __init__(self, freq_hz: float, damping: float, dt_s: float) -> None:
        w = 2.0 * np.pi * freq_hz
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * damping * w]])
        b = np.array([0.0, -1.0])
        self._ad = expm(a * dt_s)
        self._bd = np.linalg.solve(a, (self._ad - np.eye(2)) @ b)
        self._c = np.array([-w * w, -2.0 * damping * w])
        self._x = np.zeros(2)

    @classmethod
    def from_config(cls, noise: SimNoiseConfig, dt_s: float) -> AccelMount | None:
        """The configured mount, or None for a rigid one (``accel_mount_hz = 0``)."""
        if noise.accel_mount_hz <= 0.0:
            return None
        return cls(noise.accel_mount_hz, noise.accel_mount_damping, dt_s)

    def settle(self, accel_m_s2: float) -> None:
        """Start at rest under ``accel_m_s2``: ``y = -a / ω²``."""
        self._x = np.array([accel_m_s2 / self._c[0], 0.0])

    def step(self, accel_m_s2: float) -> None:
        """Advance one tick with the body's acceleration held."""
        self._x = self._ad @ self._x + self._bd * accel_m_s2

    def output(self) -> float:
        """What the sensor reads now, m/s²."""
        return float(self._c @ self._x)


def _actuator(cfg: Config, dt: float, x0: float) -> HydraulicActuator:
    h = cfg.sim.hydraulics
    v, c = h.valve, h.cylinder
    return HydraulicActuator(
        valve=ValveParams(v.rated_flow_m3_s, v.rated_drop_pa, v.spool_freq_hz,
                          v.spool_damping, v.null_leak_m3_s_pa, v.null_bias),
        cylinder=CylinderParams(c.bore_m, c.rod_m, c.stroke_m, c.dead_volume_m3,
                                c.coulomb_n, c.viscous_n_s_m, c.cross_leak_m3_s_pa),
        supply=SupplyParams(h.supply_pa, h.tank_pa, h.bulk_modulus_pa, h.relief_pa),
        dt_s=dt,
        x0_m=x0,
    )


class SimBackend(Backend):
    """The simulated rig (see the module docstring).

    Parameters
    ----------
    config : Config
        The resolved configuration (``rig``, ``sim``, ``loop``).
    seed : int, optional
        Noise seed; default ``sim.seed``.
    ground : {"hard", "soft"}, optional
        Initial ground; default ``sim.ground.initial``.
    belt_speed_m_s, drop_height_m : float, optional
        Initial belt speed and foot clearance; defaults from ``sim``.
    """

    name = "sim"
    plant_on_wall_clock = False  # stepped once a tick: a stall of the loop only pauses it
    provides = (SimulatedPlant,)
    topics = ("/sim/truth",)

    @classmethod
    def lockstep_options(cls) -> dict:
        return {}  # always stepped by the loop: lockstep needs nothing more

    def __init__(self, config: Config, *, seed: int | None = None, ground: str | None = None,
                 belt_speed_m_s: float | None = None, drop_height_m: float | None = None):
        super().__init__()
        self.config = config
        self.seed = config.sim.seed if seed is None else seed
        self._initial_ground = config.sim.ground.initial if ground is None else ground
        self._belt = config.sim.belt_speed_m_s if belt_speed_m_s is None else belt_speed_m_s
        self._drop = config.sim.drop_height_m if drop_height_m is None else drop_height_m
        self._unstable: str | None = None  # why the physics is gone, once it is
        period = 1.0 / config.loop.rate_hz
        steps = period / config.sim.physics_dt_s
        self.steps_per_tick = round(steps)
        if self.steps_per_tick < 1 or abs(steps - self.steps_per_tick) > 1e-9:
            raise DriverError(
                f"sim: the control period {period:g} s is not a whole number of physics "
                f"steps of sim.physics_dt_s = {config.sim.physics_dt_s:g} s"
            )
        self._period_s = period
        self.scaling = Scaling(config.rig.scaling)
        self._per_volt = 1.0 / config.rig.scaling.dac.range_v
        self.noise_scale = 1.0

    # lifecycle -------------------------------------------------------------------------
    def _configure(self) -> None:
        cfg = self.config
        m = self.model = rig_model.build_model(cfg)
        d = self.data = mujoco.MjData(m)
        self._index(m)
        d.qpos[self._q_hip] = cfg.rig.home.hip_rad
        d.qpos[self._q_knee] = cfg.rig.home.knee_rad
        rig_model.beam_angle_for_clearance(m, d, self._drop)
        mujoco.mj_forward(m, d)
        dt = m.opt.timestep
        self.hydraulics = (
            _actuator(cfg, dt, self._extension(0)),
            _actuator(cfg, dt, self._extension(1)),
        )
        self.set_ground(self._initial_ground)
        self.set_belt_speed(self._belt)
        self._rng = np.random.default_rng(self.seed)
        self._normals: list[float] = []
        self._pot_noise_v = cfg.sim.noise.stringpot_v
        self._accel_noise_m_s2 = cfg.sim.noise.accel_m_s2
        self._seq = 0
        mujoco.mj_forward(m, d)
        self._mount = AccelMount.from_config(cfg.sim.noise, 1.0 / cfg.loop.rate_hz)
        if self._mount is not None:
            self._mount.settle(self._true_accel())

    def _index(self, m: mujoco.MjModel) -> None:
        self._q_beam = m.joint("beam").qposadr[0]
        self._q_hip = m.joint("hip").qposadr[0]
        self._q_knee = m.joint("knee").qposadr[0]
        self._q_foot = m.joint("foot_spring").qposadr[0]
        self._ground_joint = m.joint("ground").id
        self._ground_dof = m.joint("ground").dofadr[0]
        self._belt_geom = m.geom("belt").id
        self._tendons = (m.tendon("hip_cyl").id, m.tendon("knee_cyl").id)
        self._stroke_low = tuple(float(m.tendon_range[t][0]) for t in self._tendons)
        self._sensor = {name: m.sensor(name).adr[0] for name in
                        ("imu", "foot_touch", "hip_pos", "hip_vel", "foot_pos", "foot_vel",
                         "foot_angvel")}
        self._foot_radius = float(m.geom("foot").size[0])
        a = self._sensor  # truth()'s sensordata indices, in SimTruth's order
        self._truth_sensors = (a["hip_pos"] + 2, a["hip_vel"] + 2, a["hip_pos"],
                               a["foot_pos"] + 2, a["foot_touch"], a["foot_pos"],
                               a["foot_vel"], a["foot_angvel"] + 1)

    def _activate(self) -> None:
        pass

    # per tick ----------------------------------------------------------------------------
    def _normal(self) -> float:
        """The noise stream's next standard normal. Drawn a block at a time (one numpy call
        costs what a block's list does): the same values in the same order as one
        ``standard_normal()`` call each, so a seed gives the trajectory it always gave."""
        if not self._normals:
            self._normals = self._rng.standard_normal(NORMAL_BLOCK).tolist()
            self._normals.reverse()  # popped from the end: first drawn, first used
        return self._normals.pop()

    def _read(self) -> RawSample:
        d, s = self.data, self.scaling
        noise = self.noise_scale
        q = d.qpos.tolist()  # one conversion, not a numpy scalar per joint
        hip, knee = s.encoder_counts(q[self._q_hip], q[self._q_knee])
        pot_v = s.stringpot_volts(q[self._q_beam])
        pot_v += noise * self._pot_noise_v * self._normal()
        accel = self._true_accel() if self._mount is None else self._mount.output()
        accel += noise * self._accel_noise_m_s2 * self._normal()
        status = 0 if self.last_command.armed else STATUS_DISARMED
        # board_time_us, seq, hip, knee, string pot, accelerometer, status (positional:
        # this runs every tick).
        sample = RawSample(round(d.time * 1e6), self._seq & 0xFFFFFFFF, hip, knee,
                           s.stringpot_counts(pot_v), s.accel_counts(accel), status)
        self._seq += 1
        return sample

    def _write(self, command: ValveCommand) -> None:
        if self._unstable is not None:  # no plant left to step: only the safe command
            if command != ValveCommand.safe():  # is taken, and has nothing to move
                raise DriverError(self._unstable)
            return
        self._advance(self._valve_inputs(command))

    def _advance(self, u: tuple[float, float]) -> None:
        """One control period: ``steps_per_tick`` physics steps with the command held.

        Each step updates the chamber pressures with the rod speed MuJoCo has just
        integrated, then applies the new force for the next step (a symplectic-Euler
        coupling: explicit coupling of a stiff hydraulic spring would gain energy).
        ``mj_step1``/``mj_step2`` split MuJoCo's step so the force is set in between.
        """
        m, d = self.model, self.data
        (t_hip, t_knee), (act_hip, act_knee) = self._tendons, self.hydraulics
        low_hip, low_knee = self._stroke_low
        ctrl = d.ctrl
        u_hip, u_knee = u
        started = d.time
        last = self.steps_per_tick - 1
        for i in range(self.steps_per_tick):
            # Two list conversions, not four numpy scalars (this runs every physics step).
            length, velocity = d.ten_length.tolist(), d.ten_velocity.tolist()
            ctrl[:2] = (act_hip.step(u_hip, length[t_hip] - low_hip, velocity[t_hip]),
                        act_knee.step(u_knee, length[t_knee] - low_knee, velocity[t_knee]))
            mujoco.mj_step2(m, d)
            if i < last:
                mujoco.mj_step1(m, d)
        # A full forward pass, so read() and truth() (acceleration and contact sensors
        # included) describe the state now, and the next step may start with mj_step2.
        mujoco.mj_forward(m, d)
        # A bad state makes MuJoCo reset the data, time included: time that did not move
        # on by the period is the cheap sign (reading its warning counters costs 7 us).
        if not d.time > started + 0.5 * self._period_s:
            said, _last_mujoco_warning[0] = _last_mujoco_warning[0] or "its time stopped", ""
            self._unstable = (
                f"sim: the physics went unstable (MuJoCo: {said}) and reset itself: a "
                "stiffness, damping or step in the config is beyond what sim.physics_dt_s "
                f"= {m.opt.timestep:g} s integrates")
            raise DriverError(self._unstable)
        if self._mount is not None:
            self._mount.step(self._true_accel())

    # restarts mid-run (hopper-rt identify) -----------------------------------------------
    def restart(self, state: LegState) -> None:
        """Put the rig in ``state``, as if it had run to there: the beam and leg joints at
        the measured angles and rates (the hip kept level by the parallelogram, the beam's
        flex at rest), the foot pad and the ground plate at rest under their weight, each
        valve's spool where its command history leaves it, and the chamber pressures as a
        fresh actuator starts them (zero net force on the rod, about mid-supply: a flight's
        loads on the rods are small against the 3 kN the supply can make)."""
        self._require(State.ACTIVE, "restart")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        level = m.joint("hip_level")
        held = any(m.eq(i).name == "parallelogram" for i in range(m.neq))
        for joint, q, rate in (("beam", state.beam_rad, state.beam_rate_rad_s),
                               ("hip", state.hip_rad, state.hip_rate_rad_s),
                               ("knee", state.knee_rad, state.knee_rate_rad_s)):
            j = m.joint(joint)
            d.qpos[j.qposadr[0]], d.qvel[j.dofadr[0]] = q, rate
        if held:
            d.qpos[level.qposadr[0]] = -state.beam_rad
            d.qvel[level.dofadr[0]] = -state.beam_rate_rad_s
        mujoco.mj_forward(m, d)
        for name in ("foot_spring", "ground"):  # springs at rest under their loads
            j = m.joint(name)
            k = float(m.jnt_stiffness[j.id])
            if k > 0.0:
                d.qpos[j.qposadr[0]] = (float(m.qpos_spring[j.qposadr[0]])
                                        - float(d.qfrc_bias[j.dofadr[0]]) / k)
        mujoco.mj_forward(m, d)
        for i, act in enumerate(self.hydraulics):
            act.reset(min(max(self._extension(i), 0.0), act.cylinder.stroke_m))
        inputs = [self._valve_inputs(c) for c in state.recent_commands]
        for i, act in enumerate(self.hydraulics):
            act.settle_spool([u[i] for u in inputs for _ in range(self.steps_per_tick)])
        if self._mount is not None:
            self._mount.settle(self._true_accel())
        self._unstable = None

    def _valve_inputs(self, command: ValveCommand) -> tuple[float, float]:
        """The normalised valve inputs of a command (each tick's, and a restart's spool
        history): the DAC quantises and clamps; the valve amplifier maps +/-range_v to
        +/-1; disarmed, the valves are at null."""
        if not command.armed:
            return (0.0, 0.0)
        s = self.scaling
        return (s.dac_volts(s.dac_code(command.hip_v)) * self._per_volt,
                s.dac_volts(s.dac_code(command.knee_v)) * self._per_volt)

    def readings(self) -> tuple[float, float, float, float]:
        """What the sensors would read without noise or quantisation: hip and knee angles
        (rad), beam angle (rad) and the accelerometer (m/s^2, its mount included)."""
        q = self.data.qpos
        accel = self._true_accel() if self._mount is None else self._mount.output()
        return (float(q[self._q_hip]), float(q[self._q_knee]), float(q[self._q_beam]), accel)

    # sim controls --------------------------------------------------------------------
    def set_ground(self, ground: str | GroundPresetConfig) -> None:
        """Switch the ground: ``"hard"``, ``"soft"`` or a preset with physical units."""
        preset = getattr(self.config.sim.ground, ground) if isinstance(ground, str) else ground
        self.ground_name = ground if isinstance(ground, str) else "custom"
        m = self.model
        m.jnt_stiffness[self._ground_joint] = preset.stiffness_n_m
        m.dof_damping[self._ground_dof] = preset.damping_n_s_m
        m.geom_friction[self._belt_geom][0] = preset.friction
        m.geom_friction[m.geom("foot").id][0] = preset.friction
        self.ground = preset

    def set_belt_speed(self, speed_m_s: float) -> None:
        """Treadmill belt speed, m/s (positive moves the surface towards +x)."""
        # MuJoCo skips surface velocities unless the model's flag says it has some.
        self.model.flg_surfacevel = True
        self.model.geom_surfacevel[self._belt_geom][:3] = (speed_m_s, 0.0, 0.0)
        self.belt_speed_m_s = float(speed_m_s)

    def set_noise(self, scale: float) -> None:
        """Scale every sensor noise (0 turns it off, 1 is the configured level)."""
        self.noise_scale = float(scale)

    # readouts ------------------------------------------------------------------------
    def _true_accel(self) -> float:
        """The accelerometer's axis (the hip body's z) reading of a rigid mount, m/s²."""
        return float(self.data.sensordata[self._sensor["imu"] + 2])

    def _extension(self, i: int) -> float:
        return float(self.data.ten_length[self._tendons[i]]) - self._stroke_low[i]

    def hip_height(self) -> float:
        """Hip joint height above the ground surface, m."""
        return float(self.data.sensordata[self._sensor["hip_pos"] + 2])

    def foot_force(self) -> float:
        """Normal contact force on the foot, N."""
        return float(self.data.sensordata[self._sensor["foot_touch"]])

    def touch(self) -> bool:
        """Whether the foot is in contact with the ground."""
        return self.foot_force() > 0.0

    def truth(self) -> SimTruth:
        """The full ground truth at the current sim time."""
        d = self.data
        # List conversions, then plain Python floats: indexing numpy arrays one value at a
        # time costs more than the whole record (this runs every logged tick); the fields
        # positionally, in SimTruth's order (keywords cost a third more here).
        sd, q, length = d.sensordata.tolist(), d.qpos.tolist(), d.ten_length.tolist()
        hip_z, hip_vz, hip_x, foot_z, touch, foot_x, foot_vx, foot_wy = self._truth_sensors
        (t_hip, t_knee), (low_hip, low_knee) = self._tendons, self._stroke_low
        hip, knee = self.hydraulics
        r = self._foot_radius
        return SimTruth(
            d.time, sd[hip_z], sd[hip_vz], sd[hip_x], sd[foot_z] - r, sd[touch], sd[foot_x],
            # The contact point's speed: the centre's plus ω × (0, 0, -r).
            sd[foot_vx] - r * sd[foot_wy],
            q[self._q_beam], q[self._q_hip], q[self._q_knee], q[self._q_foot],
            length[t_hip] - low_hip, length[t_knee] - low_knee,
            hip.pa_pa, hip.pb_pa, knee.pa_pa, knee.pb_pa,
            self.ground.stiffness_n_m, self.ground.damping_n_s_m, self.ground_name,
            self.belt_speed_m_s,
        )
