"""What the Ray backend costs on one machine (issue #23): a two-node Ray cluster on this machine, one
CPU per node, against the local path with the same two workers, measured in one run.

    python benchmarks/bench_ray.py --out experiments/results/bench_ray.json

1. Evaluation throughput, episodes/s: the evaluation stream of a barely trained policy (the fast
   network, reach the flag at 120x90, each episode cut at ``--limit-scale`` of the time limit so
   that every one is the same length) over ``--episodes`` rounds, on 2 local processes and on 2
   Ray actors; the ratio is of the steady state (first episode back to last), and the ratio with
   start-up (spawning processes or starting actors, building envs) is recorded beside it.
2. A3C env frames/s on reach the flag: the same ``train_a3c`` config (action repeat 5, fast
   network; 2 workers in 2 processes, and the default 8 workers in 2) with the local Hogwild
   processes and with Ray actors on the two nodes, read from the run's own metrics after a
   warm-up, as ``bench_a3c.py`` does; beside it the CPU seconds of the learner and of every
   other process (:class:`CpuShares`), which say where the cores went. Ray runs each case twice:
   with the weights published to the actors after every update, and after every 4th
   (``publish_every``), which saves three in four of their transfers.

Goals (the issue): Ray ≥ 0.9x the local pool for evaluation, ≥ 0.8x Hogwild for A3C.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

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


PUBLISH = (1, 4)
"""Ray's :attr:`A3CConfig.publish_every`: weights sent for every update (A3C as published), and
for one in four."""
A3C_CASES = ((2, 2), (8, 2))
"""(workers, processes): one env per actor-learner, and the MuJoCo default (the paper's 8 workers
batched in one process per core), whose updates are 4x larger and so 4x fewer per frame."""


def a3c_rate(root: Path, workers: int, processes: int, frames: int, warmup_frames: int, publish_every: int = 1) -> dict:
    config = A3CConfig(task=TASK, steps=frames, workers=workers, processes=processes, log_every=max(100, frames // 50),
                       epoch_steps=10 * frames, run_root=str(root), publish_every=publish_every)
    started = time.perf_counter()
    with CpuShares() as shares:
        run = train_a3c(config, progress=False)
    wall = time.perf_counter() - started
    rate, steps, measured = interval_rate(metrics_rows(run), warmup_frames)
    return {"cpu_seconds": shares.seconds(), "workers": workers, "processes": processes,
            "env_frames_per_s": round(rate, 1), "measured_frames": steps, "measured_s": round(measured, 1),
            "budget_frames": frames, "publish_every": publish_every, "wall_s": round(wall, 1)}


def measure_backend(label: str, checkpoint: Path, root: Path, args: argparse.Namespace,
                    publish: tuple[int, ...] = (1,)) -> tuple[dict, list[dict]]:
    """The evaluation and the A3C cases on the backend ``NAVSUITE_RAY`` selects now, the A3C cases
    at each of ``publish`` (:attr:`A3CConfig.publish_every`: Ray only)."""
    evaluation = evaluation_rate(checkpoint, args.episodes, args.limit_scale)
    print(f"evaluation, {label}: {evaluation['steady_episodes_per_s']} episodes/s "
          f"({evaluation['episodes_per_s']} with start-up)", flush=True)
    a3c = [a3c_rate(root, *case, args.a3c_frames, args.warmup_frames, every) for case in A3C_CASES for every in publish]
    for rate in a3c:
        print(f"A3C, {label}, {rate['workers']} workers in {rate['processes']}, weights published every "
              f"{rate['publish_every']} updates: {rate['env_frames_per_s']} env frames/s", flush=True)
    return evaluation, a3c


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/bench_ray.json")
    parser.add_argument("--episodes", type=int, default=40, help="evaluation rounds per backend")
    parser.add_argument("--limit-scale", type=float, default=0.25, help="each round cut at this share of the time limit")
    parser.add_argument("--a3c-frames", type=int, default=30_000, help="A3C budget per backend (env frames)")
    parser.add_argument("--warmup-frames", type=int, default=8_000, help="A3C frames left out at the start")
    args = parser.parse_args()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        checkpoint = fresh_checkpoint(root / "bc")
        local_eval, local_a3c = measure_backend("local pool / Hogwild", checkpoint, root / "local", args)
        with cluster.local_cluster(nodes=2, cpus_per_node=1) as address:
            os.environ[cluster.RAY_VARIABLE] = address
            try:
                ray_eval, ray_a3c = measure_backend("Ray, 2 nodes x 1 CPU", checkpoint, root / "ray", args, PUBLISH)
            finally:
                del os.environ[cluster.RAY_VARIABLE]
    same = ray_eval.pop("traces") == local_eval.pop("traces")
    record = {
        "machine": machine(), "task": TASK, "versions": library_versions(), "wall_s": round(time.perf_counter() - started, 1),
        "cluster": "ray.cluster_utils: 2 nodes on this machine, 1 CPU each, loopback",
        "evaluation": {"local_pool_2_workers": local_eval, "ray_2_nodes": ray_eval,
                       "ratio": round(ray_eval["steady_episodes_per_s"] / local_eval["steady_episodes_per_s"], 3),
                       "ratio_with_startup": round(ray_eval["episodes_per_s"] / local_eval["episodes_per_s"], 3), "goal": 0.9,
                       "same_episodes": same},
        "a3c": [{"workers": local["workers"], "processes": local["processes"], "publish_every": remote["publish_every"],
                 "hogwild": local, "ray_2_nodes": remote,
                 "ratio": round(remote["env_frames_per_s"] / local["env_frames_per_s"], 3), "goal": 0.8}
                for local, remote in zip((case for case in local_a3c for _ in PUBLISH), ray_a3c)],
    }
    print(f"evaluation ratio {record['evaluation']['ratio']} (goal 0.9); A3C ratios "
          + ", ".join(f"{case['workers']} workers, published every {case['publish_every']}: {case['ratio']}"
                      for case in record["a3c"]) + " (goal 0.8)")
    print(f"wrote {write_results(args.out, record)}")


if __name__ == "__main__":
    main()
