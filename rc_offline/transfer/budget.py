"""The only door to the target world: every step is counted and the budget is enforced."""

from __future__ import annotations

import numpy as np

from rc_offline.envs.family import make_world


class BudgetExceeded(RuntimeError):
    """Raised when a learner tries to step the target world past its budget."""


class TargetWorld:
    """A target world with an exact step budget (``target_budget``).

    Resets are free; each ``step`` is one budgeted transition. Evaluation never goes through
    here (it uses its own worlds and seeds), so evaluation data cannot reach a buffer.
    """

    def __init__(self, robot, task, target_budget: int, seed: int, used: int = 0):
        if target_budget < 0:
            raise ValueError("target_budget must be >= 0")
        self.world = make_world(robot, task)
        self.target_budget = int(target_budget)
        self.used = int(used)
        self._seed = int(seed)
        self._episode = 0
        self.obs: np.ndarray | None = None
        self.signals: np.ndarray | None = None  # the last step's reward signals (locomotion)

    @property
    def remaining(self) -> int:
        return self.target_budget - self.used

    def _reset(self) -> None:
        # one seed stream per target episode, so a resumed run replays the same episodes
        seed = int(np.random.SeedSequence([self._seed, 2, self._episode]).generate_state(1)[0])
        self.obs, _ = self.world.reset(seed=seed)
        self._episode += 1

    def start_episode(self, seed: int) -> None:
        """Reset now to the initial state of ``seed`` (free, like every reset): episodes of
        the caller's choosing, e.g. the same initial states for two candidate policies."""
        self.obs, _ = self.world.reset(seed=int(seed))

    def end_episode(self) -> None:
        """Cut the current episode here: the next step starts a new one."""
        self.obs = None

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, bool, bool]:
        """One budgeted step with ``action`` from the current state: (s, s', r, terminated,
        truncated); the step's reward signals (where the world has them) are ``self.signals``
        and the state to act from next is ``self.obs`` (None after an episode's end)."""
        if self.remaining <= 0:
            raise BudgetExceeded(f"target budget of {self.target_budget} steps is spent")
        if self.obs is None:
            self._reset()
        obs = self.obs
        next_obs, reward, terminated, truncated, info = self.world.step(action)
        self.signals = None if "signals" not in info else np.asarray(info["signals"], np.float64)
        self.used += 1
        self.obs = None if (terminated or truncated) else next_obs
        return obs, next_obs, reward, terminated, truncated

    def state(self) -> dict:
        return {"used": self.used, "episode": self._episode,
                "obs": None if self.obs is None else self.obs.tolist(),
                **({} if self.obs is None else self.world.checkpoint_state())}

    def restore(self, state: dict) -> None:
        """Continue exactly where a checkpointed run stopped (steps spent stay spent)."""
        self.used, self._episode = int(state["used"]), int(state["episode"])
        if state["obs"] is None:
            self.obs = None
            return
        self.world.restore_checkpoint_state(state)
        self.obs = np.array(state["obs"])
