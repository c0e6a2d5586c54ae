"""Remote env speed: steps/s through ``python -m navsuite serve`` on loopback beside the same env
in-process, in the same run: the two are stepped in lockstep and each step is timed alone, so that
background load falls on both alike (and the two episodes are checked to be identical).

    python benchmarks/bench_remote.py --out experiments/results/bench_remote.json

Goal: remote >= 85 % of in-process steps/s on the MuJoCo tasks (120x90 frames, teacher acting).
The grid is reported too: its step is an array lookup of microseconds, so remotely it is bound by
the loopback round trip, which the ``overhead_us_per_step`` column shows for every task.

``two_clients_reach_flag`` decides the server's design: two clients on one server (a thread per
client) against two servers with one client each (a process per client), beside two in-process
envs in two processes.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from typing import Any, Callable

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import gymnasium
import mujoco
from navsuite.envs.registration import MUJOCO_TASKS, make_env
from navsuite.remote import make_remote_env
from navsuite.results import write_results
from navsuite.seeds import EVAL_SEED_BASE

WARMUP_STEPS = 20
"""Steps before timing: the GL context is created on the first render."""


def teacher_steps_per_s(env: gymnasium.Env, steps: int, seed: int) -> float:
    """Steps/s with the teacher acting, resets (seed, seed+1, ...) included in the time."""
    _, info = env.reset(seed=seed)
    for _ in range(WARMUP_STEPS):
        _, _, _, _, info = env.step(max(0, info["teacher_action"]))
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(max(0, info["teacher_action"]))
        if terminated or truncated:
            seed += 1
            _, info = env.reset(seed=seed)
    return steps / (time.perf_counter() - start)


def _timed(call: Callable[[], Any]) -> tuple[Any, float]:
    start = time.perf_counter()
    result = call()
    return result, time.perf_counter() - start


def paired_steps_per_s(local: gymnasium.Env, remote: gymnasium.Env, steps: int, seed: int) -> tuple[float, float]:
    """Steps/s of both envs driven in lockstep, each step timed alone (the order alternates), so
    that background load falls on both alike. The two run the same episode, which is checked."""
    envs, elapsed = (local, remote), [0.0, 0.0]
    infos = [env.reset(seed=seed)[1] for env in envs]
    for index in range(WARMUP_STEPS + steps):
        action = max(0, infos[0]["teacher_action"])
        results = [None, None]
        for which in ((0, 1) if index % 2 else (1, 0)):
            results[which], seconds = _timed(lambda: envs[which].step(action))
            elapsed[which] += seconds if index >= WARMUP_STEPS else 0.0
        if results[0][0].tobytes() != results[1][0].tobytes() or results[0][1:] != results[1][1:]:
            raise AssertionError(f"remote and in-process diverged at step {index}")
        infos = [result[4] for result in results]
        if results[0][2] or results[0][3]:
            seed += 1
            for which in (0, 1):
                (_, infos[which]), seconds = _timed(lambda: envs[which].reset(seed=seed))
                elapsed[which] += seconds
    return steps / elapsed[0], steps / elapsed[1]


def start_server() -> tuple[subprocess.Popen, str]:
    """``navsuite serve`` on a free loopback port; returns the process and its HOST:PORT."""
    process = subprocess.Popen(
        [sys.executable, "-m", "navsuite", "serve", "--host", "127.0.0.1", "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    match = re.search(r"on (127\.0\.0\.1:\d+)", process.stdout.readline())
    if not match:
        process.kill()
        raise RuntimeError("the server did not start")
    return process, match.group(1)


def compare(task: str, address: str, steps: int, rounds: int) -> dict[str, float]:
    """Paired rounds on successive seeds; medians over rounds."""
    local, remote = make_env(task), make_remote_env(address, task)
    pairs = [paired_steps_per_s(local, remote, steps, EVAL_SEED_BASE + 1000 * index) for index in range(rounds)]
    local.close()
    remote.close()
    in_process = statistics.median(pair[0] for pair in pairs)
    through_server = statistics.median(pair[1] for pair in pairs)
    return {
        "in_process_steps_per_s": in_process,
        "remote_steps_per_s": through_server,
        "remote_vs_in_process": statistics.median(r / l for l, r in pairs),
        "overhead_us_per_step": 1e6 * (1 / through_server - 1 / in_process),
    }


def _worker(job: tuple[str, str | None, int, int]) -> float:
    task, address, steps, seed = job
    env = make_env(task) if address is None else make_remote_env(address, task)
    try:
        return teacher_steps_per_s(env, steps, seed)
    finally:
        env.close()


def two_clients(task: str, addresses: tuple[str, str], steps: int, rounds: int) -> dict[str, float]:
    """Aggregate steps/s of two client processes: both on one server (a thread per client, the
    design chosen), each on its own server (what a process per client gives), and two in-process
    envs in two processes for scale; alternating rounds, medians."""
    seeds = (EVAL_SEED_BASE, EVAL_SEED_BASE + 1000)
    setups = {
        "in_process_2_processes": (None, None),
        "one_server_2_threads": (addresses[0], addresses[0]),
        "two_servers_1_client_each": addresses,
    }
    results: dict[str, list[float]] = {name: [] for name in setups}
    with mp.get_context("spawn").Pool(2) as pool:
        for _ in range(rounds):
            for name, targets in setups.items():
                jobs = [(task, target, steps, seed) for target, seed in zip(targets, seeds)]
                results[name].append(sum(pool.map(_worker, jobs)))
    row = {f"{name}_steps_per_s": statistics.median(values) for name, values in results.items()}
    row["threads_vs_processes"] = statistics.median(
        t / p for t, p in zip(results["one_server_2_threads"], results["two_servers_1_client_each"])
    )
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/bench_remote.json")
    parser.add_argument("--steps", type=int, default=500, help="timed steps per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--tasks", nargs="+", default=[*MUJOCO_TASKS, "grid15"])
    args = parser.parse_args()

    load_before = os.getloadavg()
    servers = [start_server() for _ in range(2)]
    address = servers[0][1]
    try:
        rows = {}
        for task in args.tasks:
            row = compare(task, address, args.steps, args.rounds)
            rows[task] = {key: round(value, 3) for key, value in row.items()}
            print(f"{task:21s} in-process {row['in_process_steps_per_s']:8.0f} steps/s | remote "
                  f"{row['remote_steps_per_s']:7.0f} ({row['remote_vs_in_process']:.0%}) | "
                  f"+{row['overhead_us_per_step']:.0f} us/step", flush=True)
        addresses = (servers[0][1], servers[1][1])
        concurrent = {key: round(value, 3) for key, value in two_clients("reach_flag", addresses, args.steps, args.rounds).items()}
        print(f"reach_flag, 2 clients: {concurrent}", flush=True)
    finally:
        for process, _ in servers:
            process.terminate()
            process.wait(30)
    mujoco_ratios = [rows[task]["remote_vs_in_process"] for task in args.tasks if task in MUJOCO_TASKS]
    record = {
        "seed": EVAL_SEED_BASE,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "mujoco": mujoco.__version__,
                    "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
                    "load_average_before_after": [round(load_before[0], 2), round(os.getloadavg()[0], 2)]},
        "steps_per_round": args.steps,
        "rounds": args.rounds,
        "goal": {"remote_vs_in_process_mujoco": 0.85},
        "min_remote_vs_in_process_mujoco": min(mujoco_ratios) if mujoco_ratios else None,
        "tasks": rows,
        "two_clients_reach_flag": concurrent,
    }
    print(f"wrote {write_results(args.out, record, indent=2)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
