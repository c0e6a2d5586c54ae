"""Replay memory for DQN that stores every frame once.

A transition ``(s, a, r, s', terminated)`` shares its ``s'`` with the next transition's ``s``, so
each env writes a *stream* of frames into its own ring: the reset frame, then one frame per step.
The transition that starts at slot ``p`` ends at slot ``p + 1``. When an episode ends, its final
frame is written, and the next reset frame goes into the slot after it; the final frame's slot then
starts no transition (``valid`` stays false), so a sample never crosses from one episode into the
next. That costs one slot per episode instead of doubling the memory, as storing ``s`` and ``s'``
per transition does (120x90 frames: 100 000 transitions take 1.1 GB instead of 2.2 GB).

Gymnasium vector envs in their default ``NEXT_STEP`` autoreset mode return the final frame with
``terminated`` or ``truncated`` set, and on the *next* call the reset frame (the action is ignored,
the reward is 0). :meth:`ReplayBuffer.add` takes exactly what ``step`` returned and recognises that
call by the previous call's done flag, so no fake transition from final to reset frame is stored.

``frame_stack > 1`` builds each state from the last ``k`` frames of the same episode (the
episode's first frame repeated before it starts), read out of the same rings at sampling time.

Demonstration transitions (DQfD) live in a second buffer of the same class, sized so that it
never wraps (``is_demo=True`` marks its samples for the margin loss).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class Batch:
    """A sample of transitions as torch tensors; observations stay uint8 (N, H, W, C·k)."""

    observations: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    """The discounted reward sum over the (n-)step window."""
    next_observations: torch.Tensor
    terminated: torch.Tensor
    """1.0 where the episode terminated within the (n-)step: no bootstrap from ``next_observations``."""
    discounts: torch.Tensor
    """γ^n for each sample: the factor on the bootstrapped value."""
    is_demo: torch.Tensor
    """1.0 for demonstration transitions (DQfD's margin loss applies to those only)."""


class ReplayBuffer:
    """Per-env frame rings of ``capacity // n_envs`` slots each; see the module docstring."""

    def __init__(
        self,
        capacity: int,
        frame_shape: tuple[int, int, int],
        n_envs: int = 1,
        frame_stack: int = 1,
        gamma: float = 0.99,
        is_demo: bool = False,
    ) -> None:
        if capacity < 2 * n_envs:
            raise ValueError(f"capacity {capacity} is too small for {n_envs} envs (need 2 slots per env)")
        if frame_stack < 1:
            raise ValueError(f"frame_stack must be >= 1, got {frame_stack}")
        self.n_envs = n_envs
        self.slots = capacity // n_envs
        self.frame_shape = tuple(frame_shape)
        self.frame_stack = frame_stack
        self.gamma = gamma
        self.is_demo = is_demo
        self.frames = np.zeros((n_envs, self.slots, *frame_shape), dtype=np.uint8)
        self.actions = np.zeros((n_envs, self.slots), dtype=np.int64)
        self.rewards = np.zeros((n_envs, self.slots), dtype=np.float32)
        self.terminated = np.zeros((n_envs, self.slots), dtype=bool)
        self.valid = np.zeros((n_envs, self.slots), dtype=bool)
        """A complete transition starts at this slot."""
        self.age = np.zeros((n_envs, self.slots), dtype=np.int64)
        """Steps since the episode's reset frame (0 for the reset frame): bounds frame stacks and n-step sums."""
        self.head = np.zeros(n_envs, dtype=np.int64)
        """Slot of each env's newest frame."""
        self.started = np.zeros(n_envs, dtype=bool)
        self.episode_over = np.ones(n_envs, dtype=bool)
        """The newest frame ended its episode, so the next frame is a reset frame."""
        self.written = np.zeros(n_envs, dtype=np.int64)

    def __len__(self) -> int:
        return int(self.valid.sum())

    # --- writing -------------------------------------------------------------------------------
    def reset(self, observations: np.ndarray) -> None:
        """Start every env's stream with the frames ``reset()`` returned, (n_envs, H, W, C)."""
        for env in range(self.n_envs):
            self._write_frame(env, observations[env], new_episode=True)

    def add(
        self,
        observations: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None:
        """Record one vector-env step: what ``step(actions)`` returned. For an env whose previous
        step ended its episode, ``observations`` holds its reset frame and no transition is stored."""
        for env in range(self.n_envs):
            if self.episode_over[env]:
                self._write_frame(env, observations[env], new_episode=True)
                continue
            previous = self.head[env]
            self.actions[env, previous] = actions[env]
            self.rewards[env, previous] = rewards[env]
            self.terminated[env, previous] = terminated[env]
            self._write_frame(env, observations[env], new_episode=False)
            self.valid[env, previous] = True
            self.episode_over[env] = bool(terminated[env] or truncated[env])

    def _write_frame(self, env: int, frame: np.ndarray, new_episode: bool) -> None:
        slot = (self.head[env] + 1) % self.slots if self.started[env] else 0
        self.frames[env, slot] = frame
        self.valid[env, slot] = False  # the transition that started here is being overwritten
        self.age[env, slot] = 0 if new_episode else self.age[env, self.head[env]] + 1
        self.head[env] = slot
        self.started[env] = True
        self.written[env] += 1
        if new_episode:
            self.episode_over[env] = False

    # --- reading -------------------------------------------------------------------------------
    def sample(self, batch_size: int, rng: np.random.Generator, n_step: int = 1) -> Batch:
        """Uniform over stored transitions whose frames are intact."""
        return self.gather(*self.sample_indices(batch_size, rng), n_step)

    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(envs, slots) of ``batch_size`` transitions drawn uniformly, with replacement; DQfD
        gathers the same draw as 1-step and n-step transitions."""
        envs, slots = np.nonzero(self._sampleable())
        if len(envs) == 0:
            raise ValueError("the replay buffer holds no complete transition yet")
        pick = rng.integers(len(envs), size=batch_size)
        return envs[pick], slots[pick]

    def _sampleable(self) -> np.ndarray:
        """``valid`` minus, once a ring has wrapped, the oldest ``frame_stack - 1`` slots: their
        stacked history lay before them and has been overwritten by the newest frames. (n-step
        windows need no mask: they stop at the head, whose transition is never complete.)"""
        mask = self.valid.copy()
        for env in range(self.n_envs):
            if self.written[env] > self.slots:
                for offset in range(1, self.frame_stack):
                    mask[env, (self.head[env] + offset) % self.slots] = False
        return mask

    def gather(self, envs: np.ndarray, slots: np.ndarray, n_step: int = 1) -> Batch:
        """The transitions starting at ``(envs[i], slots[i])``, as a :class:`Batch`. With
        ``n_step > 1`` the reward is the discounted sum over up to ``n_step`` steps, cut at the
        episode's end (truncation bootstraps from the final frame, termination does not)."""
        rewards = np.zeros(len(slots), dtype=np.float32)
        terminated = np.zeros(len(slots), dtype=bool)
        discounts = np.ones(len(slots), dtype=np.float32)
        ends = slots.copy()
        running = np.ones(len(slots), dtype=bool)
        for step in range(n_step):
            current = (slots + step) % self.slots
            if step > 0:
                # the window stops at an episode's end and at the head (no complete transition there)
                running &= self.valid[envs, current]
            rewards += np.where(running, discounts * self.rewards[envs, current], 0.0).astype(np.float32)
            terminated |= running & self.terminated[envs, current]
            ends = np.where(running, (current + 1) % self.slots, ends)
            discounts = np.where(running, discounts * self.gamma, discounts).astype(np.float32)
            running &= ~self.terminated[envs, current]
        return Batch(
            observations=torch.from_numpy(self._stacked(envs, slots)),
            actions=torch.from_numpy(self.actions[envs, slots]),
            rewards=torch.from_numpy(rewards),
            next_observations=torch.from_numpy(self._stacked(envs, ends)),
            terminated=torch.from_numpy(terminated.astype(np.float32)),
            discounts=torch.from_numpy(discounts),
            is_demo=torch.full((len(slots),), float(self.is_demo)),
        )

    def _stacked(self, envs: np.ndarray, slots: np.ndarray) -> np.ndarray:
        if self.frame_stack == 1:
            return self.frames[envs, slots]
        ages = self.age[envs, slots]
        # oldest first, repeating the episode's first frame before it starts
        parts = [self.frames[envs, (slots - np.minimum(back, ages)) % self.slots]
                 for back in range(self.frame_stack - 1, -1, -1)]
        return np.concatenate(parts, axis=-1)

    def stacked_observation(self, env: int) -> np.ndarray:
        """The current state of ``env`` (its newest frames), for acting with frame stacking."""
        return self._stacked(np.array([env]), np.array([self.head[env]]))[0]


def concatenate(first: Batch, second: Batch) -> Batch:
    """One batch from two (replay and demonstration samples)."""
    return Batch(*(torch.cat([getattr(first, f), getattr(second, f)]) for f in Batch.__dataclass_fields__))
