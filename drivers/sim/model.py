"""The MuJoCo model of the rig, built from the config.

The rig of the paper's Fig. 8 in the x-z plane (all hinges about -y, so positive angles
swing forward or up):

- ``beam``: a 2 m aluminium box beam on a hinge at the pivot; its far end carries the
  hip, which therefore rides on an arc;
- ``hip``: the hip body (valves, manifold, housings) on the beam end, kept level by a
  parallelogram (an equality constraint holds the fixed tendon ``hip_pitch``, the sum
  of the beam's and the hip's joint angles, at zero), with the accelerometer site above
  the hip joint. Were it rigid on the beam, it would tilt
  with the beam and swing the stiff leg's foot sideways by leg length times the beam's
  swing (about 2 cm a stance), scuffing away half of every hop in friction;
- ``thigh`` (link 1) on the ``hip`` hinge (θ1), ``shank`` (link 2) on the ``knee`` hinge
  (θ2), both relative angles as the encoders measure them;
- ``foot``: the contact sphere at the end of the shank;
- ``foot_pad``: the compliant foot (Table 2: about 10000 N/m), a small mass on a
  vertical spring under the contact point. The rig's hip has no horizontal freedom (the
  beam), so a spring along a tilted shank would drag the foot sideways on the ground at
  every compression and dissipate half the hop in friction; the foot's rubber compresses
  along the contact normal, and that is what the pad models;
- ``ground``: a plate on a vertical slide joint under the pad, whose spring and damper
  *are* the ground stiffness and damping in N/m and N s/m: a padded floor is a compliant
  layer, and a joint spring states its stiffness in physical units, where MuJoCo's
  contact softness (solref/solimp) would scale with the effective mass. The sphere-pad
  contact itself is made stiff. The pad's top geom moves its surface at the belt speed
  (``geom_surfacevel``): the treadmill, with no extra bodies.
- Options (``[sim.beam]``, ``[sim.foot]``): the beam in 2-3 segments joined by bending
  springs; the hip rigid on the beam (no parallelogram); the foot's spring along the
  shank instead of under the contact; sideways give of the pad (a horizontal spring).
- Each hydraulic cylinder is a spatial tendon between its base site and its rod-eye site:
  the tendon length is the cylinder length, its rate the rod speed, and a motor on the
  tendon applies the cylinder force, which MuJoCo maps to joint torques through the leg's
  geometry. The tendon's range is the stroke: end stops are MuJoCo limit constraints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco

from hopper_rt.config.schema import Config, CylinderMountConfig
from hopper_rt.errors import ConfigError

#: Mass of the ground plate, kg: the moving part of a padded floor under the foot.
GROUND_PLATE_KG = 0.5


@dataclass(frozen=True)
class RigMasses:
    """Masses derived from the config, kg."""

    beam: float
    hip_body: float


def rig_masses(cfg: Config) -> RigMasses:
    """The beam's mass from its box section, and the hip body's as what the total leaves.

    Table 2's total of 18 kg is read as the mass the foot carries: NOTES.md's 0.133 s
    stance is half the period of 18 kg on 10000 N/m. A uniform beam pivoting at one end
    weighs on its far end with a third of its mass (its inertia m L²/3 over L²), so the
    hip body is ``total - links - foot - beam / 3``.
    """
    m = cfg.rig.mass
    inner = m.beam_width_m - 2.0 * m.beam_wall_m
    area = m.beam_width_m**2 - inner**2
    beam = m.beam_density_kg_m3 * area * cfg.rig.geometry.beam_length_m
    hip = m.total_kg - beam / 3.0 - m.thigh_kg - m.shank_kg - m.foot_kg
    if hip <= 0.0:
        raise ConfigError(
            f"rig.mass.total_kg = {m.total_kg:g}: must exceed the links, foot and a third "
            "of the beam "
            f"({m.total_kg - hip:.3f} kg)"
        )
    return RigMasses(beam=beam, hip_body=hip)


def _rod_inertia(mass: float, length: float) -> str:
    i = mass * length * length / 12.0
    return f"{i:.6g} {i:.6g} {mass * 1e-4:.6g}"


def _site(name: str, x: float, z: float) -> str:
    return f'<site name="{name}" pos="{x:.6g} 0 {z:.6g}" size="0.008"/>'


def _mount_sites(prefix: str, mount: CylinderMountConfig) -> tuple[str, str]:
    return (_site(f"{prefix}_base", mount.base_x_m, mount.base_z_m),
            _site(f"{prefix}_rod", mount.rod_x_m, mount.rod_z_m))


def build_xml(cfg: Config, tendon_ranges: dict[str, tuple[float, float]] | None = None) -> str:
    """The rig's MJCF. ``tendon_ranges`` (cylinder name -> min, max length in m) sets the
    strokes; without it the tendons are unlimited (used once to measure home lengths)."""
    g, mass = cfg.rig.geometry, cfg.rig.mass
    masses = rig_masses(cfg)
    h = cfg.sim.hydraulics
    hip_base, hip_rod = _mount_sites("hip_cyl", h.hip_mount)
    knee_base, knee_rod = _mount_sites("knee_cyl", h.knee_mount)
    dt, tc = cfg.sim.physics_dt_s, cfg.sim.softness_timeconst_s
    ground = getattr(cfg.sim.ground, cfg.sim.ground.initial)
    L, n = g.beam_length_m, cfg.sim.beam.segments
    ranges = tendon_ranges or {}

    def tendon(name: str) -> str:
        lim = ranges.get(name)
        # Stiff end stops (sim.softness_timeconst_s) so the rod cannot tunnel past them.
        attrs = (f'limited="true" range="{lim[0]:.9g} {lim[1]:.9g}" '
                 f'solreflimit="{tc:.9g} 1"') if lim else ""
        return (f'<spatial name="{name}" {attrs} width="0.006">'
                f'<site site="{name}_base"/><site site="{name}_rod"/></spatial>')

    return f"""
<mujoco model="hopper-rig">
  <compiler angle="radian" autolimits="true"/>
  <!-- impratio and elliptic cones: stiff friction, so a loaded foot does not creep -->
  <option timestep="{dt:.9g}" integrator="implicitfast" gravity="0 0 -9.81" cone="elliptic"
          impratio="10"/>
  <default>
    <geom contype="0" conaffinity="0" density="0"/>
    <joint solreflimit="{tc:.9g} 1"/>
  </default>
  <worldbody>
    <body name="ground" pos="0 0 0">
      <joint name="ground" type="slide" axis="0 0 1" range="-0.1 0.01"
             stiffness="{ground.stiffness_n_m:.9g}" damping="{ground.damping_n_s_m:.9g}"/>
      <inertial pos="0 0 -0.04" mass="{GROUND_PLATE_KG}" diaginertia="0.1 0.1 0.1"/>
      <geom type="box" size="1.5 0.3 0.02" pos="0 0 -0.04"/>
      {_foot_pad_xml(cfg, ground)}
    </body>
    {_beam_open_xml(cfg, masses)}
      <body name="hip" pos="{L / n:.9g} 0 0">
        <joint name="hip_level" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0" mass="{masses.hip_body:.9g}" diaginertia="0.08 0.08 0.08"/>
        <geom type="box" size="0.12 0.06 0.05" pos="-0.08 0 0.03"/>
        <site name="imu" pos="0 0 {g.imu_height_m:.6g}" size="0.01"/>
        <site name="hip" pos="0 0 0" size="0.01"/>
        {hip_base}
        <body name="thigh">
          <joint name="hip" type="hinge" axis="0 -1 0" range="-1.0 2.2"/>
          <inertial pos="0 0 {-g.thigh_length_m / 2:.9g}" mass="{mass.thigh_kg:.9g}"
                    diaginertia="{_rod_inertia(mass.thigh_kg, g.thigh_length_m)}"/>
          <geom type="capsule" fromto="0 0 0 0 0 {-g.thigh_length_m:.9g}" size="0.025"/>
          {hip_rod}
          {knee_base}
          <body name="shank" pos="0 0 {-g.thigh_length_m:.9g}">
            <joint name="knee" type="hinge" axis="0 -1 0" range="-2.6 0.0"/>
            <inertial pos="0 0 {-g.shank_length_m / 2:.9g}" mass="{mass.shank_kg:.9g}"
                      diaginertia="{_rod_inertia(mass.shank_kg, g.shank_length_m)}"/>
            <geom type="capsule" fromto="0 0 0 0 0 {-g.shank_length_m:.9g}" size="0.018"/>
            {knee_rod}
            <body name="foot" pos="0 0 {-g.shank_length_m:.9g}">
              {_foot_spring_in_shank_xml(cfg)}
              <geom name="foot" type="sphere" size="{g.foot_radius_m:.6g}" contype="1"
                    conaffinity="1" condim="3" friction="{ground.friction:.6g} 0.005 0.0001"
                    solref="{tc:.9g} 1"/>
              <site name="foot_touch" type="sphere" size="{g.foot_radius_m * 1.3:.6g}"/>
            </body>
          </body>
        </body>
      </body>
    {"</body>" * n}
  </worldbody>
  <equality>
    {_hip_level_xml(cfg)}
  </equality>
  <tendon>
    {_hip_pitch_tendon_xml(cfg)}
    {tendon("hip_cyl")}
    {tendon("knee_cyl")}
  </tendon>
  <actuator>
    <motor name="hip_cyl" tendon="hip_cyl" gear="1"/>
    <motor name="knee_cyl" tendon="knee_cyl" gear="1"/>
  </actuator>
  <sensor>
    <accelerometer name="imu" site="imu"/>
    <touch name="foot_touch" site="foot_touch"/>
    <framepos name="hip_pos" objtype="site" objname="hip"/>
    <framelinvel name="hip_vel" objtype="site" objname="hip"/>
    <framepos name="foot_pos" objtype="xbody" objname="foot"/>
    <framelinvel name="foot_vel" objtype="xbody" objname="foot"/>
    <frameangvel name="foot_angvel" objtype="xbody" objname="foot"/>
  </sensor>
</mujoco>
"""


#: Mass of the rubber under the contact when the foot's spring is in the shank, kg: what
#: moves with the sideways give.
RUBBER_KG = 0.02


def _foot_pad_xml(cfg: Config, ground) -> str:
    """The belt pad under the foot: with the vertical foot, on the foot spring (the foot's
    mass); with the shank foot, only the rubber. Either way with the sideways give if
    configured."""
    foot, sim_foot, tc = cfg.rig.foot, cfg.sim.foot, cfg.sim.softness_timeconst_s
    joints, pad_kg = [], RUBBER_KG
    if sim_foot.axis == "vertical":
        joints.append(f'<joint name="foot_spring" type="slide" axis="0 0 -1" '
                      f'range="0 {foot.travel_m:.9g}" stiffness="{foot.stiffness_n_m:.9g}" '
                      f'damping="{foot.damping_n_s_m:.9g}"/>')
        pad_kg = cfg.rig.mass.foot_kg
    if sim_foot.shear_stiffness_n_m > 0.0:
        joints.append(f'<joint name="foot_shear" type="slide" axis="1 0 0" range="-0.02 0.02" '
                      f'stiffness="{sim_foot.shear_stiffness_n_m:.9g}" '
                      f'damping="{sim_foot.shear_damping_n_s_m:.9g}"/>')
    return f"""<body name="foot_pad" pos="0 0 0">
        {" ".join(joints)}
        <inertial pos="0 0 -0.01" mass="{pad_kg:.9g}" diaginertia="1e-5 1e-5 1e-5"/>
        <geom name="belt" type="box" size="1.5 0.3 0.01" pos="0 0 -0.01" contype="1"
              conaffinity="1" condim="3" friction="{ground.friction:.6g} 0.005 0.0001"
              solref="{tc:.9g} 1"/>
      </body>"""


def _foot_spring_in_shank_xml(cfg: Config) -> str:
    """With ``sim.foot.axis = "shank"``, the foot sphere rides on a slide along the shank
    (compression pushes it up towards the knee), carrying the foot's mass."""
    if cfg.sim.foot.axis != "shank":
        return ""
    foot = cfg.rig.foot
    return (f'<joint name="foot_spring" type="slide" axis="0 0 1" range="0 {foot.travel_m:.9g}" '
            f'stiffness="{foot.stiffness_n_m:.9g}" damping="{foot.damping_n_s_m:.9g}"/>\n'
            f'              <inertial pos="0 0 0" mass="{cfg.rig.mass.foot_kg:.9g}" '
            'diaginertia="1e-5 1e-5 1e-5"/>')


def _hip_level_xml(cfg: Config) -> str:
    """The parallelogram holds the hip level (its links bend with the beam, so the hip's
    pitch stays zero); without it, the hip is locked to the beam's end and tilts with it."""
    tc = cfg.sim.softness_timeconst_s
    if cfg.sim.beam.parallelogram:
        # The hip's pitch in the world, the sum of the beam's joints and hip_level
        # (the fixed tendon "hip_pitch"), held at zero: level however the beam bends.
        return (f'<tendon name="parallelogram" tendon1="hip_pitch" polycoef="0 0 0 0 0" '
                f'solref="{tc:.9g} 1"/>')
    return (f'<joint name="hip_on_beam" joint1="hip_level" polycoef="0 0 0 0 0" '
            f'solref="{tc:.9g} 1"/>')


def _hip_pitch_tendon_xml(cfg: Config) -> str:
    """A fixed tendon whose length is the hip body's pitch in the world (rad)."""
    flex = "".join(f'<joint joint="beam_flex{i}" coef="1"/>'
                   for i in range(1, cfg.sim.beam.segments))
    return (f'<fixed name="hip_pitch"><joint joint="beam" coef="1"/>{flex}'
            '<joint joint="hip_level" coef="1"/></fixed>')


def beam_bending(cfg: Config) -> tuple[float, float, float]:
    """The beam's section and first bending mode.

    Returns ``(EI, k_joint, f1)``: the bending stiffness E I (N m²) of the box section,
    ``I = (b⁴ - (b - 2t)⁴) / 12``; the stiffness (N m/rad) of each spring joining the
    ``n`` segments of length ``l = L / n``, ``k = E I / l`` (a lumped beam); and the first
    mode of the beam pinned at both ends (the pivot, and the hip held by the leg or its own
    inertia), ``f1 = π / (2 L²) √(E I / (ρ A))``, Hz.
    """
    m, n = cfg.rig.mass, cfg.sim.beam.segments
    L = cfg.rig.geometry.beam_length_m
    b, inner = m.beam_width_m, m.beam_width_m - 2.0 * m.beam_wall_m
    ei = cfg.sim.beam.modulus_pa * (b**4 - inner**4) / 12.0
    rho_a = m.beam_density_kg_m3 * (b * b - inner * inner)
    f1 = math.pi / (2.0 * L * L) * math.sqrt(ei / rho_a)
    return ei, ei / (L / n), f1


def _beam_open_xml(cfg: Config, masses: RigMasses) -> str:
    """The beam's bodies, left open for the hip: one rigid body, or ``n`` segments joined
    by bending springs (``beam_flex1``, ...) damped for ``sim.beam.damping_ratio`` at
    the first mode (``c = 2 ζ k / ω1``)."""
    g, n = cfg.rig.geometry, cfg.sim.beam.segments
    L, w = g.beam_length_m, cfg.rig.mass.beam_width_m / 2.0
    seg, seg_kg = L / n, masses.beam / n
    _, k, f1 = beam_bending(cfg)
    c = 2.0 * cfg.sim.beam.damping_ratio * k / (2.0 * math.pi * f1)
    out = []
    for i in range(n):
        pos = f"{-L:.9g} 0 {g.pivot_height_m:.9g}" if i == 0 else f"{seg:.9g} 0 0"
        joint = ('<joint name="beam" type="hinge" axis="0 -1 0" range="-0.6 0.6"/>' if i == 0
                 else f'<joint name="beam_flex{i}" type="hinge" axis="0 -1 0" '
                      f'stiffness="{k:.9g}" damping="{c:.9g}"/>')
        out.append(f"""<body name="beam{i if i else ''}" pos="{pos}">
      {joint}
      <inertial pos="{seg / 2:.9g} 0 0" mass="{seg_kg:.9g}"
                diaginertia="{_rod_inertia(seg_kg, seg)}"/>
      <geom type="box" size="{seg / 2:.9g} {w:.6g} {w:.6g}" pos="{seg / 2:.9g} 0 0"/>""")
    return "\n".join(out)


def home_tendon_lengths(cfg: Config) -> dict[str, float]:
    """Cylinder lengths (m) at the home pose, from an unlimited model."""
    m = mujoco.MjModel.from_xml_string(build_xml(cfg))
    d = mujoco.MjData(m)
    d.qpos[m.joint("hip").qposadr[0]] = cfg.rig.home.hip_rad
    d.qpos[m.joint("knee").qposadr[0]] = cfg.rig.home.knee_rad
    mujoco.mj_kinematics(m, d)
    mujoco.mj_tendon(m, d)
    return {name: float(d.ten_length[m.tendon(name).id]) for name in ("hip_cyl", "knee_cyl")}


def build_model(cfg: Config) -> mujoco.MjModel:
    """The compiled rig, with each cylinder's stroke placed so that the home pose sits at
    its configured extension."""
    h = cfg.sim.hydraulics
    home = home_tendon_lengths(cfg)
    ranges = {}
    for name, mount in (("hip_cyl", h.hip_mount), ("knee_cyl", h.knee_mount)):
        if not 0.0 < mount.home_extension_m < h.cylinder.stroke_m:
            key = f"sim.hydraulics.{name.split('_')[0]}_mount.home_extension_m"
            raise ConfigError(f"{key} = {mount.home_extension_m:g}: must be inside the stroke "
                              f"(0, {h.cylinder.stroke_m:g}) m")
        low = home[name] - mount.home_extension_m
        ranges[name] = (low, low + h.cylinder.stroke_m)
    return mujoco.MjModel.from_xml_string(build_xml(cfg, ranges))


def beam_angle_for_clearance(m: mujoco.MjModel, d: mujoco.MjData, clearance_m: float) -> float:
    """The beam angle (rad) that puts the bottom of the foot ``clearance_m`` above the
    ground surface, with the leg joints as they are in ``d`` (bisection on the kinematics).
    Leaves ``d`` at that angle, with the parallelogram's hip joint at minus it (or at zero,
    the hip on the beam, without the parallelogram)."""
    beam = m.joint("beam").qposadr[0]
    level = m.joint("hip_level").qposadr[0]
    foot = m.body("foot").id
    radius = float(m.geom("foot").size[0])
    # The parallelogram keeps the hip level; without it the hip tilts with the beam.
    parallelogram = m.eq("parallelogram").id if "parallelogram" in _eq_names(m) else None

    def clearance(angle: float) -> float:
        d.qpos[beam] = angle
        d.qpos[level] = -angle if parallelogram is not None else 0.0
        mujoco.mj_kinematics(m, d)
        return float(d.xpos[foot][2]) - radius - clearance_m

    lo, hi = -0.6, 0.6
    if clearance(lo) > 0.0 or clearance(hi) < 0.0:
        raise ConfigError(f"sim.drop_height_m = {clearance_m:g}: out of the beam's reach")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if clearance(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    angle = 0.5 * (lo + hi)
    clearance(angle)
    return angle


def _eq_names(m: mujoco.MjModel) -> set[str]:
    return {m.eq(i).name for i in range(m.neq)}


def moment_arm(m: mujoco.MjModel, d: mujoco.MjData, tendon: str, joint: str) -> float:
    """d(cylinder length)/d(joint angle), m/rad, at the state in ``d`` (central difference;
    ``d.qpos`` is left as it was)."""
    adr, t, step = m.joint(joint).qposadr[0], m.tendon(tendon).id, 1e-6
    q0 = float(d.qpos[adr])
    lengths = []
    for q in (q0 - step, q0 + step):
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_tendon(m, d)
        lengths.append(float(d.ten_length[t]))
    d.qpos[adr] = q0
    mujoco.mj_kinematics(m, d)
    mujoco.mj_tendon(m, d)
    return (lengths[1] - lengths[0]) / (2 * step)


__all__ = [
    "GROUND_PLATE_KG",
    "RUBBER_KG",
    "RigMasses",
    "beam_angle_for_clearance",
    "beam_bending",
    "build_model",
    "build_xml",
    "home_tendon_lengths",
    "moment_arm",
    "rig_masses",
]
