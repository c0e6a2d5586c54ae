"""Policies that act on a batch of observations: the teacher (reads ``info``), uniform random,
and a trained network (its most probable action, as the paper evaluates)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from navsuite.learn.nets import entropy_bits
from navsuite.learn.runs import policy_from_checkpoint


class BatchPolicy(Protocol):
    def act(self, observations: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        """(B, H, W, C) uint8 observations and their infos -> (B,) actions."""


class TeacherPolicy:
    def act(self, observations: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        return np.array([info["teacher_action"] for info in infos], dtype=np.int64)


class RandomPolicy:
    def __init__(self, n_actions: int, seed: int) -> None:
        self.n_actions = n_actions
        self.rng = np.random.default_rng(seed)

    def act(self, observations: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        return self.rng.integers(self.n_actions, size=len(observations))


class NetPolicy:
    """A trained network acting greedily. One torch thread: evaluation runs a policy per core."""

    def __init__(self, checkpoint: str | Path, threads: int = 1) -> None:
        torch.set_num_threads(threads)
        self.net, self.meta = policy_from_checkpoint(checkpoint)
        if self.meta.get("frame_stack", 1) != 1:
            raise ValueError(f"{checkpoint} sees stacks of {self.meta['frame_stack']} frames; the evaluator feeds single frames")

    @torch.no_grad()
    def probabilities(self, observations: np.ndarray) -> np.ndarray:
        logits = self.net(torch.from_numpy(np.ascontiguousarray(observations)))
        return torch.softmax(logits, dim=1).numpy()

    def act(self, observations: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        return self.probabilities(observations).argmax(axis=1)

    @staticmethod
    def entropy(probabilities: np.ndarray) -> np.ndarray:
        return entropy_bits(torch.from_numpy(probabilities)).numpy()


def make_policy(spec: str, n_actions: int, seed: int) -> BatchPolicy:
    """``teacher``, ``random`` or a checkpoint path (a ``.pt`` file or a run directory)."""
    if spec == "teacher":
        return TeacherPolicy()
    if spec == "random":
        return RandomPolicy(n_actions, seed)
    if not Path(spec).exists():
        raise FileNotFoundError(f"policy {spec!r} is neither 'teacher', 'random' nor an existing checkpoint")
    return NetPolicy(spec)
