"""The `cnn` agent's cost by size: the learner's time per PPO minibatch and the rollout policy's per
step, for choosing the CPU default (README, "Training throughput on CPUs").

Each size (in float32, and some in bfloat16: `model.precision`, the CPU default's where the CPU has
it): forward, backward and an Adam step over one minibatch of 512 samples as the CPU default
cuts them (16 sequences of 32 steps, episode starts inside, 64x64 frames), and a policy forward
under `torch.inference_mode` for 32 envs, one step. Sizes interleaved over `--rounds` rounds,
medians. What a size does to learning is not measured here: that takes training runs.
Run: .venv/bin/python bench/agent_sizes.py [--rounds 5] [--threads 2]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from objnav_train.models import make_agent, model_config
from machine import describe  # bench/, the script's directory
from arg_types import positive_int  # bench/, the script's directory

SIZES = {  # name: ModelConfig fields
    "default (16,16,32 -> 32, GRU 128)": {},
    "default in bfloat16": {"precision": "bfloat16"},
    "conv1 8 wide": {"cnn_widths": (8, 16, 32)},
    "GRU input 16x7x7": {"cnn_channels": 16},
    "conv1 8 wide, GRU input 16x7x7": {"cnn_widths": (8, 16, 32), "cnn_channels": 16},
    "8,8,16 -> 16": {"cnn_widths": (8, 8, 16), "cnn_channels": 16},
    "GRU 64": {"hidden": 64},
    "8,8,16 -> 16 in bfloat16": {"cnn_widths": (8, 8, 16), "cnn_channels": 16, "precision": "bfloat16"},
}


def learner_ms(agent, t: int = 32, n: int = 16, reps: int = 8) -> float:
    opt = torch.optim.Adam(agent.parameters(), lr=1e-4)
    g = torch.Generator().manual_seed(0)
    obs = {"rgb": torch.randint(0, 256, (t, n, 64, 64, 3), dtype=torch.uint8, generator=g),
           "goal": torch.randint(0, 12, (t, n), generator=g)}
    starts = (torch.rand(t, n, generator=g) < 0.15).float()  # the CPU default's ~7-step episodes
    times = []
    for _ in range(reps + 2):
        t0 = time.perf_counter()
        logits, values, _ = agent(obs, agent.initial_hidden(n), starts)
        loss = logits.logsumexp(-1).mean() + values.pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times[2:])


def policy_ms(agent, n: int = 32, reps: int = 20) -> float:
    obs = {"rgb": torch.randint(0, 256, (1, n, 64, 64, 3), dtype=torch.uint8), "goal": torch.zeros(1, n, dtype=torch.long)}
    hidden, starts = agent.initial_hidden(n), torch.zeros(1, n)
    times = []
    with torch.inference_mode():
        for _ in range(reps + 3):
            t0 = time.perf_counter()
            agent(obs, hidden, starts)
            times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times[3:])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=positive_int, default=5)
    ap.add_argument("--threads", type=positive_int, default=2)
    args = ap.parse_args()
    print(describe(), flush=True)
    torch.set_num_threads(args.threads)
    agents = {}
    for name, fields in SIZES.items():
        torch.manual_seed(0)
        agents[name] = make_agent(model_config("cnn", **fields), n_actions=4)
    learn = {k: [] for k in SIZES}
    infer = {k: [] for k in SIZES}
    for _ in range(args.rounds):  # interleaved: every size sees the same machine weather
        for name, agent in agents.items():
            learn[name].append(learner_ms(agent))
            infer[name].append(policy_ms(agent))
    base_l, base_i = statistics.median(learn[next(iter(SIZES))]), statistics.median(infer[next(iter(SIZES))])
    print(f"cnn agent sizes, {args.threads} torch threads, medians of {args.rounds} rounds "
          "(learner: fwd+bwd+Adam on 512 samples; policy: one step of 32 envs)")
    for name, agent in agents.items():
        params = sum(p.numel() for p in agent.parameters())
        lm, im = statistics.median(learn[name]), statistics.median(infer[name])
        print(f"  {name:<36} {params / 1e3:6.0f}k params  learner {lm:6.1f} ms ({lm / base_l:4.2f}x)  "
              f"policy {im:5.2f} ms ({im / base_i:4.2f}x)")
    # the CPU default's update: 4 epochs x 2 minibatches; a rollout: 32 policy steps
    lm, im = statistics.median(learn[next(iter(SIZES))]), statistics.median(infer[next(iter(SIZES))])
    print(f"  default per 1,024 env steps: learner {8 * lm:.0f} ms, policy {32 * im:.0f} ms (float32)")


if __name__ == "__main__":
    main()
