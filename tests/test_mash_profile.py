"""The ``mash`` agent profile: MASH's motion per action (3° per turn, 0.033 m per move at cruising
speed) on the same physics robot, its camera (1.75 m, level, FOVy 45°), the ``*-mash-v0`` ids with
their own time limits (in process and on a server), teachers that still finish, and a default
profile that did not move."""
from __future__ import annotations

import math
import threading

import gymnasium
import numpy as np
import pytest

from navsuite.envs.registration import MASH_LIMITS, MUJOCO_TASKS, PROFILE_TASKS, TASKS, make_env
from navsuite.remote import RemoteError, RemoteServer, ServerConfig, make_remote_env
from navsuite.remote.limits import env_kwargs_problem
from navsuite.rollout import TeacherPolicy, run_episode
from navsuite.seeds import EVAL_SEED_BASE
from navsuite.sim.model import load_model
from navsuite.sim.profiles import MASH_STEP_LENGTH, PROFILES
from navsuite.sim.robot import RobotConfig
from tests.conftest import small_env
from tests.test_robot import cruising_step, pose


def test_a_move_and_a_turn_are_mashs_at_cruising_speed():
    env = small_env("eat_all_disks_mash")
    assert abs(cruising_step(env) - MASH_STEP_LENGTH) < 0.002  # 0.0328 m: rolling resistance, as MASH's friction
    for _ in range(5):
        env.step(1)
    _, yaw0 = pose(env)
    env.step(1)
    _, yaw1 = pose(env)
    assert abs(math.degrees(math.remainder(yaw1 - yaw0, math.tau)) - 3.0) < 0.2


def test_camera_is_mashs_level_at_1_75_m():
    env = make_env("reach_flag_mash")
    env.reset(seed=0)
    unwrapped = env.unwrapped
    camera = unwrapped.robot.camera_id
    assert unwrapped.data.cam_xpos[camera][2] == pytest.approx(1.75, abs=0.005)  # the chassis rests on its wheels
    looking = -unwrapped.data.cam_xmat[camera].reshape(3, 3)[:, 2]
    assert abs(looking[2]) < 1e-6, "the camera is level"
    assert unwrapped.model.cam_fovy[camera] == 45.0
    assert unwrapped.observation_space.shape == (90, 120, 1)
    # the teachers' field of view is MASH's: 2 atan(tan 22.5° · 4/3) = 57.8° horizontally
    assert math.degrees(2 * unwrapped.task.view.half_fov) == pytest.approx(57.82, abs=0.01)
    assert math.degrees(unwrapped.task.view.tolerance) == pytest.approx(1.5)


@pytest.mark.parametrize("slug", PROFILE_TASKS)
def test_mash_ids_make_and_step(slug):
    spec = TASKS[slug]
    env = gymnasium.make(spec.env_id)
    assert spec.env_id.endswith("-mash-v0") and env.spec.max_episode_steps == spec.max_episode_steps
    assert spec.max_episode_steps == MASH_LIMITS[slug.removesuffix("_mash")]
    assert env.unwrapped.profile == "mash" and env.unwrapped.robot.config == PROFILES["mash"].robot
    observation, info = env.reset(seed=0)
    assert observation.shape == env.observation_space.shape
    _, _, terminated, truncated, info = env.step(info["teacher_action"])
    assert info["frames"] == 1 and not (terminated or truncated)
    assert slug not in MUJOCO_TASKS, "MUJOCO_TASKS names the four tasks, which experiments run by default"


def test_profile_is_an_option_of_every_mujoco_env_and_explicit_motion_wins():
    assert small_env("reach_flag", profile="mash").unwrapped.robot.config == PROFILES["mash"].robot
    env = small_env("follow_line_mash", turn_angle=5.0)
    assert env.unwrapped.robot.config == RobotConfig(MASH_STEP_LENGTH, 5.0, 0.1)
    assert math.degrees(env.unwrapped.task.view.tolerance) == pytest.approx(2.5)


@pytest.mark.parametrize("profile", ["fast", "MASH", None, 1])
def test_an_unknown_profile_is_refused(profile):
    with pytest.raises(ValueError, match=r"profile must be one of \('default', 'mash'\)"):
        make_env("reach_flag", profile=profile)


def test_the_server_allows_the_profiles_only():
    assert env_kwargs_problem({"profile": "mash"}) is None
    assert "profile must be one of ['default', 'mash']" in env_kwargs_problem({"profile": "fast"})


def test_a_server_serves_the_mash_tasks_with_their_limit_and_keeps_their_profile():
    server = RemoteServer(ServerConfig(host="127.0.0.1", port=0, idle_timeout=60.0))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    address = "{}:{}".format(*server.address)
    try:
        env = make_remote_env(address, "follow_line_mash", width=40, height=30)
        env.reset(seed=0)
        assert env.unwrapped.welcome["max_episode_steps"] == MASH_LIMITS["follow_line"]
        env.close()
        with pytest.raises(RemoteError, match="follow_line_mash fixes profile"):
            make_remote_env(address, "follow_line_mash", profile="default").reset(seed=0)
        plain = make_remote_env(address, "reach_flag", profile="mash", width=40, height=30)
        seen, _ = plain.reset(seed=0)
        plain.close()
        assert np.array_equal(seen, small_env("reach_flag", profile="mash").reset(seed=0)[0])
        assert not np.array_equal(seen, small_env("reach_flag").reset(seed=0)[0])
    finally:
        server.close()
        thread.join(10)


def test_the_default_profile_is_unchanged():
    default, named = make_env("reach_flag"), make_env("reach_flag", profile="default")
    assert default.unwrapped.robot.config == RobotConfig(0.15, 10.0, 0.1)
    compiled = load_model("reach_flag")
    for env in (default, named):
        model, camera = env.unwrapped.model, env.unwrapped.robot.camera_id
        assert np.array_equal(model.cam_pos[camera], compiled.cam_pos[camera])  # 1.5 m, from robot.xml
        assert np.array_equal(model.cam_quat[camera], compiled.cam_quat[camera])  # pitched 10° down
    assert compiled.cam_pos[compiled.camera("ego").id][2] == 1.5
    assert TASKS["follow_line"].max_episode_steps == 800 and "profile" not in TASKS["follow_line"].kwargs
    first, _ = default.reset(seed=3)
    second, _ = named.reset(seed=3)
    assert np.array_equal(first, second)
    for _ in range(5):
        assert np.array_equal(default.step(0)[0], named.step(0)[0])


def _episodes(task: str, seeds: range, **kwargs):
    env = small_env(task, **kwargs)
    return [run_episode(env, TeacherPolicy(), seed) for seed in seeds]


SEEDS = range(EVAL_SEED_BASE, EVAL_SEED_BASE + 6)


def test_reach_flag_teacher_reaches_the_flag():
    episodes = _episodes("reach_flag_mash", SEEDS)
    assert all(e.success for e in episodes), [(e.seed, e.end, e.steps) for e in episodes]


def test_follow_line_teacher_turns_both_corners_without_a_jump():
    """Whole episodes (about 1300 frames each): both corners at 3° a turn, on wheels."""
    env = small_env("follow_line_mash")
    for seed in (EVAL_SEED_BASE, EVAL_SEED_BASE + 1):
        _, info = env.reset(seed=seed)
        previous, _ = pose(env)
        terminated = truncated = False
        while not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(info["teacher_action"])
            here, _ = pose(env)
            assert np.linalg.norm(here - previous) < 1.5 * MASH_STEP_LENGTH
            previous = here
        assert info["is_success"], seed


def test_reach_correct_object_teachers():
    """The avoiding teacher always reaches the trophy; MASH's straight-line teacher (the paper's
    comparator) ends every episode, on the distractor where it stands in the way (seed 2000000),
    and the avoiding teacher goes round it there."""
    avoid = _episodes("reach_correct_object_mash", SEEDS)
    mash = _episodes("reach_correct_object_mash", SEEDS, teacher="mash")
    assert all(e.success for e in avoid), [(e.seed, e.end, e.steps) for e in avoid]
    assert all(e.end in ("success", "failure") for e in mash)
    assert [e.seed for e in mash if not e.success] == [EVAL_SEED_BASE]


def test_eat_all_disks_teacher_eats():
    (episode,) = _episodes("eat_all_disks_mash", range(EVAL_SEED_BASE, EVAL_SEED_BASE + 1))
    assert episode.steps == MASH_LIMITS["eat_all_disks"] and episode.disks_eaten >= 1
