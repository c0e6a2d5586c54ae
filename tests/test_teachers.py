"""Teachers: success on a sample of evaluation seeds, with the thresholds the spec sets for 200
seeds (``make teacher`` / ``python -m navsuite teacher`` measure the full figure), and the
property active learning relies on: the action is a function of the current state alone."""
from __future__ import annotations

import math
import pickle

import pytest

from navsuite.rollout import TeacherPolicy, run_episode
from navsuite.seeds import EVAL_SEED_BASE
from navsuite.tasks.reach_correct_object import REACH_RADIUS, REVEAL_DISTANCE
from navsuite.tasks.steering import distance
from tests.conftest import small_env

EPISODES = 25


@pytest.mark.parametrize(
    "task, kwargs, min_success",
    [
        ("reach_flag", {}, 0.96),
        ("follow_line", {}, 0.96),
        ("follow_line", {"teacher": "mash"}, 0.96),
        ("reach_correct_object", {}, 0.96),
        ("reach_correct_object", {"teacher": "mash"}, 0.80),
        ("reach_correct_object", {"teacher": "reveal"}, 0.96),
        # at A3C's control rate the teachers steer to within half a decision's turn (25°): with
        # one frame's tolerance they overshot back and forth (reach_flag 20 %, follow_line 0 %)
        ("reach_flag", {"action_repeat": 5}, 0.96),
        ("follow_line", {"action_repeat": 5}, 0.96),
        ("reach_correct_object", {"action_repeat": 5}, 0.96),
    ],
)
def test_teacher_success_rate(task, kwargs, min_success):
    env = small_env(task, **kwargs)
    results = [run_episode(env, TeacherPolicy(), EVAL_SEED_BASE + i) for i in range(EPISODES)]
    rate = sum(r.success for r in results) / EPISODES
    assert rate >= min_success, f"{task} {kwargs}: teacher success {rate:.0%}"


def test_eat_all_disks_teacher_score():
    env = small_env("eat_all_disks")
    results = [run_episode(env, TeacherPolicy(), EVAL_SEED_BASE + i) for i in range(10)]
    mean = sum(r.disks_eaten for r in results) / len(results)
    assert mean >= 3.5, f"teacher ate {mean:.2f} disks per episode"


def test_avoiding_teacher_beats_mash_teacher_when_the_distractor_blocks():
    """Seeds where the straight line to the trophy passes the distractor: MASH's teacher fails on
    some of them, the default teacher goes around."""
    avoid, mash = small_env("reach_correct_object"), small_env("reach_correct_object", teacher="mash")
    mash_failures = [
        seed
        for seed in range(EVAL_SEED_BASE, EVAL_SEED_BASE + 60)
        if not run_episode(mash, TeacherPolicy(), seed).success
    ]
    assert mash_failures, "expected MASH's teacher to hit the distractor on some seeds"
    assert all(run_episode(avoid, TeacherPolicy(), seed).success for seed in mash_failures)


def test_revealing_teacher_drives_to_the_nearer_pedestal_until_it_can_tell_which_it_is():
    """The ``reveal`` teacher treats both pedestals alike beyond REVEAL_DISTANCE: on some seeds it
    heads for the distractor first, turns away once within that distance, and still never
    reaches it."""
    env = small_env("reach_correct_object", teacher="reveal")
    task = env.unwrapped.task
    turned_away = 0
    for seed in range(EVAL_SEED_BASE, EVAL_SEED_BASE + 20):
        _, info = env.reset(seed=seed)
        closest, terminated, truncated = math.inf, False, False
        while not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(info["teacher_action"])
            closest = min(closest, distance(task.robot.pose(env.unwrapped.data), task.distractor))
        assert info["is_success"], seed
        assert closest > REACH_RADIUS
        turned_away += closest < REVEAL_DISTANCE
    assert turned_away >= 3, f"the teacher approached the distractor on {turned_away} of 20 seeds"


def test_teacher_is_a_function_of_the_current_state(mujoco_task):
    """Restoring a pickled mid-episode state gives the same teacher action as the original, and
    the teacher labels states it never drove into (here: after random actions)."""
    env = small_env(mujoco_task)
    _, info = env.reset(seed=EVAL_SEED_BASE)
    for step in range(30):
        action = (step * 7) % 3  # an arbitrary non-teacher policy
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
        clone = pickle.loads(pickle.dumps(env.unwrapped))
        assert clone.teacher_action() == info["teacher_action"] == env.unwrapped.teacher_action()


def test_follow_line_teacher_pivots_before_each_corner():
    """The follow-the-line teacher turns toward the next leg in one run of turns when the robot
    comes within PIVOT_BEFORE of a corner, rather than in single turns spread along a curve."""
    import numpy as np

    from navsuite.sim.robot import Action
    from navsuite.tasks.follow_line import PIVOT_BEFORE

    env = small_env("follow_line")
    task = env.unwrapped.task
    for seed in range(EVAL_SEED_BASE, EVAL_SEED_BASE + 3):
        _, info = env.reset(seed=seed)
        legs = np.diff(task.path, axis=0)
        pending = list(zip(task._corners, np.sign(legs[:-1, 0] * legs[1:, 1] - legs[:-1, 1] * legs[1:, 0])))
        done, runs = False, []
        while not done:
            arc = task.progress(task.robot.pose(env.unwrapped.data))
            if pending and arc >= pending[0][0] - PIVOT_BEFORE:
                _, side = pending.pop(0)
                runs.append((side, []))
            action = int(info["teacher_action"])
            if runs and len(runs[-1][1]) < 4:
                runs[-1][1].append(action)
            _, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        assert info["is_success"] and len(runs) == 2, f"seed {seed}: teacher did not reach the flag past two corners"
        for side, actions in runs:
            toward = Action.TURN_LEFT if side > 0 else Action.TURN_RIGHT
            assert actions == [toward] * 4, f"seed {seed}: expected four {toward.name} at the pivot, got {actions}"


def test_mash_follow_line_teacher_steers_at_the_waypoint_before_each_corner_then_at_the_flag():
    """MASH's waypoints, 2.4 m before each corner on the centre line, as a function of the
    robot's progress: the next waypoint from WAYPOINT_REACHED before one, the flag after the last."""
    from navsuite.envs.registration import task_spec
    from navsuite.tasks.follow_line import WAYPOINT_BEFORE, WAYPOINT_REACHED

    env = small_env("follow_line", teacher="mash")
    env.reset(seed=EVAL_SEED_BASE)
    task = env.unwrapped.task
    first, second = task._corners
    waypoints = [task.point_at(corner - WAYPOINT_BEFORE) for corner in (first, second)]
    for arc, aim in ((0.0, waypoints[0]), (first - WAYPOINT_BEFORE - 2 * WAYPOINT_REACHED, waypoints[0]),
                     (first - WAYPOINT_BEFORE, waypoints[1]), (first + 1.0, waypoints[1]),
                     (second - WAYPOINT_BEFORE, tuple(task.path[-1])), (second + 5.0, tuple(task.path[-1]))):
        x, y = task.point_at(arc)
        assert tuple(task.teacher_aim((x, y, 0.0))) == pytest.approx(aim), arc
    assert task_spec("follow_line").teachers == ("lookahead", "mash") == task_spec("follow_line_mash").teachers
    assert task_spec("reach_flag").teachers == ()
    with pytest.raises(ValueError, match="unknown teacher 'waypoints' for follow_line"):
        small_env("follow_line", teacher="waypoints")


@pytest.mark.parametrize("teacher", ["lookahead", "mash"])
def test_follow_line_teachers_label_a_mirrored_layout_with_the_mirrored_actions(teacher):
    """``mirror_layout`` reflects a seed's layout across the room's diagonal. Driven by mirrored
    actions, the robot's state stays the mirror image of the original's, every frame is the
    original's flipped left to right (the stripes run across the diagonal, so the reflection maps
    them onto themselves), and both teachers label it with the mirrored action at every step: the
    premise of training on mirrored frames (BCConfig.mirror)."""
    import numpy as np

    swap = {0: 0, 1: 2, 2: 1}
    env, mirror = small_env("follow_line", teacher=teacher), small_env("follow_line", teacher=teacher, mirror_layout=True)
    frame, info = env.reset(seed=EVAL_SEED_BASE)
    mirror_frame, mirrored = mirror.reset(seed=EVAL_SEED_BASE)
    np.testing.assert_allclose(mirror.unwrapped.task.path, env.unwrapped.task.path[:, ::-1])
    rng = np.random.default_rng(0)
    for step in range(120):
        assert mirrored["teacher_action"] == swap[info["teacher_action"]], step
        assert np.abs(mirror_frame[:, ::-1].astype(int) - frame.astype(int)).mean() < 0.5, step
        x, y, yaw = env.unwrapped.robot.pose(env.unwrapped.data)
        mx, my, myaw = mirror.unwrapped.robot.pose(mirror.unwrapped.data)
        assert (mx, my) == pytest.approx((y, x), abs=1e-6)
        assert math.remainder(myaw - (math.pi / 2 - yaw), math.tau) == pytest.approx(0.0, abs=1e-6)
        action = int(info["teacher_action"]) if rng.random() < 0.7 else int(rng.integers(3))
        frame, _, done, _, info = env.step(action)
        mirror_frame, _, mirror_done, _, mirrored = mirror.step(swap[action])
        assert done == mirror_done
        if done:
            break
