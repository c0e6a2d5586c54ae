"""Aggregate env steps/s of A3C training, with 2 and 8 workers, on grid15 and reach_flag.

    python benchmarks/bench_a3c.py --out experiments/results/bench_a3c.json

Each case is a real ``train_a3c`` run (fast network, the task's default frame skip and n-step
length) whose budget is sized to train for about ``--seconds`` after the workers have started.
Throughput is read from the run's own metrics: the training rows' ``sps`` weighted by the steps
each covers, leaving out the first ``--warmup`` seconds' worth of steps at the expected rate (the
first rows include spawning the workers, each of which imports torch) and, as ``train_a3c``'s SPS
column does, the test phases. On a 2-core machine 8 workers cannot be faster than
2; the comparison shows what the extra processes cost.
"""
from __future__ import annotations

import argparse
import csv
import os
import platform
import tempfile
import time
from pathlib import Path

import torch

from navsuite.learn.a3c import A3CConfig, train_a3c
from navsuite.results import write_results

CASES = [("grid15", 2), ("grid15", 8), ("reach_flag", 2), ("reach_flag", 8)]
EXPECTED_SPS = {"grid15": 300, "reach_flag": 300}
"""Rough steps/s on 2 cores, only to size each budget; the measurement does not depend on it."""


def training_rate(run: Path, warmup_steps: int) -> tuple[float, int, float]:
    """(steps/s, steps, seconds) over the training rows after ``warmup_steps`` env steps."""
    steps = seconds = 0.0
    previous = 0
    with (run / "metrics.csv").open() as f:
        for row in csv.DictReader(f):
            if row["epoch"]:
                continue
            step = int(row["step"])
            if previous >= warmup_steps and row["sps"] and float(row["sps"]) > 0:
                steps += step - previous
                seconds += (step - previous) / float(row["sps"])
            previous = step
    return steps / seconds, int(steps), seconds


def bench(task: str, workers: int, seconds: float, warmup: float, root: Path) -> dict:
    warmup_steps = int(EXPECTED_SPS[task] * warmup)
    budget = warmup_steps + int(EXPECTED_SPS[task] * seconds)
    config = A3CConfig(task=task, steps=budget, workers=workers, log_every=max(100, budget // 100),
                       run_root=str(root))
    started = time.perf_counter()
    run = train_a3c(config, progress=False)
    wall = time.perf_counter() - started
    rate, steps, measured = training_rate(run, warmup_steps)
    print(f"{task} x{workers}: {rate:.0f} env steps/s over {steps} steps ({measured:.1f} s), {wall:.1f} s in all")
    return {"task": task, "workers": workers, "net": config.net, "frame_skip": config.frame_skip,
            "n_steps": config.n_steps, "env_steps_per_s": round(rate, 1), "measured_steps": steps,
            "measured_s": round(measured, 1), "budget_steps": budget, "wall_s": round(wall, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/bench_a3c.json")
    parser.add_argument("--seconds", type=float, default=20.0, help="training time measured per case")
    parser.add_argument("--warmup", type=float, default=10.0, help="seconds of steps left out at the start")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        results = [bench(task, workers, args.seconds, args.warmup, Path(root)) for task, workers in CASES]
    record = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "torch": torch.__version__},
        "seconds": args.seconds,
        "warmup_s": args.warmup,
        "results": results,
    }
    print(write_results(args.out, record))


if __name__ == "__main__":
    main()
