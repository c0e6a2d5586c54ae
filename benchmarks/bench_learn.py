"""Learning-side speed: imitation training samples/s beside a bare torch loop on the same network
and batch (target >= 95 %: the data pipeline must not be the bottleneck), and evaluation steps/s
of a network policy beside the teacher's, for the paper's network and the fast one.

``eval_steps_per_s`` is ``evaluate`` end to end (2 worker processes, their start-up included,
which weighs on short episodes such as the teacher's). One worker's steady state, what a
1000-round evaluation runs at per core, is figure 6 of ``bench_experience.py`` (target >= 90 % of
the teacher's). The forward pass alone (one thread, the worker's batch) is timed here: with the
env's step per worker it says where a worker's time goes.

    python benchmarks/bench_learn.py --out experiments/results/bench_learn.json
"""
from __future__ import annotations

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from navsuite.eval.evaluate import evaluate
from navsuite.learn.imitation import Split, train_epoch
from navsuite.learn.nets import NETS, PolicyNet
from navsuite.learn.policy import NetPolicy
from navsuite.learn.runs import PolicyCard, save_checkpoint
from navsuite.results import write_results
from navsuite.seeds import EVAL_SEED_BASE

OBS_SHAPE = (90, 120, 1)
EVAL_WORKERS, EVAL_ENVS_PER_WORKER = 2, 4
"""The evaluator's layout (``evaluate``'s defaults), used by the eval timing."""


def bare_loop_sps(net: PolicyNet, batch: int, batches: int) -> float:
    """The floor: the same forward/backward/step on tensors that are already batches."""
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4)
    frames = torch.randint(0, 256, (batch, *OBS_SHAPE), dtype=torch.uint8)
    actions = torch.randint(0, 3, (batch,))
    start = time.perf_counter()
    for _ in range(batches):
        loss = F.cross_entropy(net(frames), actions)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return batch * batches / (time.perf_counter() - start)


def trainer_sps(net: PolicyNet, batch: int, batches: int) -> float:
    """navsuite's epoch loop over an in-memory uint8 dataset (gather by index, per-batch stats)."""
    n = batch * batches
    rng = np.random.default_rng(0)
    split = Split.from_arrays(rng.integers(0, 256, (n, *OBS_SHAPE), dtype=np.uint8), rng.integers(0, 3, n))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4)
    return train_epoch(net, optimizer, split, batch, torch.Generator().manual_seed(0))[2]


def forward_ms_per_sample(checkpoint: Path, batch: int, seconds: float = 3.0) -> float:
    """One evaluation worker's forward pass (``NetPolicy``, one thread) per observation."""
    policy = NetPolicy.from_checkpoint(checkpoint)
    observations = np.random.default_rng(0).integers(0, 256, (batch, *OBS_SHAPE), dtype=np.uint8)
    infos, slots = [{}] * batch, list(range(batch))
    policy.act(observations, infos, slots)  # warm up
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        policy.act(observations, infos, slots)
        calls += 1
    elapsed = time.perf_counter() - start
    torch.set_num_threads(2)  # NetPolicy set one; the training loops here use two
    return 1000 * elapsed / (calls * batch)


def eval_steps_per_s(task: str, policy: str, episodes: int) -> float:
    """``evaluate`` end to end, worker start-up included."""
    start = time.perf_counter()
    report = evaluate(task, policy, episodes=episodes, seed=EVAL_SEED_BASE, workers=EVAL_WORKERS,
                      envs_per_worker=EVAL_ENVS_PER_WORKER, progress=False)
    steps = sum(trace["steps"] for trace in report["traces"])
    return steps / (time.perf_counter() - start)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/bench_learn.json")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--batches", type=int, default=30)
    parser.add_argument("--task", default="reach_flag")
    parser.add_argument("--episodes", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(2)

    rows: dict[str, dict[str, float]] = {}
    teacher_sps = eval_steps_per_s(args.task, "teacher", args.episodes)
    for name in NETS:
        torch.manual_seed(0)
        net = PolicyNet(name, OBS_SHAPE, 3)
        bare_loop_sps(net, args.batch, 3)  # warm up
        bare = bare_loop_sps(net, args.batch, args.batches)
        ours = trainer_sps(net, args.batch, args.batches)
        with tempfile.TemporaryDirectory() as directory:
            checkpoint = Path(directory) / "untrained.pt"
            card = PolicyCard(task=args.task, algo="bc", net=name, obs_shape=OBS_SHAPE, n_actions=3)
            save_checkpoint(checkpoint, card, model=net.state_dict())
            policy_sps = eval_steps_per_s(args.task, str(checkpoint), args.episodes)
            forward_ms = forward_ms_per_sample(checkpoint, EVAL_ENVS_PER_WORKER)
        rows[name] = {
            "bare_torch_samples_per_s": round(bare, 1),
            "trainer_samples_per_s": round(ours, 1),
            "trainer_vs_bare": round(ours / bare, 3),
            "eval_steps_per_s": round(policy_sps, 1),
            "eval_vs_teacher": round(policy_sps / teacher_sps, 3),
            "forward_ms_per_sample": round(forward_ms, 2),
        }
        print(f"{name:6s} train {ours:7.1f} samples/s vs bare torch {bare:7.1f} ({ours / bare:.0%}) | "
              f"eval {policy_sps:7.1f} steps/s vs teacher {teacher_sps:7.1f} ({policy_sps / teacher_sps:.0%}) | "
              f"forward {forward_ms:.2f} ms/sample", flush=True)
    record = {
        "seed": EVAL_SEED_BASE,
        "batch": args.batch,
        "task": args.task,
        "torch_threads": 2,
        "eval_workers": EVAL_WORKERS,
        "eval_envs_per_worker": EVAL_ENVS_PER_WORKER,
        "targets": {"trainer_vs_bare": 0.95},
        "teacher": {"eval_steps_per_s": round(teacher_sps, 1)},
        "nets": rows,
    }
    print(f"wrote {write_results(args.out, record, indent=2)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
