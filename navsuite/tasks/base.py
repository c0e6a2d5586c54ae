"""What every task shares: the rectangular room, wall-contact penalties, layout sampling helpers
and the interface the Gymnasium env drives.

A task owns layout randomisation (``sample_layout``), its goal reward and termination (``goal``)
and its teacher (``teacher_action``). The teacher is a function of the *current* simulator state
only, so it can label any state a student drives into (what active learning needs).
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np

from navsuite.sim.robot import Action, DiffDriveRobot
from navsuite.tasks.steering import Pose

WALLS = ("wall_east", "wall_west", "wall_north", "wall_south")
WALL_HALF_THICKNESS = 0.1
WALL_CONTACT_PENALTY = -1.0


@dataclass(frozen=True)
class GoalOutcome:
    """The goal's verdict on the state after an action."""

    reward: float = 0.0
    terminated: bool = False
    success: bool = False


@dataclass(frozen=True)
class TeacherView:
    """What the teachers know about the camera: its half horizontal field of view, the margin that
    keeps a target clearly inside the image, and the steering tolerance."""

    half_fov: float
    margin: float
    tolerance: float

    def sees(self, angle: float) -> bool:
        return abs(angle) < self.half_fov - self.margin


class Task(abc.ABC):
    """Base class of the four MuJoCo tasks. Subclasses set ``arena`` (an ``assets/xml`` name)."""

    arena: ClassVar[str]

    def __init__(self, model: mujoco.MjModel, robot: DiffDriveRobot, view: TeacherView) -> None:
        self.model = model
        self.robot = robot
        self.view = view
        self._wall_mocap = [int(model.body(name).mocapid[0]) for name in WALLS]
        self._is_robot_geom = np.zeros(model.ngeom, bool)
        self._is_robot_geom[robot.geom_ids] = True
        self._is_wall_geom = np.zeros(model.ngeom, bool)
        self._is_wall_geom[[model.geom(name).id for name in WALLS]] = True
        self._touching: frozenset[int] = frozenset()
        self.room = (10.0, 10.0)
        self.rng = np.random.default_rng(0)

    # -- episode -------------------------------------------------------------------------------
    def reset(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Sample a new layout with ``rng`` (the env's ``np_random``); the robot starts at rest."""
        self.rng = rng
        self.sample_layout(data, rng)
        self._touching = frozenset()

    def evaluate(self, data: mujoco.MjData) -> tuple[dict[str, float], GoalOutcome]:
        """Reward terms and the goal's outcome for the state after an action."""
        touching = self._walls_touched(data)
        new_contacts = len(touching - self._touching)
        self._touching = touching
        outcome = self.goal(data, self.robot.pose(data))
        terms = {"goal": outcome.reward, "wall": WALL_CONTACT_PENALTY * new_contacts}
        return terms, outcome

    def _walls_touched(self, data: mujoco.MjData) -> frozenset[int]:
        pairs = data.contact.geom[: data.ncon]
        wall_side = self._is_wall_geom[pairs]
        if not wall_side.any():
            return frozenset()
        robot_side = self._is_robot_geom[pairs]
        hits = pairs[(robot_side[:, 0] & wall_side[:, 1]) | (robot_side[:, 1] & wall_side[:, 0])]
        return frozenset(hits[self._is_wall_geom[hits]].tolist())

    # -- layout helpers ------------------------------------------------------------------------
    def set_room(self, data: mujoco.MjData, width: float, height: float) -> None:
        """Move the four walls so the free floor is ``width`` x ``height`` metres, centred at 0."""
        self.room = (float(width), float(height))
        east, west, north, south = self._wall_mocap
        offset_x = width / 2 + WALL_HALF_THICKNESS
        offset_y = height / 2 + WALL_HALF_THICKNESS
        data.mocap_pos[east] = (offset_x, 0.0, 1.5)
        data.mocap_pos[west] = (-offset_x, 0.0, 1.5)
        data.mocap_pos[north] = (0.0, offset_y, 1.5)
        data.mocap_pos[south] = (0.0, -offset_y, 1.5)

    def zone(self, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of the floor at least ``margin`` metres from every wall."""
        half = np.array(self.room) / 2 - margin
        return -half, half

    @staticmethod
    def sample_separated(
        rng: np.random.Generator, count: int, low: np.ndarray, high: np.ndarray, min_distance: float
    ) -> np.ndarray:
        """``count`` points uniform in the box, every pair more than ``min_distance`` apart
        (rejection sampling, as MASH does)."""
        for _ in range(10_000):
            points = rng.uniform(low, high, size=(count, 2))
            gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)
            if np.all(gaps[np.triu_indices(count, 1)] > min_distance):
                return points
        raise RuntimeError(f"could not place {count} points {min_distance} m apart in {low}..{high}")

    def place_robot(self, data: mujoco.MjData, xy: np.ndarray, yaw: float) -> None:
        self.robot.set_pose(data, float(xy[0]), float(xy[1]), float(yaw))

    @staticmethod
    def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
        return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))

    # -- what subclasses define ----------------------------------------------------------------
    @abc.abstractmethod
    def sample_layout(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Room size, object positions and the robot's start pose."""

    @abc.abstractmethod
    def goal(self, data: mujoco.MjData, pose: Pose) -> GoalOutcome:
        """Goal reward and termination for the current state."""

    @abc.abstractmethod
    def teacher_action(self, data: mujoco.MjData) -> Action:
        """The optimal action for the current state (memoryless, deterministic)."""

    def layout(self) -> dict[str, Any]:
        """The privileged description of the episode's layout (JSON-friendly)."""
        return {"room": list(self.room)}

    def info(self, data: mujoco.MjData) -> dict[str, Any]:
        """Task-specific entries for the step ``info`` dict, of the state in ``data``."""
        return {}

    def privileged_info(self, data: mujoco.MjData) -> dict[str, Any]:
        """Task-specific entries that read privileged state, added to ``info`` only in privileged
        envs (as the teacher's action is), so RL and evaluation steps do not compute them."""
        return {}

    teachers: ClassVar[tuple[str, ...]] = ()
    """The names the task's ``teacher`` option takes, its default first; empty when the task has
    one teacher and no such option."""

    auxiliary_classes: ClassVar[tuple[int, ...]] = ()
    """Class counts of the task's privileged auxiliary targets, one per target (none by default).
    A learner may predict them from the frame during training, so that its features learn what the
    frame shows of the privileged state (on reach the correct object: where each object stands)."""

    auxiliary_mirrors: ClassVar[tuple[tuple[int, ...], ...]] = ()
    """For each auxiliary target, the class each of its classes becomes in the left-right mirror
    image of the state (a bearing's slice swaps sides), so that a learner that trains on mirrored
    frames (``BCConfig.mirror``) mirrors their targets too. One tuple per target."""

    def auxiliary_targets(self, data: mujoco.MjData) -> tuple[int, ...]:
        """The auxiliary targets of the current state, target ``i`` in ``[0, auxiliary_classes[i])``."""
        return ()
