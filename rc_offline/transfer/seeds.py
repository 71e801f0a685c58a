"""The seed axis of the run loops: K runs of one variant stepped together in one process.

A SAC update of these small networks is mostly per-operation overhead: K seeds'
updates as one stacked update (:class:`~rc_offline.agents.sac.SAC` with ``seeds=K``) pay it
once. Everything else stays per seed: each seed keeps its own run (:class:`~.loop.Run`: target
world and exact budget, buffers, classifiers, evaluation, run directory, checkpoint), and
only the learning requests of the K runs meet in one stacked update.

- :class:`SeedStreams`: one random stream per seed. A seed's own code runs inside
  ``streams.active(k)``, which swaps the global torch RNG to seed k's stream, so every draw
  it makes (network initialisation, classifier noise, policy noise while acting) is the draw
  a process running that seed alone makes. The stacked learner draws its update noise from
  the same streams' generators. Without streams (one seed, the default) nothing is swapped
  and the global RNG is the seed's stream.
- :class:`SeedGroup` hands out the learners: a run's n-th learner is seed k's member of the
  group's n-th stack (Algorithm 1: its SAC, its domain classifiers and its target reward
  model; Algorithm 2 adds a second SAC and the reverse classifiers, Algorithm 3 three SACs
  and the shared classifiers).
- :class:`~rc_offline.agents.sac.SeedMember` (and ``ClassifierMember``,
  ``RewardModelMember``): one seed's view of a stack, with the single-seed interface.
- :func:`lockstep` drives the K runs' step generators (``Run.step_requests``): each
  yields ``(member, input)`` when it needs an update and gets that member's metrics back;
  the stack's ``update_seeds`` answers the K requests at once.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Generator, Iterator, Sequence
from typing import Any

import torch
from torch import Tensor

from rc_offline.agents.sac import SAC, SACConfig, SeedMember
from rc_offline.compensation.classifiers import (
    ClassifierConfig,
    ClassifierMember,
    DomainClassifiers,
)
from rc_offline.compensation.model import DynamicsModel, DynamicsModelConfig, DynamicsModelMember
from rc_offline.compensation.task import RewardModel, RewardModelConfig, RewardModelMember

__all__ = ["SeedGroup", "SeedMember", "SeedSlot", "SeedStreams", "StepRequests", "active",
           "alone", "lockstep"]

# what a run's step yields and gets back: (learner, its input) -> that learner's metrics;
# the learner is a seed's member of a stack (SAC with a Batch, the domain classifiers
# with their source and target transitions, the reward model with target transitions)
StepRequests = Generator[tuple[Any, Any], dict[str, Tensor], dict[str, Tensor]]


class SeedStreams:
    """Per-seed torch random streams (CPU, and the run's CUDA device when there is one)."""

    def __init__(self, seeds: Sequence[int], device: torch.device):
        self.device = device
        self.cpu = [torch.Generator().manual_seed(s) for s in seeds]
        self.cuda = ([torch.Generator(device=device).manual_seed(s) for s in seeds]
                     if device.type == "cuda" else None)

    @property
    def generators(self) -> list[torch.Generator]:
        """The generators the stacked learner draws its update noise from, one per seed."""
        return self.cuda if self.cuda is not None else self.cpu

    @contextlib.contextmanager
    def active(self, k: int) -> Iterator[None]:
        """Run a block with the global RNG set to seed ``k``'s stream (kept afterwards)."""
        saved = torch.get_rng_state()
        torch.set_rng_state(self.cpu[k].get_state())
        if self.cuda is not None:
            saved_cuda = torch.cuda.get_rng_state(self.device)
            torch.cuda.set_rng_state(self.cuda[k].get_state(), self.device)
        try:
            yield
        finally:
            self.cpu[k].set_state(torch.get_rng_state())
            torch.set_rng_state(saved)
            if self.cuda is not None:
                self.cuda[k].set_state(torch.cuda.get_rng_state(self.device))
                torch.cuda.set_rng_state(saved_cuda, self.device)


def active(streams: SeedStreams | None, k: int):
    """``streams.active(k)``, or nothing to swap for a run alone."""
    return contextlib.nullcontext() if streams is None else streams.active(k)


class SeedGroup:
    """The stacked learners of K runs; :meth:`slot` is what run k asks for its learners."""

    def __init__(self, size: int, streams: SeedStreams | None = None):
        if streams is None and size != 1:
            raise ValueError("a group of several seeds needs their streams")
        self.size, self.streams = size, streams
        self.stacks: list[Any] = []  # SAC or DomainClassifiers, each over the K seeds

    def slot(self, k: int) -> SeedSlot:
        return SeedSlot(self, k)

    def member(self, n: int, k: int, build: Callable[[int, list | None], Any], config: Any):
        """Seed ``k``'s member of the n-th stack (``build(seeds, generators)`` makes it on
        first use), its networks drawn now from the global RNG (seed k's stream inside
        ``streams.active(k)``)."""
        if n == len(self.stacks):
            self.stacks.append(build(self.size, None if self.streams is None
                                     else self.streams.generators))
        stack = self.stacks[n]
        if stack.config != config:
            from rc_offline.errors import RcOfflineError

            raise RcOfflineError("the seeds of one process must share their learner "
                                 "settings; run them with --seeds-per-process 1")
        stack.init_seed(k)
        return stack.member(k)


class SeedSlot:
    """Run k's place in a :class:`SeedGroup`: its learners in the order it asks for them."""

    def __init__(self, group: SeedGroup, k: int):
        self.group, self.k, self.count = group, k, 0

    def _member(self, build: Callable[[int, list | None], Any], config: Any):
        member = self.group.member(self.count, self.k, build, config)
        self.count += 1
        return member

    def learner(self, obs_dim: int, act_dim: int, config: SACConfig,
                device: torch.device) -> SeedMember:
        """This seed's member of a stacked SAC."""
        def build(seeds: int, generators: list | None) -> SAC:
            return SAC(obs_dim, act_dim, config, device=device, seeds=seeds,
                       generators=generators, init=False)

        return self._member(build, config)

    def classifiers(self, act_dim: int, config: ClassifierConfig,
                    device: torch.device) -> ClassifierMember:
        """This seed's member of stacked domain classifiers."""
        def build(seeds: int, generators: list | None) -> DomainClassifiers:
            return DomainClassifiers(act_dim, config, device=device, seeds=seeds,
                                     generators=generators, init=False)

        return self._member(build, config)

    def reward_model(self, act_dim: int, config: RewardModelConfig,
                     device: torch.device) -> RewardModelMember:
        """This seed's member of a stacked target reward model."""
        def build(seeds: int, generators: list | None) -> RewardModel:
            return RewardModel(act_dim, config, device=device, seeds=seeds, init=False)

        return self._member(build, config)


    def dynamics_model(self, obs_dim: int, act_dim: int, config: DynamicsModelConfig,
                       device: torch.device) -> DynamicsModelMember:
        """This seed's member of a stacked target dynamics model (the model mode)."""
        def build(seeds: int, generators: list | None) -> DynamicsModel:
            return DynamicsModel(obs_dim, act_dim, config, device=device, seeds=seeds,
                                 init=False)

        return self._member(build, config)


def alone() -> SeedSlot:
    """The slot of a run with no other seeds (the global RNG is its stream)."""
    return SeedGroup(1).slot(0)


def lockstep(steps: Sequence[StepRequests], streams: SeedStreams | None) -> list[Any]:
    """Drive K step generators together: every request of one round goes to the same
    stacked learner (seed k asks for member k) and is answered by one stacked update. Each
    seed's own code runs inside its stream. Returns each generator's return value."""
    requests: list[tuple[Any, Any] | None] = [None] * len(steps)  # (member, its input)
    results: list[Any] = [None] * len(steps)

    def advance(k: int, reply: dict[str, Tensor] | None) -> None:
        with active(streams, k):
            try:
                requests[k] = steps[k].send(reply)
            except StopIteration as stop:
                requests[k], results[k] = None, stop.value

    for k in range(len(steps)):
        advance(k, None)
    while any(r is not None for r in requests):
        if any(r is None for r in requests):
            raise RuntimeError("seeds of one group fell out of step (one finished its "
                               "update while another asked for a learner)")
        stack = requests[0][0].stack
        if any(m.stack is not stack or m.k != k for k, (m, _) in enumerate(requests)):
            raise RuntimeError("seeds of one group asked for different learners")
        replies = stack.update_seeds([payload for _, payload in requests])
        for k in range(len(steps)):
            advance(k, replies[k])
    return results
