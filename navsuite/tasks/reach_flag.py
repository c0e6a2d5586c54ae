"""Reach the flag (MASH ``reach_1_flag`` in ``SingleRoom``).

A rectangular room of 6-20 m a side with one flag; robot pose and flag position are random. +10 and
success when the robot's centre comes within ``REACH_RADIUS`` of the pole; -1 per new wall contact.

Teacher: while the flag is outside the field of view, TURN_LEFT (search, as MASH does); once it is
in view, steer straight at it. A flag in view stays in view while steering, so the rule needs no
memory of having seen it.
"""
from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from navsuite.sim.robot import Action
from navsuite.tasks.base import GoalOutcome, Task
from navsuite.tasks.steering import Pose, bearing, distance, steer

ROOM_SIDE = (6.0, 20.0)
"""Free floor per side in metres (MASH: 30-100 cells of 0.2 m)."""
START_MARGIN = 0.6
"""Robot and flag keep this far from the walls (MASH: 3 cells)."""
MIN_SEPARATION = 1.5
"""Robot-flag distance at the start (MASH: 0.89 m, which a 0.25 m robot nearly touches)."""
REACH_RADIUS = 0.6
"""Centre-to-pole distance that counts as reaching the flag (MASH's trigger: about 0.58 m)."""
GOAL_REWARD = 10.0


class ReachFlagTask(Task):
    arena = "reach_flag"

    def __init__(self, model: mujoco.MjModel, robot, view) -> None:
        super().__init__(model, robot, view)
        self._flag_mocap = int(model.body("flag").mocapid[0])
        self.flag = np.zeros(2)

    def sample_layout(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self.set_room(data, *rng.uniform(*ROOM_SIDE, size=2))
        robot_xy, self.flag = self.sample_separated(rng, 2, *self.zone(START_MARGIN), MIN_SEPARATION)
        data.mocap_pos[self._flag_mocap] = (*self.flag, 0.0)
        data.mocap_quat[self._flag_mocap] = self.yaw_quat(rng.uniform(-math.pi, math.pi))
        self.place_robot(data, robot_xy, rng.uniform(-math.pi, math.pi))

    def goal(self, data: mujoco.MjData, pose: Pose) -> GoalOutcome:
        if distance(pose, self.flag) < REACH_RADIUS:
            return GoalOutcome(GOAL_REWARD, terminated=True, success=True)
        return GoalOutcome()

    def teacher_action(self, data: mujoco.MjData) -> Action:
        angle = bearing(self.robot.pose(data), self.flag)
        if not self.view.sees(angle):
            return Action.TURN_LEFT
        return steer(angle, self.view.tolerance)

    def layout(self) -> dict[str, Any]:
        return {**super().layout(), "flag": self.flag.tolist()}
