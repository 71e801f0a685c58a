"""Videos of policies: the final evaluation of a transfer run and ``evaluate --video`` write
an MP4 (goal marked) and a still into the run directory; ``report`` shows the still beside
the learning curves, linked to the video. Real rendering (EGL), real PyAV decoding."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from rc_offline.cli import main
from rc_offline.data.video import read_mp4, write_mp4
from rc_offline.errors import RcOfflineError

TINY = ["--updates", "20", "--batch-size", "32", "--eval-every", "10", "--eval-episodes", "2",
        "--start-updates", "5", "--device", "cpu", "--quiet", "--budget", "40"]


@pytest.fixture(scope="module")
def run(small_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("video-run") / "run"
    assert main(["transfer", "--source", str(small_dataset), "--robot", "arm2", "--task",
                 "euclid", "--out", str(out), *TINY]) == 0
    return out


def test_transfer_run_ends_with_a_policy_video(run):
    summary = json.loads((run / "summary.json").read_text())
    entry = summary["policy_video"]
    assert entry["video"] == "policy-arm2-euclid.mp4" and entry["still"] == "policy-arm2-euclid.png"
    frames = read_mp4(run / entry["video"])
    assert frames.shape == (3 * 51, 128, 128, 3)  # 3 episodes of 50 steps + their start
    # the arm moves within an episode, and episode 2 starts elsewhere than episode 1 ended
    assert np.abs(frames[0].astype(int) - frames[50].astype(int)).mean() > 0.1
    assert np.abs(frames[50].astype(int) - frames[51].astype(int)).mean() > 0.1
    from PIL import Image

    still = np.asarray(Image.open(run / entry["still"]).convert("RGB"))
    assert still.shape == (128, 128, 3)
    assert np.abs(still.astype(int) - frames[50].astype(int)).mean() < 4  # its last frame
    # the goal disc is drawn: reddish pixels are there
    red = (still[..., 0] > 150) & (still[..., 1] < 120) & (still[..., 2] < 120)
    assert red.sum() >= 4
    assert not list(run.glob(".*partial*"))


def test_no_video_flag_and_evaluate_video(small_dataset, tmp_path, capsys):
    out = tmp_path / "plain"
    assert main(["transfer", "--source", str(small_dataset), "--robot", "arm2", "--task",
                 "euclid", "--out", str(out), "--no-video", *TINY]) == 0
    assert not list(out.glob("*.mp4")) and "policy_video" not in json.loads(
        (out / "summary.json").read_text())
    capsys.readouterr()
    assert main(["evaluate", str(out), "--robot", "arm1", "--episodes", "2", "--video"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed["video"] == "policy-arm1-euclid.mp4"
    assert read_mp4(out / "policy-arm1-euclid.mp4").shape[0] == 153


def test_report_puts_stills_and_links_beside_the_curves(run, tmp_path, capsys):
    from rc_offline.experiments.report import write_report

    runs = tmp_path / "runs" / "vid"
    for seed in (1, 0):
        shutil.copytree(run, runs / "algo" / f"seed{seed}")
    (runs / "algo" / "seed1" / "policy-arm2-euclid.png").unlink()
    written, _ = write_report(tmp_path / "runs", tmp_path / "reports", recipes_dir=tmp_path)
    md = (tmp_path / "reports" / "results.md").read_text()
    assert "[![algo](vid-algo-policy.png)](vid-algo-policy.mp4)" in md
    assert "algo (seed 0)" in md  # the lowest seed's video
    assert md.index("![vid](vid.png)") < md.index("vid-algo-policy.png")
    for name in ("vid-algo-policy.png", "vid-algo-policy.mp4"):
        assert tmp_path / "reports" / name in written

    # a corrupt video: one line from the CLI, and no report written
    mp4 = runs / "algo" / "seed0" / "policy-arm2-euclid.mp4"
    mp4.write_bytes(mp4.read_bytes()[:300])
    capsys.readouterr()
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "again")]) == 2
    err = capsys.readouterr().err
    assert "policy-arm2-euclid.mp4: not a readable MP4 video" in err and err.count("\n") == 1
    assert not (tmp_path / "again").exists()


def test_mp4_round_trip_and_bad_files(tmp_path):
    frames = np.zeros((6, 32, 48, 3), dtype=np.uint8)
    for k in range(6):  # grey levels with a white square moving right (h264 is lossy)
        frames[k] += 30 * k
        frames[k, 8:24, 4 + 4 * k:20 + 4 * k] = 255
    path = write_mp4(list(frames), tmp_path / "a.mp4", fps=50)
    back = read_mp4(path)
    assert back.shape == frames.shape and np.abs(back.astype(int) - frames).mean() < 6
    assert back[5, 16, 30].min() > 200 and back[0, 16, 30].max() < 100  # the square moved
    assert [p.name for p in tmp_path.iterdir()] == ["a.mp4"]  # no temp file left
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all" * 10)
    for name, message in (("junk.mp4", "not a readable MP4 video"), ("none.mp4", "not found")):
        with pytest.raises(RcOfflineError, match=message):
            read_mp4(tmp_path / name)


@pytest.mark.parametrize("gl", ["glfw-no-display", "broken-libegl"])
def test_a_machine_that_cannot_render_still_finishes_the_run(small_dataset, tmp_path, gl):
    """No usable GL platform (GLFW with no display; an EGL library that does not load, as on
    a node without Mesa): one warning line, the run and its summary are complete, no video."""
    import os
    import subprocess
    import sys

    out = tmp_path / "no-gl"
    if gl == "glfw-no-display":
        env = {**os.environ, "MUJOCO_GL": "glfw", "DISPLAY": "", "WAYLAND_DISPLAY": ""}
    else:  # an empty file where the dynamic loader looks first for libEGL
        libs = tmp_path / "lib"
        libs.mkdir()
        for name in ("libEGL.so", "libEGL.so.1"):
            (libs / name).write_bytes(b"")
        env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}  # the run picks EGL
        env["LD_LIBRARY_PATH"] = str(libs)
    done = subprocess.run([sys.executable, "-m", "rc_offline.cli", "transfer", "--source",
                           str(small_dataset), "--robot", "arm2", "--task", "euclid",
                           "--out", str(out), *TINY], capture_output=True, text=True, env=env,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    warnings = [line for line in done.stderr.splitlines() if "no policy video" in line]
    assert len(warnings) == 1 and "cannot render headless" in warnings[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["final_score"] is not None and "policy_video" not in summary
    assert not list(out.glob("*.mp4"))
