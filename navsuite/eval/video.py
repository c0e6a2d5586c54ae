"""Rollout videos: the env's ``rgb_array`` frames (egocentric and top-down side by side) to mp4."""
from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from navsuite.envs.registration import make_env
from collections.abc import Callable

import gymnasium as gym

from navsuite.eval.rollout import EpisodeResult, Policy


def record_episode(
    task: str, policy_for: Callable[[gym.Env], Policy], seed: int, out: Path, fps: int = 10, **env_kwargs
) -> EpisodeResult:
    """Run one episode of ``policy_for(env)`` and write every frame to ``out`` (H.264 mp4)."""
    env = make_env(task, render_mode="rgb_array", **env_kwargs)
    policy = policy_for(env)
    out.parent.mkdir(parents=True, exist_ok=True)
    observation, info = env.reset(seed=seed)
    score, steps, done = 0.0, 0, False
    with imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=8) as writer:
        writer.append_data(_even(env.render()))
        while not done:
            observation, reward, terminated, truncated, info = env.step(policy(observation, info))
            score += float(reward)
            steps += 1
            done = terminated or truncated
            writer.append_data(_even(env.render()))
    env.close()
    return EpisodeResult(seed, bool(info["is_success"]), score, steps, info.get("disks_eaten"))


def _even(frame: np.ndarray) -> np.ndarray:
    """Crop to even sides, which H.264's 4:2:0 chroma needs."""
    return frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2]
