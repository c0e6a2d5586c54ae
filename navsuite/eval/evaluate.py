"""Evaluating a policy in the simulator, as the paper does: success rate over many rounds, the
disks eaten on eat_all_disks, and the time-limit sweep of its Fig. 11.

Each episode runs once, to the longest time limit asked for; the shorter limits are read off its
event trace (policies are memoryless and deterministic, so an episode cut at L steps is the prefix
of the same episode cut later). Episodes run on :func:`navsuite.rollout.episode_stream`: spread
over worker processes, each stepping a few envs together and choosing their actions in one batched
forward pass. Learned policies run in envs that skip the teacher (``privileged=False``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from navsuite.envs.registration import (
    DISKS_EATEN,
    decision_limit,
    frame_limit,
    task_spec,
)
from navsuite.eval.policies import policy_factory
from navsuite.rollout import EnvFactory, Episode, episode_stream
from navsuite.seeds import EVAL_SEED_BASE, SEED_RANGE, seed_range_of

if TYPE_CHECKING:  # torch is imported only to evaluate a checkpoint
    from navsuite.learn.runs import PolicyCard


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate (sound near 0 % and 100 %)."""
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summary_at(traces: Sequence[Episode], limit: int, counts_disks: bool) -> dict[str, Any]:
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


def probe(factory: EnvFactory, card: PolicyCard | None, source: str) -> int:
    """The number of actions of the factory's env, built once before any worker starts; a
    checkpoint whose card does not fit that env is refused here (:meth:`PolicyCard.check_env`)."""
    env = factory.make()
    try:
        if card is not None:
            card.check_env(factory.task, env, source)
        return int(env.action_space.n)
    finally:
        env.close()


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
    remote: str | None = None,
    progress: bool = True,
    sample: bool = False,
) -> dict[str, Any]:
    """Evaluate ``policy`` (``teacher``, ``random`` or a checkpoint) on ``episodes`` seeds from
    ``seed``; a checkpoint acts greedily, as the paper's, or with ``sample`` by drawing each action
    from its distribution (reproducibly: the draws are seeded by the episode's seed). Learned
    policies must use evaluation seeds, disjoint from every demonstration seed. A checkpoint is
    evaluated in the env it was trained in (its ``env_kwargs``, e.g. a frame stack) unless
    ``env_kwargs`` says otherwise. ``remote`` runs the envs on ``navsuite serve`` there."""
    spec = task_spec(task)
    card = None
    if policy not in ("teacher", "random"):
        from navsuite.learn.runs import load_card

        card = load_card(policy)
    if env_kwargs is None and card is not None:
        env_kwargs = dict(card.env_kwargs)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not time_limit_scales:
        raise ValueError("time_limit_scales must name at least one scale")
    if policy not in ("teacher", "random") and (
        seed_range_of(seed) != "eval" or seed_range_of(seed + episodes - 1) != "eval"
    ):
        raise ValueError(
            f"seeds {seed}..{seed + episodes - 1} are not all in the evaluation range "
            f"[{EVAL_SEED_BASE}, {EVAL_SEED_BASE + SEED_RANGE}); demonstrations use the others"
        )
    env_kwargs = dict(env_kwargs or {})
    repeat = env_kwargs.get("action_repeat", 1)
    limits = {scale: decision_limit(spec, scale, action_repeat=repeat) for scale in time_limit_scales}
    factory = EnvFactory(spec.slug, {**env_kwargs, "max_episode_steps": frame_limit(spec, max(time_limit_scales))},
                         remote=remote)
    n_actions = 0 if policy == "teacher" else probe(factory, card, policy)
    traces = episode_stream(factory, policy_factory(policy, n_actions, sample=sample), range(seed, seed + episodes),
                            workers=workers, envs_per_worker=envs_per_worker)
    if progress:
        from tqdm import tqdm

        traces = tqdm(traces, total=episodes, desc=f"eval {spec.slug}", unit="ep")
    traces = list(traces)
    return {
        "task": spec.slug,
        "policy": policy,
        "seed": seed,
        "episodes": episodes,
        "env_kwargs": env_kwargs,
        "acting": "sampled" if sample else "greedy",
        "results": {
            str(scale): summary_at(traces, limit, spec.scoring == DISKS_EATEN) for scale, limit in limits.items()
        },
        "traces": [t.trace() for t in traces],
    }
