"""Eat all disks (MASH ``eat_black_disks`` in ``HugeRoom``).

A 30-40 m room with always three black disks (1.5 m radius) on the floor. Driving onto a disk
(centre within ``EAT_RADIUS``) eats it: +10, and the same disk respawns more than ``RESPAWN_GAP``
from the other disks and the robot. ``eating="mash"`` takes MASH's rule instead, which eats from
3.33 m along each axis: under MASH's level camera a disk leaves the bottom of the frame 2.7 m
away, so with the overlap rule the last metre of every approach is blind, and the registered
``eat_all_disks_mash`` takes MASH's rule with MASH's camera. No terminal state: episodes end at
the time limit and the score is the number of disks eaten. -1 per new wall contact.

Teacher: steer at the nearest disk whose centre is in the field of view; with none in view,
TURN_LEFT (search). MASH's teacher keeps its target until something is eaten; choosing the nearest
visible disk afresh at every step needs no memory and gives the same paths except when a nearer disk
comes into view, where going for it is no worse.
"""
from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from navsuite.sim.robot import Action
from navsuite.tasks.base import GoalOutcome, Task
from navsuite.tasks.steering import Pose, bearing, steer

ROOM_SIDE = (30.0, 40.0)
START_MARGIN = 1.8
"""Disks and robot keep this far from the walls (MASH: 9 cells)."""
DISK_COUNT = 3
DISK_RADIUS = 1.5
EAT_RADIUS = DISK_RADIUS + 0.25
"""``eating="overlap"``: robot centre to disk centre when the robot's body overlaps the disk."""
MASH_EAT_HALF_SIDE = 3.33
"""``eating="mash"``: MASH eats a disk when the robot's bounding box overlaps the box of the disk's
trigger, a cylinder of 3.0 m radius: both centres closer than this along each world axis
(``shared/reference/mash-tasks.md`` §1.3)."""
EATING = {"overlap": (2, EAT_RADIUS), "mash": (np.inf, MASH_EAT_HALF_SIDE)}
"""Values of the ``eating`` option, the default first: the norm of the robot-to-disk offset and
the distance under which it eats (Euclidean, or MASH's square: the largest of the two axes)."""
RESPAWN_GAP = 5.0
"""Distance of a (re)spawned disk from the other disks and the robot (MASH's respawn rule; used at
the start too, where MASH's 2.24 m lets disks overlap)."""
RESPAWN_BATCH = 1000
EAT_REWARD = 10.0


class EatAllDisksTask(Task):
    arena = "eat_all_disks"

    def __init__(self, model: mujoco.MjModel, robot, view, eating: str = "overlap") -> None:
        super().__init__(model, robot, view)
        if eating not in EATING:
            raise ValueError(f"eating must be one of {tuple(EATING)}, got {eating!r}")
        self.eating = eating
        self._eat_norm, self._eat_reach = EATING[eating]
        self._disk_mocap = [int(model.body(f"disk_{i}").mocapid[0]) for i in range(DISK_COUNT)]
        self.disks = np.zeros((DISK_COUNT, 2))
        self.eaten = 0

    def sample_layout(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self.set_room(data, *rng.uniform(*ROOM_SIDE, size=2))
        points = self.sample_separated(rng, DISK_COUNT + 1, *self.zone(START_MARGIN), RESPAWN_GAP)
        self.disks = points[1:].copy()
        self.eaten = 0
        for index in range(DISK_COUNT):
            self._move_disk(data, index)
        self.place_robot(data, points[0], rng.uniform(-math.pi, math.pi))

    def _move_disk(self, data: mujoco.MjData, index: int) -> None:
        data.mocap_pos[self._disk_mocap[index]] = (*self.disks[index], 0.0)

    def _respawn(self, data: mujoco.MjData, index: int, robot_xy: np.ndarray) -> None:
        """MASH's rule: uniform in the zone, far from the other disks and the robot; the required gap
        shrinks by 1 m after each batch of failed draws."""
        others = np.vstack([np.delete(self.disks, index, axis=0), robot_xy])
        gap = RESPAWN_GAP
        while True:
            candidates = self.rng.uniform(*self.zone(START_MARGIN), size=(RESPAWN_BATCH, 2))
            far = np.all(np.linalg.norm(candidates[:, None] - others[None], axis=-1) > gap, axis=1)
            if far.any():
                self.disks[index] = candidates[np.argmax(far)]
                self._move_disk(data, index)
                mujoco.mj_kinematics(self.model, data)  # so the next frame shows the disk moved
                return
            gap -= 1.0

    def goal(self, data: mujoco.MjData, pose: Pose) -> GoalOutcome:
        robot_xy = np.array(pose[:2])
        offsets = self.disks - robot_xy
        eaten = np.flatnonzero(np.linalg.norm(offsets, ord=self._eat_norm, axis=1) < self._eat_reach)
        for index in eaten:
            self._respawn(data, int(index), robot_xy)
        self.eaten += len(eaten)
        return GoalOutcome(EAT_REWARD * len(eaten))

    def teacher_action(self, data: mujoco.MjData) -> Action:
        pose = self.robot.pose(data)
        visible = [
            (float(np.hypot(*(disk - pose[:2]))), angle)
            for disk in self.disks
            if self.view.sees(angle := bearing(pose, disk))
        ]
        if not visible:
            return Action.TURN_LEFT
        return steer(min(visible)[1], self.view.tolerance)

    def layout(self) -> dict[str, Any]:
        return {**super().layout(), "disks": self.disks.tolist()}

    def info(self, data: mujoco.MjData) -> dict[str, Any]:
        return {"disks_eaten": self.eaten}
