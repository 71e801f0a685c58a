"""Headless camera views of a reacher world: the named cameras of the generated MJCF,
rendered with MuJoCo's offscreen renderer on EGL (Mesa's llvmpipe where there is no GPU).

Rendering replays recorded joint positions (``qpos`` per frame) in a model of its own built
with cameras (:func:`rc_offline.envs.mjcf.build_model` ``cameras=True``): the simulation
never sees a camera or a renderer, so state-only collection and its trajectories are
untouched, and a frame shows the exact state of its ``observation.state``.

Nothing here is imported unless rendering is asked for: :func:`use_egl` must run before the
first ``import mujoco`` of the process to select EGL the documented way (``MUJOCO_GL``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

import numpy as np

from rc_offline.errors import RcOfflineError, suggest

MIN_IMAGE_SIZE = 16  # below this the arm is a few pixels
MIN_GOAL_MARKER = 0.025  # m: the marker stays visible where the success radius is tiny
# The goal as drawn in every view: a flat disc of the task's success radius, at least
# MIN_GOAL_MARKER (the MJCF's own goal sphere is 9 mm, about 2 pixels at 128x128).
GOAL_RGBA = (0.9, 0.2, 0.2, 0.45)


def use_egl() -> None:
    """Select MuJoCo's EGL backend (headless) for this process.

    A ``MUJOCO_GL`` the user set (e.g. ``osmesa``) is kept. If ``mujoco`` was imported before
    (a test session, a notebook), its GL context class was bound at import; it is switched
    to EGL here, which is what ``MUJOCO_GL=egl`` would have selected.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    if "mujoco" not in sys.modules or os.environ["MUJOCO_GL"].lower() != "egl":
        return
    from mujoco.rendering.classic import gl_context

    if getattr(gl_context, "GLContext", None) is None or \
            gl_context.GLContext.__module__ != "mujoco.egl":
        from mujoco.egl import GLContext

        gl_context.GLContext = GLContext


def check_cameras(names: Sequence[str]) -> tuple[str, ...]:
    """The camera names, checked against the MJCF's; one line for an unknown or repeated one."""
    from rc_offline.envs.mjcf import CAMERA_NAMES

    for name in names:
        if name not in CAMERA_NAMES:
            raise RcOfflineError(f"--camera: unknown camera {name!r}; "
                                 f"{suggest(name, list(CAMERA_NAMES))}")
    if len(set(names)) != len(names):
        raise RcOfflineError(f"--camera: a camera is named twice ({' '.join(names)}); name "
                             "each once")
    return tuple(names)


def check_image_size(size: int, flag: str = "--camera-size") -> int:
    """A square image size in pixels: even (the videos are yuv420p) and within the range."""
    from rc_offline.envs.mjcf import MAX_IMAGE_SIZE

    if not MIN_IMAGE_SIZE <= size <= MAX_IMAGE_SIZE or size % 2:
        raise RcOfflineError(f"{flag} {size}: must be an even number of pixels from "
                             f"{MIN_IMAGE_SIZE} to {MAX_IMAGE_SIZE}")
    return size


def _cannot_render(err: Exception) -> RcOfflineError:
    return RcOfflineError(f"cannot render headless ({err.__class__.__name__}: "
                          f"{str(err)[:120]}); rendering needs an EGL library (Mesa libEGL) "
                          "and MUJOCO_GL=egl")


class PoseRenderer:
    """Renders the named cameras of one robot card at recorded joint positions.

    ``render(qpos)`` returns ``{camera: (size, size, 3) uint8}``. One EGL context per
    renderer; call :meth:`close` (or use it as a context manager) to free it.
    """

    def __init__(self, robot, cameras: Sequence[str], size: int,
                 goal_radius: float | None = None):
        try:
            use_egl()  # mujoco.egl needs the EGL library: missing on macOS and bare nodes
        except Exception as err:
            raise _cannot_render(err) from None
        import mujoco

        from rc_offline.cards import load_robot
        from rc_offline.envs.mjcf import build_model

        self.cameras = check_cameras(cameras)
        self.size = check_image_size(size)
        self.model = build_model(load_robot(robot), cameras=True)
        self.data = mujoco.MjData(self.model)
        self._target = self.model.body("target").id
        self.goal_radius = goal_radius
        try:
            self._renderer = mujoco.Renderer(self.model, size, size)
        except Exception as err:  # no EGL library, no display: say what is missing
            raise _cannot_render(err) from None

    def render(self, qpos: np.ndarray) -> dict[str, np.ndarray]:
        import mujoco

        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # cameras follow the new poses
        out = {}
        for name in self.cameras:
            self._renderer.update_scene(self.data, camera=name)
            if self.goal_radius:
                self._mark_goal()
            out[name] = self._renderer.render()
        return out

    def _mark_goal(self) -> None:
        """A translucent disc of the success radius around the goal, added to the scene only."""
        import mujoco

        scene = self._renderer.scene
        if scene.ngeom >= scene.maxgeom:
            return
        pos = self.data.xpos[self._target].copy()
        pos[2] = 0.002  # just above the floor, under the arm
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_CYLINDER,
                            np.array([max(self.goal_radius, MIN_GOAL_MARKER), 0.001, 0.0]), pos,
                            np.eye(3).reshape(-1), np.array(GOAL_RGBA, dtype=np.float32))
        scene.ngeom += 1

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> PoseRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DatasetFrames:
    """The camera frames of a collected dataset, rendered on demand frame by frame.

    ``frame(i)`` renders the state of transition ``i`` (its ``observation.state``) from
    ``qpos[i]``; the LeRobot writer pulls frames one at a time, so no more than one image per
    camera is ever held.
    """

    def __init__(self, renderer: PoseRenderer, qpos: np.ndarray):
        self.renderer, self.qpos = renderer, qpos
        self.cameras, self.size = renderer.cameras, renderer.size

    def frame(self, i: int) -> dict[str, np.ndarray]:
        return self.renderer.render(self.qpos[i])
