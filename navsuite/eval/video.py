"""Rollout videos: the env's ``rgb_array`` frames (egocentric and top-down views side by side) to
mp4, with the chosen action — and, for a network, the entropy of its action distribution — written
on each frame."""
from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np
from PIL import Image, ImageDraw

from navsuite.envs.registration import make_env
from navsuite.eval.policies import BatchPolicy, NetPolicy
from navsuite.eval.rollout import EpisodeResult


def record_episode(task: str, policy: BatchPolicy, seed: int, out: Path, fps: int = 10, **env_kwargs) -> EpisodeResult:
    """Run one episode of ``policy`` and write every frame to ``out`` (H.264 mp4)."""
    env = make_env(task, render_mode="rgb_array", **env_kwargs)
    names = getattr(env.unwrapped, "action_names", None) or [str(i) for i in range(env.action_space.n)]
    out.parent.mkdir(parents=True, exist_ok=True)
    observation, info = env.reset(seed=seed)
    score, steps, done, caption = 0.0, 0, False, "start"
    with imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=8) as writer:
        while not done:
            writer.append_data(_annotate(env.render(), f"step {steps}  {caption}"))
            if isinstance(policy, NetPolicy):
                probabilities = policy.probabilities(observation[None])
                action = int(probabilities.argmax())
                caption = f"{names[action]}  H={float(policy.entropy(probabilities)[0]):.2f} bits"
            else:
                action = int(policy.act(observation[None], [info])[0])
                caption = names[action]
            observation, reward, terminated, truncated, info = env.step(action)
            score += float(reward)
            steps += 1
            done = terminated or truncated
        outcome = "success" if info["is_success"] else ("failure" if terminated else "time limit")
        writer.append_data(_annotate(env.render(), f"step {steps}  {outcome}  score {score:g}"))
    env.close()
    return EpisodeResult(seed, bool(info["is_success"]), score, steps, info.get("disks_eaten"))


def _annotate(frame: np.ndarray, text: str) -> np.ndarray:
    """Draw ``text`` on a dark strip at the top left; crop to even sides for H.264's 4:2:0."""
    image = Image.fromarray(frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2])
    draw = ImageDraw.Draw(image)
    left, top, right, bottom = draw.textbbox((6, 4), text)
    draw.rectangle((0, 0, right + 6, bottom + 4), fill=(0, 0, 0))
    draw.text((6, 4), text, fill=(255, 255, 255))
    return np.asarray(image)
