"""Environment speed: env steps/s with the teacher acting (one process, and a 2-process
AsyncVectorEnv), beside the raw frame rate of ``mujoco.Renderer`` at 120x90 on the same model,
measured in the same run, and the mean reset time.

    python benchmarks/bench_env.py --out experiments/results/bench_env.json

Targets (2-core machine): env steps/s >= 90 % of the raw renderer's frames/s; 2 processes >= 1.8x
one; reset <= 20 ms. For scale, Farama Miniworld does about 850 steps/s at 120x90 here.

Two kinds of two-process runs are measured: Gymnasium's AsyncVectorEnv (lockstep: every step
waits for the slower worker) and two independent processes (how demos and teacher evaluation run).
The same comparison with ``privileged=False`` (no teacher computed) is figure 1 of
``bench_experience.py``.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import time

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import gymnasium
import mujoco
import numpy as np
from benchlib import bare_renderer, timed_render
from navsuite.envs.registration import MUJOCO_TASKS, make_env
from navsuite.results import write_results
from navsuite.seeds import EVAL_SEED_BASE


def teacher_loop(task: str, steps: int, seed: int, with_raw: bool) -> dict[str, float]:
    """Steps the env with the teacher acting. With ``with_raw``, after every step the two bare
    renderers draw the very same state, timed apart from the step, so env and raw renderer are
    compared on identical frames. Resets are timed separately."""
    env = make_env(task)
    raws = [bare_renderer(env, False), bare_renderer(env, True)] if with_raw else []
    _, info = env.reset(seed=seed)
    step_time, raw_time, reset_times = 0.0, [0.0, 0.0], []
    for _ in range(steps):
        start = time.perf_counter()
        _, _, terminated, truncated, info = env.step(info["teacher_action"])
        step_time += time.perf_counter() - start
        for index, renderer in enumerate(raws):
            raw_time[index] += timed_render(renderer, env)
        if terminated or truncated:
            seed += 1
            start = time.perf_counter()
            _, info = env.reset(seed=seed)
            reset_times.append(time.perf_counter() - start)
    while len(reset_times) < 20:
        seed += 1
        start = time.perf_counter()
        env.reset(seed=seed)
        reset_times.append(time.perf_counter() - start)
    for renderer in raws:
        renderer.close()
    env.close()
    result = {"env_steps_per_s": steps / step_time, "reset_ms": 1000 * float(np.mean(reset_times))}
    if with_raw:
        result["raw_renderer_fps"] = steps / raw_time[0]
        result["raw_renderer_frame_sized_buffer_fps"] = steps / raw_time[1]
    return result


def _independent_worker(args: tuple[str, int, int]) -> float:
    task, steps, seed = args
    return teacher_loop(task, steps, seed, with_raw=False)["env_steps_per_s"]


def independent_processes_sps(task: str, steps: int, workers: int = 2) -> float:
    """Aggregate steps/s of ``workers`` processes each stepping its own env (how demonstration
    collection and teacher evaluation use the cores)."""
    jobs = [(task, steps, EVAL_SEED_BASE + 1000 * i) for i in range(workers)]
    with mp.get_context("spawn").Pool(workers) as pool:
        return float(sum(pool.map(_independent_worker, jobs)))


def _make(task: str):
    def thunk():
        return make_env(task)

    return thunk


def vector_sps(task: str, steps_per_env: int, workers: int = 2) -> float:
    envs = gymnasium.vector.AsyncVectorEnv([_make(task) for _ in range(workers)], context="spawn")
    _, infos = envs.reset(seed=[EVAL_SEED_BASE + i for i in range(workers)])
    for _ in range(20):  # warm up: GL contexts are created on the first render in each worker
        _, _, _, _, infos = envs.step(infos["teacher_action"])
    start = time.perf_counter()
    for _ in range(steps_per_env):
        _, _, _, _, infos = envs.step(infos["teacher_action"])
    elapsed = time.perf_counter() - start
    envs.close()
    return workers * steps_per_env / elapsed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/bench_env.json")
    parser.add_argument("--steps", type=int, default=2000, help="env steps per measurement")
    parser.add_argument("--tasks", nargs="+", default=list(MUJOCO_TASKS))
    args = parser.parse_args()

    rows = {}
    for task in args.tasks:
        row = teacher_loop(task, args.steps, EVAL_SEED_BASE, with_raw=True)
        sps = row["env_steps_per_s"]
        row["env_vs_raw_renderer"] = sps / row["raw_renderer_fps"]
        row["env_vs_raw_renderer_frame_sized_buffer"] = sps / row["raw_renderer_frame_sized_buffer_fps"]
        row["vector2_steps_per_s"] = vector_sps(task, args.steps // 2)
        row["vector2_speedup"] = row["vector2_steps_per_s"] / sps
        row["independent2_steps_per_s"] = independent_processes_sps(task, args.steps)
        row["independent2_speedup"] = row["independent2_steps_per_s"] / sps
        rows[task] = {key: round(value, 3) for key, value in row.items()}
        print(
            f"{task:21s} raw {row['raw_renderer_fps']:6.0f} fps (frame-sized buffer "
            f"{row['raw_renderer_frame_sized_buffer_fps']:6.0f}) | env {sps:6.0f} steps/s "
            f"({row['env_vs_raw_renderer']:.0%} / {row['env_vs_raw_renderer_frame_sized_buffer']:.0%}) | "
            f"AsyncVectorEnv(2) {row['vector2_steps_per_s']:6.0f} ({row['vector2_speedup']:.2f}x) | "
            f"2 processes {row['independent2_steps_per_s']:6.0f} ({row['independent2_speedup']:.2f}x) | "
            f"reset {row['reset_ms']:.2f} ms",
            flush=True,
        )
    record = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "mujoco": mujoco.__version__,
                    "MUJOCO_GL": os.environ.get("MUJOCO_GL"), "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS")},
        "seed": EVAL_SEED_BASE,
        "steps_per_measurement": args.steps,
        "targets": {"env_vs_raw_renderer": 0.9, "two_process_speedup": 1.8, "reset_ms": 20.0,
                    "miniworld_reference_steps_per_s": 850},
        "tasks": rows,
    }
    print(f"wrote {write_results(args.out, record, indent=2)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
