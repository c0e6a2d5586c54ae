"""The robot moves by physics: roughly its nominal step and turn at cruising speed, a smooth path
(no jumps), upright, and stopped by walls."""
from __future__ import annotations

import math

import numpy as np

from navsuite.sim.robot import RobotConfig
from tests.conftest import small_env
from tests.test_nav_rewards import teleport


def pose(env):
    state = env.unwrapped.privileged_state()["robot"]
    return np.array([state["x"], state["y"]]), state["yaw"]


def cruising_step(env) -> float:
    """Distance of one GO_FORWARD after ten, from rest at the room's centre."""
    env.reset(seed=0)
    teleport(env, 0.0, 0.0, 0.0)
    for _ in range(10):
        env.step(0)
    p0, _ = pose(env)
    env.step(0)
    p1, _ = pose(env)
    return float(np.linalg.norm(p1 - p0))


def test_cruising_step_and_turn_match_the_nominal_values():
    env = small_env("eat_all_disks")
    assert abs(cruising_step(env) - RobotConfig.step_length) < 0.01
    for _ in range(5):
        env.step(1)
    _, yaw0 = pose(env)
    env.step(1)
    _, yaw1 = pose(env)
    turned = math.degrees(math.remainder(yaw1 - yaw0, math.tau))
    assert abs(turned - RobotConfig.turn_angle) < 1.0


def test_step_and_turn_are_parameters():
    env = small_env("eat_all_disks", step_length=0.1, turn_angle=5.0)
    assert abs(cruising_step(env) - 0.1) < 0.01


def test_motion_is_continuous_and_upright():
    env = small_env("follow_line")
    _, info = env.reset(seed=1)
    previous, _ = pose(env)
    for _ in range(150):
        _, _, terminated, truncated, info = env.step(info["teacher_action"])
        here, _ = pose(env)
        assert np.linalg.norm(here - previous) < 1.5 * RobotConfig.step_length
        previous = here
        data = env.unwrapped.data
        up = data.xmat[env.unwrapped.robot.body_id].reshape(3, 3)[:, 2]
        assert up[2] > 0.99, "the robot tipped over"
        if terminated or truncated:
            break


def test_walls_stop_the_robot():
    env = small_env("reach_flag")
    env.reset(seed=3)
    width, height = env.unwrapped.task.room
    teleport(env, 0.0, 0.0, math.pi / 2)  # drive north into the wall
    for _ in range(int(height / RobotConfig.step_length) + 40):
        env.step(0)
    here, _ = pose(env)
    assert here[1] < height / 2 - 0.2
    assert here[1] > height / 2 - 1.0, "it should have driven up to the wall"
