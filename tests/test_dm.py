"""``navsuite.dm``: every task as a ``dm_env.Environment`` passes dm_env's own conformance tests
(``dm_env.test_utils.EnvironmentTestMixin``), and its episodes are the Gymnasium env's."""
from __future__ import annotations

import unittest

import numpy as np
import pytest

dm_env = pytest.importorskip("dm_env")
pytest.importorskip("tree")  # dm_env's test utilities need dm-tree
from dm_env import test_utils  # noqa: E402

from navsuite import dm  # noqa: E402
from navsuite.envs.registration import TASKS, make_env  # noqa: E402

SMALL = {"width": 40, "height": 30}
LIMIT = 30
"""A short time limit, so that the mixin's longer episode reaches LAST (a truncation)."""


def _conformance_case(task: str, privileged: bool) -> type:
    kwargs = {} if TASKS[task].is_grid else dict(SMALL)

    class Conformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
        def make_object_under_test(self):
            return dm.load(task, seed=3, max_episode_steps=LIMIT, privileged=privileged, **kwargs)

        def make_action_sequence(self):
            for step in range(LIMIT + 5):
                yield np.int64(step % 3)

    Conformance.__name__ = f"TestConformance_{task}_{'privileged' if privileged else 'plain'}"
    Conformance.__qualname__ = Conformance.__name__
    return Conformance


for _task, _privileged in [*((task, True) for task in TASKS), ("grid5", False), ("reach_flag", False)]:
    _case = _conformance_case(_task, _privileged)
    globals()[_case.__name__] = _case


def test_specs_and_a_teacher_episode_equal_the_gymnasium_env():
    environment = dm.load("reach_flag", seed=5, **SMALL)
    gym_env = make_env("reach_flag", **SMALL)
    spec = environment.observation_spec()
    assert spec["pixels"].shape == (30, 40, 1) and spec["pixels"].dtype == np.uint8
    assert environment.action_spec().num_values == 3
    step = environment.reset()
    obs, info = gym_env.reset(seed=5)
    assert step.first() and np.array_equal(step.observation["pixels"], obs)
    while not step.last():
        action = int(step.observation["teacher_action"])
        assert action == info["teacher_action"]
        step = environment.step(action)
        obs, reward, terminated, truncated, info = gym_env.step(action)
        assert np.array_equal(step.observation["pixels"], obs) and step.reward == reward
    assert terminated and info["is_success"] and step.discount == 0.0
    assert environment.step(0).first(), "after LAST, step starts a new episode"


def test_a_time_limit_is_a_truncation_with_discount_one():
    environment = dm.load("grid5", max_episode_steps=2)
    environment.reset()
    environment.step(0)
    last = environment.step(0)
    assert last.last() and last.discount == 1.0
    assert "teacher_action" not in dm.load("grid5", privileged=False).observation_spec()
