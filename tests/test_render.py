"""Camera views: named cameras of the MJCF rendered headless (real EGL) into LeRobot video
features, decoded back through ``LeRobotDataset`` (PyAV)."""

from __future__ import annotations

import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from rc_offline.cards import load_robot
from rc_offline.cli import main
from rc_offline.envs.mjcf import build_model, robot_mjcf


def test_cameras_change_no_dynamics_and_only_come_when_asked():
    card = load_robot("reacher-v5")
    assert "<camera" not in robot_mjcf(card)  # Gymnasium's reacher.xml has none
    assert robot_mjcf(card, cameras=True).count("<camera") == 2
    plain, seen = build_model(card), build_model(card, cameras=True)
    assert seen.ncam == 2 and plain.ncam == 0
    d0, d1 = mujoco.MjData(plain), mujoco.MjData(seen)
    rng = np.random.default_rng(0)
    for _ in range(40):
        d0.ctrl[:] = d1.ctrl[:] = rng.uniform(-1, 1, 2)
        mujoco.mj_step(plain, d0, nstep=2)
        mujoco.mj_step(seen, d1, nstep=2)
    assert np.array_equal(d0.qpos, d1.qpos) and np.array_equal(d0.qvel, d1.qvel)


def test_pose_renderer_draws_the_arm_where_it_is():
    from rc_offline.envs.render import PoseRenderer

    with PoseRenderer("arm1", ["top", "side"], 64, goal_radius=0.02) as r:
        a = r.render(np.array([0.0, 0.0, 0.1, 0.1]))
        b = r.render(np.array([np.pi / 2, 1.0, 0.1, 0.1]))
    assert a["top"].shape == (64, 64, 3) and a["top"].dtype == np.uint8
    for cam in ("top", "side"):  # the arm moved: pixels changed, but not the whole image
        changed = np.abs(a[cam].astype(int) - b[cam].astype(int)).sum(-1) > 30
        assert 5 < changed.sum() < 64 * 64 // 4


def _collect(out, *extra):
    return main(["collect", "--episodes", "2", "--policy", "random", "--seed", "4",
                 "--out", str(out), *extra])


def test_collect_with_cameras_decodes_through_lerobot(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from rc_offline.data.buffer import load_dataset
    from rc_offline.envs.render import PoseRenderer
    from rc_offline.envs.rollout import rollout_with_poses

    assert _collect(tmp_path / "cam", "--camera", "top", "side", "--camera-size", "64") == 0
    assert _collect(tmp_path / "plain") == 0
    ds = LeRobotDataset("local/cam", root=tmp_path / "cam", video_backend="pyav")
    assert len(ds) == 100 and set(ds.meta.video_keys) == {"observation.images.top",
                                                            "observation.images.side"}
    meta = json.loads((tmp_path / "cam/meta/rc_offline.json").read_text())
    assert meta["cameras"] == {"names": ["top", "side"], "size": 64, "codec": "h264"}

    # the states are those of state-only collection, bit for bit
    cam, plain = load_dataset(tmp_path / "cam"), load_dataset(tmp_path / "plain")
    assert np.array_equal(cam.observation.numpy(), plain.observation.numpy())
    assert np.array_equal(cam.action.numpy(), plain.action.numpy())

    # each decoded frame shows its own state: close to a fresh render of that state, and
    # farther from the render of another frame of the episode
    _, qpos = rollout_with_poses("arm1", "euclid", "random", 2, seed=4)
    with PoseRenderer("arm1", ["top"], 64, goal_radius=0.02) as r:
        for i in (0, 37, 99):
            got = ds[i]["observation.images.top"].permute(1, 2, 0).numpy()
            assert got.shape == (64, 64, 3)
            own = r.render(qpos[i])["top"] / 255.0
            other = r.render(qpos[i - 30 if i >= 30 else i + 30])["top"] / 255.0
            moved = np.abs(own - other).max(-1) > 0.1  # pixels the arm is in, in one of them
            assert moved.sum() > 10
            assert np.abs(got - own)[moved].mean() < 0.5 * np.abs(got - other)[moved].mean()
            assert np.abs(got - own).mean() < 0.03  # lossy h264, but the same picture


@pytest.mark.parametrize("flags, message", [
    (["--camera", "front"], "unknown camera 'front'"),
    (["--camera", "top", "top"], "named twice"),
    (["--camera", "top", "--camera-size", "8"], "--camera-size 8: must be an even number"),
    (["--camera", "top", "--camera-size", "2048"], "--camera-size 2048"),
    (["--camera", "top", "--camera-size", "33"], "--camera-size 33"),
    (["--camera-size", "64"], "give the cameras too"),
])
def test_bad_camera_inputs_are_one_line_and_leave_nothing(tmp_path, capsys, flags, message):
    assert _collect(tmp_path / "ds", *flags) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []  # no dataset, no lock, no partial dir


def test_state_only_collect_never_touches_rendering(tmp_path):
    code = f"""
import sys
from rc_offline.cli import main
assert main(["collect", "--episodes", "1", "--policy", "random", "--out", {str(tmp_path / 'd')!r}]) == 0
print(sorted(m for m in sys.modules if m in ("mujoco.egl", "rc_offline.envs.render", "OpenGL")))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={"PATH": "/usr/bin:/bin", "HF_HUB_OFFLINE": "1"})
    assert out.stdout.strip().splitlines()[-1] == "[]"
