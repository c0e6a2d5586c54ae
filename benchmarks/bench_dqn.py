"""DQN training speed: navsuite's DQN beside Stable-Baselines3's DQN on the same env with the same
algorithmic settings (batch 32, an update every 4 env steps, 1000 warm-up steps, target copy every
1000), in the same run. Goal: >= 1.5x SB3's env steps/s.

Each side's own network is used: SB3's ``CnnPolicy`` (NatureCNN, 512 features) and navsuite's
``fast`` net (256 hidden units); their parameter counts are recorded beside the speeds. SB3 is an
optional bench dependency (``pip install stable-baselines3``); without it only navsuite is timed.

    python benchmarks/bench_dqn.py --out experiments/results/bench_dqn.json
"""
from __future__ import annotations

import navsuite  # noqa: F401

import argparse
import os
import tempfile
import time

import torch

from navsuite.envs.registration import make_env
from navsuite.learn.dqn import DQNConfig, train_dqn
from navsuite.results import write_results

SETTINGS = dict(batch_size=32, train_every=4, learning_starts=1_000, target_every=1_000)


def navsuite_sps(task: str, steps: int, threads: int) -> dict:
    """With the package's defaults but ``threads``: on MuJoCo tasks the env steps in a subprocess
    while the network updates. One thread is the default (safe when the cores are shared); two is
    what SB3 takes on this machine."""
    with tempfile.TemporaryDirectory() as runs:
        config = DQNConfig(task=task, steps=steps, buffer_size=steps, run_root=runs, threads=threads,
                           epoch_steps=10 * steps, test_episodes=1, **SETTINGS)
        start = time.perf_counter()
        train_dqn(config, progress=False)
        elapsed = time.perf_counter() - start
    from navsuite.learn.nets import PolicyNet

    env = make_env(task)
    net = PolicyNet("fast", env.observation_space.shape, int(env.action_space.n))
    env.close()
    # the time includes one greedy test episode at the end (the only test phase at this epoch length)
    return {"env_steps_per_s": steps / elapsed, "seconds": elapsed, "parameters": sum(p.numel() for p in net.parameters()),
            "threads": config.resolved().threads, "async_env": config.resolved().async_env}


def sb3_sps(task: str, steps: int) -> dict | None:
    """SB3 as a user runs it: one env in-process, torch's default threads (2 here)."""
    try:
        from stable_baselines3 import DQN
    except ImportError:
        return None
    torch.set_num_threads(os.cpu_count() or 1)  # torch's default; our run may have changed it
    env = make_env(task)
    model = DQN("CnnPolicy", env, buffer_size=steps, learning_starts=SETTINGS["learning_starts"],
                batch_size=SETTINGS["batch_size"], train_freq=SETTINGS["train_every"],
                target_update_interval=SETTINGS["target_every"], learning_rate=1e-4, verbose=0, seed=0, device="cpu")
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    elapsed = time.perf_counter() - start
    parameters = sum(p.numel() for p in model.q_net.parameters())
    env.close()
    return {"env_steps_per_s": steps / elapsed, "seconds": elapsed, "parameters": parameters,
            "threads": torch.get_num_threads()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["grid15", "reach_flag"])
    parser.add_argument("--steps", type=int, default=4_000)
    parser.add_argument("--out", default="experiments/results/bench_dqn.json")
    args = parser.parse_args()
    rows = []
    for task in args.tasks:
        ours = {threads: navsuite_sps(task, args.steps, threads) for threads in (1, 2)}
        theirs = sb3_sps(task, args.steps)
        row = {"task": task, "steps": args.steps, "navsuite_1_thread": ours[1], "navsuite_2_threads": ours[2],
               "sb3": theirs}
        if theirs:
            row["ratio_1_thread"] = ours[1]["env_steps_per_s"] / theirs["env_steps_per_s"]
            row["ratio_2_threads"] = ours[2]["env_steps_per_s"] / theirs["env_steps_per_s"]
        rows.append(row)
        print(f"{task}: navsuite {ours[1]['env_steps_per_s']:.0f} (1 thread) / {ours[2]['env_steps_per_s']:.0f} "
              f"(2 threads) env steps/s" + (f", SB3 {theirs['env_steps_per_s']:.0f}" if theirs else ", SB3 not installed"))
    write_results(args.out, {"settings": SETTINGS, "goal": ">= 1.5x SB3", "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
