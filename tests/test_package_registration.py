"""``import rc_offline`` registers the Gymnasium ids, as Gymnasium plugin packages do, and
stays cheap: it does not import Gymnasium itself (the CLI's start-up must not pay ~0.2 s)."""

from __future__ import annotations

import subprocess
import sys

import pytest

CHECK = """
import gymnasium as gym
env = gym.make("rc_offline/Reacher-v0", robot="arm2", task="manhattan")
obs, _ = env.reset(seed=0)
assert obs.shape == (10,) and env.unwrapped.robot.name == "arm2", obs
"""


@pytest.mark.parametrize("first", [
    "import rc_offline\nimport sys\nassert 'gymnasium' not in sys.modules\n",  # hook, lazy
    "import gymnasium.spaces\nimport rc_offline\n",  # gymnasium already there: at once
], ids=["rc_offline-first", "gymnasium-first"])
def test_import_rc_offline_registers_the_env_ids(first):
    _python(first + CHECK)


def _python(code: str) -> None:
    """Run ``code`` in a fresh interpreter (imports and sys.meta_path of its own)."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def test_the_hook_leaves_once_gymnasium_is_imported():
    code = ("import sys, rc_offline\n"
            "hooks = lambda: [f for f in sys.meta_path if type(f).__module__ == 'rc_offline']\n"
            "assert len(hooks()) == 1\n"
            "import gymnasium\n"
            "assert hooks() == [], sys.meta_path\n")
    _python(code)


def test_reloading_the_package_keeps_one_hook():
    code = ("import importlib, sys, rc_offline\n"
            "importlib.reload(rc_offline); importlib.reload(rc_offline)\n"
            "hooks = lambda: [f for f in sys.meta_path if type(f).__module__ == 'rc_offline']\n"
            "assert len(hooks()) == 1, sys.meta_path\n" + CHECK +
            "assert hooks() == [], sys.meta_path\n")
    _python(code)
