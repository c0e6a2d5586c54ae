"""The registry of navsuite tasks: one slug, three spellings (``follow_line``, ``FollowLineEnv``,
``navsuite/FollowLine-v0``).

Time limits live here, at registration, as Gymnasium's ``max_episode_steps``; the paper sweeps
them (its Fig. 11), so ``gymnasium.make(id, max_episode_steps=...)`` or
:func:`make_env` with ``time_limit_scale`` changes them.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import gymnasium

from navsuite.envs.frame_stack import stack_frames


@dataclass(frozen=True)
class TaskSpec:
    """How one task is registered."""

    slug: str
    """Module / ``TASK=`` / data-folder name, e.g. ``follow_line``."""
    env_id: str
    """Gymnasium id, e.g. ``navsuite/FollowLine-v0``."""
    entry_point: str
    """``module:Class`` of the environment."""
    max_episode_steps: int
    """Default time limit in agent steps (actions)."""
    kwargs: dict[str, Any] = field(default_factory=dict)


REMOTE_VARIABLE = "NAVSUITE_REMOTE"
"""Environment variable naming a ``HOST:PORT`` env server that :func:`make_env` connects to."""

_MUJOCO = "navsuite.envs.nav_env:"
TASKS: dict[str, TaskSpec] = {
    spec.slug: spec
    for spec in (
        TaskSpec("reach_flag", "navsuite/ReachFlag-v0", _MUJOCO + "ReachFlagEnv", 300),
        TaskSpec("follow_line", "navsuite/FollowLine-v0", _MUJOCO + "FollowLineEnv", 800),
        TaskSpec("reach_correct_object", "navsuite/ReachCorrectObject-v0", _MUJOCO + "ReachCorrectObjectEnv", 300),
        TaskSpec("eat_all_disks", "navsuite/EatAllDisks-v0", _MUJOCO + "EatAllDisksEnv", 500),
        TaskSpec("grid5", "navsuite/Grid5-v0", "navsuite.envs.grid:GridNavEnv", 100, {"size": 5}),
        TaskSpec("grid15", "navsuite/Grid15-v0", "navsuite.envs.grid:GridNavEnv", 300, {"size": 15}),
        TaskSpec("grid30", "navsuite/Grid30-v0", "navsuite.envs.grid:GridNavEnv", 600, {"size": 30}),
    )
}
MUJOCO_TASKS: tuple[str, ...] = ("reach_flag", "follow_line", "reach_correct_object", "eat_all_disks")
GRID_TASKS: tuple[str, ...] = ("grid5", "grid15", "grid30")
REMOTE_ENV_ID = "navsuite/Remote-v0"
"""A client of ``python -m navsuite serve`` (``navsuite.remote``); not a task, so not in TASKS. The
server's env carries the time limit, so this id has none."""


def register_envs() -> None:
    """Register every task, and the remote client, with Gymnasium (idempotent)."""
    for spec in TASKS.values():
        if spec.env_id not in gymnasium.registry:
            gymnasium.register(
                id=spec.env_id,
                entry_point=spec.entry_point,
                max_episode_steps=spec.max_episode_steps,
                kwargs=dict(spec.kwargs),
            )
    if REMOTE_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=REMOTE_ENV_ID, entry_point="navsuite.remote.client:RemoteEnv", max_episode_steps=None)


def task_spec(task: str) -> TaskSpec:
    """The spec of ``task`` (a slug or a Gymnasium id); the error lists the valid names."""
    for spec in TASKS.values():
        if task in (spec.slug, spec.env_id):
            return spec
    valid = ", ".join(TASKS)
    raise ValueError(f"unknown task {task!r}; valid tasks: {valid}")


def make_env(
    task: str,
    *,
    time_limit_scale: float = 1.0,
    max_episode_steps: int | None = None,
    frame_stack: int = 1,
    **kwargs: Any,
) -> gymnasium.Env:
    """``gymnasium.make`` for a task slug or id. The time limit is the registered one scaled by
    ``time_limit_scale``, or ``max_episode_steps`` when given. ``frame_stack=k`` makes each
    observation the last ``k`` frames as channels (:mod:`navsuite.envs.frame_stack`); it is an env
    option like the others, so datasets and checkpoints record it in their ``env_kwargs``.

    With ``NAVSUITE_REMOTE=HOST:PORT`` in the environment (what the CLI's ``--remote`` sets), the env
    is a client of ``python -m navsuite serve`` there instead: demonstrations, evaluation and
    training then run against the remote simulator unchanged, worker processes included."""
    spec = task_spec(task)
    steps = _time_limit(spec, time_limit_scale, max_episode_steps)
    remote = os.environ.get(REMOTE_VARIABLE)
    if remote:
        from navsuite.remote.client import make_remote_env

        # Stacking happens here, on the agent's side: the server sends single frames.
        return stack_frames(make_remote_env(remote, spec.slug, max_episode_steps=steps, **kwargs), frame_stack)
    return stack_frames(gymnasium.make(spec.env_id, max_episode_steps=steps, **kwargs), frame_stack)


def make_local_env(
    task: str,
    *,
    time_limit_scale: float = 1.0,
    max_episode_steps: int | None = None,
    frame_stack: int = 1,
    **kwargs: Any,
) -> gymnasium.Env:
    """:func:`make_env` in this process, whatever ``NAVSUITE_REMOTE`` says (the server's factory)."""
    spec = task_spec(task)
    steps = _time_limit(spec, time_limit_scale, max_episode_steps)
    return stack_frames(gymnasium.make(spec.env_id, max_episode_steps=steps, **kwargs), frame_stack)


def _time_limit(spec: TaskSpec, time_limit_scale: float, max_episode_steps: int | None) -> int:
    if not time_limit_scale > 0:
        raise ValueError(f"time_limit_scale must be > 0, got {time_limit_scale}")
    return max_episode_steps or max(1, round(spec.max_episode_steps * time_limit_scale))
