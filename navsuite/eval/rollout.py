"""Running a single-env policy for one episode (tests, quick checks); batched, parallel evaluation
is :mod:`navsuite.eval.evaluate`."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

Policy = Callable[[np.ndarray, dict[str, Any]], int]
"""Maps (observation, info) to an action; the info carries ``teacher_action``."""


def teacher_policy(observation: np.ndarray, info: dict[str, Any]) -> int:
    return int(info["teacher_action"])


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
