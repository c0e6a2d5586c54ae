"""Running policies for whole episodes and summarising the results.

Episodes are seeded one by one (episode ``i`` of a run with seed ``S`` uses ``reset(seed=S+i)``),
so a result does not depend on how the episodes were split across worker processes.
"""
from __future__ import annotations

import math
import multiprocessing as mp
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from navsuite.envs.registration import make_env

Policy = Callable[[np.ndarray, dict[str, Any]], int]
"""Maps (observation, info) to an action; the info carries ``teacher_action``."""


def teacher_policy(observation: np.ndarray, info: dict[str, Any]) -> int:
    return int(info["teacher_action"])


def random_policy(action_space: gym.spaces.Space, seed: int) -> Policy:
    """Uniformly random actions from ``action_space``, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)

    def policy(observation: np.ndarray, info: dict[str, Any]) -> int:
        return int(rng.integers(action_space.n))

    return policy


@dataclass(frozen=True)
class EpisodeResult:
    seed: int
    success: bool
    score: float
    """Sum of rewards (MASH's score)."""
    steps: int
    disks_eaten: int | None = None


def run_episode(env: gym.Env, policy: Policy, seed: int) -> EpisodeResult:
    observation, info = env.reset(seed=seed)
    score, steps, done = 0.0, 0, False
    while not done:
        observation, reward, terminated, truncated, info = env.step(policy(observation, info))
        score += float(reward)
        steps += 1
        done = terminated or truncated
    return EpisodeResult(seed, bool(info["is_success"]), score, steps, info.get("disks_eaten"))


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate (sound near 0 % and 100 %)."""
    if trials == 0:
        return (0.0, 1.0)
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarise(results: list[EpisodeResult]) -> dict[str, Any]:
    """Success rate (with its 95 % interval), mean score and mean steps over the episodes."""
    successes = sum(r.success for r in results)
    summary: dict[str, Any] = {
        "episodes": len(results),
        "success_rate": successes / len(results),
        "success_rate_ci95": list(wilson_interval(successes, len(results))),
        "mean_score": float(np.mean([r.score for r in results])),
        "mean_steps": float(np.mean([r.steps for r in results])),
        "max_steps": int(max(r.steps for r in results)),
    }
    if results[0].disks_eaten is not None:
        eaten = [r.disks_eaten for r in results]
        summary["disks_eaten_total"] = int(sum(eaten))
        summary["disks_eaten_per_episode"] = float(np.mean(eaten))
    return summary


# -- parallel teacher runs ----------------------------------------------------------------------
_worker_env: gym.Env | None = None


def _init_worker(task: str, env_kwargs: dict[str, Any], time_limit_scale: float) -> None:
    global _worker_env
    _worker_env = make_env(task, time_limit_scale=time_limit_scale, **env_kwargs)


def _teacher_episode(seed: int) -> EpisodeResult:
    assert _worker_env is not None
    return run_episode(_worker_env, teacher_policy, seed)


def teacher_rollouts(
    task: str,
    episodes: int,
    seed: int,
    *,
    workers: int = 2,
    time_limit_scale: float = 1.0,
    env_kwargs: dict[str, Any] | None = None,
) -> Iterator[EpisodeResult]:
    """Teacher episodes with seeds ``seed .. seed+episodes-1``, in seed order, on ``workers``
    processes (each renders in its own GL context, created after the process starts)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    initargs = (task, env_kwargs or {}, time_limit_scale)
    seeds = range(seed, seed + episodes)
    if workers <= 1:
        _init_worker(*initargs)
        yield from map(_teacher_episode, seeds)
        return
    with mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=initargs) as pool:
        yield from pool.imap(_teacher_episode, seeds)


def result_dicts(results: list[EpisodeResult]) -> list[dict[str, Any]]:
    return [asdict(r) for r in results]
