"""Gymnasium environments for the four MuJoCo navigation tasks.

One base class, :class:`NavEnv`, owns the model, the robot, the cameras and the step loop; each
task class (``navsuite.tasks``) owns layout, goal and teacher. Subclasses only pick the task.
"""
from __future__ import annotations

import math
import sys
from dataclasses import replace
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from navsuite.envs.options import check_action_repeat, check_privileged
from navsuite.sim.camera import (
    LazyRenderer,
    luminance,
    top_down_camera,
    top_down_option,
)
from navsuite.sim.model import load_model
from navsuite.sim.profiles import get_profile, mount_camera
from navsuite.sim.robot import Action, DiffDriveRobot
from navsuite.tasks.base import Task, TeacherView
from navsuite.tasks.eat_all_disks import EatAllDisksTask
from navsuite.tasks.follow_line import FollowLineTask
from navsuite.tasks.reach_correct_object import ReachCorrectObjectTask
from navsuite.tasks.reach_flag import ReachFlagTask

OBSERVATIONS = ("luminance", "rgb")
VIEW_MARGIN_DEG = 3.0
"""A teacher counts a target as in view only this far inside the image's edge."""
VIDEO_HEIGHT = 360


class NavEnv(gym.Env):
    """A differential-drive robot in a MuJoCo room, seen through its egocentric camera.

    **Actions** — ``Discrete(3)``: 0 GO_FORWARD, 1 TURN_LEFT, 2 TURN_RIGHT (the paper's three
    network outputs); ``backward=True`` adds 3 GO_BACKWARD (MASH's fourth). Each action holds wheel
    velocities for ``control_period`` simulated seconds; the nominal motion is ``step_length``
    metres or ``turn_angle`` degrees, the real one follows from the physics.

    **Profile** — ``profile="default"`` (0.15 m, 10°, camera 1.5 m high pitched 10° down) or
    ``"mash"`` (MASH's agent: 0.033 m, 3°, camera 1.75 m high and level); see
    :mod:`navsuite.sim.profiles`. ``step_length``, ``turn_angle`` and ``control_period`` left at
    ``None`` take the profile's values. The ``*-mash-v0`` ids fix ``profile="mash"`` and carry
    time limits that fit its slower motion.

    **Observation** — ``Box(0, 255, (height, width, 1), uint8)``: BT.601 luminance of the 120x90
    egocentric frame (the paper's input); ``observation="rgb"`` gives ``(height, width, 3)``.

    **Rewards** — the task's goal reward plus -1 for each new wall contact;
    ``info["reward_terms"]`` has both terms.

    **Info** — ``is_success``, ``reward_terms``, ``frames`` (physics actions this step simulated),
    ``teacher_action`` (the teacher's action for the returned state; only with ``privileged=True``),
    ``auxiliary_targets`` (the task's privileged training targets, :attr:`Task.auxiliary_classes`;
    likewise only with ``privileged=True``, and only on tasks that define them) and task extras
    (``disks_eaten``; ``progress``, metres along follow-the-line's centre line, only with
    ``privileged=True``). The privileged state (robot pose and the layout) comes from
    :meth:`privileged_state`.

    **Action repeat** — ``action_repeat=k`` performs the chosen action for ``k`` frames (control
    periods) and renders once, at the end: rewards and reward terms are summed, and the repeat
    stops at the frame that ends the episode. One frame is one physics action of
    ``control_period`` simulated seconds; a step under ``action_repeat=k`` is one *decision* of up
    to ``k`` frames. The time limit registered in frames is counted in steps (decisions),
    ``ceil(frames / k)`` (:func:`navsuite.envs.registration.create_env`; paper §5.4: frame skip 5).

    **Privileged** — ``privileged=False`` leaves ``teacher_action`` out of ``info``, so the teacher
    (a few geometric tests per step) runs only for those who read it: demonstrations, active
    learning and DAgger ask for it, RL and the evaluation of learned policies do not.

    **Arguments** — ``render_mode`` (``None`` or ``"rgb_array"``: egocentric and top-down views
    side by side, 360 px high), ``observation``, ``width``, ``height``, ``backward``, ``profile``,
    ``step_length``, ``turn_angle``, ``control_period``, ``action_repeat``, ``privileged`` and task
    options (``teacher`` for follow_line and reach_correct_object, ``mirror_layout`` for follow_line). Time limits are set at registration (``max_episode_steps``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    task_class: ClassVar[type[Task]]

    def __init__(
        self,
        *,
        render_mode: str | None = None,
        observation: str = "luminance",
        width: int = 120,
        height: int = 90,
        backward: bool = False,
        profile: str = "default",
        step_length: float | None = None,
        turn_angle: float | None = None,
        control_period: float | None = None,
        action_repeat: int = 1,
        privileged: bool = True,
        **task_options: Any,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        for name, value in (("width", width), ("height", height)):
            if not isinstance(value, (int, np.integer)) or not 16 <= value <= 480:
                raise ValueError(f"{name} must be an integer in [16, 480], got {value!r}")
        self.action_repeat = check_action_repeat(action_repeat)
        self.privileged = check_privileged(privileged)
        self.render_mode = render_mode
        self.observation_kind = observation
        agent = get_profile(profile)
        self.profile = profile
        motion = {"step_length": step_length, "turn_angle": turn_angle, "control_period": control_period}
        config = replace(agent.robot, **{name: value for name, value in motion.items() if value is not None})
        self.model = load_model(self.task_class.arena)
        if agent.camera is not None:
            mount_camera(self.model, self.model.camera("ego").id, agent.camera)
        self.data = mujoco.MjData(self.model)
        self.robot = DiffDriveRobot(self.model, config)
        # one rendered frame per step, and a step lasts action_repeat control periods of simulated time
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / (self.robot.config.control_period * self.action_repeat)}
        fovy = math.radians(float(self.model.cam_fovy[self.robot.camera_id]))
        half_fov = math.atan(math.tan(fovy / 2) * width / height)
        # the teachers steer to within half of what one decision turns: a tighter tolerance would
        # overshoot it back and forth under action_repeat (a teacher of 20 % on reach_flag at 5)
        view = TeacherView(half_fov, math.radians(VIEW_MARGIN_DEG), math.radians(config.turn_angle) * self.action_repeat / 2)
        self.task = self.task_class(self.model, self.robot, view, **task_options)
        self.actions = tuple(Action)[: 4 if backward else 3]
        self.action_names = tuple(action.name for action in self.actions)
        self.action_space = spaces.Discrete(len(self.actions))
        channels = 1 if observation == "luminance" else 3
        self.observation_space = spaces.Box(0, 255, (height, width, channels), np.uint8)
        self._ego = LazyRenderer(self.model, height, width)
        video_width = round(VIDEO_HEIGHT * width / height)
        self._video_ego = LazyRenderer(self.model, VIDEO_HEIGHT, video_width)
        self._video_top = LazyRenderer(self.model, VIDEO_HEIGHT, VIDEO_HEIGHT)

    # -- Gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"{type(self).__name__}.reset takes no options, got {sorted(options)}")
        mujoco.mj_resetData(self.model, self.data)
        self.task.reset(self.data, self.np_random)
        mujoco.mj_forward(self.model, self.data)
        return self._observation(), self._info(success=False, terms={"goal": 0.0, "wall": 0.0}, frames=0)

    def step(self, action: Any):
        command = self._decode(action)
        totals = {"goal": 0.0, "wall": 0.0}
        for frames in range(1, self.action_repeat + 1):
            self.robot.command(self.data, command)
            mujoco.mj_step(self.model, self.data, nstep=self.robot.substeps)
            terms, outcome = self.task.evaluate(self.data)
            for name, value in terms.items():
                totals[name] += value
            if outcome.terminated:
                break
        reward = float(sum(totals.values()))
        info = self._info(outcome.success, totals, frames)
        return self._observation(), reward, outcome.terminated, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        ego = self._video_ego.render(self.data, self.robot.camera_id)
        width, height = self.task.room
        camera = top_down_camera((0.0, 0.0), max(width, height) + 1.0)
        top = self._video_top.render(self.data, camera, top_down_option())
        return np.concatenate([ego, top], axis=1)

    def close(self) -> None:
        for renderer in (self._ego, self._video_ego, self._video_top):
            renderer.close()

    # -- privileged access (teachers, tests, datasets) -------------------------------------------
    def teacher_action(self) -> int:
        """The teacher's action for the current state, as an index into this env's actions."""
        return self.actions.index(self.task.teacher_action(self.data))

    def privileged_state(self) -> dict[str, Any]:
        """Robot pose (x, y, yaw) and the episode's layout: what the teachers read."""
        x, y, yaw = self.robot.pose(self.data)
        return {"robot": {"x": x, "y": y, "yaw": yaw}, **self.task.layout()}

    # -- internals -------------------------------------------------------------------------------
    def _decode(self, action: Any) -> Action:
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)) or not (
            0 <= action < len(self.actions)
        ):
            choices = ", ".join(f"{i}={name}" for i, name in enumerate(self.action_names))
            raise ValueError(f"invalid action {action!r}; valid actions: {choices}")
        return self.actions[int(action)]

    def _observation(self) -> np.ndarray:
        rgb = self._ego.render(self.data, self.robot.camera_id)
        return luminance(rgb) if self.observation_kind == "luminance" else rgb

    def _info(self, success: bool, terms: dict[str, float], frames: int) -> dict[str, Any]:
        info = {"is_success": success, "reward_terms": terms, "frames": frames, **self.task.info(self.data)}
        if self.privileged:
            info["teacher_action"] = self.teacher_action()
            info.update(self.task.privileged_info(self.data))
            if self.task.auxiliary_classes:
                info["auxiliary_targets"] = self.task.auxiliary_targets(self.data)
        return info


class ReachFlagEnv(NavEnv):
    task_class = ReachFlagTask


class FollowLineEnv(NavEnv):
    task_class = FollowLineTask


class ReachCorrectObjectEnv(NavEnv):
    task_class = ReachCorrectObjectTask


class EatAllDisksEnv(NavEnv):
    task_class = EatAllDisksTask


# Each env's card: its task module's description, then what all the envs share.
for _env in (ReachFlagEnv, FollowLineEnv, ReachCorrectObjectEnv, EatAllDisksEnv):
    _env.__doc__ = f"{sys.modules[_env.task_class.__module__].__doc__}\n{NavEnv.__doc__}"
