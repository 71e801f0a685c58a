"""Do no harm: a transfer from a pretrained start ends with the better of its starting policy
and its final one, as the target episodes the budget already pays for measure them.

Fine-tuning can lose what the start knew (critics that meet target data, a few thousand
updates of an actor that chases their errors). So the starting policy stays a candidate, as
in policy-set methods (PEX): before the first update it runs ``select_steps`` target steps
deterministically, in episodes of at most ``select_steps`` steps (at most the world's time
limit) from fixed initial states, one after another until the steps are spent (a robot that
falls early runs more episodes); after the last update the final policy runs the same
episodes from the same initial states (common random numbers: the two returns differ by the
policies, not by the draws). The run keeps the final actor unless the starting one returned
more over the episodes both completed, by more than ``margin`` standard errors of the paired
differences where a margin is given: the final policy is what the budget paid for, so the
start must show it is better, not only draw a luckier episode. A single common episode has
no spread to measure; there the plain comparison decides (do no harm: the start it knows is
kept where it returned more). With more starting candidates (``start_candidates``: other
learners, e.g. one that clones the data beside one that leans on its critic) each runs the
same episodes before the first update and the run starts from the one that returned most;
that start is the final policy's rival. Every such step is a budgeted target step and enters
the target buffer like any other (the first ones are on-policy data of the start, which the
critics learn from first).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

SELECTION_STREAM = 3  # the initial-state seeds' stream, apart from TargetWorld's own (2)
DISCARDED = "discarded."  # checkpoint prefix of the final actor the rule turned down


def common_means(returns: list[list[float]]) -> list[float]:
    """Each candidate's mean return over the episodes every candidate completed (common
    random numbers: the same initial states, in order)."""
    k = min(len(r) for r in returns)
    return [float(np.mean(r[:k])) for r in returns]


def start_wins(initial: list[float], final: list[float], margin: float) -> bool:
    """Whether the start beat the final policy over the episodes both completed: by anything
    (``margin`` 0, or a single common episode, which has no spread), or by more than
    ``margin`` standard errors of the paired differences."""
    initial_mean, final_mean = common_means([initial, final])
    se = difference_se(initial, final)
    if margin <= 0 or se is None:
        return initial_mean > final_mean
    return initial_mean - final_mean > margin * se


def difference_se(initial: list[float], final: list[float]) -> float | None:
    """The standard error of the mean paired difference over the common episodes (None for
    fewer than two)."""
    k = min(len(initial), len(final))
    if k < 2:
        return None
    d = np.asarray(initial[:k], dtype=np.float64) - np.asarray(final[:k], dtype=np.float64)
    return float(d.std(ddof=1) / np.sqrt(k))


class PolicySelection:
    """The candidates' episodes in the target world and the choice between them."""

    def __init__(self, steps: int, episode_steps: int, seed: int, margin: float = 0.0):
        self.steps = int(steps)
        self.margin = float(margin)  # standard errors the start must win by (0: anything)
        self.horizon = min(self.steps, int(episode_steps))
        self.episodes = max(1, self.steps // self.horizon)  # where no episode ends early
        self._seed = int(seed)
        self.initial_returns: list[float] = []  # the start's episodes, in order
        self.final_returns: list[float] = []  # the final policy's, from the same states
        self.initial_return: float | None = None  # each side's mean over the episodes
        self.final_return: float | None = None  # both completed
        self.start_returns: list[float] = []  # each starting candidate's mean, in order
        self.start = 0  # the candidate the run started from
        self.steps_used = 0  # by the candidates so far (the rest of the budget is learning's)

    def _episode_seed(self, i: int) -> int:
        return int(np.random.SeedSequence([self._seed, SELECTION_STREAM, i]).generate_state(1)[0])

    @property
    def chosen(self) -> str | None:
        """'initial' or 'final' once both have run (a tie keeps the final policy)."""
        if self.initial_return is None or self.final_return is None:
            return None
        if not self.final_returns:  # a state restored from before the episodes were kept
            return "initial" if self.initial_return > self.final_return else "final"
        return ("initial" if start_wins(self.initial_returns, self.final_returns, self.margin)
                else "final")

    def run(self, act: Callable[[np.ndarray], np.ndarray], target, add) -> list[float]:
        """The returns of ``act`` (deterministic) over the candidate episodes, each step taken
        in ``target`` (a :class:`~.budget.TargetWorld`) and handed to ``add(obs, action,
        reward, next_obs, done, truncated, signals)``. Episodes of at most ``horizon`` steps
        follow each other from the fixed initial states until ``steps`` are spent: a robot
        that falls early runs more of them (the budget it was given is used, and the
        comparison rests on more episodes). An episode the step limit cuts short is not
        counted."""
        returns, used, i = [], 0, 0
        while used < self.steps:
            target.start_episode(self._episode_seed(i))
            total, completed = 0.0, False
            for t in range(self.horizon):
                obs = target.obs
                action = act(obs)
                obs, next_obs, reward, done, truncated = target.step(action)
                used += 1
                total += float(reward)
                completed = done or truncated or t == self.horizon - 1
                cut = truncated or t == self.horizon - 1 or used == self.steps
                add(obs, action, reward, next_obs, done, cut, target.signals)  # cut: bootstrap
                if completed or used == self.steps:
                    break
            target.end_episode()
            if completed:
                returns.append(total)
            i += 1
        self.steps_used += used
        return returns

    def choose_start(self, returns: list[list[float]]) -> int:
        """The starting candidate that returned most over the episodes every candidate
        completed (the first on a tie): the start."""
        self.start_returns = common_means(returns)
        self.start = int(np.argmax(self.start_returns))
        self.initial_returns = [float(r) for r in returns[self.start]]
        self.initial_return = self.start_returns[self.start]
        return self.start

    def choose_final(self, returns: list[float]) -> str:
        """The final policy's episodes against the start's: 'initial' or 'final'."""
        self.final_returns = [float(r) for r in returns]
        self.initial_return, self.final_return = common_means([self.initial_returns,
                                                               self.final_returns])
        return self.chosen

    def state(self) -> dict:
        return {"initial_return": self.initial_return, "final_return": self.final_return,
                "initial_returns": self.initial_returns, "final_returns": self.final_returns,
                "steps_used": self.steps_used, "start_returns": self.start_returns,
                "start": self.start}

    def restore(self, state: dict) -> None:
        self.initial_return = state["initial_return"]
        self.final_return = state["final_return"]
        self.initial_returns = list(state.get("initial_returns", []))
        self.final_returns = list(state.get("final_returns", []))
        self.steps_used = int(state["steps_used"])
        self.start_returns = list(state.get("start_returns", []))
        self.start = int(state.get("start", 0))

    def summary(self) -> dict:
        return {"steps": self.steps, "episodes": self.episodes, "horizon": self.horizon,
                **self.state(), "compared_episodes": min(len(self.initial_returns),
                                                         len(self.final_returns)),
                "margin": self.margin,
                "difference_se": difference_se(self.initial_returns, self.final_returns),
                "chosen": self.chosen}
