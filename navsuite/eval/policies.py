"""Policies by name, as the CLI and the experiments give them: ``teacher``, ``random`` or a
checkpoint path. :func:`policy_factory` returns a picklable factory, so worker processes build
their own copy (:func:`navsuite.rollout.episode_stream`). torch is imported only for a checkpoint,
so the teacher and random policies run where only the core package is installed."""
from __future__ import annotations

from functools import partial
from pathlib import Path

from navsuite.rollout import Policy, PolicyFactory, RandomPolicy, TeacherPolicy


def policy_factory(spec: str, n_actions: int, seed: int = 0, sample: bool = False) -> PolicyFactory:
    """``teacher``, ``random`` (seeded by ``seed`` and each episode's seed) or a checkpoint path (a
    ``.pt`` file or a run directory), acting greedily or, with ``sample``, by drawing from its
    action distribution (seeded as ``random``)."""
    if sample and spec in ("teacher", "random"):
        raise ValueError(f"sample=True draws from a network's action distribution; {spec!r} has none")
    if spec == "teacher":
        return TeacherPolicy
    if spec == "random":
        return partial(RandomPolicy, n_actions, seed)
    if not Path(spec).exists():
        raise FileNotFoundError(f"policy {spec!r} is neither 'teacher', 'random' nor an existing checkpoint")
    from navsuite.learn.policy import NetPolicy

    return partial(NetPolicy.from_checkpoint, spec, sample=sample, seed=seed)


def make_policy(spec: str, n_actions: int, seed: int = 0, sample: bool = False) -> Policy:
    """The policy :func:`policy_factory` describes, built in this process."""
    return policy_factory(spec, n_actions, seed, sample)()
