"""The tasks as ``dm_env.Environment``s, for the DeepMind stack (Acme, dm_env-based agents).

``navsuite.dm.load("follow_line")`` wraps the same env :func:`~navsuite.envs.registration.make_env`
builds (same physics, rendering, teacher, time limit and options), so an episode is the same
sequence of frames and rewards under either interface (tested). Specs:

- observation: a dict with ``pixels`` (``BoundedArray`` uint8, (H, W, C), 0–255) and, for a
  privileged env (the default), ``teacher_action`` (int64 scalar: the teacher's action for these
  pixels, -1 where none is optimal), as dm_env agents expect privileged signals: extra
  observation entries;
- action: ``DiscreteArray`` over the env's actions;
- reward: float64 scalar; discount: float64 in [0, 1], 0 at a termination and 1 at a time limit
  (a truncation is ``LAST`` with discount 1, as dm_env defines it).

After a ``LAST`` step, ``step`` starts a new episode (dm_env's rule); ``reset`` does so at any time.
The first reset uses ``seed`` and later ones continue the env's generator, so a seeded env gives
the same episodes every time.

Built on ``dm_env`` alone (the ``[dm]`` extra): dm-control's ``mjcf``/composer would rebuild our
MJCF includes (room, robot, one arena per task) as Python objects without changing a frame, and
its viewer and suite are not needed, so it is not a dependency.
"""
from __future__ import annotations

from typing import Any

import dm_env
import numpy as np
from dm_env import specs

from navsuite.envs.registration import make_env


class NavsuiteEnvironment(dm_env.Environment):
    """A navsuite task behind the ``dm_env`` interface (see the module docstring)."""

    def __init__(self, task: str, seed: int | None = None, **env_kwargs: Any) -> None:
        self._env = make_env(task, **env_kwargs)
        self._privileged = bool(getattr(self._env.unwrapped, "privileged", True))
        self._seed = seed
        self._needs_reset = True
        space = self._env.observation_space
        pixels = specs.BoundedArray(space.shape, np.uint8, 0, 255, name="pixels")
        self._observation_spec = {"pixels": pixels}
        if self._privileged:
            self._observation_spec["teacher_action"] = specs.Array((), np.int64, name="teacher_action")
        self._action_spec = specs.DiscreteArray(int(self._env.action_space.n), dtype=np.int64, name="action")

    @property
    def gymnasium_env(self) -> Any:
        """The wrapped Gymnasium env (privileged state, rendering)."""
        return self._env

    def reset(self) -> dm_env.TimeStep:
        observation, info = self._env.reset(seed=self._seed)
        self._seed = None  # later resets continue the generator
        self._needs_reset = False
        return dm_env.restart(self._observation(observation, info))

    def step(self, action: Any) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        observation, reward, terminated, truncated, info = self._env.step(int(action))
        timestep_observation = self._observation(observation, info)
        if terminated:
            self._needs_reset = True
            return dm_env.termination(float(reward), timestep_observation)
        if truncated:
            self._needs_reset = True
            return dm_env.truncation(float(reward), timestep_observation)
        return dm_env.transition(float(reward), timestep_observation)

    def observation_spec(self) -> dict[str, specs.Array]:
        return dict(self._observation_spec)

    def action_spec(self) -> specs.DiscreteArray:
        return self._action_spec

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, name="reward")

    def discount_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, name="discount")

    def close(self) -> None:
        self._env.close()

    def _observation(self, pixels: np.ndarray, info: dict[str, Any]) -> dict[str, np.ndarray]:
        observation = {"pixels": np.asarray(pixels, dtype=np.uint8)}
        if self._privileged:
            observation["teacher_action"] = np.int64(info.get("teacher_action", -1))
        return observation


def load(task: str, seed: int | None = None, **env_kwargs: Any) -> NavsuiteEnvironment:
    """``task`` (a slug or Gymnasium id) as a ``dm_env.Environment``; ``env_kwargs`` are
    :func:`~navsuite.envs.registration.make_env`'s (``width``, ``action_repeat``,
    ``privileged=False`` …)."""
    return NavsuiteEnvironment(task, seed, **env_kwargs)
