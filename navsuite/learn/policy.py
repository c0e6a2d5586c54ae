"""A trained network as a :class:`navsuite.rollout.Policy`: its most probable action (the paper
evaluates greedily), for evaluation, videos, active learning and the RL test phases alike. A
Q-network acts the same way: argmax of Q is argmax of softmax(Q). A classifier's policy can also
act by drawing from its action distribution (``sample=True``), which a memoryless policy needs to
leave the loops greedy acting can close (``docs/imitation.md``)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from navsuite.learn.nets import PolicyNet, entropy_bits
from navsuite.learn.runs import PolicyCard, policy_from_checkpoint
from navsuite.rollout import Episode, SeededPolicy, run_episode
from navsuite.seeds import TEST_SEED_BASE


class NetPolicy(SeededPolicy):
    """``net`` acting on a batch: greedily, or with ``sample`` by drawing each action from the
    softmax of the outputs, from the episode's generator (:class:`~navsuite.rollout.SeededPolicy`),
    so that an episode's draws do not depend on the worker or batch it ran in. One torch thread by default: evaluation runs a
    policy per core, and a batch-1 forward pass was 22x slower with two threads on a busy machine."""

    privileged = False

    def __init__(self, net: PolicyNet, card: PolicyCard | None = None, threads: int | None = 1, *,
                 sample: bool = False, seed: int = 0) -> None:
        super().__init__(seed)
        if threads is not None:
            torch.set_num_threads(threads)
        self.net = net
        self.card = card
        """What the checkpoint says the policy is (None for a network passed in directly)."""
        self.sample = sample

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, threads: int | None = 1, *, sample: bool = False,
                        seed: int = 0) -> NetPolicy:
        """The policy stored in a checkpoint (or a run directory's last one)."""
        if threads is not None:
            torch.set_num_threads(threads)
        net, card = policy_from_checkpoint(checkpoint)
        if card.frame_stack != 1:
            raise ValueError(f"{checkpoint} stacks {card.frame_stack} frames in its replay memory; evaluate it "
                             "in an env with frame_stack set instead")
        return cls(net, card, threads=None, sample=sample, seed=seed)

    @torch.no_grad()
    def probabilities(self, observations: np.ndarray) -> np.ndarray:
        logits = self.net(torch.from_numpy(np.ascontiguousarray(observations)))
        return torch.softmax(logits, dim=1).numpy()

    @torch.no_grad()
    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray:
        """Greedy: the argmax of the raw outputs, the same action as the most probable one without
        the ties float rounding can make between nearly equal Q-values after a softmax. Sampling:
        one uniform draw per episode and step, turned into an action through the cumulative
        probabilities."""
        if not self.sample:
            return self.net(torch.from_numpy(np.ascontiguousarray(observations))).argmax(dim=1).numpy()
        return drawn_actions(self.probabilities(observations), np.array([self._rngs[slot].random() for slot in slots]))

    @staticmethod
    def entropy(probabilities: np.ndarray) -> np.ndarray:
        """Entropy in bits of each row of action probabilities."""
        return entropy_bits(torch.from_numpy(probabilities)).numpy()


def drawn_actions(probabilities: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """The action each row of ``probabilities`` gives to its uniform draw in [0, 1), through the
    cumulative probabilities (inverse transform sampling)."""
    cumulative = np.cumsum(probabilities.astype(np.float64), axis=1)
    chosen = (cumulative <= (uniforms * cumulative[:, -1])[:, None]).sum(axis=1)
    return np.minimum(chosen, cumulative.shape[1] - 1).astype(np.int64)


def test_phase(net: PolicyNet, env: gymnasium.Env, epoch: int, episodes: int) -> list[Episode]:
    """The paper's test after each epoch, for DQN and A3C alike: ``episodes`` greedy episodes of
    ``net`` on held-out seeds ``TEST_SEED_BASE + epoch * episodes + i``, never a training seed. The
    net is left in training mode."""
    net.eval()
    greedy = NetPolicy(net, threads=None)
    results = [run_episode(env, greedy, TEST_SEED_BASE + epoch * episodes + i) for i in range(episodes)]
    net.train()
    return results
