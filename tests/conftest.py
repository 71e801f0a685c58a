"""Shared fixture factories: real transitions from MuJoCo worlds, real LeRobot datasets on
``tmp_path``. The Hugging Face Hub is never contacted (``HF_HUB_OFFLINE=1``)."""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

# A suite started in the background by a non-interactive shell (`CI=true bash .ci/run &`)
# inherits SIGINT ignored, and so would every child; the interruption tests send Ctrl-C as a
# user would, so give this process (and children importing conftest) Python's own handler.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Before anything imports huggingface_hub/datasets/lerobot: offline, quiet, isolated caches.
_HF_TMP = Path(tempfile.mkdtemp(prefix="rc-offline-tests-hf-"))
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_HOME"] = str(_HF_TMP / "hf")
os.environ["HF_LEROBOT_HOME"] = str(_HF_TMP / "lerobot")
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
os.environ.pop("HF_TOKEN", None)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

TESTS_DIR = Path(__file__).resolve().parent
if str(TESTS_DIR) not in sys.path:
    sys.path.insert(0, str(TESTS_DIR))


def random_transitions(episodes: int = 4, seed: int = 0, robot: str = "arm1",
                       task: str = "euclid", steps: int = 50, policy: str = "random"):
    """Transitions from ``BatchedWorlds`` stepped with uniform random actions (real MuJoCo),
    laid out like ``rollout_transitions``: episode-major, float32 on disk."""
    from rc_offline import __version__
    from rc_offline.cards import card_dict, load_robot, load_task
    from rc_offline.data.transitions import Transitions
    from rc_offline.envs.world import BatchedWorlds

    rng = np.random.default_rng(seed)
    worlds = BatchedWorlds(robot, task, episodes, episode_steps=steps)
    obs = worlds.reset(seed * 1000 + np.arange(episodes))
    cols: dict[str, list] = {k: [] for k in ("obs", "act", "next", "rew", "done", "trunc")}
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, (episodes, 2))
        next_obs, reward, terminated, truncated = worlds.step(action)
        for k, v in zip(cols, (obs, action, next_obs, reward, terminated, truncated),
                        strict=True):
            cols[k].append(v)
        obs = next_obs

    def flat(k: str) -> np.ndarray:  # (T, B, ...) -> (B*T, ...)
        a = np.swapaxes(np.stack(cols[k]), 0, 1)
        return a.reshape(episodes * steps, *a.shape[2:])

    return Transitions(
        observation=flat("obs"), action=flat("act"), next_observation=flat("next"),
        reward=flat("rew"), done=flat("done"), truncated=flat("trunc"),
        episode_index=np.repeat(np.arange(episodes, dtype=np.int64), steps),
        frame_index=np.tile(np.arange(steps, dtype=np.int64), episodes),
        metadata={"robot": card_dict(load_robot(robot)), "task": card_dict(load_task(task)),
                  "policy": policy, "seed": seed, "rc_offline_version": __version__})


@pytest.fixture
def make_transitions():
    """Factory: ``make_transitions(episodes=4, seed=0, robot='arm1', task='euclid')``."""
    return random_transitions


@pytest.fixture
def make_dataset(tmp_path):
    """Factory writing a real LeRobot dataset under ``tmp_path``; returns its path."""
    from rc_offline.data.lerobot_io import write_dataset

    def make(name: str = "ds", episodes: int = 4, seed: int = 0, robot: str = "arm1",
             task: str = "euclid", steps: int = 50, **kwargs) -> Path:
        t = random_transitions(episodes, seed, robot, task, steps)
        return write_dataset(t, tmp_path / name, **kwargs)

    return make


@contextlib.contextmanager
def interrupted_after(monkeypatch, updates: int):
    """Ctrl-C in the update after ``updates`` (whose checkpoint is then on disk)."""
    from rc_offline.transfer.loop import RunLoop

    original = RunLoop.after_update

    def interrupt(self, metrics):
        original(self, metrics)
        if self.run.updates == updates + 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(RunLoop, "after_update", interrupt)
    try:
        yield
    finally:
        monkeypatch.setattr(RunLoop, "after_update", original)


def interrupted_and_whole(config, tmp_path: Path, monkeypatch, updates: int = 20):
    """A transfer run whole and one interrupted after ``updates`` then resumed: both
    summaries and both final checkpoints' tensors (resumed first)."""
    from safetensors.torch import load_file

    from rc_offline.transfer.loop import resume_transfer, run_transfer

    _, whole = run_transfer(config, 0, tmp_path / "whole", progress=False, video=False)
    with interrupted_after(monkeypatch, updates), pytest.raises(KeyboardInterrupt):
        run_transfer(config, 0, tmp_path / "again", progress=False, video=False)
    _, again = resume_transfer(tmp_path / "again.partial", progress=False, video=False)
    ours, theirs = (load_file(str(tmp_path / d / "checkpoint.safetensors"))
                    for d in ("again", "whole"))
    return again, whole, ours, theirs


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory) -> Path:
    """A 6-episode arm1/euclid dataset shared by read-only tests (do not modify it)."""
    from rc_offline.data.lerobot_io import write_dataset

    root = tmp_path_factory.mktemp("shared") / "arm1-euclid-random"
    return write_dataset(random_transitions(6, seed=1), root)


@pytest.fixture
def rollout_or_random(monkeypatch):
    """Make ``collect`` use real rollouts when rc_offline.envs.rollout exists, else the
    random-action factory above."""
    import importlib.util

    from rc_offline.data import commands

    if importlib.util.find_spec("rc_offline.envs.rollout") is None:
        def fake(robot, task, policy, episodes, seed, batch=64, progress=None,
                 load_run=None):
            t = random_transitions(episodes, seed, robot, task, policy=policy)
            if progress is not None:
                progress(episodes)
            return t

        monkeypatch.setattr(commands, "_rollout_transitions", fake)
    return commands


def pytest_configure(config):
    # lerobot re-enables datasets' progress bars after loading; the env var above wins
    config.addinivalue_line("filterwarnings", "ignore:Cannot enable progress bars")


@pytest.fixture(scope="session")
def datasets(tmp_path_factory):
    """Two small real datasets from different worlds, M11 = arm1/euclid and M22 =
    arm2/manhattan (4 random episodes each), shared by the Algorithm 2 and 3 tests."""
    from rc_offline.data.lerobot_io import write_dataset
    from rc_offline.envs.rollout import rollout_transitions

    root = tmp_path_factory.mktemp("two-world-data")
    a = write_dataset(rollout_transitions("arm1", "euclid", "random", episodes=4, seed=0),
                      root / "arm1-euclid")
    b = write_dataset(rollout_transitions("arm2", "manhattan", "random", episodes=4, seed=1),
                      root / "arm2-manhattan")
    return [str(a), str(b)]


@pytest.fixture
def cli(tmp_path, monkeypatch, capsys):
    """``cli(argv, *needles)``: runs the CLI from tmp_path, expects exit 2 and one error
    line holding the needles, and checks that nothing on disk changed."""
    from test_reliability_support import one_line_error, repo_snapshot, snapshot

    from rc_offline.cli import main

    monkeypatch.chdir(tmp_path)

    def run(argv: list, *needles: str) -> str:
        capsys.readouterr()
        before, repo = snapshot(tmp_path), repo_snapshot()
        assert main([str(a) for a in argv]) == 2
        line = one_line_error(capsys.readouterr().err, *needles)
        assert snapshot(tmp_path) == before, "files changed under the temporary directory"
        assert repo_snapshot() == repo, "the repository's datasets/ or runs/ changed"
        return line

    return run


# -- one Ray cluster, and the order xdist hands modules out in ------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def ray_address():
    """A real one-node Ray cluster with 2 CPUs, its own temp dir, one for the whole test run
    (its tests are one module, which xdist's ``loadfile`` runs on one worker); stopped at the
    end."""
    temp = Path(tempfile.mkdtemp(prefix="rc-ray-"))  # short: Ray's socket paths must fit
    port = _free_port()
    # token authentication, as Ray sets up a cluster by default; an explicit --address
    # uses it only with RAY_AUTH_MODE=token (docs/SCALE.md), here for the whole session
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    ray_cli = Path(sys.executable).with_name("ray")
    proc = subprocess.Popen(
        [str(ray_cli), "start", "--head", "--block", "--num-cpus", "2", "--port", str(port),
         "--node-ip-address", "127.0.0.1", "--ray-client-server-port", str(_free_port()),
         "--temp-dir", str(temp), "--include-dashboard", "false", "--disable-usage-stats"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, **auth, "OMP_NUM_THREADS": "1"})
    patch = pytest.MonkeyPatch()
    for key, value in auth.items():
        patch.setenv(key, value)
    # Ray reads RAY_AUTH_MODE when it is first imported; CI installs rc-offline[ray], so a
    # missing Ray fails here rather than skipping
    import ray  # noqa: F401
    output, up = [], threading.Event()

    def read() -> None:  # never block on its pipe; --block prints this once the cluster is up
        for line in proc.stdout:
            output.append(line)
            if "Ray runtime started" in line:
                up.set()

    threading.Thread(target=read, daemon=True).start()
    if not up.wait(timeout=180):  # a start that died or hangs fails here instead of waiting
        proc.kill()
        patch.undo()
        shutil.rmtree(temp, ignore_errors=True)
        pytest.fail("ray start did not come up in 180 s:\n" + "".join(output[-30:]))
    try:
        yield f"127.0.0.1:{port}"
    finally:
        proc.terminate()  # `ray start --block` stops its GCS, raylet and workers on SIGTERM
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(temp, ignore_errors=True)
        patch.undo()


_WORKERS_WHY: list[str] = []  # why `-n auto` chose its number, for the report header


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto`` (``make test``): one worker per core that other work leaves free (at most
    4), and none (the tests run in this process) where that is fewer than two: beside busy
    neighbours a second worker adds its own imports and nothing else (ten modules beside two
    busy transfers on a 2-core machine: 209 s on two workers, 176 s in one process)."""
    from rc_offline.transfer.threads import busy_between, cores_taken, cpu_jiffies

    first = cpu_jiffies()
    time.sleep(1.0)  # what the machine's other work uses now, not a minute's load average
    second = cpu_jiffies()
    busy = 0.0 if first is None or second is None else busy_between(first, second)
    free = len(os.sched_getaffinity(0)) - cores_taken(busy)
    workers = min(free, 4) if free >= 2 else 0
    _WORKERS_WHY.append(f"xdist workers: {workers} ({busy:.1f} cores busy with other work)")
    return workers


def pytest_report_header(config: pytest.Config) -> list[str]:
    return _WORKERS_WHY


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``make test``: ``-n auto --dist loadfile``) each module is one unit of
    work, handed out in collection order: the module of the Ray cluster's tests, the longest,
    comes first, so it starts at once instead of half-way. (Not ``--dist loadgroup``: xdist
    3.8 groups by renaming node ids, which pytest 9.2 no longer reads, so its groups split.)"""
    if hasattr(config, "workerinput"):  # a plain run keeps the collection order
        items.sort(key=lambda item: "ray_address" not in item.fixturenames)  # stable sort


def run_python(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter (what ``import`` costs or registers, from nothing)."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout)


def gymnasium_minari(dataset_id: str, env_id: str = "Reacher-v5", episodes: int = 2,
                     steps: int = 50, observation_dim: int | None = None,
                     with_env: bool = True):
    """A Minari dataset of random-action rollouts of Gymnasium's ``env_id``, written as a
    Minari user would (``create_dataset_from_buffers``, no rc-offline metadata; the first
    ``observation_dim`` numbers of each observation); returns (dataset, what was recorded:
    obs, action, reward per episode)."""
    import warnings

    import gymnasium as gym
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    env = gym.make(env_id)
    width = env.action_space.shape[0]
    rng = np.random.default_rng(0)
    buffers, seen = [], {"obs": [], "action": [], "reward": []}
    for e in range(episodes):
        obs = [env.reset(seed=e)[0]]
        acts, rews = [], []
        for _ in range(steps):
            a = rng.uniform(-1, 1, width).astype(np.float32)
            o, r, _, _, _ = env.step(a)
            obs.append(o)
            acts.append(a)
            rews.append(r)
        obs_arr = np.asarray(obs)[:, :observation_dim]
        buffers.append(EpisodeBuffer(id=e, observations=obs_arr, actions=np.asarray(acts),
                                     rewards=rews, terminations=[False] * steps,
                                     truncations=[False] * (steps - 1) + [True]))
        seen["obs"].append(obs_arr)
        seen["action"].append(np.asarray(acts))
        seen["reward"].append(np.asarray(rews))
    space = gym.spaces.Box(-np.inf, np.inf, (buffers[0].observations.shape[1],), np.float64)
    with warnings.catch_warnings():  # minari's reminders of fields left empty
        warnings.simplefilter("ignore", UserWarning)
        ds = minari.create_dataset_from_buffers(
            dataset_id, buffers, env=env_id if with_env else None, observation_space=space,
            action_space=gym.spaces.Box(-1.0, 1.0, (width,), np.float32),
            algorithm_name="random", data_format="arrow")
    return ds, seen
