"""The averaged actor (``actor_average``): a Polyak average of the actor's weights that
starts at the loaded actor, leaves learning untouched, ends a run as its actor, and resumes
exactly."""

from __future__ import annotations

import pytest
import torch
from conftest import interrupted_and_whole
from safetensors.torch import load_file
from test_sac import random_batch

from rc_offline.agents.sac import SAC, SACConfig
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.loop import run_transfer
from rc_offline.transfer.pretrain import PretrainSpec, pretrain

torch.set_num_threads(1)

RATE = 0.2
ACTOR_KEYS = ("actor.trunk.0.weight", "actor.trunk.0.bias", "actor.trunk.2.weight",
              "actor.trunk.2.bias", "actor.head.weight", "actor.head.bias")
TINY = dict(updates=30, budget=60, batch_size=32, eval_every=15, eval_episodes=2,
            checkpoint_every=10, start_updates=5, classifier_warmup=5)


def actor_of(state: dict[str, torch.Tensor], prefix: str = "actor.") -> dict[str, torch.Tensor]:
    return {k: state[prefix + k[6:]] for k in ACTOR_KEYS}


def test_the_average_is_the_polyak_average_of_the_actors_it_followed():
    torch.manual_seed(0)
    agent = SAC(6, 2, SACConfig(hidden_sizes=(32, 32), actor_average=RATE))
    expected = {k: v.double() for k, v in actor_of(agent.state_dict()).items()}
    for i in range(8):
        agent.update(random_batch(seed=i))
        actor = actor_of(agent.state_dict())
        expected = {k: (1 - RATE) * expected[k] + RATE * actor[k].double() for k in expected}
    average = actor_of(agent.state_dict(), "actor_average.")
    for k in ACTOR_KEYS:
        torch.testing.assert_close(average[k].double(), expected[k], atol=1e-6, rtol=0)
        assert not torch.equal(average[k], actor_of(agent.state_dict())[k])  # it lags
    agent.use_actor_average(0)
    actor = actor_of(agent.state_dict())
    assert all(torch.equal(actor[k], average[k]) for k in ACTOR_KEYS)


def test_keeping_an_average_leaves_learning_bit_for_bit_unchanged():
    states = []
    for rate in (0.0, RATE):
        torch.manual_seed(1)
        agent = SAC(6, 2, SACConfig(hidden_sizes=(32, 32), actor_average=rate))
        for i in range(5):
            agent.update(random_batch(seed=i))
        states.append(agent.state_dict())
    plain, averaged = states
    assert not any(k.startswith("actor_average.") for k in plain)
    assert {k for k in averaged if not k.startswith("actor_average.")} == set(plain)
    assert all(torch.equal(plain[k], averaged[k]) for k in plain)


def test_a_learner_without_an_average_starts_one_at_its_own_actor():
    torch.manual_seed(2)
    source = SAC(6, 2, SACConfig(hidden_sizes=(32, 32)))
    source.update(random_batch())
    torch.manual_seed(3)  # other weights, and an average of them
    agent = SAC(6, 2, SACConfig(hidden_sizes=(32, 32), actor_average=RATE))
    agent.load_state_dict(source.state_dict())
    state = agent.state_dict()
    assert all(torch.equal(v, actor_of(source.state_dict())[k])
               for k, v in actor_of(state, "actor_average.").items())


@pytest.fixture(scope="module")
def learner(tmp_path_factory):
    from conftest import random_transitions

    from rc_offline.data.lerobot_io import write_dataset

    root = tmp_path_factory.mktemp("average")
    data = write_dataset(random_transitions(4, seed=2), root / "arm1-euclid-random")
    spec = PretrainSpec(updates=20, batch_size=32, eval_every=20, eval_episodes=1,
                        score_episodes=1, checkpoint_every=20)
    return data, pretrain(str(data), root / "learner", spec, progress=False)


def test_a_run_ends_with_its_average_which_starts_at_the_learner(tmp_path, learner):
    """A rate near 0 keeps the average at the start: the run ends with the learner's own
    actor, though its last actor moved; the run's last evaluation is of that actor."""
    data, path = learner
    start = load_file(str(path / "model.safetensors"))
    config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                            init=str(path), actor_average=1e-9, **TINY)
    run_dir, summary = run_transfer(config, 0, tmp_path / "run", progress=False, video=False)
    final = load_file(str(run_dir / "checkpoint.safetensors"))
    for k in ACTOR_KEYS:
        torch.testing.assert_close(final[f"agent.{k}"], start[k], atol=1e-6, rtol=0)
        torch.testing.assert_close(final[f"agent.actor_average.{k[6:]}"], start[k],
                                   atol=1e-6, rtol=0)
    plain_dir, _ = run_transfer(TransferConfig(source=[str(data)], robot="arm2",
                                               task="manhattan", init=str(path), **TINY),
                                0, tmp_path / "plain", progress=False, video=False)
    plain = load_file(str(plain_dir / "checkpoint.safetensors"))
    assert not torch.allclose(plain["agent.actor.head.weight"], start["actor.head.weight"],
                              atol=1e-3)  # without an average the actor moved


def test_an_averaging_run_with_selection_resumes_to_the_uninterrupted_run(tmp_path, learner,
                                                                         monkeypatch):
    data, path = learner
    config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                            init=str(path), actor_average=0.05, select_steps=10, **TINY)
    again, whole, ours, theirs = interrupted_and_whole(config, tmp_path, monkeypatch)
    assert again["selection"] == whole["selection"]
    assert again["final_return"] == whole["final_return"]
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs if k.startswith("agent.actor"))
