"""Foxglove well-known schemas for the MCAP export (``foxglove-schemas-protobuf``), so the
arm replays in Foxglove's 3D panel next to the JSON channels of :mod:`mcap_io`:

- ``/rc_offline/transforms``  ``foxglove.FrameTransforms``: the pose of every body (``body0``,
  ``body1``, ``fingertip``, ``target``) in ``world``, from MuJoCo's forward kinematics of the
  frame's joint angles (atan2 of the stored cos/sin) and goal;
- ``/rc_offline/scene``       ``foxglove.SceneUpdate``: the goal (a sphere and a disc of the
  task's success radius), sent when it moves, and the links as capsule-like cylinders
  locked to their body frames, sent once at the start.

Import reads only the JSON channels, so these never change what a log imports to.
"""

from __future__ import annotations

import math

import numpy as np

TRANSFORMS_TOPIC = "/rc_offline/transforms"
SCENE_TOPIC = "/rc_offline/scene"
WORLD = "world"
BODIES = ("body0", "body1", "fingertip", "target")


def file_descriptor_set(message_class) -> bytes:
    """The serialized FileDescriptorSet of a protobuf message and its imports: the MCAP
    schema data of a ``protobuf`` channel."""
    from google.protobuf.descriptor_pb2 import FileDescriptorProto, FileDescriptorSet

    out, seen = FileDescriptorSet(), set()

    def add(file) -> None:
        if file.name in seen:
            return
        seen.add(file.name)
        for dep in file.dependencies:
            add(dep)
        proto = FileDescriptorProto()
        file.CopyToProto(proto)
        out.file.append(proto)

    add(message_class.DESCRIPTOR.file)
    return out.SerializeToString()


class ArmKinematics:
    """World poses of the bodies of one robot card at given joint angles and goal."""

    def __init__(self, robot):
        import mujoco

        from rc_offline.envs.mjcf import build_model

        self.model = build_model(robot)
        self.data = mujoco.MjData(self.model)
        self.ids = [self.model.body(name).id for name in BODIES]

    def poses(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (4, 3), quaternions w-x-y-z (4, 4)) of :data:`BODIES` for one
        observation (cos q, sin q, goal, ...)."""
        import mujoco

        q = np.arctan2(state[2:4], state[0:2])
        self.data.qpos[:] = [q[0], q[1], state[4], state[5]]
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.xpos[self.ids].copy(), self.data.xquat[self.ids].copy()


def _timestamp(msg_time, ns: int) -> None:
    msg_time.seconds, msg_time.nanos = divmod(int(ns), 10**9)


def transforms_message(ns: int, pos: np.ndarray, quat: np.ndarray) -> bytes:
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    msg = FrameTransforms()
    for name, p, qt in zip(BODIES, pos.tolist(), quat.tolist(), strict=True):
        tf = msg.transforms.add()
        _timestamp(tf.timestamp, ns)
        tf.parent_frame_id, tf.child_frame_id = WORLD, name
        tf.translation.x, tf.translation.y, tf.translation.z = p
        tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = qt
    return msg.SerializeToString()


def goal_message(ns: int, goal: list[float], radius: float) -> bytes:
    """The goal entity: a red sphere (the MJCF's target geom) and a flat disc of the
    task's success radius, in ``world``."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    msg = SceneUpdate()
    entity = msg.entities.add()
    _timestamp(entity.timestamp, ns)
    entity.frame_id, entity.id = WORLD, "goal"
    sphere = entity.spheres.add()
    sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z = goal[0], goal[1], 0.01
    sphere.pose.orientation.w = 1.0
    sphere.size.x = sphere.size.y = sphere.size.z = 0.018
    sphere.color.r, sphere.color.g, sphere.color.b, sphere.color.a = 0.9, 0.2, 0.2, 1.0
    disc = entity.cylinders.add()
    disc.pose.position.x, disc.pose.position.y, disc.pose.position.z = goal[0], goal[1], 0.001
    disc.pose.orientation.w = 1.0
    disc.size.x = disc.size.y = 2 * radius
    disc.size.z = 0.002
    disc.bottom_scale = disc.top_scale = 1.0
    disc.color.r, disc.color.g, disc.color.b, disc.color.a = 0.9, 0.2, 0.2, 0.4
    return msg.SerializeToString()


def links_message(ns: int, robot) -> bytes:
    """The two links as cylinders along their body's x axis, locked to the body frames."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    msg = SceneUpdate()
    half_turn_y = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # z axis -> x axis
    lengths = (robot.link_lengths[0], robot.link_lengths[1] + robot.fingertip_offset)
    for body, length in zip(("body0", "body1"), lengths, strict=True):
        entity = msg.entities.add()
        _timestamp(entity.timestamp, ns)
        entity.frame_id, entity.id, entity.frame_locked = body, f"link-{body}", True
        link = entity.cylinders.add()
        link.pose.position.x = length / 2
        (link.pose.orientation.w, link.pose.orientation.x, link.pose.orientation.y,
         link.pose.orientation.z) = half_turn_y
        link.size.x = link.size.y = 2 * robot.link_radius
        link.size.z = length
        link.bottom_scale = link.top_scale = 1.0
        link.color.r, link.color.g, link.color.b, link.color.a = 0.0, 0.4, 0.6, 1.0
    return msg.SerializeToString()


def register(writer) -> dict[str, int]:
    """Register the two Foxglove channels on an MCAP ``Writer``; their channel ids."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    ids = {}
    for key, topic, cls in (("transforms", TRANSFORMS_TOPIC, FrameTransforms),
                            ("scene", SCENE_TOPIC, SceneUpdate)):
        sid = writer.register_schema(name=cls.DESCRIPTOR.full_name, encoding="protobuf",
                                     data=file_descriptor_set(cls))
        ids[key] = writer.register_channel(topic=topic, message_encoding="protobuf",
                                           schema_id=sid)
    return ids
