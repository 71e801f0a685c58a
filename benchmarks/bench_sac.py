"""SAC gradient updates per second: rc-offline's SAC against Stable-Baselines3's, side by side.

Both learners use the same sizes (actor and twin critics 256x256, batch 256, fp32) on one
thread, and both sample their own batches from a filled replay buffer: SB3 through
``model.train(gradient_steps=N, batch_size=256)`` on its ``ReplayBuffer``, ours through random
indexing into preallocated tensors followed by ``SAC.update``. The two alternate for several
rounds in one process (these machines are noisy) and the median per-round ratio is reported.

    .venv/bin/python benchmarks/bench_sac.py [--rounds 5] [--steps 200] [--device cpu] [--bf16]

The table also gives minor page faults per update (``getrusage``), because how glibc's
malloc happens to treat 256-512 KB tensor blocks depends on the process's allocation history:
``benchmarks/profile_sac.py``'s process pays ~1000 per update (fresh mmap pages every
update); both learners in this script run at ~0 (figures in docs/BENCHMARKS.md).

``--busy`` runs a busy-looping Python process beside the measurement, as on a shared machine
(compare ``--threads 1`` with ``--threads 2``: torch's second thread needs the second core).

Both learners run with the allocator setting every rc-offline learner uses
(:func:`rc_offline.agents.allocator.keep_freed_memory`: freed tensor blocks stay in the
process); ``--glibc-defaults`` leaves glibc's malloc as it is, for the comparison.

``--bf16`` adds a third row: ours with ``SACConfig(bf16_matmul=True)`` (bfloat16 autocast of
the network matmuls; not the fp32 like-for-like comparison).

``--layer-norm`` gives our learners LayerNorm critics (``SACConfig(critic_layer_norm=True)``,
``pretrain --critic-layer-norm``): its ratio to SB3 against the plain run's is LayerNorm's cost.

``--seeds 1 2 5 10`` adds the seed axis: a learner holding K seeds as stacked
parameters, each seed sampling its own batch, timed in the same rounds. Its rows give the
per-seed updates/s (K x the stacked updates/s), the ratio to SB3 in the same round and the
share of the fp32 FLOP limit: a matmul microbenchmark (256x256 by 256x256, the layer size)
run in the same process gives the core's GFLOP/s, and :func:`update_flops` the FLOPs of one
seed's update (counted from the layer sizes: 0.57 GFLOP here).
"""

from __future__ import annotations

import argparse
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.agents.allocator import keep_freed_memory  # noqa: E402
from rc_offline.agents.sac import SAC, Batch, SACConfig, metrics_to_floats  # noqa: E402

OBS_DIM, ACT_DIM, BATCH, BUFFER = 10, 2, 256, 50_000


def replay_data(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {"obs": rng.normal(size=(BUFFER, OBS_DIM)).astype(np.float32),
            "action": rng.uniform(-1, 1, size=(BUFFER, ACT_DIM)).astype(np.float32),
            "reward": rng.normal(size=BUFFER).astype(np.float32),
            "next_obs": rng.normal(size=(BUFFER, OBS_DIM)).astype(np.float32),
            "done": np.zeros(BUFFER, dtype=np.float32)}


def make_sb3(data: dict[str, np.ndarray], device: str):
    import gymnasium as gym
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.logger import configure

    class Dummy(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)

    model = SB3SAC("MlpPolicy", Dummy(), policy_kwargs={"net_arch": [256, 256]},
                   buffer_size=BUFFER, batch_size=BATCH, learning_starts=0, device=device,
                   seed=0)
    model.set_logger(configure(None, []))
    rb = model.replay_buffer
    rb.observations[:, 0] = data["obs"]
    rb.next_observations[:, 0] = data["next_obs"]
    rb.actions[:, 0] = data["action"]
    rb.rewards[:, 0] = data["reward"]
    rb.dones[:, 0] = data["done"]
    rb.pos, rb.full = 0, True
    return model


def make_ours(data: dict[str, np.ndarray], device: str, bf16: bool = False, seeds: int = 1,
              layer_norm: bool = False):
    generators = [torch.Generator(device=device).manual_seed(k) for k in range(seeds)]
    config = SACConfig(hidden_sizes=(256, 256), batch_size=BATCH, bf16_matmul=bf16,
                       critic_layer_norm=layer_norm)
    agent = SAC(OBS_DIM, ACT_DIM, config, device=device, seeds=seeds,
                generators=generators if seeds > 1 else None)
    buf = {k: torch.as_tensor(v, device=device) for k, v in data.items()}
    return agent, buf


def run_ours(agent: SAC, buf: dict[str, torch.Tensor], steps: int) -> None:
    metrics = {}
    for _ in range(steps):
        if agent.seeds == 1:
            idx = torch.randint(BUFFER, (BATCH,), device=agent.device)
        else:  # every seed its own batch: (K, B) indices
            idx = torch.randint(BUFFER, (agent.seeds, BATCH), device=agent.device)
        metrics = agent.update(Batch(buf["obs"][idx], buf["action"][idx], buf["reward"][idx],
                                     buf["next_obs"][idx], buf["done"][idx]))
    metrics_to_floats({k: v.sum() for k, v in metrics.items()})  # one sync per block


def update_flops(obs: int = OBS_DIM, act: int = ACT_DIM, hidden: tuple[int, int] = (256, 256),
                 batch: int = BATCH) -> float:
    """Matmul FLOPs of one seed's SAC update: actor forward F_a (next obs: target; obs:
    actor loss, with its backward 2 F_a), twin-critic forward F_c (target critics, critics
    with backward 2 F_c, and the actor's pass through the critics with the input gradient
    only, F_c): 4 F_a + 6 F_c, each matmul 2 m n k."""
    def forward(sizes: list[int], heads: int) -> float:
        return heads * sum(2.0 * batch * a * b for a, b in zip(sizes[:-1], sizes[1:],
                                                                  strict=True))

    f_actor = forward([obs, *hidden, 2 * act], 1)
    f_critic = forward([obs + act, *hidden, 1], 2)
    return 4 * f_actor + 6 * f_critic


def matmul_gflops(device: str, n: int = 256, reps: int = 500) -> float:
    """The core's fp32 matmul rate at the layer size (n x n by n x n), best of 3."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    for _ in range(20):
        a @ b
    best = 0.0
    for _ in range(3):
        t = timed(lambda: [a @ b for _ in range(reps)], [])
        best = max(best, reps * 2.0 * n ** 3 / t / 1e9)
    return best


def timed(fn, faults: list[int]) -> float:
    """Seconds ``fn`` takes; appends the minor page faults it caused to ``faults``."""
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    start, faults0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    fn()
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults0)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds")
    parser.add_argument("--steps", type=int, default=200, help="gradient updates per round")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--bf16", action="store_true", help="also time ours with bf16 matmuls")
    parser.add_argument("--busy", action="store_true",
                        help="keep one other process busy on the CPU while measuring")
    parser.add_argument("--seeds", type=int, nargs="+", default=[],
                        help="also time K stacked seeds (the seed axis), e.g. 1 2 5 10")
    parser.add_argument("--layer-norm", action="store_true",
                        help="our learners with LayerNorm critics")
    parser.add_argument("--glibc-defaults", action="store_true",
                        help="leave malloc untuned (rc-offline's learners keep freed memory)")
    args = parser.parse_args()
    if not args.glibc_defaults:
        keep_freed_memory()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    data = replay_data(np.random.default_rng(0))
    sb3 = make_sb3(data, args.device)
    norm = args.layer_norm
    agent, buf = make_ours(data, args.device, layer_norm=norm)
    agent_bf16 = make_ours(data, args.device, bf16=True, layer_norm=norm)[0] if args.bf16 else None
    args.stacks = {k: make_ours(data, args.device, seeds=k, layer_norm=norm)[0]
                   for k in args.seeds}
    sb3.train(gradient_steps=20, batch_size=BATCH)  # warm-up (allocator, kernels)
    run_ours(agent, buf, 20)
    if agent_bf16 is not None:
        run_ours(agent_bf16, buf, 20)
    for stack in args.stacks.values():
        run_ours(stack, buf, 5)

    neighbour = (subprocess.Popen([sys.executable, "-c", "while True: pass"])
                 if args.busy else None)
    try:
        rates = measure(args, sb3, agent, agent_bf16, buf)
    finally:
        if neighbour is not None:
            neighbour.kill()
    report(args, *rates)


def measure(args, sb3, agent, agent_bf16, buf):
    """Alternating rounds; returns per-round rates, ratios and page faults."""
    ours_rates, sb3_rates, bf16_rates, ratios, bf16_ratios = [], [], [], [], []
    args.seed_rates, args.seed_ratios, args.gflops = {}, {}, []
    faults: dict[str, list[int]] = {"sb3": [], "ours": [], "bf16": []}
    args.seed_faults = {}
    for r in range(args.rounds):
        t_sb3 = timed(lambda: sb3.train(gradient_steps=args.steps, batch_size=BATCH),
                      faults["sb3"])
        t_ours = timed(lambda: run_ours(agent, buf, args.steps), faults["ours"])
        sb3_rates.append(args.steps / t_sb3)
        ours_rates.append(args.steps / t_ours)
        ratios.append(t_sb3 / t_ours)
        line = (f"round {r}: sb3 {sb3_rates[-1]:.1f}/s  ours {ours_rates[-1]:.1f}/s  "
                f"ratio {ratios[-1]:.2f}")
        if agent_bf16 is not None:
            t_bf16 = timed(lambda: run_ours(agent_bf16, buf, args.steps), faults["bf16"])
            bf16_rates.append(args.steps / t_bf16)
            bf16_ratios.append(t_sb3 / t_bf16)
            line += f"  ours-bf16 {bf16_rates[-1]:.1f}/s  ratio {bf16_ratios[-1]:.2f}"
        for k, stack in args.stacks.items():
            steps = max(10, args.steps // k)  # about the same seed-updates per row
            t_k = timed(lambda stack=stack, steps=steps: run_ours(stack, buf, steps),
                        args.seed_faults.setdefault(k, []))
            args.seed_faults[k][-1] /= steps
            args.seed_rates.setdefault(k, []).append(k * steps / t_k)  # per-seed updates/s
            args.seed_ratios.setdefault(k, []).append(args.seed_rates[k][-1] / sb3_rates[-1])
            line += f"  K={k} {args.seed_rates[k][-1]:.1f}/s"
        args.gflops.append(matmul_gflops(args.device))
        line += f"  matmul {args.gflops[-1]:.0f} GFLOP/s"
        print(line, file=sys.stderr)
    return sb3_rates, ours_rates, bf16_rates, ratios, bf16_ratios, faults


def report(args, sb3_rates, ours_rates, bf16_rates, ratios, bf16_ratios, faults) -> None:
    import stable_baselines3

    cmd = "python benchmarks/bench_sac.py " + " ".join(sys.argv[1:])
    setting = ", glibc malloc defaults" if args.glibc_defaults else ", freed memory kept"
    setting += ", our critics with LayerNorm" if args.layer_norm else ""
    print(f"\nSAC gradient updates/s ({args.device}, {args.threads} thread(s), batch {BATCH}, "
          f"256x256 actor and twin critics, fp32{', busy neighbour' if args.busy else ''}"
          f"{setting}; {args.rounds} alternating rounds of {args.steps} updates)\n")
    print("| learner | median updates/s | min | max | page faults / update |")
    print("|---|---:|---:|---:|---:|")
    rows = [("Stable-Baselines3 SAC " + stable_baselines3.__version__, sb3_rates, "sb3"),
            ("rc-offline SAC (fp32)", ours_rates, "ours")]
    if bf16_rates:
        rows.append(("rc-offline SAC (bf16_matmul)", bf16_rates, "bf16"))
    for name, rates, key in rows:
        per_update = statistics.median(faults[key]) / args.steps
        print(f"| {name} | {statistics.median(rates):.1f} | {min(rates):.1f} | "
              f"{max(rates):.1f} | {per_update:.0f} |")
    print(f"\nmedian ratio rc-offline (fp32) / SB3: **{statistics.median(ratios):.2f}x** "
          f"(per-round: {', '.join(f'{x:.2f}' for x in ratios)})")
    if bf16_ratios:
        print(f"median ratio rc-offline (bf16_matmul) / SB3: "
              f"**{statistics.median(bf16_ratios):.2f}x** "
              f"(per-round: {', '.join(f'{x:.2f}' for x in bf16_ratios)})")
    if args.seeds:
        report_seed_axis(args)
    print(f"\ntorch {torch.__version__}, python {platform.python_version()}, "
          f"{platform.processor() or platform.machine()}")
    print(f"command: `{cmd.strip()}`")


def report_seed_axis(args) -> None:
    gflops = statistics.median(args.gflops)
    flops = update_flops()
    limit = gflops * 1e9 / flops
    print(f"\nSeed axis: K seeds stacked in one learner. Matmul {gflops:.0f} GFLOP/s (256x256 "
          f"fp32, median of rounds), {flops / 1e9:.3f} GFLOP per seed's update, so the "
          f"limit is {limit:.0f} updates/s per seed-equivalent.\n")
    print("| K | per-seed updates/s (median) | stacked updates/s | x SB3 (same round) | "
          "share of FLOP limit | page faults / stacked update |")
    print("|---:|---:|---:|---:|---:|---:|")
    for k, rates in args.seed_rates.items():
        rate = statistics.median(rates)
        print(f"| {k} | {rate:.1f} | {rate / k:.1f} | "
              f"{statistics.median(args.seed_ratios[k]):.2f}x | {rate / limit:.0%} | "
              f"{statistics.median(args.seed_faults[k]):.0f} |")


if __name__ == "__main__":
    main()
