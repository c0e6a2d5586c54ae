"""Rollout videos: the env's ``rgb_array`` frames (egocentric and top-down views side by side) to
mp4, with the chosen action — and, for a network, the entropy of its action distribution — written
on each frame.

The episode runs on :func:`navsuite.rollout.run_episode` like any other; :class:`Narrator` wraps
the policy and, each time it is asked for an action, renders the state it acts on."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium
import imageio.v2 as imageio
import numpy as np
from PIL import Image, ImageDraw

from navsuite.rollout import EnvFactory, Episode, Policy, run_episode


class Narrator:
    """``policy`` acting in ``env`` (one env), writing each state's frame captioned with the action
    chosen there to ``writer``."""

    def __init__(self, policy: Policy, env: gymnasium.Env, writer: Any) -> None:
        self.policy = policy
        self.privileged = policy.privileged
        self.env = env
        self.writer = writer
        self.names = getattr(env.unwrapped, "action_names", None) or [str(i) for i in range(env.action_space.n)]
        self.steps = 0

    def begin_episode(self, slot: int, seed: int) -> None:
        self.steps = 0
        self.policy.begin_episode(slot, seed)

    def end_episode(self, slot: int) -> dict[str, Any]:
        return self.policy.end_episode(slot)

    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray:
        actions = self.policy.act(observations, infos, slots)
        caption = self.names[int(actions[0])]
        if hasattr(self.policy, "probabilities"):  # a learned policy (NetPolicy): show how sure it is
            probabilities = self.policy.probabilities(observations)
            caption += f"  H={float(self.policy.entropy(probabilities)[0]):.2f} bits"
        self.writer.append_data(annotate(self.env.render(), f"step {self.steps}  {caption}"))
        self.steps += 1
        return actions


def record_video(factory: EnvFactory, policy: Policy, seed: int, out: Path, fps: float | None = None) -> Episode:
    """Run one episode of ``policy`` and write every frame to ``out`` (H.264 mp4), at ``fps`` or,
    by default, the env's ``render_fps`` (real time: one frame per step of simulated time)."""
    env = factory.make(render_mode="rgb_array", privileged=bool(policy.privileged))
    fps = fps or env.metadata.get("render_fps", 10)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=8) as writer:
            episode = run_episode(env, Narrator(policy, env, writer), seed)
            outcome = {"success": "success", "failure": "failure"}.get(episode.end, "time limit")
            writer.append_data(annotate(env.render(), f"step {episode.steps}  {outcome}  score {episode.score:g}"))
    finally:
        env.close()
    return episode


def annotate(frame: np.ndarray, text: str) -> np.ndarray:
    """Draw ``text`` on a dark strip at the top left; crop to even sides for H.264's 4:2:0."""
    image = Image.fromarray(frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2])
    draw = ImageDraw.Draw(image)
    left, top, right, bottom = draw.textbbox((6, 4), text)
    draw.rectangle((0, 0, right + 6, bottom + 4), fill=(0, 0, 0))
    draw.text((6, 4), text, fill=(255, 255, 255))
    return np.asarray(image)
