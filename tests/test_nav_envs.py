"""Gymnasium contract of the four MuJoCo envs: checker, spaces, determinism, pickling, vector envs
and clear errors on bad input."""
from __future__ import annotations

import pickle
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from navsuite.envs.registration import MUJOCO_TASKS, TASKS, make_env, task_spec
from tests.conftest import small_env


@pytest.mark.parametrize("task", MUJOCO_TASKS)
def test_env_checker_passes(task):
    env = gymnasium.make(TASKS[task].env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_default_spaces_are_the_papers(mujoco_task):
    env = make_env(mujoco_task)
    assert env.observation_space == gymnasium.spaces.Box(0, 255, (90, 120, 1), np.uint8)
    assert env.action_space == gymnasium.spaces.Discrete(3)
    assert env.unwrapped.action_names == ("GO_FORWARD", "TURN_LEFT", "TURN_RIGHT")
    observation, info = env.reset(seed=1)
    assert observation.shape == (90, 120, 1) and observation.dtype == np.uint8
    assert {"is_success", "reward_terms", "teacher_action"} <= info.keys()
    # A start facing a nearby wall sees one flat colour; most starts see a scene.
    contrasts = [env.reset(seed=seed)[0].std() for seed in range(6)]
    assert sum(c > 5 for c in contrasts) >= 4, contrasts


def test_rgb_observation_and_backward_action():
    env = make_env("reach_flag", observation="rgb", width=64, height=48, backward=True)
    observation, _ = env.reset(seed=0)
    assert observation.shape == (48, 64, 3)
    assert env.action_space.n == 4 and env.unwrapped.action_names[3] == "GO_BACKWARD"
    x0 = env.unwrapped.privileged_state()["robot"]
    for _ in range(8):
        env.step(3)
    x1 = env.unwrapped.privileged_state()["robot"]
    heading = np.array([np.cos(x0["yaw"]), np.sin(x0["yaw"])])
    assert (np.array([x1["x"] - x0["x"], x1["y"] - x0["y"]]) @ heading) < -0.2


def rollout(env, seed: int, steps: int = 40):
    observation, info = env.reset(seed=seed)
    frames, rewards, states = [observation], [], []
    for _ in range(steps):
        observation, reward, terminated, truncated, info = env.step(info["teacher_action"])
        frames.append(observation)
        rewards.append(reward)
        states.append(env.unwrapped.data.qpos.copy())
        if terminated or truncated:
            break
    return np.array(frames), np.array(rewards), np.array(states), env.unwrapped.privileged_state()


def test_same_seed_same_episode(mujoco_task):
    first = rollout(small_env(mujoco_task), seed=7)
    second = rollout(small_env(mujoco_task), seed=7)
    np.testing.assert_array_equal(first[0], second[0])  # pixels, same backend
    np.testing.assert_array_equal(first[1], second[1])
    np.testing.assert_array_equal(first[2], second[2])  # physics state
    assert first[3] == second[3]  # layout and final pose



def test_an_episode_does_not_depend_on_the_episodes_before_it(mujoco_task):
    """Workers reuse one env for many episodes, so seed 7's frames must be the same after another
    layout has been rendered (follow_line's resized band planes once kept the first shape)."""
    used = small_env(mujoco_task)
    rollout(used, seed=3)
    after, fresh = rollout(used, seed=7), rollout(small_env(mujoco_task), seed=7)
    np.testing.assert_array_equal(after[0], fresh[0])
    assert after[3] == fresh[3]


def test_layout_differs_across_seeds(mujoco_task):
    env = small_env(mujoco_task)
    layouts = []
    for seed in range(5):
        env.reset(seed=seed)
        state = env.unwrapped.privileged_state()
        layouts.append(repr({k: v for k, v in state.items()}))
    assert len(set(layouts)) == 5


def test_env_pickles_and_continues_identically(mujoco_task):
    env = small_env(mujoco_task)
    env.reset(seed=3)
    for _ in range(5):
        env.step(0)
    clone = pickle.loads(pickle.dumps(env))
    for action in (1, 0, 0, 2, 0):
        a = env.step(action)
        b = clone.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]


def test_async_vector_env_with_two_workers():
    envs = gymnasium.vector.AsyncVectorEnv(
        [lambda: small_env("reach_flag"), lambda: small_env("reach_flag")], context="spawn"
    )
    observations, infos = envs.reset(seed=[11, 12])
    assert observations.shape == (2, 30, 40, 1)
    assert not np.array_equal(observations[0], observations[1])
    for _ in range(5):
        observations, rewards, terminated, truncated, infos = envs.step(infos["teacher_action"])
    assert observations.shape == (2, 30, 40, 1)
    envs.close()


def test_time_limit_truncates():
    env = make_env("eat_all_disks", time_limit_scale=0.01, **{"width": 40, "height": 30})
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        *_, terminated, truncated, _ = env.step(1)
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert steps == round(TASKS["eat_all_disks"].max_episode_steps * 0.01)


def test_render_shows_egocentric_and_top_down_views():
    env = make_env("follow_line", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[1] > frame.shape[0]  # two views side by side
    top = frame[:, -frame.shape[0] :]
    yellow = (top[..., 0] > 180) & (top[..., 1] > 150) & (top[..., 2] < 90)
    assert yellow.mean() > 0.02, "the top-down view should show the striped band"


# -- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize("action", [3, -1, 1.5, "go", None, True])
def test_invalid_action_raises_clear_error(action):
    env = small_env("reach_flag")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="invalid action.*GO_FORWARD"):
        env.unwrapped.step(action)


def test_numpy_integer_actions_are_accepted():
    env = small_env("reach_flag")
    env.reset(seed=0)
    env.step(np.int64(0))
    env.step(np.array(1))


def test_unknown_task_lists_valid_ones():
    with pytest.raises(ValueError, match="valid tasks: reach_flag, follow_line"):
        task_spec("reach_the_moon")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"observation": "depth"}, "observation must be one of"),
        ({"width": 8}, "width must be an integer"),
        ({"height": 90.5}, "height must be an integer"),
        ({"render_mode": "ansi"}, "render_mode must be"),
        ({"step_length": -0.1}, "step_length must be a positive number"),
        ({"turn_angle": 0}, "turn_angle must be a positive number"),
        ({"control_period": 0.013}, "whole multiple of the physics timestep"),
        ({"time_limit_scale": 0}, "time_limit_scale must be > 0"),
        ({"time_limit_scale": float("nan")}, "time_limit_scale must be > 0 and finite"),
        ({"action_repeat": 0}, "action_repeat must be an integer >= 1"),
        ({"action_repeat": 2.5}, "action_repeat must be an integer >= 1"),
        ({"action_repeat": True}, "action_repeat must be an integer >= 1"),
        ({"privileged": "yes"}, "privileged must be True or False"),
    ],
)
def test_bad_options_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_env("reach_flag", **kwargs)


def test_unknown_teacher_and_reset_options_raise():
    with pytest.raises(ValueError, match="unknown teacher 'oracle'"):
        make_env("reach_correct_object", teacher="oracle")
    with pytest.raises(TypeError):
        make_env("reach_flag", teacher="mash")
    env = small_env("reach_flag")
    with pytest.raises(ValueError, match="takes no options"):
        env.reset(seed=0, options={"flag": (0, 0)})
