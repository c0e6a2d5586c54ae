"""Follow the line (MASH ``follow_the_line`` in ``Line``).

A large room (30-40 m by 22-32 m) with a band of yellow/black chevrons, 5.8 m wide, of three
straight legs: along the room's long axis, across it, and along it again, with a new first-leg
length every episode (MASH's ``createSimpleLine``). The chevrons lie along each leg, centred on it
and pointing toward the flag, in the same place relative to the leg's start in every layout. The robot starts at the band's dead end facing along the
first leg; a flag (red or blue) stands at the far end. +10 and success at the flag; -10 and failure
as soon as the robot's centre leaves the band; -1 per new wall contact.

Teacher: MASH's shape (drive along a leg, pivot before the corner, cut it along a chord), but
without MASH's state machine: the mode follows from the robot's progress along the centre line,
so the teacher can label any state a student reaches (active learning, DAgger).

- On a leg, it steers at the point ``LOOKAHEAD`` metres ahead on that leg's centre line, which
  holds the robot on the centre line and brings it back when off it.
- From ``PIVOT_BEFORE`` metres before a corner to ``CHORD_END`` metres after it, it steers at one
  fixed point ``CHORD_AIM`` metres down the next leg: it turns in place when the window opens,
  then drives straight along the chord.

``teacher="mash"``: MASH's waypoint teacher (``TeacherFollowTheLineLineRoom``), as a function of
the current state: it steers at the point ``WAYPOINT_BEFORE`` metres before the first corner on
the first leg's centre line, then at the same point before the second corner on the second leg
(the straight line between them cuts the first corner inside the band), then at the flag. Where
MASH switches when the robot's cell touches a waypoint, this teacher switches once the robot's
progress along the centre line is within ``WAYPOINT_REACHED`` of it, so a student that passes a
waypoint off to one side is still labelled. Its labels are long runs: straight ahead at a far
point, one turn in place at each waypoint.

Pure pursuit around the corner (the previous teacher) interleaved single turns with forward steps
at a rate set by the exact bearing, which a memoryless student cannot read off the image; its
cloned student never turned (measured while the band was still drawn wrongly, see docs/tasks.md).
Here every turn comes in a run of the same label where the corner is still in view (5.9 m ahead when the pivot starts; the nearest visible floor is
2.35 m = 1.5 m / tan 32.5°).
"""
from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from navsuite.sim.robot import Action
from navsuite.tasks.base import GoalOutcome, Task
from navsuite.tasks.steering import Pose, bearing, distance, steer

LONG_SIDE = (30.0, 40.0)
SHORT_SIDE = (22.0, 32.0)
BAND_HALF_WIDTH = 2.9
END_INSET = 4.0
"""Start and flag sit this far from the two nearest walls (MASH: 20 cells)."""
MIN_LEG = 8.0
"""Shortest first and last leg (MASH: 40 cells)."""
START_SLACK = 0.4
"""Band behind the start position (MASH: 1-2 cells)."""
REACH_RADIUS = 0.6
LOOKAHEAD = 3.0
"""Distance ahead on the centre line that the teacher steers at, at most PIVOT_BEFORE so that the
point stays on the current leg."""
PIVOT_BEFORE = 3.0
"""The teacher leaves the centre line this far before a corner. The corner must be in view then
(the band ends PIVOT_BEFORE + BAND_HALF_WIDTH ahead) and the chord must keep clear of the band's
inner edge (it passes 2 m from it)."""
CHORD_AIM = 3.5
CHORD_END = 2.0
"""The chord aims CHORD_AIM past the corner and hands back to the leg rule CHORD_END past it,
before the fixed aim point is so near that its bearing swings."""
WAYPOINT_BEFORE = 2.4
"""MASH's waypoints sit 12 cells (2.4 m) before each corner on the centre line (``teacher="mash"``)."""
WAYPOINT_REACHED = 0.2
"""The MASH teacher moves on to the next waypoint this far before reaching one (MASH: within one cell)."""
TEACHERS = ("lookahead", "mash")
"""``lookahead``: the centre-line pursuit with a chord at each corner (the default); ``mash``: MASH's waypoints."""
FLAG_COLOURS = {"red": (0.83, 0.39, 0.29, 1.0), "blue": (0.35, 0.42, 0.62, 1.0)}
BAND_HEIGHT = 0.003


class FollowLineTask(Task):
    arena = "follow_line"
    teachers = TEACHERS

    def __init__(self, model: mujoco.MjModel, robot, view, teacher: str = "lookahead",
                 mirror_layout: bool = False) -> None:
        super().__init__(model, robot, view)
        if teacher not in TEACHERS:
            raise ValueError(f"unknown teacher {teacher!r} for follow_line; choose from {TEACHERS}")
        if not isinstance(mirror_layout, bool):
            raise ValueError(f"mirror_layout must be True or False, got {mirror_layout!r}")
        self.teacher = teacher
        self.mirror_layout = mirror_layout
        """Reflect each seed's layout across the room's diagonal (x and y swap): the same draw seen
        in a mirror, whose first corner turns the other way. A diagnostic: the chevrons are
        symmetric about each leg's centre line, so every frame is the original's flipped left to
        right (tested)."""
        self._flag_mocap = int(model.body("flag").mocapid[0])
        self._cloth = model.geom("flag_cloth").id
        self._band_geoms = [model.geom(f"band_{i}").id for i in range(3)]
        self._band_mocap = [int(model.body(f"band_{i}").mocapid[0]) for i in range(3)]
        self.path = np.zeros((4, 2))
        self.rects = np.zeros((3, 4))
        self._rect_list: list[tuple[float, ...]] = []
        self._legs: list[tuple[tuple[float, float], tuple[float, float], float]] = []
        self._corners: list[float] = []
        """Arc lengths of the two corners along the centre line."""
        self.flag_colour = "red"

    def sample_layout(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        along_x = bool(rng.integers(2))
        long_side, short_side = rng.uniform(*LONG_SIDE), rng.uniform(*SHORT_SIDE)
        width, height = (long_side, short_side) if along_x else (short_side, long_side)
        start = np.array([-width / 2 + END_INSET, -height / 2 + END_INSET])
        end = -start
        span = (end - start)[0 if along_x else 1]
        first = rng.uniform(MIN_LEG, span - MIN_LEG)
        corner1 = start + (np.array([first, 0.0]) if along_x else np.array([0.0, first]))
        corner2 = np.array([corner1[0], end[1]]) if along_x else np.array([end[0], corner1[1]])
        self.path = np.array([start, corner1, corner2, end])
        if self.mirror_layout:
            width, height = height, width
            self.path = self.path[:, ::-1].copy()
            start, corner1, end = self.path[0], self.path[1], self.path[3]
        self.set_room(data, width, height)
        self.rects = self._band_rectangles(self.path)
        self._rect_list = [tuple(map(float, rect)) for rect in self.rects]
        points = [tuple(map(float, point)) for point in self.path]
        self._legs = [(a, b, math.dist(a, b)) for a, b in zip(points[:-1], points[1:])]
        self._corners = [self._legs[0][2], self._legs[0][2] + self._legs[1][2]]
        self._lay_band(data)
        self.flag_colour = "red" if rng.random() < 0.5 else "blue"
        self.model.geom_rgba[self._cloth] = FLAG_COLOURS[self.flag_colour]
        data.mocap_pos[self._flag_mocap] = (*end, 0.0)
        flag_yaw = rng.uniform(-math.pi, math.pi)
        data.mocap_quat[self._flag_mocap] = self.yaw_quat(math.pi / 2 - flag_yaw if self.mirror_layout else flag_yaw)
        heading = corner1 - start
        self.place_robot(data, start, math.atan2(heading[1], heading[0]))

    def _lay_band(self, data: mujoco.MjData) -> None:
        """Turn each leg's box so that its x axis runs along the leg, toward the flag: its texture,
        anchored to the box, then lays the chevrons along the leg and centred on it, as MASH's
        decals do, the same way on every leg and in every layout."""
        for index, (geom, mocap, (x0, x1, y0, y1)) in enumerate(zip(self._band_geoms, self._band_mocap, self.rects)):
            (ax, ay), (bx, by) = self.path[index], self.path[index + 1]
            data.mocap_pos[mocap] = ((x0 + x1) / 2, (y0 + y1) / 2, BAND_HEIGHT)
            data.mocap_quat[mocap] = self.yaw_quat(math.atan2(by - ay, bx - ax))
            along_x = abs(bx - ax) > abs(by - ay)
            half_x, half_y = (x1 - x0) / 2, (y1 - y0) / 2
            self.model.geom_size[geom, :2] = (half_x, half_y) if along_x else (half_y, half_x)

    @staticmethod
    def _band_rectangles(path: np.ndarray) -> np.ndarray:
        """Axis-aligned rectangles (x0, x1, y0, y1) that tile the band without overlap: each leg
        covers the corner square at its far end, and the next leg starts past it."""
        rects = []
        for index in range(3):
            a, b = path[index], path[index + 1]
            direction = (b - a) / np.linalg.norm(b - a)
            back = START_SLACK if index == 0 else -BAND_HALF_WIDTH
            p, q = a - back * direction, b + BAND_HALF_WIDTH * direction
            lo, hi = np.minimum(p, q), np.maximum(p, q)
            side = BAND_HALF_WIDTH * (1 - np.abs(direction))
            rects.append((lo[0] - side[0], hi[0] + side[0], lo[1] - side[1], hi[1] + side[1]))
        return np.array(rects)

    def on_band(self, xy) -> bool:
        return any(x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1 for x0, x1, y0, y1 in self._rect_list)

    def goal(self, data: mujoco.MjData, pose: Pose) -> GoalOutcome:
        if distance(pose, self.path[-1]) < REACH_RADIUS:
            return GoalOutcome(10.0, terminated=True, success=True)
        if not self.on_band(pose):
            return GoalOutcome(-10.0, terminated=True, success=False)
        return GoalOutcome()

    def progress(self, xy) -> float:
        """Arc length along the centre line of the point closest to ``xy``. Plain floats: this
        runs at every step, and numpy's call overhead on three segments costs more than the maths."""
        best_gap, best_arc, travelled = math.inf, 0.0, 0.0
        for (ax, ay), (bx, by), length in self._legs:
            t = min(1.0, max(0.0, ((xy[0] - ax) * (bx - ax) + (xy[1] - ay) * (by - ay)) / length**2))
            gap = math.hypot(ax + t * (bx - ax) - xy[0], ay + t * (by - ay) - xy[1])
            if gap < best_gap:
                best_gap, best_arc = gap, travelled + t * length
            travelled += length
        return best_arc

    def point_at(self, arc: float) -> tuple[float, float]:
        """The centre-line point at arc length ``arc`` (clipped to the flag)."""
        for (ax, ay), (bx, by), length in self._legs:
            if arc <= length:
                return (ax + (bx - ax) * arc / length, ay + (by - ay) * arc / length)
            arc -= length
        return self._legs[-1][1]

    def teacher_aim(self, pose: Pose) -> tuple[float, float]:
        """The point the teacher steers at from ``pose`` (see the module docstring)."""
        arc = self.progress(pose)
        if self.teacher == "mash":
            for corner in self._corners:
                if arc < corner - WAYPOINT_BEFORE - WAYPOINT_REACHED:
                    return self.point_at(corner - WAYPOINT_BEFORE)
            return self.point_at(math.inf)
        for corner in self._corners:
            if corner - PIVOT_BEFORE <= arc < corner + CHORD_END:
                return self.point_at(corner + CHORD_AIM)
        return self.point_at(arc + LOOKAHEAD)  # on the current leg: LOOKAHEAD <= PIVOT_BEFORE

    def teacher_action(self, data: mujoco.MjData) -> Action:
        pose = self.robot.pose(data)
        angle = bearing(pose, self.teacher_aim(pose))
        if not self.view.sees(angle):
            return Action.TURN_LEFT if angle > 0 else Action.TURN_RIGHT
        return steer(angle, self.view.tolerance)

    def privileged_info(self, data: mujoco.MjData) -> dict[str, Any]:
        """``progress``: how far along the centre line the robot has come (metres, the arc length
        of the centre-line point closest to it), which says where a policy left the band."""
        return {"progress": self.progress(self.robot.pose(data))}

    def layout(self) -> dict[str, Any]:
        return {
            **super().layout(),
            "path": self.path.tolist(),
            "band_rectangles": self.rects.tolist(),
            "flag": self.path[-1].tolist(),
            "flag_colour": self.flag_colour,
        }
