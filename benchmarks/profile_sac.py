"""Where one SAC update's time goes (torch profiler), and eager vs ``torch.compile``.

1 thread, batch 256, 256x256 networks, random replay data (as ``bench_sac.py``). Prints the
share of op time spent in matmuls, the ops per update, and with ``--compile`` the speed of
the critic and actor losses compiled with inductor against eager, interleaved rounds.

    .venv/bin/python benchmarks/profile_sac.py [--updates 50] [--compile] [--seeds K]

``--seeds K`` profiles a learner of K stacked seeds (each its own batch) and also gives the
shares of ReLU backward and of copies, the element-wise work that grows with K.

``--floor`` times, one by one on warm inputs, every matmul an update does (the shapes of the
learner's own layers), the element-wise passes no unfused implementation can skip (ReLU
forward and backward, bias gradients, the fused Adam steps, Polyak averaging) and the fixed
cost of an update (the same update on 8-wide layers and 8 samples, less those 8-wide
kernels' own times, which hold their dispatch already). Their sum is the fastest
update these kernels allow, given as a share of the core's fp32 limit: the ceiling of the
seed axis's target on this machine.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sac import matmul_gflops, update_flops  # noqa: E402

from rc_offline.agents.allocator import keep_freed_memory  # noqa: E402
from rc_offline.agents.sac import SAC, Batch, SACConfig  # noqa: E402

BUFFER, BATCH = 50_000, 256
MATMULS = ("aten::bmm", "aten::baddbmm", "aten::addmm", "aten::mm")


def replay() -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {"obs": torch.randn(BUFFER, 10, generator=g),
            "action": torch.rand(BUFFER, 2, generator=g) * 2 - 1,
            "reward": torch.randn(BUFFER, generator=g), "done": torch.zeros(BUFFER),
            "next_obs": torch.randn(BUFFER, 10, generator=g)}


def stepper(agent: SAC, buf: dict[str, torch.Tensor], batch: int = BATCH):
    def step() -> None:
        i = torch.randint(BUFFER, (batch,) if agent.seeds == 1 else (agent.seeds, batch))
        agent.update(Batch(buf["obs"][i], buf["action"][i], buf["reward"][i],
                           buf["next_obs"][i], buf["done"][i]))
    return step


class CompiledLossSAC(SAC):
    """The same update with the critic and actor losses compiled (inductor, CPU), forward
    and backward; the optimiser steps, temperature and Polyak averaging stay eager."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._critic_loss = torch.compile(self._critic_loss_fn, dynamic=False)
        self._actor_loss = torch.compile(self._actor_loss_fn, dynamic=False)

    def _critic_loss_fn(self, obs, action, reward, next_obs, done, alpha, noise):
        with torch.no_grad():
            next_action, next_log_prob, _ = self.actor(next_obs, noise)
            next_q = self.critic_target(next_obs, next_action).min(1).values
            target_q = reward + self.config.gamma * (1.0 - done) * (
                next_q - alpha * next_log_prob)
        q = self.critic(obs, action)  # (K, 2, B)
        return (q - target_q[:, None]).square().mean(-1).sum(-1).sum()

    def _actor_loss_fn(self, obs, alpha, noise, params):
        action, log_prob, _ = self.actor(obs, noise)
        q_pi = self.critic(obs, action, params).min(1).values
        return (alpha * log_prob - q_pi).mean(-1).sum(), log_prob.detach()

    def _update(self, batch: Batch) -> dict:
        alpha = self.log_alpha.detach().exp()[:, None]
        shape = (self.seeds, batch.obs.shape[1], self.act_dim)
        loss = self._critic_loss(batch.obs, batch.action, batch.reward, batch.next_obs,
                                 batch.done, alpha, torch.randn(shape))
        self.critic_optim.minimize(loss)
        loss, log_prob = self._actor_loss(batch.obs, alpha, torch.randn(shape),
                                          [p.detach() for p in self._critic_params])
        self.actor_optim.minimize(loss)
        self.actor.weights_changed()
        alpha_loss = -(self.log_alpha[:, None] * (log_prob + self.target_entropy)).mean(-1)
        self.alpha_optim.minimize(alpha_loss.sum())
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, self.config.tau)
        return {}


def profile(updates: int, seeds: int = 1) -> None:
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    step = stepper(SAC(10, 2, SACConfig(), seeds=seeds), replay())
    for _ in range(30):
        step()
    faults0, start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.perf_counter()
    for _ in range(100):
        step()
    seconds = time.perf_counter() - start
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults0
    # glibc serves 256 KB-2.6 MB tensor blocks from fresh mmap pages every update unless
    # freed memory is kept (the learners' setting; --glibc-defaults to see the difference)
    print(f"unprofiled: {100 / seconds:.1f} updates/s, {faults / 100:.0f} minor page faults "
          f"per update")
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    matmul = sum(e.self_cpu_time_total for e in events if e.key in MATMULS)
    print(f"op time per update {total / updates / 1e3:.2f} ms; matmuls {100 * matmul / total:.0f}%"
          f"; aten::copy_ calls per update "
          f"{sum(e.count for e in events if e.key == 'aten::copy_') / updates:.0f}; all op calls "
          f"per update {sum(e.count for e in events if e.key.startswith('aten::')) / updates:.0f}")
    if seeds > 1:
        def share(key: str) -> float:
            return 100 * sum(e.self_cpu_time_total for e in events if e.key == key) / total

        seconds = matmul / updates / 1e6
        print(f"{seeds} seeds: ReLU backward (aten::threshold_backward) {share('aten::threshold_backward'):.0f}%, "
              f"aten::copy_ {share('aten::copy_'):.0f}% of op time; matmuls at "
              f"{seeds * update_flops() / seconds / 1e9:.0f} GFLOP/s")


def best_ms(fn, reps: int = 30) -> float:
    """Best of 3 mean wall times of ``fn`` in ms, after a warm-up (its inputs stay warm)."""
    for _ in range(5):
        fn()
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - start) / reps)
    return 1e3 * best


def net_floor(net, passes: int, backwards: tuple[tuple[bool, bool], ...],
              batch: int = BATCH) -> dict[str, float]:
    """ms per update of one stacked network's unavoidable kernels: ``passes`` forward
    passes (one ``baddbmm`` and, on hidden layers, an in-place ReLU each) and one backward
    per ``(weight_grads, input_grad)`` entry (weight and bias gradients where asked, the
    input gradient of every layer but the first unless asked, ReLU backward per hidden)."""
    members, shapes = net.members, net.layer_shapes()
    x = [torch.randn(members, batch, n) for n in net.sizes]
    w = [torch.randn(members, a, b) for a, b in shapes]
    bias = [torch.randn(members, 1, b) for _, b in shapes]
    matmul = elementwise = 0.0
    for i in range(len(shapes)):
        matmul += passes * best_ms(lambda i=i: torch.baddbmm(bias[i], x[i], w[i]))
    for h in x[1:-1]:  # hidden activations
        elementwise += passes * best_ms(h.relu_)
    for weight_grads, input_grad in backwards:
        for i in range(len(shapes)):
            g = x[i + 1]
            if weight_grads:
                matmul += best_ms(lambda i=i, g=g: x[i].transpose(1, 2).bmm(g))
                elementwise += best_ms(lambda g=g: g.sum(1, keepdim=True))
            if i > 0 or input_grad:
                matmul += best_ms(lambda i=i, g=g: g.bmm(w[i].transpose(1, 2)))
        for h in x[1:-1]:
            # h stands in for the incoming gradient too: same shape, same traffic
            elementwise += best_ms(lambda h=h: torch.ops.aten.threshold_backward(h, h, 0.0))
    return {"matmul": matmul, "elementwise": elementwise}


def kernels(agent: SAC, batch: int = BATCH) -> tuple[float, float]:
    """ms per update of ``agent``'s unavoidable kernels, each timed alone: (matmuls,
    element-wise passes)."""
    # critics: target, online and the actor's pass forward; the critic loss's backward
    # (weights) and the actor loss's (the action's input gradient only); actor: two forward
    # passes (next and current observations), one backward (weights)
    critic = net_floor(agent.critic.net, 3, ((True, False), (False, True)), batch)
    actor = net_floor(agent.actor.net, 2, ((True, False),), batch)
    elementwise = critic["elementwise"] + actor["elementwise"]
    for optim in (agent.critic_optim, agent.actor_optim, agent.alpha_optim):
        grads = [torch.zeros_like(p) for p in optim.params]
        elementwise += best_ms(lambda o=optim, g=grads: o.step(g))
    elementwise += best_ms(lambda: torch._foreach_lerp_(
        agent._target_params, agent._critic_params, 0.005))
    return critic["matmul"] + actor["matmul"], elementwise


def floor(seeds: int) -> None:
    """The fastest update the learner's kernels allow, against the core's fp32 limit."""
    agent = SAC(10, 2, SACConfig(), seeds=seeds)
    matmul, elementwise = kernels(agent)
    measured = best_ms(stepper(agent, replay()), reps=20)
    # the same update on 8-wide layers and 8 samples: what it costs whatever the sizes
    # (Python, dispatch, autograd bookkeeping), the part no kernel fusion removes. Its
    # kernels' own dispatch is in the kernel times above too: counted once, not twice
    tiny = SAC(10, 2, SACConfig(hidden_sizes=(8, 8)), seeds=seeds)
    fixed = best_ms(stepper(tiny, replay(), batch=8), reps=50) - sum(kernels(tiny, batch=8))
    limit_ms = 1e3 * seeds * update_flops() / (matmul_gflops("cpu") * 1e9)

    def share(ms: float) -> str:
        return f"{ms:.2f} ({100 * limit_ms / ms:.0f}%)"

    print(f"{seeds} seed(s), ms per stacked update (share of the fp32 limit): limit "
          f"{limit_ms:.2f}; matmuls alone {share(matmul)}; + fixed cost per update "
          f"{fixed:.2f} = {share(matmul + fixed)}; + unavoidable element-wise passes "
          f"{elementwise:.2f} = floor {share(matmul + fixed + elementwise)}; measured update "
          f"{share(measured)}")


def compare_compile(rounds: int = 4, steps: int = 100, seeds: int = 1) -> None:
    buf = replay()
    eager = stepper(SAC(10, 2, SACConfig(), seeds=seeds), buf)
    compiled = stepper(CompiledLossSAC(10, 2, SACConfig(), seeds=seeds), buf)
    start = time.perf_counter()
    for _ in range(5):
        compiled()
    print(f"compile + 5 updates: {time.perf_counter() - start:.1f} s")
    for _ in range(20):
        eager()
        compiled()
    for r in range(rounds):
        t0 = time.perf_counter()
        for _ in range(steps):
            eager()
        t1 = time.perf_counter()
        for _ in range(steps):
            compiled()
        t2 = time.perf_counter()
        print(f"round {r}: eager {seeds * steps / (t1 - t0):.1f}/s, compiled "
              f"{seeds * steps / (t2 - t1):.1f}/s per seed, compiled/eager "
              f"{(t1 - t0) / (t2 - t1):.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=50)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    parser.add_argument("--seeds", type=int, default=1, help="stacked seeds (the seed axis)")
    parser.add_argument("--floor", action="store_true",
                        help="also time the update's unavoidable kernels one by one")
    parser.add_argument("--glibc-defaults", action="store_true",
                        help="leave malloc untuned (rc-offline's learners keep freed memory)")
    args = parser.parse_args()
    if not args.glibc_defaults:
        keep_freed_memory()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    profile(args.updates, args.seeds)
    if args.floor:
        floor(args.seeds)
    if args.compile:
        compare_compile(seeds=args.seeds)
    print(f"command: `python benchmarks/profile_sac.py {' '.join(sys.argv[1:])}`".rstrip())


if __name__ == "__main__":
    main()
