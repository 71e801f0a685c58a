"""Generate the MJCF of a reacher world from a robot card.

With the ``reacher-v5`` card the output is element-for-element Gymnasium's ``reacher.xml``
(same defaults, bodies, joints, actuators), which is what makes trajectories identical.
"""

from __future__ import annotations

import math

import mujoco

from rc_offline.cards import RobotCard

# Gymnasium's arena is a 0.3 m box; longer arms get a larger one so the walls never touch them.
_GYM_ARENA = 0.3

# Named cameras of ``robot_mjcf(..., cameras=True)``: a view straight down on the arena and an
# oblique one from the front edge (the -y side), both framing the whole arena.
CAMERA_NAMES = ("top", "side")
_FOVY = 45.0  # MuJoCo's default vertical field of view, degrees
MAX_IMAGE_SIZE = 512  # offscreen buffer of the camera model; larger renders are refused


def _arena_half_size(robot: RobotCard) -> float:
    return max(_GYM_ARENA, round(robot.reach + robot.link_radius + 0.05, 3))


def _camera_xml(arena: float) -> str:
    """The named cameras, placed so the arena (plus a margin) fills the view."""
    reach = (arena + 0.05) / math.tan(math.radians(_FOVY / 2))
    d, h = 0.8 * reach, 0.8 * reach  # oblique view: 45 degrees down onto the base
    return (f'\n    <camera name="top" pos="0 0 {reach:.4f}" xyaxes="1 0 0 0 1 0"/>'
            f'\n    <camera name="side" pos="0 -{d:.4f} {h:.4f}" xyaxes="1 0 0 0 {h:.4f} {d:.4f}"/>')


def robot_mjcf(robot: RobotCard, cameras: bool = False) -> str:
    """The MJCF text of ``robot`` with a movable goal ('target') body.

    ``cameras`` adds the named cameras of :data:`CAMERA_NAMES` and an offscreen buffer for
    rendering; they change no dynamics, and without them ``reacher-v5`` stays
    element-for-element Gymnasium's ``reacher.xml``.
    """
    l0, l1 = robot.link_lengths
    tip = l1 + robot.fingertip_offset
    r = robot.link_radius
    a = _arena_half_size(robot)
    lo, hi = robot.joint_range
    goal_range = a - 0.03
    g0, g1 = robot.joint_gears
    base_limits = 'limited="false"'
    if robot.base_range is not None:
        base_limits = f'limited="true" range="{robot.base_range[0]!r} {robot.base_range[1]!r}"'
    payload = ""
    friction = f' frictionloss="{robot.joint_friction!r}"' if robot.joint_friction > 0 else ""
    if robot.payload_mass > 0:  # mass overrides density; no contact, like the fingertip
        payload = (f'\n          <geom contype="0" conaffinity="0" name="payload" pos="0 0 0" '
                   f'rgba="0.5 0.5 0.5 1" size="{r!r}" type="sphere" '
                   f'mass="{robot.payload_mass!r}"/>')
    camera_xml = _camera_xml(a) if cameras else ""
    obstacle = ""
    if robot.obstacle is not None:  # contype 1 against the links' default conaffinity 1
        x, y, radius = robot.obstacle
        obstacle = (f'\n    <geom conaffinity="0" contype="1" fromto="{x!r} {y!r} 0 {x!r} {y!r} 0.03" '
                    f'name="obstacle" rgba="0.4 0.4 0.4 1" size="{radius!r}" type="capsule"/>')
    visual = (f'\n  <visual><global offwidth="{MAX_IMAGE_SIZE}" offheight="{MAX_IMAGE_SIZE}"/>'
              '</visual>') if cameras else ""
    return f"""<mujoco model="reacher-{robot.name}">
  <compiler angle="radian" inertiafromgeom="true"/>{visual}
  <default>
    <joint armature="{robot.armature!r}" damping="{robot.damping!r}" limited="true"/>
    <geom contype="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
  </default>
  <option gravity="0 0 -9.81" integrator="{robot.integrator}" timestep="{robot.timestep!r}"/>
  <worldbody>
    <geom conaffinity="0" contype="0" name="ground" pos="0 0 0" rgba="0.9 0.9 0.9 1" size="1 1 10" type="plane"/>
    <geom conaffinity="0" fromto="-{a} -{a} .01 {a} -{a} .01" name="sideS" rgba="0.9 0.4 0.6 1" size=".02" type="capsule"/>
    <geom conaffinity="0" fromto="{a} -{a} .01 {a} {a} .01" name="sideE" rgba="0.9 0.4 0.6 1" size=".02" type="capsule"/>
    <geom conaffinity="0" fromto="-{a} {a} .01 {a} {a} .01" name="sideN" rgba="0.9 0.4 0.6 1" size=".02" type="capsule"/>
    <geom conaffinity="0" fromto="-{a} -{a} .01 -{a} {a} .01" name="sideW" rgba="0.9 0.4 0.6 1" size=".02" type="capsule"/>
    <geom conaffinity="0" contype="0" fromto="0 0 0 0 0 0.02" name="root" rgba="0.9 0.4 0.6 1" size="{r * 1.1!r}" type="cylinder"/>{obstacle}{camera_xml}
    <body name="body0" pos="0 0 .01">
      <geom fromto="0 0 0 {l0!r} 0 0" name="link0" rgba="0.0 0.4 0.6 1" size="{r!r}" type="capsule" density="{robot.density!r}"/>
      <joint axis="0 0 1" {base_limits}{friction} name="joint0" pos="0 0 0" type="hinge"/>
      <body name="body1" pos="{l0!r} 0 0">
        <joint axis="0 0 1"{friction} limited="true" name="joint1" pos="0 0 0" range="{lo!r} {hi!r}" type="hinge"/>
        <geom fromto="0 0 0 {l1!r} 0 0" name="link1" rgba="0.0 0.4 0.6 1" size="{r!r}" type="capsule" density="{robot.density!r}"/>
        <body name="fingertip" pos="{tip!r} 0 0">
          <geom contype="0" name="fingertip" pos="0 0 0" rgba="0.0 0.8 0.6 1" size="{r!r}" type="sphere" density="{robot.density!r}"/>{payload}
        </body>
      </body>
    </body>
    <body name="target" pos=".1 -.1 .01">
      <joint armature="0" axis="1 0 0" damping="0" limited="true" name="target_x" pos="0 0 0" range="-{goal_range} {goal_range}" ref=".1" stiffness="0" type="slide"/>
      <joint armature="0" axis="0 1 0" damping="0" limited="true" name="target_y" pos="0 0 0" range="-{goal_range} {goal_range}" ref="-.1" stiffness="0" type="slide"/>
      <geom conaffinity="0" contype="0" name="target" pos="0 0 0" rgba="0.9 0.2 0.2 1" size=".009" type="sphere"/>
    </body>
  </worldbody>
  <actuator>
    <motor ctrllimited="true" ctrlrange="-1.0 1.0" gear="{g0!r}" joint="joint0"/>
    <motor ctrllimited="true" ctrlrange="-1.0 1.0" gear="{g1!r}" joint="joint1"/>
  </actuator>
</mujoco>
"""


def build_model(robot: RobotCard, cameras: bool = False) -> mujoco.MjModel:
    """Compile the MJCF of ``robot``; collision detection is switched off when no pair of
    geoms can ever collide (true of every Reacher card), which changes no result."""
    model = mujoco.MjModel.from_xml_string(robot_mjcf(robot, cameras=cameras))
    if not can_collide(model):
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return model


def can_collide(model: mujoco.MjModel) -> bool:
    """Whether MuJoCo's contype/conaffinity filter lets any two geoms collide."""
    contype, conaffinity = model.geom_contype, model.geom_conaffinity
    return bool(((contype[:, None] & conaffinity[None, :]) != 0).any())


def capsule_volume(radius: float, length: float) -> float:
    return math.pi * radius**2 * length + 4.0 / 3.0 * math.pi * radius**3


def sphere_volume(radius: float) -> float:
    return 4.0 / 3.0 * math.pi * radius**3
