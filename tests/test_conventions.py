"""Conventions users of the ecosystem expect: ``gymnasium.make`` takes the options ``make_env``
takes (frame stacking and time limits included), and ``render_fps`` is the real time of a step."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from navsuite.envs.registration import TASKS, make_env


def _steps_to_truncation(env: gymnasium.Env) -> int:
    env.reset(seed=0)
    for steps in range(1, 10_000):
        *_, terminated, truncated, _ = env.step(1)
        assert not terminated
        if truncated:
            return steps
    raise AssertionError("never truncated")


@pytest.mark.parametrize("task,env_id,kwargs", [("grid5", "navsuite/Grid5-v0", {"random_start": True}),
                                                ("reach_flag", "navsuite/ReachFlag-v0", {"width": 40, "height": 30})])
def test_gymnasium_make_stacks_frames_as_make_env_does(task, env_id, kwargs):
    made, ours = gymnasium.make(env_id, frame_stack=3, **kwargs), make_env(task, frame_stack=3, **kwargs)
    assert made.observation_space == ours.observation_space and made.observation_space.shape[2] == 3
    observations = [env.reset(seed=4)[0] for env in (made, ours)]
    for action in (0, 1, 2, 0):
        observations += [env.step(action)[0] for env in (made, ours)]
    for first, second in zip(observations[::2], observations[1::2]):
        np.testing.assert_array_equal(first, second)


def test_render_fps_follows_the_control_period_and_the_action_repeat():
    assert make_env("reach_flag").metadata["render_fps"] == pytest.approx(10.0)
    assert make_env("reach_flag", control_period=0.2).metadata["render_fps"] == pytest.approx(5.0)
    assert make_env("reach_flag", control_period=0.04, action_repeat=5).metadata["render_fps"] == pytest.approx(5.0)


@pytest.mark.parametrize("kwargs,frames", [({"time_limit_scale": 0.05}, 5), ({"time_limit_scale": 1.5}, 150),
                                           ({"max_episode_frames": 12}, 12)])
def test_gymnasium_make_takes_the_time_limit_options(kwargs, frames):
    assert TASKS["grid5"].max_episode_steps == 100
    made = gymnasium.make("navsuite/Grid5-v0", **kwargs)
    assert _steps_to_truncation(made) == frames == made.spec.max_episode_steps
    scale, limit = kwargs.get("time_limit_scale", 1.0), kwargs.get("max_episode_frames")
    assert _steps_to_truncation(make_env("grid5", time_limit_scale=scale, max_episode_steps=limit)) == frames
    assert _steps_to_truncation(make_env("grid5", time_limit_scale=scale, max_episode_frames=limit)) == frames


def test_gymnasium_make_counts_the_limit_in_decisions_under_action_repeat():
    made = gymnasium.make("navsuite/ReachFlag-v0", action_repeat=7, time_limit_scale=0.1, width=40, height=30)
    assert _steps_to_truncation(made) == made.spec.max_episode_steps == 5  # ceil(30 frames / 7)


def test_an_env_rebuilt_from_its_spec_keeps_its_limit():
    env = make_env("grid5", time_limit_scale=0.3)
    rebuilt = gymnasium.make(env.spec)
    assert _steps_to_truncation(rebuilt) == _steps_to_truncation(env) == 30
    assert rebuilt.spec.kwargs == env.spec.kwargs


@pytest.mark.parametrize("kwargs,message", [({"max_episode_frames": 0}, "max_episode_frames must be an integer >= 1"),
                                            ({"time_limit_scale": -1.0}, "time_limit_scale must be > 0")])
def test_gymnasium_make_refuses_bad_time_limits(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gymnasium.make("navsuite/Grid5-v0", **kwargs)


def test_make_env_refuses_two_spellings_of_one_limit():
    with pytest.raises(ValueError, match="not both"):
        make_env("grid5", max_episode_steps=5, max_episode_frames=6)
