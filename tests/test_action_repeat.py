"""The lean env step: ``action_repeat=k`` is k frames of physics with one render, and
``privileged=False`` leaves the teacher out; neither changes what happens in the simulator."""
from __future__ import annotations

import numpy as np
import pytest

from navsuite.envs.registration import make_env
from navsuite.sim.camera import LazyRenderer
from tests.conftest import small_env

SEED = 2_000_123


def test_a_repeated_action_is_k_single_frames(mujoco_task):
    """Same pose, same summed reward, same final frame as k steps of the unrepeated env."""
    single, repeated = small_env(mujoco_task), small_env(mujoco_task, action_repeat=5)
    single.reset(seed=SEED)
    repeated.reset(seed=SEED)
    for action in (0, 1, 0, 2):
        total = 0.0
        for _ in range(5):
            frame, reward, terminated, _, _ = single.step(action)
            total += reward
            assert not terminated
        repeated_frame, repeated_reward, _, _, info = repeated.step(action)
        assert info["frames"] == 5
        assert repeated_reward == pytest.approx(total)
        np.testing.assert_array_equal(repeated_frame, frame)
        assert repeated.unwrapped.privileged_state() == single.unwrapped.privileged_state()


def test_a_repeated_step_renders_once(monkeypatch):
    calls = []
    original = LazyRenderer.render

    def counting(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(LazyRenderer, "render", counting)
    env = small_env("reach_flag", action_repeat=5)
    env.reset(seed=SEED)
    calls.clear()
    for _ in range(3):
        env.step(0)
    assert len(calls) == 3


def test_the_repeat_stops_at_the_frame_that_ends_the_episode():
    """The teacher drives the repeated env; replaying its actions frame by frame in the plain env
    ends the episode at exactly the frame count the repeated env reported, and some episodes end
    inside a repeat (their last decision has fewer than k frames)."""
    k, short_last_decisions = 2, 0
    for seed in range(SEED, SEED + 6):
        repeated, single = small_env("reach_flag", action_repeat=k), small_env("reach_flag")
        _, info = repeated.reset(seed=seed)
        actions, frames, terminated, truncated = [], 0, False, False
        while not (terminated or truncated):
            actions.append(info["teacher_action"])
            _, _, terminated, truncated, info = repeated.step(actions[-1])
            frames += info["frames"]
        if truncated:  # a time-out ends at the limit, not inside a repeat: it says nothing here
            continue
        short_last_decisions += info["frames"] < k
        single.reset(seed=seed)
        plain = [a for a in actions for _ in range(k)][:frames]
        for index, action in enumerate(plain):
            _, _, ended, _, _ = single.step(action)
            assert ended == (index == frames - 1)
    assert short_last_decisions > 0


def test_time_limit_counts_decisions_under_repeat():
    env = make_env("reach_flag", width=40, height=30, max_episode_steps=12, action_repeat=5)
    env.reset(seed=SEED)
    decisions, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(1)  # turning in place never ends the episode
        decisions += 1
        assert not terminated
    assert decisions == 3  # ceil(12 / 5)


@pytest.mark.parametrize("task", ["reach_flag", "grid5"])
def test_unprivileged_envs_have_no_teacher_and_the_same_episode(task):
    kwargs = {"width": 40, "height": 30} if task != "grid5" else {}
    privileged, lean = make_env(task, **kwargs), make_env(task, privileged=False, **kwargs)
    frame, info = privileged.reset(seed=SEED)
    lean_frame, lean_info = lean.reset(seed=SEED)
    assert "teacher_action" in info and "teacher_action" not in lean_info
    for action in (0, 1, 2, 0):
        frame, reward, *_ , info = privileged.step(action)
        lean_frame, lean_reward, *_, lean_info = lean.step(action)
        np.testing.assert_array_equal(frame, lean_frame)
        assert reward == lean_reward and "teacher_action" not in lean_info


def test_grid_action_repeat_sums_moves():
    env = make_env("grid5", action_repeat=2)
    _, info = env.reset(seed=0, options={"start": 1})
    _, reward, _, _, info = env.step(2)  # FORWARD twice: cell 1 -> 11
    assert (info["cell"], info["frames"], reward) == (11, 2, 0.0)
