"""A trained network as a :class:`navsuite.rollout.Policy`: its most probable action (the paper
evaluates greedily), for evaluation, videos, active learning and the RL test phases alike. A
Q-network acts the same way: argmax of Q is argmax of softmax(Q)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from navsuite.learn.nets import PolicyNet, entropy_bits
from navsuite.learn.runs import PolicyCard, policy_from_checkpoint
from navsuite.rollout import Episode, PolicyBase, run_episode
from navsuite.seeds import TEST_SEED_BASE


class NetPolicy(PolicyBase):
    """``net`` acting greedily on a batch. One torch thread by default: evaluation runs a policy
    per core, and a batch-1 forward pass was 22x slower with two threads on a busy machine."""

    privileged = False

    def __init__(self, net: PolicyNet, card: PolicyCard | None = None, threads: int | None = 1) -> None:
        if threads is not None:
            torch.set_num_threads(threads)
        self.net = net
        self.card = card
        """What the checkpoint says the policy is (None for a network passed in directly)."""

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, threads: int | None = 1) -> NetPolicy:
        """The policy stored in a checkpoint (or a run directory's last one)."""
        if threads is not None:
            torch.set_num_threads(threads)
        net, card = policy_from_checkpoint(checkpoint)
        if card.frame_stack != 1:
            raise ValueError(f"{checkpoint} stacks {card.frame_stack} frames in its replay memory; evaluate it "
                             "in an env with frame_stack set instead")
        return cls(net, card, threads=None)

    @torch.no_grad()
    def probabilities(self, observations: np.ndarray) -> np.ndarray:
        logits = self.net(torch.from_numpy(np.ascontiguousarray(observations)))
        return torch.softmax(logits, dim=1).numpy()

    @torch.no_grad()
    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray:
        """The argmax of the raw outputs: the same action as the most probable one, without the
        ties float rounding can make between nearly equal Q-values after a softmax."""
        return self.net(torch.from_numpy(np.ascontiguousarray(observations))).argmax(dim=1).numpy()

    @staticmethod
    def entropy(probabilities: np.ndarray) -> np.ndarray:
        """Entropy in bits of each row of action probabilities."""
        return entropy_bits(torch.from_numpy(probabilities)).numpy()


def test_phase(net: PolicyNet, env: gymnasium.Env, epoch: int, episodes: int) -> list[Episode]:
    """The paper's test after each epoch, for DQN and A3C alike: ``episodes`` greedy episodes of
    ``net`` on held-out seeds ``TEST_SEED_BASE + epoch * episodes + i``, never a training seed. The
    net is left in training mode."""
    net.eval()
    greedy = NetPolicy(net, threads=None)
    results = [run_episode(env, greedy, TEST_SEED_BASE + epoch * episodes + i) for i in range(episodes)]
    net.train()
    return results
