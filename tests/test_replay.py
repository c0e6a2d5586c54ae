"""The DQN replay memory: transitions around episode boundaries and vector-env autoresets, frame
stacking, n-step windows, ring wrap-around — checked against the grid's known dynamics."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import navsuite  # noqa: F401  (registers the envs)
from navsuite.envs.digit_font import number_images
from navsuite.envs.registration import make_env
from navsuite.learn.replay import ReplayBuffer

SIZE = 3
IMAGES = number_images(SIZE * SIZE)
MOVES = ((0, -1), (0, 1), (1, 0), (-1, 0))


def cell_of(frame: np.ndarray) -> int:
    """The cell number drawn in a grid frame."""
    matches = [i for i, image in enumerate(IMAGES) if np.array_equal(image, frame)]
    assert len(matches) == 1
    return matches[0] + 1


def expected_next(cell: int, action: int) -> tuple[int, float]:
    row, column = divmod(cell - 1, SIZE)
    row2, column2 = row + MOVES[action][0], column + MOVES[action][1]
    if not (0 <= row2 < SIZE and 0 <= column2 < SIZE):
        return cell, -1.0
    nxt = row2 * SIZE + column2 + 1
    return nxt, 1.0 if nxt == SIZE * SIZE - 1 else 0.0


def fill_from_vector_env(buffer: ReplayBuffer, n_envs: int, steps: int, seed: int = 0) -> int:
    """Random actions in a SyncVectorEnv (NEXT_STEP autoreset, short time limit); returns episodes ended."""
    envs = gym.vector.SyncVectorEnv([lambda: make_env("grid5", max_episode_steps=6, size=SIZE)] * n_envs)
    observations, _ = envs.reset(seed=seed)
    buffer.reset(observations)
    rng = np.random.default_rng(seed)
    ended = 0
    for _ in range(steps):
        actions = rng.integers(4, size=n_envs)
        observations, rewards, terminated, truncated, _ = envs.step(actions)
        buffer.add(observations, actions, rewards, terminated, truncated)
        ended += int((terminated | truncated).sum())
    envs.close()
    return ended


@pytest.mark.parametrize("capacity", [40, 1000])
def test_every_sampled_transition_obeys_the_grid_dynamics(capacity: int) -> None:
    buffer = ReplayBuffer(capacity, (84, 84, 1), n_envs=2)
    ended = fill_from_vector_env(buffer, n_envs=2, steps=300)
    assert ended > 50  # many boundaries crossed (time limit 6 and the target)
    batch = buffer.sample(500, np.random.default_rng(1))
    for i in range(500):
        cell = cell_of(batch.observations[i].numpy())
        nxt, reward = expected_next(cell, int(batch.actions[i]))
        # a reset frame never follows the final frame of the previous episode
        assert cell_of(batch.next_observations[i].numpy()) == nxt
        assert batch.rewards[i] == reward
        assert batch.terminated[i] == float(reward == 1.0)
        assert batch.discounts[i] == pytest.approx(0.99)


def test_autoreset_step_stores_no_transition() -> None:
    """NEXT_STEP autoreset: the step after an episode's end returns the reset frame and stores nothing."""
    buffer = ReplayBuffer(100, (2, 2, 1))
    frame = lambda v: np.full((1, 2, 2, 1), v, np.uint8)  # noqa: E731
    no, yes = np.array([False]), np.array([True])
    buffer.reset(frame(0))
    buffer.add(frame(1), np.array([2]), np.array([0.0]), no, no)
    buffer.add(frame(2), np.array([3]), np.array([1.0]), yes, no)  # terminal
    buffer.add(frame(10), np.array([0]), np.array([0.0]), no, no)  # autoreset: reset frame, action ignored
    buffer.add(frame(11), np.array([1]), np.array([0.0]), no, yes)  # truncated
    assert len(buffer) == 3
    batch = buffer.gather(*np.nonzero(buffer.valid))
    pairs = sorted((int(s[0, 0, 0]), int(n[0, 0, 0]), int(a)) for s, n, a in
                   zip(batch.observations, batch.next_observations, batch.actions))
    assert pairs == [(0, 1, 2), (1, 2, 3), (10, 11, 1)]
    assert batch.terminated.tolist() == [0.0, 1.0, 0.0]


def test_frame_stacks_stay_inside_their_episode() -> None:
    buffer = ReplayBuffer(100, (1, 1, 1), frame_stack=3)
    frame = lambda v: np.full((1, 1, 1, 1), v, np.uint8)  # noqa: E731
    no, yes = np.array([False]), np.array([True])
    buffer.reset(frame(1))
    buffer.add(frame(2), np.array([0]), np.array([0.0]), no, no)
    buffer.add(frame(3), np.array([0]), np.array([0.0]), no, yes)
    buffer.add(frame(7), np.array([0]), np.array([0.0]), no, no)  # reset frame of episode 2
    buffer.add(frame(8), np.array([0]), np.array([0.0]), no, no)
    batch = buffer.gather(*np.nonzero(buffer.valid))
    stacks = [(s.flatten().tolist(), n.flatten().tolist()) for s, n in zip(batch.observations, batch.next_observations)]
    assert stacks == [([1, 1, 1], [1, 1, 2]), ([1, 1, 2], [1, 2, 3]), ([7, 7, 7], [7, 7, 8])]
    assert buffer.stacked_observation(0).flatten().tolist() == [7, 7, 8]


def test_n_step_window_sums_discounted_rewards_and_stops_at_episode_ends() -> None:
    buffer = ReplayBuffer(100, (1, 1, 1), gamma=0.5)
    frame = lambda v: np.full((1, 1, 1, 1), v, np.uint8)  # noqa: E731
    no, yes = np.array([False]), np.array([True])
    buffer.reset(frame(0))
    for value, reward, term in [(1, 1.0, no), (2, 2.0, no), (3, 4.0, yes)]:
        buffer.add(frame(value), np.array([0]), np.array([reward]), term, no)
    buffer.add(frame(9), np.array([0]), np.array([0.0]), no, no)  # reset
    buffer.add(frame(10), np.array([0]), np.array([8.0]), no, yes)  # truncated
    envs, slots = np.zeros(4, np.int64), np.array([0, 1, 2, 4])
    batch = buffer.gather(envs, slots, n_step=3)
    assert batch.rewards.tolist() == [1 + 0.5 * 2 + 0.25 * 4, 2 + 0.5 * 4, 4.0, 8.0]
    assert batch.terminated.tolist() == [1.0, 1.0, 1.0, 0.0]  # truncation still bootstraps
    assert batch.discounts.tolist() == [0.125, 0.25, 0.5, 0.5]
    assert batch.next_observations.flatten().tolist() == [3, 3, 3, 10]


def test_wrapped_ring_never_serves_overwritten_history() -> None:
    buffer = ReplayBuffer(10, (1, 1, 1), frame_stack=4)
    frame = lambda v: np.full((1, 1, 1, 1), v, np.uint8)  # noqa: E731
    no = np.array([False])
    buffer.reset(frame(0))
    for value in range(1, 25):  # one long episode, the ring wraps twice
        buffer.add(frame(value), np.array([0]), np.array([0.0]), no, no)
    batch = buffer.sample(200, np.random.default_rng(0))
    for state, nxt in zip(batch.observations, batch.next_observations):
        values = state.flatten().tolist()
        assert values == list(range(values[-1] - 3, values[-1] + 1))  # consecutive frames, none stale
        assert nxt.flatten().tolist() == [v + 1 for v in values]


def test_empty_buffer_refuses_to_sample() -> None:
    buffer = ReplayBuffer(10, (1, 1, 1))
    with pytest.raises(ValueError, match="no complete transition"):
        buffer.sample(4, np.random.default_rng(0))
    with pytest.raises(ValueError, match="too small"):
        ReplayBuffer(3, (1, 1, 1), n_envs=2)
