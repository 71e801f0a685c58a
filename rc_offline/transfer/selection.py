"""Do no harm: a transfer from a pretrained start ends with the better of its starting policy
and its final one, as the target episodes the budget already pays for measure them.

Fine-tuning can lose what the start knew (critics that meet target data, a few thousand
updates of an actor that chases their errors). So the starting policy stays a candidate, as
in policy-set methods (PEX): before the first update it runs ``select_steps`` target steps
deterministically, in episodes of at most ``select_steps`` steps (at most the world's time
limit) from fixed initial states; after the last update the final policy runs the same
episodes from the same initial states (common random numbers: the two returns differ by the
policies, not by the draws). The run keeps the final actor unless the starting one returned
more. With more starting candidates (``start_candidates``: other learners, e.g. one that
clones the data beside one that leans on its critic) each runs the same episodes before the
first update and the run starts from the one that returned most; that start is the
final policy's rival. Every such step is a budgeted target step and enters the target buffer like any other
(the first ones are on-policy data of the start, which the critics learn from first).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

SELECTION_STREAM = 3  # the initial-state seeds' stream, apart from TargetWorld's own (2)
DISCARDED = "discarded."  # checkpoint prefix of the final actor the rule turned down


class PolicySelection:
    """The two candidates' episodes in the target world and the choice between them."""

    def __init__(self, steps: int, episode_steps: int, seed: int):
        self.steps = int(steps)
        self.horizon = min(self.steps, int(episode_steps))
        self.episodes = max(1, self.steps // self.horizon)
        self._seeds = [int(np.random.SeedSequence([seed, SELECTION_STREAM, i]).generate_state(1)[0])
                       for i in range(self.episodes)]
        self.initial_return: float | None = None
        self.final_return: float | None = None
        self.start_returns: list[float] = []  # each starting candidate's, in order
        self.start = 0  # the candidate the run started from
        self.steps_used = 0  # by both candidates so far (the rest of the budget is learning's)

    @property
    def chosen(self) -> str | None:
        """'initial' or 'final' once both have run (a tie keeps the final policy)."""
        if self.initial_return is None or self.final_return is None:
            return None
        return "initial" if self.initial_return > self.final_return else "final"

    def run(self, act: Callable[[np.ndarray], np.ndarray], target, add) -> float:
        """Mean return of ``act`` (deterministic) over the candidate episodes, each step
        taken in ``target`` (a :class:`~.budget.TargetWorld`) and handed to ``add(obs, action,
        reward, next_obs, done, truncated, signals)``."""
        returns = []
        for seed in self._seeds:
            target.start_episode(seed)
            total = 0.0
            for t in range(self.horizon):
                obs = target.obs
                action = act(obs)
                obs, next_obs, reward, done, truncated = target.step(action)
                cut = truncated or t == self.horizon - 1  # a cut is a truncation: bootstrap
                add(obs, action, reward, next_obs, done, cut, target.signals)
                self.steps_used += 1
                total += float(reward)
                if done or truncated:
                    break
            target.end_episode()
            returns.append(total)
        return float(np.mean(returns))

    def choose_start(self, returns: list[float]) -> int:
        """The starting candidate that returned most (the first on a tie): the start."""
        self.start_returns = [float(r) for r in returns]
        self.start = int(np.argmax(self.start_returns))
        self.initial_return = self.start_returns[self.start]
        return self.start

    def state(self) -> dict:
        return {"initial_return": self.initial_return, "final_return": self.final_return,
                "steps_used": self.steps_used, "start_returns": self.start_returns,
                "start": self.start}

    def restore(self, state: dict) -> None:
        self.initial_return = state["initial_return"]
        self.final_return = state["final_return"]
        self.steps_used = int(state["steps_used"])
        self.start_returns = list(state.get("start_returns", []))
        self.start = int(state.get("start", 0))

    def summary(self) -> dict:
        return {"steps": self.steps, "episodes": self.episodes, "horizon": self.horizon,
                **self.state(), "chosen": self.chosen}
