"""The registry of navsuite tasks: one slug, three spellings (``follow_line``, ``FollowLineEnv``,
``navsuite/FollowLine-v0``), and what each task *is* as data: its family (MuJoCo room or grid)
and how it is scored (success rate, or disks eaten), so that no caller tests a slug by name.

Time limits live here, at registration, in frames (physics actions): each task's
``max_episode_steps``, which the paper sweeps (its Fig. 11). The registered entry point,
:func:`create_env`, applies the limit itself, so ``gymnasium.make`` and :func:`make_env` take the
same options and build the same env: ``time_limit_scale`` scales it, ``max_episode_frames`` replaces
it, and under ``action_repeat=k`` it is counted in decisions, ``ceil(frames / k)``. The Gymnasium
spec therefore registers no limit of its own; ``gymnasium.make(id, max_episode_steps=n)`` still
works, but adds Gymnasium's ``TimeLimit`` on top, which can only shorten episodes.

``gymnasium.make`` also takes ``frame_stack`` (:mod:`navsuite.envs.wrappers`).

This module builds envs in this process only. Envs on a ``navsuite serve`` server are built by
:class:`navsuite.rollout.EnvFactory` (``remote="HOST:PORT"``); there is no process-wide switch.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium
from gymnasium.envs.registration import load_env_creator
from gymnasium.wrappers import TimeLimit

from navsuite.envs.options import check_action_repeat
from navsuite.envs.wrappers import stack_frames


@dataclass(frozen=True)
class Scoring:
    """How a task's episodes are scored in tables: the per-episode quantity, its label and the
    format of a mean (success rate on three tasks, disks eaten on eat_all_disks, as in the paper)."""

    metric: Literal["success_rate", "disks_eaten"]
    label: str
    format: str
    """A ``str.format`` spec for the metric's value, e.g. ``{:.1%}``."""

    def render(self, value: float) -> str:
        return self.format.format(value)


SUCCESS_RATE = Scoring("success_rate", "success rate", "{:.1%}")
DISKS_EATEN = Scoring("disks_eaten", "disks eaten", "{:.0f}")


@dataclass(frozen=True)
class TaskSpec:
    """How one task is registered, and what kind of task it is."""

    slug: str
    """Module / ``TASK=`` / data-folder name, e.g. ``follow_line``."""
    env_id: str
    """Gymnasium id, e.g. ``navsuite/FollowLine-v0``."""
    entry_point: str
    """``module:Class`` of the environment."""
    max_episode_steps: int
    """Default time limit in frames (physics actions, or grid moves)."""
    family: Literal["mujoco", "grid"]
    """``mujoco`` (a room seen by the robot's camera) or ``grid`` (images of cell numbers)."""
    scoring: Scoring = SUCCESS_RATE
    kwargs: dict[str, Any] = field(default_factory=dict)

    @property
    def is_grid(self) -> bool:
        return self.family == "grid"

    def _task_attribute(self, name: str, absent: Any) -> Any:
        """A class attribute of the task's definition (``Task``; the grid has none: ``absent``),
        read without building an env, so a remote env's collection knows it too."""
        return getattr(getattr(load_env_creator(self.entry_point), "task_class", None), name, absent)

    def _task_fact(self, name: str) -> tuple:
        return tuple(self._task_attribute(name, ()))

    @property
    def teachers(self) -> tuple[str, ...]:
        """The values of the task's ``teacher`` env option, its default first (``Task.teachers``;
        empty where there is no such option)."""
        return self._task_fact("teachers")

    @property
    def arena(self) -> str | None:
        """The ``assets/xml`` arena the task is drawn in (``Task.arena``; None for the grid)."""
        return self._task_attribute("arena", None)

    @property
    def rules(self) -> dict[str, Any]:
        """What decides an episode besides its seed and the code, as recorded beside results
        computed from one: the options the id fixes (a profile, a rule such as ``eating="mash"``,
        the grid's size) and the digest of its arena's files (None for the grid). A dataset or a
        stored teacher evaluation whose rules differ is not reused (:mod:`navsuite.data.demos`,
        ``experiments/imitation.py``). JSON-normalised, so stored and current rules compare equal."""
        from navsuite.sim.model import scene_digest  # loads MuJoCo, which registration alone does not need

        return {"task_options": json.loads(json.dumps(self.kwargs, sort_keys=True)),
                "scene": None if self.arena is None else scene_digest(self.arena)}

    @property
    def auxiliary_mirrors(self) -> tuple[tuple[int, ...], ...]:
        """What each auxiliary target's classes become in the mirror image (``Task.auxiliary_mirrors``)."""
        return self._task_fact("auxiliary_mirrors")

    @property
    def auxiliary_classes(self) -> tuple[int, ...]:
        """Class counts of the task's privileged auxiliary targets (``Task.auxiliary_classes``)."""
        return self._task_fact("auxiliary_classes")


_MUJOCO = "navsuite.envs.nav_env:"
_GRID = "navsuite.envs.grid:GridNavEnv"
TASKS: dict[str, TaskSpec] = {
    spec.slug: spec
    for spec in (
        TaskSpec("reach_flag", "navsuite/ReachFlag-v0", _MUJOCO + "ReachFlagEnv", 300, "mujoco"),
        TaskSpec("follow_line", "navsuite/FollowLine-v0", _MUJOCO + "FollowLineEnv", 800, "mujoco"),
        TaskSpec("reach_correct_object", "navsuite/ReachCorrectObject-v0", _MUJOCO + "ReachCorrectObjectEnv", 300,
                 "mujoco"),
        TaskSpec("eat_all_disks", "navsuite/EatAllDisks-v0", _MUJOCO + "EatAllDisksEnv", 500, "mujoco", DISKS_EATEN),
        TaskSpec("grid5", "navsuite/Grid5-v0", _GRID, 100, "grid", kwargs={"size": 5}),
        TaskSpec("grid15", "navsuite/Grid15-v0", _GRID, 300, "grid", kwargs={"size": 15}),
        TaskSpec("grid30", "navsuite/Grid30-v0", _GRID, 600, "grid", kwargs={"size": 30}),
    )
}
MUJOCO_TASKS: tuple[str, ...] = tuple(slug for slug, spec in TASKS.items() if spec.family == "mujoco")
GRID_TASKS: tuple[str, ...] = tuple(slug for slug, spec in TASKS.items() if spec.family == "grid")
REMOTE_ENV_ID = "navsuite/Remote-v0"
"""A client of ``python -m navsuite serve`` (``navsuite.remote``); not a task, so not in TASKS. The
server's env carries the time limit, so this id has none."""


def profile_spec(base: TaskSpec, profile: str, max_episode_steps: int, options: dict[str, Any] | None = None) -> TaskSpec:
    """``base`` under agent ``profile`` (:mod:`navsuite.sim.profiles`) as a task of its own:
    slug ``<slug>_<profile>``, id ``navsuite/<Name>-<profile>-v0``, the profile and ``options``
    (task options that go with it) fixed in its kwargs, and its own time limit in frames, since
    the profile changes how far an action goes."""
    namespace, name = base.env_id.removesuffix("-v0").split("/")
    return TaskSpec(f"{base.slug}_{profile}", f"{namespace}/{name}-{profile}-v0", base.entry_point,
                    max_episode_steps, base.family, base.scoring, {**base.kwargs, "profile": profile, **(options or {})})


MASH_LIMITS = {"reach_flag": 1500, "follow_line": 3500, "reach_correct_object": 1500, "eat_all_disks": 1000}
"""Frames per episode under ``profile="mash"``: 2.2-2.9x the teacher's longest of 200 episodes
(520, 1608 and 610 frames: ``experiments/results/teachers.md``), as the default profile's limits
are about 2x; eat_all_disks has no end, and takes the MASH experiment server's 1000 actions."""
MASH_OPTIONS = {"eat_all_disks": {"eating": "mash"}}
"""Task rules the MASH ids take from MASH where ours differ because of the camera: MASH eats a
disk from 3.33 m along each axis, and under its level camera a disk leaves the frame 2.7 m away,
so our overlap rule (1.75 m) would make the last metre of every approach blind
(:mod:`navsuite.tasks.eat_all_disks`; tests/test_nav_rewards.py)."""
PROFILE_TASKS: dict[str, TaskSpec] = {
    spec.slug: spec for spec in (profile_spec(TASKS[task], "mash", limit, MASH_OPTIONS.get(task))
                                 for task, limit in MASH_LIMITS.items())
}
"""The MuJoCo tasks under the non-default agent profiles (``reach_flag_mash`` …). They are tasks
like any other (a slug for datasets, runs and the CLI, a Gymnasium id), so they join TASKS; they
join it after MUJOCO_TASKS is taken, which keeps naming the four tasks that experiments run by
default."""
TASKS.update(PROFILE_TASKS)


def register_envs() -> None:
    """Register every task, and the remote client, with Gymnasium (idempotent)."""
    for spec in TASKS.values():
        if spec.env_id not in gymnasium.registry:
            gymnasium.register(
                id=spec.env_id,
                entry_point="navsuite.envs.registration:create_env",
                max_episode_steps=None,  # create_env applies the task's limit
                kwargs={"env_class": spec.entry_point, "max_episode_frames": spec.max_episode_steps, **spec.kwargs},
            )
    if REMOTE_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=REMOTE_ENV_ID, entry_point="navsuite.remote.client:RemoteEnv", max_episode_steps=None)


def create_env(env_class: str, max_episode_frames: int, time_limit_scale: float = 1.0, frame_stack: int = 1,
               **kwargs: Any) -> gymnasium.Env:
    """The registered entry point of every task: the env class (``module:Class``) built with
    ``kwargs``, truncated after ``max_episode_frames`` frames scaled by ``time_limit_scale`` (in
    decisions under ``action_repeat``, :func:`decision_limit`), its observations stacked over
    ``frame_stack`` frames (:mod:`navsuite.envs.wrappers`)."""
    frames = scaled_limit(_check_frames(max_episode_frames), time_limit_scale)
    env = load_env_creator(env_class)(**kwargs)
    limit = math.ceil(frames / check_action_repeat(kwargs.get("action_repeat", 1)))
    return stack_frames(TimeLimit(env, limit), frame_stack)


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
    max_episode_frames: int | None = None,
    frame_stack: int = 1,
    **kwargs: Any,
) -> gymnasium.Env:
    """``gymnasium.make`` for a task slug or id, in this process. The time limit is the registered
    one scaled by ``time_limit_scale``, or ``max_episode_steps`` when given (``max_episode_frames``
    is the same option under the entry point's name), both in frames; with
    ``action_repeat=k`` among ``kwargs`` the env's limit becomes ``ceil(frames / k)`` decisions.
    ``frame_stack=k`` makes each observation the last ``k`` frames as channels
    (:mod:`navsuite.envs.wrappers`); it is an env option like the others, so datasets and
    checkpoints record it in their ``env_kwargs``. The env's spec records the resolved limit as
    ``max_episode_frames``, so ``gymnasium.make(env.spec)`` rebuilds the same env."""
    spec = task_spec(task)
    if max_episode_steps is not None and max_episode_frames is not None:
        raise ValueError("give max_episode_steps or max_episode_frames, not both (they are the same limit, in frames)")
    limit = max_episode_frames if max_episode_frames is not None else max_episode_steps
    return gymnasium.make(spec.env_id, max_episode_frames=frame_limit(spec, time_limit_scale, limit),
                          frame_stack=frame_stack, **kwargs)


def frame_limit(spec: TaskSpec, time_limit_scale: float = 1.0, max_episode_steps: int | None = None) -> int:
    """The time limit in frames: ``max_episode_steps`` when given, else the registered limit scaled."""
    if max_episode_steps is not None:
        _check_frames(max_episode_steps, "max_episode_steps")
    return max_episode_steps or scaled_limit(spec.max_episode_steps, time_limit_scale)


def scaled_limit(frames: int, time_limit_scale: float) -> int:
    """``frames`` times ``time_limit_scale``, rounded, at least one frame."""
    if not (isinstance(time_limit_scale, (int, float)) and math.isfinite(time_limit_scale) and time_limit_scale > 0):
        raise ValueError(f"time_limit_scale must be > 0 and finite, got {time_limit_scale!r}")
    return max(1, round(frames * time_limit_scale))


def decision_limit(spec: TaskSpec, time_limit_scale: float = 1.0, max_episode_steps: int | None = None,
                   action_repeat: int = 1) -> int:
    """The time limit in env steps (decisions): :func:`frame_limit` divided by the action repeat,
    rounded up."""
    return math.ceil(frame_limit(spec, time_limit_scale, max_episode_steps) / check_action_repeat(action_repeat))


def _check_frames(value: Any, name: str = "max_episode_frames") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return value
