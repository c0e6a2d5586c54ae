"""Env wrappers of navsuite. There is one: a short memory for memoryless policies, where the
observation is the last ``k`` frames, oldest first, as channels of one ``(H, W, k·C)`` image.
(Frame skip is not a wrapper: it is the envs' ``action_repeat`` option, which renders once per
step instead of once per frame.)

Why: one frame does not show motion (whether the robot has just turned, say), and the paper's
future work asks for memory. It is not a free gain: on follow the line two frames did worse than
one by direct imitation (docs/imitation.md).

Gymnasium's ``FrameStackObservation`` does the stacking (it repeats the reset frame before the
episode starts); this module only moves its stack axis into the channels, so the networks, the
datasets and the evaluator take stacked observations unchanged. Because the stack is part of the
observation, demonstrations, active samples and replay all store what the policy saw.

DQN's replay buffer has its own ``frame_stack`` (``navsuite.learn.replay``), which rebuilds stacks
from single stored frames to save memory; this wrapper is for everything else.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import FrameStackObservation, TransformObservation


def stack_frames(env: gymnasium.Env, frames: int) -> gymnasium.Env:
    """``env`` with observations of its last ``frames`` frames as channels; ``frames=1`` returns
    ``env`` itself."""
    if not isinstance(frames, (int, np.integer)) or isinstance(frames, bool) or frames < 1:
        raise ValueError(f"frame_stack must be an integer >= 1, got {frames!r}")
    if frames == 1:
        return env
    space = env.observation_space
    if not isinstance(space, spaces.Box) or len(space.shape) != 3:
        raise ValueError(f"frame_stack needs (H, W, C) image observations, got {space}")
    height, width, channels = space.shape
    stacked_space = spaces.Box(0, 255, (height, width, frames * channels), space.dtype)
    stacked = FrameStackObservation(env, int(frames))
    return TransformObservation(stacked, _channels_last, stacked_space)


def frame_stack_kwargs(frames: int) -> dict[str, int]:
    """The env kwargs that ask for ``frames``-frame observations. One frame is the default env and
    is left out, so single-frame datasets keep the ``env_kwargs`` they were collected with."""
    return {"frame_stack": frames} if frames > 1 else {}


def _channels_last(stack: np.ndarray) -> np.ndarray:
    """(k, H, W, C) -> (H, W, k·C), oldest frame first."""
    frames, height, width, channels = stack.shape
    return np.ascontiguousarray(np.moveaxis(stack, 0, 2).reshape(height, width, frames * channels))
