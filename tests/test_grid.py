"""Behaviour of the 2D grid navigation task (Hussein et al. 2017, §5.1)."""
from __future__ import annotations

import hashlib
import pickle
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import navsuite  # noqa: F401  (registers the ids)
from navsuite.envs.digit_font import render_number
from navsuite.envs.grid import BACK, FORWARD, LEFT, NO_ACTION, RIGHT, GridNavEnv

GRID_IDS = {5: "navsuite/Grid5-v0", 15: "navsuite/Grid15-v0", 30: "navsuite/Grid30-v0"}


def run_teacher(env: GridNavEnv, limit: int = 10_000) -> tuple[int, float, dict]:
    """Follow the teacher until the episode ends; returns (steps, return, last info)."""
    steps, total, info = 0, 0.0, {"teacher_action": env.teacher_action()}
    while steps < limit:
        _, reward, terminated, truncated, info = env.step(info["teacher_action"])
        steps, total = steps + 1, total + float(reward)
        if terminated or truncated:
            break
    return steps, total, info


def manhattan(env: GridNavEnv) -> int:
    state = env.privileged_state()
    target_row, target_col = divmod(state["target"] - 1, env.size)
    return abs(state["row"] - target_row) + abs(state["col"] - target_col)


# -- numbering and observations ---------------------------------------------------------------


@pytest.mark.parametrize("size", [5, 15, 30])
def test_numbering_from_bottom_left(size: int) -> None:
    env = GridNavEnv(size=size, target=size * size // 2 + 1)
    _, info = env.reset()
    assert info["cell"] == 1 and env.privileged_state()["row"] == env.privileged_state()["col"] == 0
    for _ in range(size - 1):
        env.step(RIGHT)
    assert env.privileged_state() == {"cell": size, "row": 0, "col": size - 1, "target": env.default_target}
    for _ in range(size - 1):
        _, _, _, _, info = env.step(FORWARD)
    assert info["cell"] == size * size
    assert env.privileged_state()["row"] == size - 1
    env.step(LEFT)
    assert env.privileged_state()["cell"] == size * size - 1
    env.step(BACK)
    assert env.privileged_state()["cell"] == size * size - 1 - size


@pytest.mark.parametrize("size", [5, 15, 30])
def test_every_cell_image_is_distinct_and_well_typed(size: int) -> None:
    env = GridNavEnv(size=size)
    hashes = set()
    for cell in range(1, size * size + 1):
        target = 2 if cell == 1 else 1
        obs, info = env.reset(options={"start": cell, "target": target})
        assert info["cell"] == cell
        assert obs.dtype == np.uint8 and obs.shape == (84, 84, 1)
        assert env.observation_space.contains(obs)
        hashes.add(hashlib.sha1(obs.tobytes()).hexdigest())
    assert len(hashes) == size * size


def test_observation_is_the_number_centred_and_large() -> None:
    image = render_number(899)
    rows, cols = np.nonzero(image)
    assert set(np.unique(image)) == {0, 255}
    assert cols.max() - cols.min() + 1 >= 60, "three digits should span most of the width"
    assert abs((rows.min() + rows.max()) / 2 - 41.5) <= 1 and abs((cols.min() + cols.max()) / 2 - 41.5) <= 1


def test_observation_is_a_copy_of_the_shared_cache() -> None:
    env = GridNavEnv(size=5)
    obs, _ = env.reset()
    obs[:] = 123
    again, _ = env.reset()
    assert not (again == 123).all()


# -- rewards and dynamics ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("start", "action"),
    [(1, LEFT), (1, BACK), (5, RIGHT), (5, BACK), (21, LEFT), (21, FORWARD), (25, RIGHT), (25, FORWARD),
     (3, BACK), (23, FORWARD), (11, LEFT), (15, RIGHT)],
)
def test_bumping_a_border_costs_one_and_stays_put(start: int, action: int) -> None:
    env = GridNavEnv(size=5, start=start, target=13)
    obs_before, _ = env.reset()
    obs, reward, terminated, truncated, info = env.step(action)
    assert reward == -1.0 and not terminated and not truncated
    assert info["cell"] == start and not info["is_success"]
    np.testing.assert_array_equal(obs, obs_before)


def test_interior_move_gives_zero() -> None:
    env = GridNavEnv(size=5, start=13, target=1)
    env.reset()
    expected = {LEFT: 12, RIGHT: 14, FORWARD: 18, BACK: 8}
    for action, cell in expected.items():
        env.reset()
        _, reward, terminated, _, info = env.step(action)
        assert (reward, terminated, info["cell"]) == (0.0, False, cell)


def test_reaching_target_gives_one_and_terminates() -> None:
    env = GridNavEnv(size=5, start=23, target=24)
    _, info = env.reset()
    assert not info["is_success"] and info["teacher_action"] == RIGHT
    _, reward, terminated, truncated, info = env.step(RIGHT)
    assert reward == 1.0 and terminated and not truncated
    assert info["is_success"] and info["cell"] == 24 and info["teacher_action"] == NO_ACTION


# -- teacher ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("size", "length"), [(5, 7), (15, 27), (30, 57)])
def test_teacher_shortest_path_from_default_start(size: int, length: int) -> None:
    env = gymnasium.make(GRID_IDS[size])
    env.reset(seed=0)
    steps, total, info = run_teacher(env.unwrapped)
    assert (steps, total, info["is_success"]) == (length, 1.0, True)
    assert length == 2 * (size - 1) - 1  # the paper's 57 steps on 30x30 (§5.1)


@pytest.mark.parametrize("size", [5, 15])
def test_teacher_solves_from_every_start_in_manhattan_steps(size: int) -> None:
    env = GridNavEnv(size=size)
    for start in range(1, size * size + 1):
        if start == env.default_target:
            continue
        env.reset(options={"start": start})
        distance = manhattan(env)
        steps, total, info = run_teacher(env)
        assert info["is_success"] and steps == distance and total == 1.0, start


def test_teacher_solves_sampled_starts_and_targets_on_30x30() -> None:
    env = GridNavEnv(size=30)
    rng = np.random.default_rng(0)
    for _ in range(200):
        start, target = (int(c) for c in rng.choice(np.arange(1, 901), size=2, replace=False))
        env.reset(options={"start": start, "target": target})
        distance = manhattan(env)
        steps, total, info = run_teacher(env)
        assert info["is_success"] and steps == distance and total == 1.0, (start, target)


def test_teacher_fixes_the_row_first() -> None:
    env = GridNavEnv(size=5, start=1, target=25)
    env.reset()
    actions = []
    while env.teacher_action() != NO_ACTION:
        actions.append(env.teacher_action())
        env.step(actions[-1])
    assert actions == [FORWARD] * 4 + [RIGHT] * 4


# -- Gymnasium conformance --------------------------------------------------------------------


@pytest.mark.parametrize("env_id", GRID_IDS.values())
def test_check_env_passes_without_warnings(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gymnasium.make(env_id).unwrapped)


@pytest.mark.parametrize(("size", "limit"), [(5, 100), (15, 300), (30, 600)])
def test_time_limit_truncates(size: int, limit: int) -> None:
    env = gymnasium.make(GRID_IDS[size])
    env.reset(seed=0)
    for step in range(1, limit + 1):
        _, _, terminated, truncated, _ = env.step(LEFT)  # stays on the left border, never reaches the target
        assert not terminated
        assert truncated == (step == limit)


def test_metadata_and_spaces() -> None:
    env = GridNavEnv(size=5)
    assert GridNavEnv.action_names == ("LEFT", "RIGHT", "FORWARD", "BACK")
    assert env.action_space == gymnasium.spaces.Discrete(4)
    assert env.observation_space == gymnasium.spaces.Box(0, 255, (84, 84, 1), np.uint8)


def test_render_marks_agent_and_target() -> None:
    env = GridNavEnv(size=5, render_mode="rgb_array")
    env.reset()
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    blue = (frame == [40, 90, 230]).all(-1)
    green = (frame == [60, 200, 90]).all(-1)
    height = frame.shape[0]
    assert blue.any() and green.any()
    assert np.nonzero(blue)[0].min() > height * 0.8, "agent (cell 1) is drawn in the bottom row"
    assert np.nonzero(green)[0].max() < height * 0.2, "target (cell 24) is drawn in the top row"
    assert GridNavEnv(size=5).render() is None


# -- determinism, random starts, pickling -----------------------------------------------------


def test_random_start_is_seeded_and_avoids_target() -> None:
    env = GridNavEnv(size=5, random_start=True, target=7)
    starts = [env.reset(seed=seed)[1]["cell"] for seed in range(300)]
    assert starts == [env.reset(seed=seed)[1]["cell"] for seed in range(300)]
    assert 7 not in starts
    assert set(starts) == set(range(1, 26)) - {7}
    other = GridNavEnv(size=5, random_start=True, target=7)
    assert [other.reset(seed=seed)[1]["cell"] for seed in range(300)] == starts


def test_same_seed_same_episode() -> None:
    def episode(seed: int) -> list[tuple]:
        env = gymnasium.make(GRID_IDS[15], random_start=True)
        obs, info = env.reset(seed=seed)
        env.action_space.seed(seed)
        trace = [(obs.tobytes(), info["cell"])]
        for _ in range(50):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            trace.append((obs.tobytes(), reward, terminated, truncated, info["cell"]))
        return trace

    assert episode(3) == episode(3)
    assert episode(3) != episode(4)


def test_default_reset_is_the_fixed_start() -> None:
    env = GridNavEnv(size=15)
    assert {env.reset(seed=s)[1]["cell"] for s in range(10)} == {1}


def test_reset_options_last_one_episode() -> None:
    env = GridNavEnv(size=5)
    env.reset(options={"start": 13, "target": 3})
    assert env.privileged_state() == {"cell": 13, "row": 2, "col": 2, "target": 3}
    env.reset()
    assert env.privileged_state() == {"cell": 1, "row": 0, "col": 0, "target": 24}


def test_pickle_round_trip_behaves_identically() -> None:
    env = GridNavEnv(size=30, random_start=True)
    env.reset(seed=5)
    env.step(FORWARD)
    copy = pickle.loads(pickle.dumps(env))
    assert len(pickle.dumps(env)) < 100_000, "the image cache is not serialised"
    assert copy.privileged_state() == env.privileged_state()
    for action in [RIGHT, FORWARD, LEFT, BACK, BACK, BACK]:
        a, b = env.step(action), copy.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:] == b[1:]
    np.testing.assert_array_equal(env.reset()[0], copy.reset()[0])
    assert env.privileged_state() == copy.privileged_state()


# -- errors -----------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [1, 0, -3, 2.5, "5", True])
def test_bad_size(size: object) -> None:
    with pytest.raises(ValueError, match="size"):
        GridNavEnv(size=size)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"start": 0}, "start"), ({"start": 26}, "start"), ({"target": 0}, "target"), ({"target": 26}, "target"),
     ({"start": 1.0}, "start"), ({"start": 24}, "differ"), ({"start": 3, "target": 3}, "differ"),
     ({"render_mode": "human"}, "render_mode")],
)
def test_bad_constructor_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GridNavEnv(size=5, **kwargs)


@pytest.mark.parametrize(
    ("options", "match"),
    [({"start": 99}, "start"), ({"target": -1}, "target"), ({"start": 24}, "differ"), ({"goal": 3}, "unknown")],
)
def test_bad_reset_options(options: dict, match: str) -> None:
    env = GridNavEnv(size=5)
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


@pytest.mark.parametrize("action", [7, -1, 4, 1.0, 0.5, "1", None, True, np.float32(2)])
def test_bad_action(action: object) -> None:
    env = GridNavEnv(size=5)
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    assert env.privileged_state()["cell"] == 1


def test_numpy_integer_actions_are_accepted() -> None:
    env = GridNavEnv(size=5)
    env.reset()
    env.step(np.int64(RIGHT))
    env.step(np.array(FORWARD))
    assert env.privileged_state()["cell"] == 7
