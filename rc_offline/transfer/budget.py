"""The only door to the target world: every step is counted and the budget is enforced."""

from __future__ import annotations

import mujoco
import numpy as np

from rc_offline.envs.world import ReacherWorld

_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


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
        self.world = ReacherWorld(robot, task)
        self.target_budget = int(target_budget)
        self.used = int(used)
        self._seed = int(seed)
        self._episode = 0
        self.obs: np.ndarray | None = None

    @property
    def remaining(self) -> int:
        return self.target_budget - self.used

    def _reset(self) -> None:
        # one seed stream per target episode, so a resumed run replays the same episodes
        seed = int(np.random.SeedSequence([self._seed, 2, self._episode]).generate_state(1)[0])
        self.obs, _ = self.world.reset(seed=seed)
        self._episode += 1

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, bool, bool]:
        """One budgeted step with ``action`` from the current state: (s, a, r, done, truncated)
        plus the next state is ``self.obs`` afterwards."""
        if self.remaining <= 0:
            raise BudgetExceeded(f"target budget of {self.target_budget} steps is spent")
        if self.obs is None:
            self._reset()
        obs = self.obs
        next_obs, reward, terminated, truncated, _ = self.world.step(action)
        self.used += 1
        self.obs = None if (terminated or truncated) else next_obs
        return obs, next_obs, reward, terminated, truncated

    def state(self) -> dict:
        model, data = self.world.model, self.world.data
        physics = np.zeros(mujoco.mj_stateSize(model, _INTEGRATION))
        mujoco.mj_getState(model, data, physics, _INTEGRATION)
        return {"used": self.used, "episode": self._episode, "physics": physics.tolist(),
                "t": self.world._t, "obs": None if self.obs is None else self.obs.tolist()}

    def restore(self, state: dict) -> None:
        """Continue exactly where a checkpointed run stopped (steps spent stay spent)."""
        self.used, self._episode = int(state["used"]), int(state["episode"])
        if state["obs"] is None:
            self.obs = None
            return
        # the whole integration state (incl. warm starts), so the next step is bit-identical;
        # the observation is restored as it was seen, not recomputed
        mujoco.mj_setState(self.world.model, self.world.data, np.array(state["physics"]),
                           _INTEGRATION)
        self.world._obs = np.array(state["obs"])
        self.world._t = int(state["t"])
        self.obs = self.world._obs.copy()
