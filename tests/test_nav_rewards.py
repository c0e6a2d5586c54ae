"""Rewards and terminations, tested by teleporting the robot (dm_control style): onto the flag,
the trophy, the wrong object, a disk, off the band and against a wall."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from navsuite.tasks.eat_all_disks import EAT_REWARD, RESPAWN_GAP
from navsuite.envs.registration import make_env, task_spec
from tests.conftest import small_env


def teleport(env, x: float, y: float, yaw: float = 0.0) -> None:
    """Put the robot at rest at (x, y) — for tests only; episodes never do this."""
    unwrapped = env.unwrapped
    unwrapped.robot.set_pose(unwrapped.data, x, y, yaw)
    mujoco.mj_forward(unwrapped.model, unwrapped.data)


def stay(env):
    """One TURN_LEFT: the robot turns in place, so its position barely changes."""
    return env.step(1)


def test_reaching_the_flag_succeeds():
    env = small_env("reach_flag")
    env.reset(seed=4)
    flag = env.unwrapped.task.flag
    _, reward, terminated, truncated, info = stay(env)
    assert reward == 0 and not terminated
    teleport(env, *flag)
    _, reward, terminated, truncated, info = stay(env)
    assert (reward, terminated, truncated, info["is_success"]) == (10.0, True, False, True)
    assert info["reward_terms"] == {"goal": 10.0, "wall": 0.0}


def test_wall_contact_costs_one_per_new_contact():
    env = small_env("reach_flag")
    env.reset(seed=4)
    width, _ = env.unwrapped.task.room
    teleport(env, width / 2 - 1.0, 0.0, yaw=0.0)  # facing the east wall, 1 m away
    rewards = [env.step(0)[1] for _ in range(25)]
    assert rewards.count(-1.0) == 1 and set(rewards) <= {0.0, -1.0}
    x = env.unwrapped.privileged_state()["robot"]["x"]
    assert x < width / 2 - 0.2, "the wall must stop the robot"
    # Pressing on costs nothing more; turning away, leaving and coming back is a new contact.
    assert all(env.step(0)[1] == 0.0 for _ in range(5))
    for action, count in ((1, 18), (0, 8), (1, 18)):
        for _ in range(count):
            env.step(action)
    rewards = [env.step(0)[1] for _ in range(30)]
    assert rewards.count(-1.0) == 1


def test_follow_line_flag_and_leaving_the_band():
    env = small_env("follow_line")
    env.reset(seed=2)
    task = env.unwrapped.task
    teleport(env, *task.path[-1])
    _, reward, terminated, _, info = stay(env)
    assert (reward, terminated, info["is_success"]) == (10.0, True, True)

    env.reset(seed=2)
    start, corner = task.path[0], task.path[1]
    along = (corner - start) / np.linalg.norm(corner - start)
    side = np.array([-along[1], along[0]])
    teleport(env, *(start + 3.0 * along + 2.5 * side))  # inside the band, near its edge
    _, reward, terminated, _, _ = stay(env)
    assert (reward, terminated) == (0.0, False)
    teleport(env, *(start + 3.0 * along + 3.3 * side))  # just outside it
    _, reward, terminated, _, info = stay(env)
    assert (reward, terminated, info["is_success"]) == (-10.0, True, False)


def test_follow_line_band_geometry_follows_the_layout():
    """The centre line lies on the band, and each leg's box covers its rectangle with its x axis
    along the leg, toward the flag (which lays the chevrons along the leg)."""
    env = small_env("follow_line")
    model, data = env.unwrapped.model, env.unwrapped.data
    for seed in range(5):
        env.reset(seed=seed)
        task = env.unwrapped.task
        for a, b in zip(task.path[:-1], task.path[1:]):  # every centre-line point is on the band
            for t in np.linspace(0, 1, 20):
                assert task.on_band(a + t * (b - a))
        for i, (x0, x1, y0, y1) in enumerate(task.rects):
            geom = model.geom(f"band_{i}").id
            np.testing.assert_allclose(data.geom_xpos[geom, :2], ((x0 + x1) / 2, (y0 + y1) / 2))
            axes = data.geom_xmat[geom].reshape(3, 3)
            leg = (task.path[i + 1] - task.path[i]) / np.linalg.norm(task.path[i + 1] - task.path[i])
            np.testing.assert_allclose(axes[:2, 0], leg, atol=1e-9)  # the box's x axis, in world
            half = np.abs(axes[:2, :2]) @ model.geom_size[geom, :2]  # its world half extents
            np.testing.assert_allclose(half, ((x1 - x0) / 2, (y1 - y0) / 2))


def test_follow_line_chevrons_start_where_the_leg_starts():
    """Every layout starts the robot 0.4 m into its first leg, facing along it, and the chevrons
    are laid from the leg's start: the floor in front of the robot looks the same in every
    layout, whichever way its first leg runs. (Stripes anchored at a fixed corner of each leg's
    box were the same only on the layouts whose first leg runs along x; those whose first leg
    runs along y saw one and the same stripes at their first corner instead.)"""
    env = small_env("follow_line")
    floors, sides = [], set()
    for seed in range(8):
        frame, _ = env.reset(seed=seed)
        path = env.unwrapped.task.path
        sides.add(bool(path[1][0] != path[0][0]))
        floors.append(frame[-frame.shape[0] // 4:].astype(int))
    assert sides == {True, False}
    assert floors[0].std() > 20  # both colours in view: a shift of the chevrons would show
    for floor in floors[1:]:
        assert np.abs(floor - floors[0]).max() <= 2


def test_follow_line_band_stands_off_the_floor_in_luminance():
    """Under MASH's level camera the headlight grazes the floor, and the band's colours stand off
    it less than their tones suggest: in the frame the student sees, compared pixel by pixel with
    the same frame drawn without the band, yellow is 19 levels above the floor and black 48 below
    (medians; ``pytest -s`` prints them). Both must stay visible, so a scene change that washed the
    band out fails here (docs/tasks.md: the overhead light tried on 2026-12-20)."""
    env = make_env("follow_line_mash")
    unwrapped = env.unwrapped
    with_band, _ = env.reset(seed=3)
    for i in range(3):
        unwrapped.data.mocap_pos[unwrapped.model.body(f"band_{i}").mocapid[0], 2] = -5.0
    mujoco.mj_forward(unwrapped.model, unwrapped.data)
    floor = unwrapped._observation()
    difference = with_band.astype(int) - floor.astype(int)
    assert np.count_nonzero(difference) > 500
    yellow, black = np.median(difference[difference > 3]), np.median(difference[difference < -3])
    print(f"band against the floor, luminance levels: yellow {yellow:+.0f}, black {black:+.0f}")
    assert yellow >= 15 and black <= -40


def test_correct_and_wrong_object():
    env = small_env("reach_correct_object")
    env.reset(seed=9)
    task = env.unwrapped.task
    teleport(env, *task.trophy)
    _, reward, terminated, _, info = stay(env)
    assert (reward, terminated, info["is_success"]) == (10.0, True, True)
    env.reset(seed=9)
    teleport(env, *task.distractor)
    _, reward, terminated, _, info = stay(env)
    assert (reward, terminated, info["is_success"]) == (-5.0, True, False)


def test_the_teacher_answers_on_the_distractor_centre():
    """There the way round the distractor has no bearing; the teacher must still pick an action
    (every step's info carries it, the episode's last included)."""
    env = small_env("reach_correct_object")
    env.reset(seed=9)
    teleport(env, *env.unwrapped.task.distractor)
    assert 0 <= env.unwrapped.teacher_action() < env.action_space.n


def test_only_the_drawn_distractor_is_visible():
    env = small_env("reach_correct_object")
    kinds = set()
    for seed in range(30):
        env.reset(seed=seed)
        task, model = env.unwrapped.task, env.unwrapped.model
        kinds.add(task.distractor_kind)
        for name in ("ball", "bottle", "lamp", "weight"):
            alpha = model.geom_rgba[model.geom_bodyid == model.body(name).id, 3]
            assert np.all(alpha == (1.0 if name == task.distractor_kind else 0.0))
    assert kinds == {"ball", "bottle", "lamp", "weight"}


def test_eating_a_disk_respawns_it_far_away():
    env = small_env("eat_all_disks")
    env.reset(seed=5)
    task = env.unwrapped.task
    target = task.disks[0].copy()
    teleport(env, *target)
    _, reward, terminated, truncated, info = stay(env)
    assert (reward, terminated, info["disks_eaten"]) == (EAT_REWARD, False, 1)
    assert len(task.disks) == 3 and not np.allclose(task.disks[0], target)
    robot = np.array([info_xy for info_xy in env.unwrapped.privileged_state()["robot"].values()][:2])
    for other in task.disks[1:]:
        assert np.linalg.norm(task.disks[0] - other) > RESPAWN_GAP
    assert np.linalg.norm(task.disks[0] - robot) > RESPAWN_GAP
    # The moved disk is where the renderer will draw it.
    body = env.unwrapped.model.body("disk_0").id
    np.testing.assert_allclose(env.unwrapped.data.xpos[body, :2], task.disks[0])
    _, reward, *_ = stay(env)
    assert reward == 0.0


def test_mash_eating_reaches_along_each_axis():
    """``eating="mash"`` (the rule of eat_all_disks_mash) eats a disk once the robot is within
    3.33 m of its centre along both world axes, a square; the overlap rule needs 1.75 m."""
    for eating, offsets in (("mash", {(3.2, 0.0): 1, (3.2, 3.2): 1, (3.45, 0.0): 0, (0.0, -3.45): 0}),
                            ("overlap", {(1.6, 0.0): 1, (1.3, 1.3): 0, (3.2, 0.0): 0})):
        env = small_env("eat_all_disks", eating=eating)
        for (dx, dy), eats in offsets.items():
            env.reset(seed=5)
            disk = env.unwrapped.task.disks[0].copy()
            teleport(env, disk[0] + dx, disk[1] + dy)
            _, reward, *_ = stay(env)
            assert reward == EAT_REWARD * eats, (eating, dx, dy)
    with pytest.raises(ValueError, match="eating must be one of"):
        small_env("eat_all_disks", eating="touch")
    assert task_spec("eat_all_disks_mash").kwargs == {"profile": "mash", "eating": "mash"}


def test_under_mash_eating_the_teachers_disk_stays_in_the_frame():
    """With MASH's level camera a disk leaves the bottom of the frame 2.7 m away. Under the
    overlap rule (eaten at 1.75 m) the teacher then steers at a disk the frame does not show, a
    label no frame can teach; under MASH's rule (eat_all_disks_mash) it never does. A frame
    shows a disk when it has dark pixels (the disks are the scene's only black); ``pytest -s``
    prints the counts."""
    from navsuite.tasks.steering import bearing

    blind = {}
    for eating in ("overlap", "mash"):
        env = make_env("eat_all_disks_mash", eating=eating)
        unwrapped, blind[eating], eaten = env.unwrapped, 0, 0
        for seed in (3000, 3001):
            observation, _ = env.reset(seed=seed)
            for _ in range(1000):
                task, pose = unwrapped.task, unwrapped.robot.pose(unwrapped.data)
                steering = any(task.view.sees(bearing(pose, disk)) for disk in task.disks)
                blind[eating] += steering and np.count_nonzero(observation < 20) < 3
                observation, _, _, _, info = env.step(unwrapped.teacher_action())
            eaten += info["disks_eaten"]
        assert eaten >= 3
    print(f"teacher frames (of 2000) steering at a disk no frame shows: {blind['overlap']} (overlap), "
          f"{blind['mash']} (mash)")
    assert blind["mash"] == 0 and blind["overlap"] > 50


def test_start_poses_are_valid(mujoco_task):
    env = small_env(mujoco_task)
    for seed in range(10):
        _, info = env.reset(seed=seed)
        state = env.unwrapped.privileged_state()
        width, height = state["room"]
        x, y = state["robot"]["x"], state["robot"]["y"]
        assert abs(x) < width / 2 - 0.5 and abs(y) < height / 2 - 0.5
        _, reward, terminated, *_ = env.step(1)
        assert reward == 0.0 and not terminated, "no reward or ending on the first step"
    assert math.isfinite(x)
