"""Reach the correct object (MASH ``reach_correct_object`` in ``SingleRoom``).

Two white pedestals (1.4-1.7 m) carry golden objects of one material: a trophy (correct) and one of
four distractors (ball, bottle, lamp, weight), so they differ only in shape. +10 and success on
reaching the trophy's pedestal, -5 and failure on reaching the other one, -1 per new wall contact.

Teachers (both TURN_LEFT while the trophy is out of view, as MASH's does):

- ``avoid`` (default): heads for the trophy, but when the distractor stands within ``CLEARANCE`` of
  the straight path it steers along the tangent of a circle of radius ``CIRCLE_RADIUS`` around the
  distractor, on the trophy's side, until the straight path is clear again. Purely geometric, so it
  is a function of the current state; a detour starts only when one of the objects is in view.
- ``mash``: straight at the trophy, ignoring the distractor (MASH's teacher; the paper measured
  80.2 % success for it).
- ``reveal``: behaves as a student that cannot yet tell the objects apart would have to: it heads
  for the nearer pedestal in view, whichever object it carries, until it is within
  ``REVEAL_DISTANCE``, where the objects' shapes can be told apart in the frame
  (``experiments/results/correct_object.md``); there it keeps going if it is the trophy and turns
  away (the search turn) if it is the distractor, which is not a candidate again while it is that
  close. On the way to the trophy it takes ``avoid``'s detour. Both objects look alike from afar,
  so ``avoid``'s demonstrations show a choice the frame does not explain (the student learns
  "drive to a pedestal"), while these show one made where the frame does.
"""
from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from navsuite.sim.robot import Action
from navsuite.tasks.base import GoalOutcome, Task
from navsuite.tasks.steering import Pose, bearing, distance, segment_distance, steer, wrap_angle

ROOM_SIDE = (6.0, 20.0)
START_MARGIN = 0.6
MIN_SEPARATION = 1.5
"""Pairwise distance between robot and pedestals at the start (MASH: 0.89 m)."""
REACH_RADIUS = 0.7
"""Centre-to-pedestal distance that counts as reaching it (MASH's trigger: about 0.73 m)."""
PEDESTAL_TOP = 1.7
PEDESTAL_HEIGHT = (1.4, 1.7)
DISTRACTORS = ("ball", "bottle", "lamp", "weight")
CLEARANCE = 1.0
"""The straight path is blocked when it passes closer than this to the distractor."""
CIRCLE_RADIUS = 1.2
"""Radius of the detour around a blocking distractor."""
REVEAL_DISTANCE = 2.5
"""Within this distance of a pedestal's axis the ``reveal`` teacher treats its object as recognised."""
TEACHERS = ("avoid", "mash", "reveal")
BEARING_BINS = 5
"""Auxiliary targets: each object's bearing in one of this many equal slices of the horizontal
field of view, or 0 when it is outside it."""
AUXILIARY_NAMES = ("trophy's bearing", "distractor's bearing", f"which is within {REVEAL_DISTANCE:g} m")
"""What each of :meth:`ReachCorrectObjectTask.auxiliary_targets` says, in order."""


class ReachCorrectObjectTask(Task):
    teachers = TEACHERS
    arena = "reach_correct_object"

    def __init__(self, model: mujoco.MjModel, robot, view, teacher: str = "avoid") -> None:
        super().__init__(model, robot, view)
        if teacher not in TEACHERS:
            raise ValueError(f"unknown teacher {teacher!r} for reach_correct_object; choose from {TEACHERS}")
        self.teacher = teacher
        self._pedestal_mocap = [int(model.body(f"pedestal_{i}").mocapid[0]) for i in range(2)]
        self._object_mocap = {name: int(model.body(name).mocapid[0]) for name in ("trophy", *DISTRACTORS)}
        self._object_geoms = {name: np.flatnonzero(model.geom_bodyid == model.body(name).id) for name in DISTRACTORS}
        self.trophy = np.zeros(2)
        self.distractor = np.zeros(2)
        self.distractor_kind = DISTRACTORS[0]
        self.heights = (PEDESTAL_TOP, PEDESTAL_TOP)

    def sample_layout(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self.set_room(data, *rng.uniform(*ROOM_SIDE, size=2))
        robot_xy, self.trophy, self.distractor = self.sample_separated(
            rng, 3, *self.zone(START_MARGIN), MIN_SEPARATION
        )
        self.distractor_kind = DISTRACTORS[rng.integers(len(DISTRACTORS))]
        self.heights = tuple(float(h) for h in rng.uniform(*PEDESTAL_HEIGHT, size=2))
        for name, geoms in self._object_geoms.items():
            # Alpha 0 takes a geom out of the rendered scene: unused distractors cost no frame time.
            self.model.geom_rgba[geoms, 3] = 1.0 if name == self.distractor_kind else 0.0
        for index, (xy, name) in enumerate(((self.trophy, "trophy"), (self.distractor, self.distractor_kind))):
            height = self.heights[index]
            data.mocap_pos[self._pedestal_mocap[index]] = (*xy, height - PEDESTAL_TOP)
            data.mocap_pos[self._object_mocap[name]] = (*xy, height)
            data.mocap_quat[self._object_mocap[name]] = self.yaw_quat(rng.uniform(-math.pi, math.pi))
        self.place_robot(data, robot_xy, rng.uniform(-math.pi, math.pi))

    def goal(self, data: mujoco.MjData, pose: Pose) -> GoalOutcome:
        if distance(pose, self.trophy) < REACH_RADIUS:
            return GoalOutcome(10.0, terminated=True, success=True)
        if distance(pose, self.distractor) < REACH_RADIUS:
            return GoalOutcome(-5.0, terminated=True, success=False)
        return GoalOutcome()

    def teacher_action(self, data: mujoco.MjData) -> Action:
        pose = self.robot.pose(data)
        if self.teacher == "reveal":
            return self._reveal_action(pose)
        to_trophy = bearing(pose, self.trophy)
        detour = self._detour_bearing(pose) if self.teacher == "avoid" else None
        if detour is not None and self._distractor_noticed(pose, to_trophy):
            return steer(detour, self.view.tolerance)
        if not self.view.sees(to_trophy):
            return Action.TURN_LEFT
        return steer(to_trophy, self.view.tolerance)

    def _reveal_action(self, pose: Pose) -> Action:
        to_trophy, to_distractor = bearing(pose, self.trophy), bearing(pose, self.distractor)
        recognised = distance(pose, self.distractor) < REVEAL_DISTANCE
        detour = self._detour_bearing(pose) if recognised else None  # from afar it could be the trophy
        if detour is not None:
            return steer(detour, self.view.tolerance)
        candidates = []
        if self.view.sees(to_trophy):
            candidates.append((distance(pose, self.trophy), to_trophy))
        if self.view.sees(to_distractor) and not recognised:
            candidates.append((distance(pose, self.distractor), to_distractor))
        if not candidates:
            return Action.TURN_LEFT
        return steer(min(candidates)[1], self.view.tolerance)

    def _distractor_noticed(self, pose: Pose, to_trophy: float) -> bool:
        """A detour starts only from what the camera shows (either object in view) and continues
        while the robot is beside the distractor, where it has just been seen."""
        return (
            self.view.sees(to_trophy)
            or self.view.sees(bearing(pose, self.distractor))
            or distance(pose, self.distractor) < 2 * CIRCLE_RADIUS
        )

    def _detour_bearing(self, pose: Pose) -> float | None:
        """Bearing of the tangent around the distractor when it blocks the way, else ``None``."""
        here = np.array(pose[:2])
        if segment_distance(self.distractor, here, self.trophy) >= CLEARANCE:
            return None
        if distance(pose, self.distractor) > distance(pose, self.trophy):
            return None
        to_distractor = self.distractor - here
        gap = float(np.linalg.norm(to_distractor))
        if gap < 1e-9:  # on the distractor's centre it has no bearing: any way to the trophy leads out
            return None
        to_trophy = self.trophy - here
        side = 1.0 if to_distractor[0] * to_trophy[1] - to_distractor[1] * to_trophy[0] >= 0 else -1.0
        # Tangent angle off the line to the distractor; inside the circle, head outward along it.
        offset = math.asin(min(1.0, CIRCLE_RADIUS / gap)) + max(0.0, CIRCLE_RADIUS - gap) / CIRCLE_RADIUS
        return wrap_angle(bearing(pose, self.distractor) + side * offset)

    auxiliary_classes = (BEARING_BINS + 1, BEARING_BINS + 1, 3)
    auxiliary_mirrors = ((0, *range(BEARING_BINS, 0, -1)),) * 2 + ((0, 1, 2),)

    def auxiliary_targets(self, data: mujoco.MjData) -> tuple[int, ...]:
        """Where the trophy and where the distractor stand in the frame (:data:`BEARING_BINS`),
        and which of them is in view within ``REVEAL_DISTANCE``, where its shape can be told
        (0 neither, 1 the trophy, 2 the distractor; the nearer if both). Both pedestals look
        alike; only a net that tells the objects on top apart can predict which is which, so these
        targets train exactly the recognition the student lacks (#20)."""
        pose = self.robot.pose(data)
        objects = (self.trophy, self.distractor)
        bins = [self._bearing_bin(bearing(pose, xy)) for xy in objects]
        gaps = [distance(pose, xy) for xy in objects]
        close = [(gap, kind) for kind, (gap, seen) in enumerate(zip(gaps, bins), 1) if seen and gap < REVEAL_DISTANCE]
        return (*bins, min(close)[1] if close else 0)

    def _bearing_bin(self, angle: float) -> int:
        half = self.view.half_fov
        if abs(angle) >= half:
            return 0
        return 1 + min(BEARING_BINS - 1, int((angle + half) / (2 * half) * BEARING_BINS))

    def layout(self) -> dict[str, Any]:
        return {
            **super().layout(),
            "trophy": self.trophy.tolist(),
            "distractor": self.distractor.tolist(),
            "distractor_kind": self.distractor_kind,
            "pedestal_heights": list(self.heights),
        }
