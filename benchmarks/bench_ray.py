"""What the Ray backend costs on one machine (issue #23): a two-node Ray cluster on this machine, one
CPU per node, against the local path with the same two workers, in one run.

    python benchmarks/bench_ray.py --out experiments/results/bench_ray.json

Each case is measured in ``--repeats`` rounds, the local path and Ray back to back, each round's
order rotated by one, and its ratio is the median of the rounds' ratios: on a shared machine the
throughput of either side moves between minutes by more than the gap to a goal (the JSON's
Hogwild frames/s of one case across its rounds show how much), and a round sees the same
neighbours.

1. Evaluation throughput, episodes/s: the evaluation stream of a barely trained policy (the fast
   network, reach the flag at 120x90, each episode cut at ``--limit-scale`` of the time limit so
   that every one is the same length) over ``--episodes`` rounds, on 2 local processes and on 2
   Ray actors; the ratio is of the steady state (first episode back to last), and the ratio with
   start-up (spawning processes or starting actors, building envs) is recorded beside it.
2. A3C env frames/s on reach the flag: the same ``train_a3c`` config (action repeat 5, fast
   network; 2 workers in 2 processes, and the default 8 workers in 2) with the local Hogwild
   processes and with Ray actors on the two nodes, read from the run's own metrics after a
   warm-up, as ``bench_a3c.py`` does. A third arm runs the Ray engine with one rollout per actor
   call instead of its default two (``A3CConfig.rollouts_per_call``): what that batching buys.
   Beside each, the CPU seconds of the learner and of every
   other process (:class:`CpuShares`), which say where the cores went, and the Ray learner's
   log lines (gradient bytes per update, snapshots, whether the replicas ended in step).
3. What one update costs each replica of the Ray engine (rebuilding a compact gradient and the
   Adam step, milliseconds), for updates of 5 and of 20 decisions: 1 and 4 envs per actor; with
   the gradient written into the parameters' gradient tensors, as the engine does, and into
   fresh tensors, which costs the kernel's page faults.

Goals (the issue): Ray ≥ 0.9x the local pool for evaluation, ≥ 0.8x Hogwild for A3C.
"""
from __future__ import annotations

import argparse
import logging
from logging.handlers import BufferingHandler
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from navsuite import cluster

os.environ.update(cluster.KEEP_LOOPBACK)  # before ray is imported: the cluster stays on loopback

from benchlib import interval_rate, machine, metrics_rows  # noqa: E402
from navsuite.learn.a3c import A3CConfig, train_a3c  # noqa: E402
from navsuite.learn.imitation import BCConfig, Split, train_bc  # noqa: E402
from navsuite.results import library_versions, write_results  # noqa: E402
from navsuite.seeds import EVAL_SEED_BASE  # noqa: E402

TASK = "reach_flag"


def fresh_checkpoint(root: Path) -> Path:
    """A fast network on reach the flag, trained for one step on blank frames: what it does does
    not matter, only that every round runs to the time limit at the cost of a real policy."""
    import numpy as np

    from navsuite.envs.registration import make_env

    env = make_env(TASK)
    shape, actions = env.observation_space.shape, int(env.action_space.n)
    names = tuple(getattr(env.unwrapped, "action_names", ()))
    env.close()
    split = Split.from_arrays(np.zeros((8, *shape), np.uint8), np.arange(8) % actions)
    config = BCConfig(task=TASK, net="fast", epochs=1, threads=1, run_root=str(root), action_names=names)
    return train_bc(config, split, split, progress=False)


def evaluation_rate(checkpoint: Path, episodes: int, scale: float) -> dict:
    """Episodes/s of the checkpoint's evaluation on 2 workers: over the whole stream (start-up
    included: spawning processes or starting actors, building envs, loading the network), and in
    the steady state, from the first episode returned to the last."""
    from navsuite.envs.registration import frame_limit, task_spec
    from navsuite.eval.policies import policy_factory
    from navsuite.rollout import EnvFactory, episode_stream

    factory = EnvFactory(TASK, {"max_episode_steps": frame_limit(task_spec(TASK), scale)})
    stream = episode_stream(factory, policy_factory(str(checkpoint), 0), range(EVAL_SEED_BASE, EVAL_SEED_BASE + episodes),
                            workers=2, envs_per_worker=1)
    started = time.perf_counter()
    arrivals, traces = [], []
    for episode in stream:
        arrivals.append(time.perf_counter())
        traces.append(episode.trace())
    wall = arrivals[-1] - started
    steady = (episodes - 1) / (arrivals[-1] - arrivals[0])
    return {"episodes": episodes, "steps": sum(t["steps"] for t in traces), "wall_s": round(wall, 2),
            "episodes_per_s": round(episodes / wall, 3), "steady_episodes_per_s": round(steady, 3),
            "startup_s": round(arrivals[0] - started, 2), "traces": traces}


class CpuShares:
    """CPU seconds spent while a case runs by this process (the learner that applies the gradients
    under Ray; under Hogwild only the test phases, as its workers apply their own) and by every
    other process on this machine (actor-learners, local workers, Ray's raylets and agents),
    sampled every half second from /proc: processes that exit with the case count up to their
    last sample."""

    def __init__(self) -> None:
        self.first: dict[int, float] = {}
        self.last: dict[int, float] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._sample, daemon=True)

    def __enter__(self) -> CpuShares:
        self._take()
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
        self._take()

    def _sample(self) -> None:
        while not self.stop.wait(0.5):
            self._take()

    def _take(self) -> None:
        tick = os.sysconf("SC_CLK_TCK")
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            seconds = (int(fields[11]) + int(fields[12])) / tick
            self.first.setdefault(int(entry.name), seconds)
            self.last[int(entry.name)] = seconds

    def seconds(self) -> dict[str, float]:
        spent = {pid: self.last[pid] - self.first[pid] for pid in self.last}
        here = spent.pop(os.getpid(), 0.0)
        return {"this process": round(here, 1), "other processes": round(sum(spent.values()), 1)}


def replica_update_ms(rows: int, repeats: int = 50) -> dict:
    """What one update costs each replica on the fast net at 120x90, one thread: rebuilding a
    compact gradient of ``rows`` decisions (:func:`expand`) and the Adam step. Every actor pays it
    for every update of every actor."""
    import torch

    from navsuite.learn.a3c import ActorCritic, SharedAdam, apply_gradient
    from navsuite.learn.a3c_ray import step_along
    from navsuite.learn.compact_gradient import LinearFactors, compress, expand
    from navsuite.learn.nets import PolicyNet

    torch.set_num_threads(1)
    model = ActorCritic(PolicyNet("fast", (90, 120, 1), 5))
    optimizer = SharedAdam(model.parameters(), lr=1e-4)
    with LinearFactors(model) as factors:
        logits, values = model(torch.randint(0, 256, (rows, 90, 120, 1), dtype=torch.uint8))
        (logits.logsumexp(1) + values).sum().backward()
    compact = compress(model.parameters(), factors, torch.tensor(1.0))
    timings = {}
    fresh = lambda: apply_gradient(model, optimizer, expand(compact, model.parameters()))  # noqa: E731
    for name, step in (("rebuild", lambda: expand(compact, model.parameters())),
                       ("rebuild_and_adam", lambda: step_along(model, optimizer, compact)),
                       ("rebuild_and_adam_fresh_tensors", fresh)):
        step()
        started = time.perf_counter()
        for _ in range(repeats):
            step()
        timings[name] = round((time.perf_counter() - started) / repeats * 1e3, 2)
    return {"rows": rows, "compact_kB": round(compact.nbytes / 1e3), "dense_kB": round(4 * sum(p.numel() for p in model.parameters()) / 1e3),
            **timings}


ONE_ROLLOUT = "ray, 1 rollout per call"
"""The A3C arm that measures the Ray engine without batching its actors' rollouts."""

A3C_CASES = ((2, 2), (8, 2))
"""(workers, processes): one env per actor-learner, and the MuJoCo default (the paper's 8 workers
batched in one process per core), whose updates are 4x larger and so 4x fewer per frame."""


def a3c_rate(root: Path, workers: int, processes: int, frames: int, warmup_frames: int,
             rollouts_per_call: int = A3CConfig.rollouts_per_call) -> dict:
    config = A3CConfig(task=TASK, steps=frames, workers=workers, processes=processes, log_every=max(100, frames // 50),
                       epoch_steps=10 * frames, run_root=str(root), rollouts_per_call=rollouts_per_call)
    lines, engine_log = BufferingHandler(capacity=1000), logging.getLogger("navsuite.learn.a3c_ray")
    engine_log.setLevel(logging.INFO)
    engine_log.addHandler(lines)
    started = time.perf_counter()
    try:
        with CpuShares() as shares:
            run = train_a3c(config, progress=False)
    finally:
        engine_log.removeHandler(lines)
    wall = time.perf_counter() - started
    rate, steps, measured = interval_rate(metrics_rows(run), warmup_frames)
    messages = [record.getMessage() for record in lines.buffer]
    return {"cpu_seconds": shares.seconds(), **({"engine_log": messages} if messages else {}),
            "workers": workers, "processes": processes,
            "env_frames_per_s": round(rate, 1), "measured_frames": steps, "measured_s": round(measured, 1),
            "budget_frames": frames, "wall_s": round(wall, 1)}


def on(address: str | None, measure: Callable[..., dict], **options: Any) -> Callable[[], dict]:
    """An arm of :func:`rounds`: ``measure(**options)`` on the cluster at ``address`` (None: the
    local path), which is left again afterwards."""
    def run() -> dict:
        cluster.use_ray(address)
        try:
            return measure(**options)
        finally:
            os.environ.pop(cluster.RAY_VARIABLE, None)
    return run


def rounds(arms: dict[str, Callable[[], dict]], repeats: int, rate: str, label: str) -> dict:
    """Each of ``arms`` (measurements; the first on the local path, see :func:`on`), ``repeats``
    times each, in rounds run back to back, each round's order rotated by one, so that a change in
    what else the shared machine runs moves the arms of a round alike: each other arm's ratio to
    the local path is the median of the rounds' ratios of ``rate``."""
    names, results = list(arms), []
    local, others = names[0], names[1:]
    for repeat in range(repeats):
        result = {}
        for name in names[repeat % len(names):] + names[:repeat % len(names)]:
            result[name] = arms[name]()
        result["ratios"] = {name: round(result[name][rate] / result[local][rate], 3) for name in others}
        print(f"{label}, round {repeat + 1}: " + ", ".join(f"{name} {result[name][rate]}" for name in names)
              + f"; ratios {result['ratios']}", flush=True)
        results.append(result)
    return {"rounds": results,
            "ratios": {name: round(statistics.median(r["ratios"][name] for r in results), 3) for name in others}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/bench_ray.json")
    parser.add_argument("--episodes", type=int, default=40, help="evaluation rounds per measurement")
    parser.add_argument("--limit-scale", type=float, default=0.25, help="each round cut at this share of the time limit")
    parser.add_argument("--a3c-frames", type=int, default=30_000, help="A3C budget per measurement (env frames)")
    parser.add_argument("--warmup-frames", type=int, default=8_000, help="A3C frames left out at the start")
    parser.add_argument("--repeats", type=int, default=3, help="rounds (the local path and each Ray arm) per case")
    args = parser.parse_args()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        checkpoint = fresh_checkpoint(root / "bc")
        with cluster.local_cluster(nodes=2, cpus_per_node=1) as address:
            evaluate = partial(evaluation_rate, checkpoint, args.episodes, args.limit_scale)
            evaluation = rounds({"local": on(None, evaluate), "ray": on(address, evaluate)},
                                args.repeats, "steady_episodes_per_s", "evaluation, episodes/s")
            a3c = []
            for workers, processes in A3C_CASES:
                train = partial(a3c_rate, root, workers, processes, args.a3c_frames, args.warmup_frames)
                # beside the engine's default, the same engine at one rollout a call: what batching buys
                arms = {"local": on(None, train), "ray": on(address, train),
                        ONE_ROLLOUT: on(address, train, rollouts_per_call=1)}
                a3c.append({"workers": workers, "processes": processes,
                            **rounds(arms, args.repeats, "env_frames_per_s",
                                     f"A3C, {workers} workers in {processes}, env frames/s"),
                            "rollouts_per_call": A3CConfig.rollouts_per_call, "goal": 0.8})
    traces = [r[name].pop("traces") for r in evaluation["rounds"] for name in ("local", "ray")]
    record = {
        "machine": machine(), "task": TASK, "versions": library_versions(), "wall_s": round(time.perf_counter() - started, 1),
        "cluster": "ray.cluster_utils: 2 nodes on this machine, 1 CPU each, loopback",
        "evaluation": {**evaluation, "ratio_with_startup": round(statistics.median(
            r["ray"]["episodes_per_s"] / r["local"]["episodes_per_s"] for r in evaluation["rounds"]), 3),
            "goal": 0.9, "same_episodes": all(trace == traces[0] for trace in traces)},
        "replica_update_ms": [replica_update_ms(rows) for rows in (5, 20)],
        "a3c": a3c,
    }
    print(f"evaluation ratio {evaluation['ratios']['ray']} (goal 0.9); A3C ratios "
          + ", ".join(f"{case['workers']} workers in {case['processes']}: {case['ratios']}" for case in a3c)
          + " (goal 0.8 for ray); medians of the rounds")
    print(f"wrote {write_results(args.out, record)}")


if __name__ == "__main__":
    main()
