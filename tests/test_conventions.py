"""Conventions users of the ecosystem expect: ``gymnasium.make`` takes the options ``make_env``
takes, and ``render_fps`` is the real time of a step."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from navsuite.envs.registration import make_env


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
