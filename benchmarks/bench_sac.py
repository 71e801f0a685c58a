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

``--bf16`` adds a third row: ours with ``SACConfig(bf16_matmul=True)`` (bfloat16 autocast of
the network matmuls; not the fp32 like-for-like comparison).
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


def make_ours(data: dict[str, np.ndarray], device: str, bf16: bool = False):
    agent = SAC(OBS_DIM, ACT_DIM, SACConfig(hidden_sizes=(256, 256), batch_size=BATCH,
                                            bf16_matmul=bf16), device=device)
    buf = {k: torch.as_tensor(v, device=device) for k, v in data.items()}
    return agent, buf


def run_ours(agent: SAC, buf: dict[str, torch.Tensor], steps: int) -> None:
    metrics = {}
    for _ in range(steps):
        idx = torch.randint(BUFFER, (BATCH,), device=agent.device)
        metrics = agent.update(Batch(buf["obs"][idx], buf["action"][idx], buf["reward"][idx],
                                     buf["next_obs"][idx], buf["done"][idx]))
    metrics_to_floats(metrics)  # a logger reads the metrics once per block: one sync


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
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    data = replay_data(np.random.default_rng(0))
    sb3 = make_sb3(data, args.device)
    agent, buf = make_ours(data, args.device)
    agent_bf16 = make_ours(data, args.device, bf16=True)[0] if args.bf16 else None
    sb3.train(gradient_steps=20, batch_size=BATCH)  # warm-up (allocator, kernels)
    run_ours(agent, buf, 20)
    if agent_bf16 is not None:
        run_ours(agent_bf16, buf, 20)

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
    faults: dict[str, list[int]] = {"sb3": [], "ours": [], "bf16": []}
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
        print(line, file=sys.stderr)
    return sb3_rates, ours_rates, bf16_rates, ratios, bf16_ratios, faults


def report(args, sb3_rates, ours_rates, bf16_rates, ratios, bf16_ratios, faults) -> None:
    import stable_baselines3

    cmd = "python benchmarks/bench_sac.py " + " ".join(sys.argv[1:])
    print(f"\nSAC gradient updates/s ({args.device}, {args.threads} thread(s), batch {BATCH}, "
          f"256x256 actor and twin critics, fp32{', busy neighbour' if args.busy else ''}; {args.rounds} alternating rounds of "
          f"{args.steps} updates)\n")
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
    print(f"\ntorch {torch.__version__}, python {platform.python_version()}, "
          f"{platform.processor() or platform.machine()}")
    print(f"command: `{cmd.strip()}`")


if __name__ == "__main__":
    main()
