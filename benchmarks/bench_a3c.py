"""How A3C's throughput scales with workers: env frames/s of training with 2 and 8 workers on
grid15 and with 2 on reach_flag (reach_flag with 8 workers, the issue's target, is figure 3 of
``bench_experience.py``, beside SB3's A2C).

    python benchmarks/bench_a3c.py --out experiments/results/bench_a3c.json

Each case is a real ``train_a3c`` run (fast network, the task's default action repeat, n-step
length and processes: one per worker on the grid, one per core on MuJoCo) whose budget is sized
to train for about ``--seconds`` after the workers have started. Throughput is read from the
run's own metrics: the training rows' ``sps`` weighted by the steps each covers, leaving out the
first ``--warmup`` seconds' worth of steps at the expected rate (the first rows include spawning
the workers, each of which imports torch). ``epoch_steps`` exceeds the budget, so no test phase
runs. On a 2-core machine 8 workers cannot be faster than 2; the comparison shows what the extra
workers cost (or, batched in 2 processes on MuJoCo, gain).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchlib import interval_rate, machine, metrics_rows
from navsuite.learn.a3c import A3CConfig, train_a3c
from navsuite.results import write_results

CASES = [("grid15", 2), ("grid15", 8), ("reach_flag", 2)]
EXPECTED_SPS = {"grid15": 200, "reach_flag": 1000}
"""Rough env frames/s on 2 cores, only to size each budget; the measurement does not depend on it."""


def bench(task: str, workers: int, seconds: float, warmup: float, root: Path) -> dict:
    warmup_steps = int(EXPECTED_SPS[task] * warmup)
    budget = warmup_steps + int(EXPECTED_SPS[task] * seconds)
    config = A3CConfig(task=task, steps=budget, workers=workers, log_every=max(100, budget // 100),
                       epoch_steps=10 * budget, run_root=str(root))
    started = time.perf_counter()
    run = train_a3c(config, progress=False)
    wall = time.perf_counter() - started
    rate, steps, measured = interval_rate(metrics_rows(run), warmup_steps)
    print(f"{task} x{workers} ({config.processes} processes): {rate:.0f} env frames/s over {steps} frames "
          f"({measured:.1f} s), {wall:.1f} s in all", flush=True)
    return {"task": task, "workers": workers, "processes": config.processes, "net": config.net,
            "action_repeat": config.action_repeat, "n_steps": config.n_steps, "env_frames_per_s": round(rate, 1),
            "measured_frames": steps, "measured_s": round(measured, 1), "budget_frames": budget, "wall_s": round(wall, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/bench_a3c.json")
    parser.add_argument("--seconds", type=float, default=20.0, help="training time measured per case")
    parser.add_argument("--warmup", type=float, default=10.0, help="seconds of steps left out at the start")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        results = [bench(task, workers, args.seconds, args.warmup, Path(root)) for task, workers in CASES]
    record = {"machine": machine(), "seconds": args.seconds, "warmup_s": args.warmup, "test_phases": 0, "results": results}
    print(f"wrote {write_results(args.out, record)}")


if __name__ == "__main__":
    main()
