"""rc-offline: transfer robot policies across robots and tasks by reward compensation.

Importing the package registers its Gymnasium ids (``rc_offline/World-v0`` for any world,
``rc_offline/Reacher-v0``, one per shipped robot card: :mod:`rc_offline.envs.ids`), as
Gymnasium plugin packages do, without importing Gymnasium itself: ``import gymnasium``
costs ~0.2 s, which the CLI's start-up (``rc-offline --help``, ~0.1 s) must not pay. If
Gymnasium is already imported the ids are registered now; otherwise a one-shot import hook
registers them right after Gymnasium's own import finishes, and then removes itself.
"""

from __future__ import annotations

import importlib.util
import sys
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from importlib.machinery import ModuleSpec
    from types import ModuleType

try:
    __version__ = version("rc-offline")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+local"

# The ids of any world -> entry point (the world module is imported only by gymnasium.make);
# rc_offline.envs.ids adds one id per shipped robot card
ENV_IDS = {"rc_offline/Reacher-v0": "rc_offline.envs.world:ReacherWorld",
           "rc_offline/World-v0": "rc_offline.envs.ids:make_world_env"}


def register_envs() -> None:
    """Register rc-offline's Gymnasium ids (idempotent); imports Gymnasium."""
    import gymnasium as gym

    from rc_offline.envs.ids import world_ids  # reads card files; no MuJoCo, no YAML parser

    for world in world_ids(ENV_IDS):
        if world.id not in gym.registry:
            # gymnasium.make("rc_offline/World-v0", robot="arm2", task="manhattan")
            gym.register(world.id, **world.register_kwargs())


class _RegisterAfterGymnasium:
    """A ``sys.meta_path`` finder (duck-typed: ``importlib.abc`` costs ~20 ms) that finds
    nothing itself: when ``gymnasium`` is about to be imported, it hands back the
    real spec with the loader's ``exec_module`` wrapped so that :func:`register_envs` runs
    once Gymnasium's ``__init__`` has finished."""

    rc_offline_gym_hook = True  # an attribute, not the class: importlib.reload makes a new one

    def find_spec(self, fullname: str, path=None, target=None) -> ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        _remove_hook()  # before the lookup below, which would otherwise come back here
        spec = importlib.util.find_spec("gymnasium")
        loader = spec.loader if spec is not None else None
        if loader is None or not hasattr(loader, "exec_module"):
            return spec  # not installed (the import fails as usual) or an unusual loader
        exec_module = loader.exec_module

        def exec_then_register(module: ModuleType) -> None:
            exec_module(module)
            try:
                register_envs()
            except Exception as err:  # never break `import gymnasium` itself
                import warnings

                warnings.warn(f"rc_offline: Gymnasium ids not registered ({err})", stacklevel=2)

        loader.exec_module = exec_then_register  # this spec's own loader instance only
        return spec


def _remove_hook() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not _is_hook(f)]


def _is_hook(finder: object) -> bool:
    return getattr(finder, "rc_offline_gym_hook", False) is True


if "gymnasium" in sys.modules:
    register_envs()
elif not any(_is_hook(f) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
