"""Steps per second of the grid navigation task, in one process.

    python benchmarks/bench_grid.py --out experiments/results/bench_grid.json

Random actions with resets, for 5×5, 15×15 and 30×30, measured twice: on the plain
:class:`~navsuite.envs.grid.GridNavEnv` (resetting on termination or at the registered step limit)
and through ``gymnasium.make`` with its default wrappers (time limit, order enforcing, passive
checker). The target is 20 000 steps/s on the plain env: the paper's DQN/A3C runs take millions of
steps (1000 epochs of 2500 steps per run), so the environment must not be what they wait for.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np

import navsuite
from navsuite.envs.grid import GridNavEnv
from navsuite.envs.registration import task_spec

SIZES = (5, 15, 30)
TARGET_STEPS_PER_S = 20_000


def random_actions(steps: int, seed: int) -> list[int]:
    """Actions drawn up front so the timing is the environment's, not the sampler's."""
    return np.random.default_rng(seed).integers(0, 4, steps).tolist()


def time_plain(size: int, actions: list[int], limit: int) -> float:
    """Steps/s of the bare env; the loop resets at the target or after ``limit`` steps."""
    env = GridNavEnv(size=size)
    env.reset(seed=0)
    episode_steps = 0
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, _, _ = env.step(action)
        episode_steps += 1
        if terminated or episode_steps == limit:
            env.reset()
            episode_steps = 0
    return len(actions) / (time.perf_counter() - start)


def time_make(size: int, actions: list[int]) -> float:
    """Steps/s through ``gymnasium.make``, whose TimeLimit supplies the truncations."""
    env = gymnasium.make(f"navsuite/Grid{size}-v0")
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def best_of(repeats: int, measure, *args) -> float:
    """The fastest of ``repeats`` runs: the least disturbed by other load on the machine."""
    return max(measure(*args) for _ in range(repeats))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("experiments/results/bench_grid.json"))
    parser.add_argument("--steps", type=int, default=200_000, help="steps per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="measurements per size; the best is kept")
    args = parser.parse_args(argv)

    actions = random_actions(args.steps, seed=0)
    plain, wrapped = {}, {}
    for size in SIZES:
        limit = task_spec(f"grid{size}").max_episode_steps
        plain[str(size)] = round(best_of(args.repeats, time_plain, size, actions, limit))
        wrapped[str(size)] = round(best_of(args.repeats, time_make, size, actions))

    result = {
        "command": shlex.join([Path(sys.executable).name, *sys.argv]),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "target_steps_per_s": TARGET_STEPS_PER_S,
        "steps_per_s": plain,
        "steps_per_s_gymnasium_make": wrapped,
        "meets_target": all(v >= TARGET_STEPS_PER_S for v in plain.values()),
        "steps_per_measurement": args.steps,
        "repeats": args.repeats,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "gymnasium": gymnasium.__version__,
            "navsuite": navsuite.__version__,
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")

    print(f"{'grid':>6} {'plain steps/s':>14} {'make steps/s':>13}  (target >= {TARGET_STEPS_PER_S} plain)")
    for size in SIZES:
        print(f"{size:>3}x{size:<2} {plain[str(size)]:>14,} {wrapped[str(size)]:>13,}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
