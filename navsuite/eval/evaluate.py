"""Evaluating a policy in the simulator, as the paper does: success rate over many rounds, the
disks eaten on eat_all_disks, and the time-limit sweep of its Fig. 11.

Each episode runs once, to the longest time limit asked for; the shorter limits are read off its
event trace (policies are memoryless and deterministic, so an episode cut at L steps is the prefix
of the same episode cut later). Episodes are spread over worker processes; each worker steps a few
envs together and chooses their actions in one batched forward pass.
"""
from __future__ import annotations

import math
import multiprocessing as mp
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from navsuite.envs.registration import make_env, task_spec
from navsuite.eval.policies import BatchPolicy, make_policy
from navsuite.seeds import EVAL_SEED_BASE, SEED_RANGE, seed_range_of


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate (sound near 0 % and 100 %)."""
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass
class EpisodeTrace:
    """What happened in one episode, with the step (1-based) of every event."""

    seed: int
    steps: int = 0
    end: str = "truncated"
    """``success``, ``failure`` or ``truncated``."""
    rewards: list[tuple[int, float]] = field(default_factory=list)
    """(step, reward) for every non-zero reward."""
    eaten: list[int] = field(default_factory=list)
    """Steps at which a disk was eaten."""


def summary_at(traces: Sequence[EpisodeTrace], limit: int, counts_disks: bool) -> dict[str, Any]:
    """The report of ``traces`` cut at ``limit`` steps (one entry of a time-limit sweep)."""
    success = [t.end == "success" and t.steps <= limit for t in traces]
    successes = int(sum(success))
    summary = {
        "time_limit": limit,
        "episodes": len(traces),
        "success_rate": successes / len(traces),
        "success_rate_ci95": list(wilson_interval(successes, len(traces))),
        # Ended by the task's failure event (the wrong object on reach_correct_object) within the
        # limit; the rest of the unsuccessful episodes ran out of time.
        "failure_rate": sum(t.end == "failure" and t.steps <= limit for t in traces) / len(traces),
        "mean_score": float(np.mean([sum(r for s, r in t.rewards if s <= limit) for t in traces])),
        "mean_steps": float(np.mean([min(t.steps, limit) for t in traces])),
        "max_steps": int(max(min(t.steps, limit) for t in traces)),
    }
    if counts_disks:
        eaten = [sum(1 for s in t.eaten if s <= limit) for t in traces]
        summary["disks_eaten_total"] = int(sum(eaten))
        summary["disks_eaten_per_episode"] = float(np.mean(eaten))
    return summary


# -- workers ------------------------------------------------------------------------------------
_envs: list = []
_policy: BatchPolicy | None = None


def _init_worker(task: str, policy: str, seed: int, envs: int, max_steps: int, env_kwargs: dict[str, Any]) -> None:
    global _envs, _policy
    _envs = [make_env(task, max_episode_steps=max_steps, **env_kwargs) for _ in range(envs)]
    _policy = make_policy(policy, _envs[0].action_space.n, seed)


def _run_chunk(seeds: list[int]) -> list[EpisodeTrace]:
    """Run one episode per seed, side by side, acting for all live envs in one batch."""
    assert _policy is not None
    traces = [EpisodeTrace(seed) for seed in seeds]
    observations, infos = zip(*(env.reset(seed=seed) for env, seed in zip(_envs, seeds)))
    observations, infos, live = list(observations), list(infos), list(range(len(seeds)))
    while live:
        actions = _policy.act(np.stack([observations[i] for i in live]), [infos[i] for i in live])
        still_live = []
        for i, action in zip(live, actions):
            observation, reward, terminated, truncated, info = _envs[i].step(int(action))
            trace = traces[i]
            trace.steps += 1
            if reward:
                trace.rewards.append((trace.steps, float(reward)))
            if info.get("disks_eaten", 0) > len(trace.eaten):
                trace.eaten.extend([trace.steps] * (info["disks_eaten"] - len(trace.eaten)))
            if terminated:
                trace.end = "success" if info["is_success"] else "failure"
            if terminated or truncated:
                continue
            observations[i], infos[i] = observation, info
            still_live.append(i)
        live = still_live
    return traces


def run_traces(
    task: str, policy: str, seeds: Sequence[int], *, max_steps: int, workers: int = 2, envs_per_worker: int = 4,
    env_kwargs: dict[str, Any] | None = None, policy_seed: int = 0,
) -> Iterator[EpisodeTrace]:
    chunks = [list(seeds[i : i + envs_per_worker]) for i in range(0, len(seeds), envs_per_worker)]
    initargs = (task, policy, policy_seed, envs_per_worker, max_steps, env_kwargs or {})
    if workers <= 1:
        _init_worker(*initargs)
        for chunk in chunks:
            yield from _run_chunk(chunk)
        return
    with mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=initargs) as pool:
        for traces in pool.imap(_run_chunk, chunks):
            yield from traces


def evaluate(
    task: str,
    policy: str,
    *,
    episodes: int = 1000,
    seed: int = EVAL_SEED_BASE,
    time_limit_scales: Sequence[float] = (1.0,),
    workers: int = 2,
    envs_per_worker: int = 4,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate ``policy`` (``teacher``, ``random`` or a checkpoint) on ``episodes`` seeds from
    ``seed``. Learned policies must use evaluation seeds, disjoint from every demonstration seed.
    A checkpoint is evaluated in the env it was trained in (its ``env_kwargs``, e.g. a frame stack)
    unless ``env_kwargs`` says otherwise."""
    spec = task_spec(task)
    if env_kwargs is None and policy not in ("teacher", "random"):
        from navsuite.learn.runs import load_checkpoint

        env_kwargs = dict(load_checkpoint(policy).get("env_kwargs", {}))
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not time_limit_scales or min(time_limit_scales) <= 0:
        raise ValueError(f"time-limit scales must be positive, got {list(time_limit_scales)}")
    if policy not in ("teacher", "random") and (
        seed_range_of(seed) != "eval" or seed_range_of(seed + episodes - 1) != "eval"
    ):
        raise ValueError(
            f"seeds {seed}..{seed + episodes - 1} are not all in the evaluation range "
            f"[{EVAL_SEED_BASE}, {EVAL_SEED_BASE + SEED_RANGE}); demonstrations use the others"
        )
    limits = {scale: max(1, round(spec.max_episode_steps * scale)) for scale in time_limit_scales}
    traces = run_traces(
        spec.slug, policy, range(seed, seed + episodes), max_steps=max(limits.values()), workers=workers,
        envs_per_worker=envs_per_worker, env_kwargs=env_kwargs,
    )
    if progress:
        from tqdm import tqdm

        traces = tqdm(traces, total=episodes, desc=f"eval {spec.slug}", unit="ep")
    traces = list(traces)
    return {
        "task": spec.slug,
        "policy": policy,
        "seed": seed,
        "episodes": episodes,
        "env_kwargs": env_kwargs or {},
        "results": {
            str(scale): summary_at(traces, limit, spec.slug == "eat_all_disks") for scale, limit in limits.items()
        },
        "traces": [asdict(t) for t in traces],
    }
