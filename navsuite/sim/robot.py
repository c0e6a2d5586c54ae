"""The differential-drive robot: named handles into the compiled model and the mapping from
discrete actions to wheel velocities.

An action commands a constant velocity on each wheel for one control period; the chassis then
moves only through wheel-floor friction, so its real displacement includes acceleration, momentum
carried from the previous action and walls in the way. ``step_length`` and ``turn_angle`` are the
*nominal* (steady-state) motion per action, from which wheel speeds follow by rolling kinematics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import mujoco
import numpy as np


class Action(IntEnum):
    """Discrete actions. The first three are the paper's network outputs; GO_BACKWARD is MASH's
    fourth action and is only available when the env is built with ``backward=True``."""

    GO_FORWARD = 0
    TURN_LEFT = 1
    TURN_RIGHT = 2
    GO_BACKWARD = 3


@dataclass(frozen=True)
class RobotConfig:
    """Motion per action. Defaults keep the slowest teacher episode well inside every time limit."""

    step_length: float = 0.15
    """Nominal forward distance of one GO_FORWARD in metres, reached at cruising speed; from rest
    the robot needs about five actions to reach it (MASH: 0.2 nominal, 0.033 effective)."""
    turn_angle: float = 10.0
    """Nominal rotation of one TURN_LEFT/TURN_RIGHT in degrees (MASH: 3; larger keeps episodes short)."""
    control_period: float = 0.1
    """Simulated seconds per action."""

    def __post_init__(self) -> None:
        for name in ("step_length", "turn_angle", "control_period"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"RobotConfig.{name} must be a positive number, got {value!r}")


class DiffDriveRobot:
    """Handles for the robot named ``robot`` in a compiled model (see ``assets/xml/robot.xml``)."""

    def __init__(self, model: mujoco.MjModel, config: RobotConfig) -> None:
        self.config = config
        self.body_id = model.body("robot").id
        root = model.joint("robot_root")
        self.qpos_adr = int(root.qposadr[0])
        self.qvel_adr = int(root.dofadr[0])
        self.camera_id = model.camera("ego").id
        self.actuator_ids = np.array([model.actuator("drive").id, model.actuator("steer").id])
        self.geom_ids = np.flatnonzero(self._body_tree_mask(model))
        wheel_radius = float(model.geom("wheel_left").size[0])  # the contact sphere
        track = float(abs(model.body("wheel_left").pos[1] - model.body("wheel_right").pos[1]))
        self.radius = float(model.geom("chassis").size[0])
        substeps = config.control_period / model.opt.timestep
        self.substeps = int(round(substeps))
        if self.substeps < 1 or abs(substeps - self.substeps) > 1e-6:
            raise ValueError(
                f"control_period {config.control_period} must be a whole multiple of the physics "
                f"timestep {model.opt.timestep}"
            )
        # Servo targets (drive, steer) in wheel rad/s: the wheels' mean speed and half difference.
        drive = config.step_length / config.control_period / wheel_radius
        steer = math.radians(config.turn_angle) / config.control_period * track / 2 / wheel_radius
        self._targets = {
            Action.GO_FORWARD: (drive, 0.0),
            Action.TURN_LEFT: (0.0, steer),
            Action.TURN_RIGHT: (0.0, -steer),
            Action.GO_BACKWARD: (-drive, 0.0),
        }

    def _body_tree_mask(self, model: mujoco.MjModel) -> np.ndarray:
        bodies = {self.body_id}
        for b in range(model.nbody):
            if model.body_parentid[b] in bodies:
                bodies.add(b)
        return np.isin(model.geom_bodyid, list(bodies))

    def command(self, data: mujoco.MjData, action: Action) -> None:
        """Set the drive and steer servo targets for one control period."""
        data.ctrl[self.actuator_ids] = self._targets[action]

    def set_pose(self, data: mujoco.MjData, x: float, y: float, yaw: float) -> None:
        """Place the robot at rest (used by ``reset`` and by tests, never during an episode)."""
        qpos = data.qpos[self.qpos_adr : self.qpos_adr + 7]
        qpos[:3] = (x, y, 0.0)
        qpos[3:] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        data.qvel[self.qvel_adr : self.qvel_adr + 6] = 0.0

    def pose(self, data: mujoco.MjData) -> tuple[float, float, float]:
        """(x, y, yaw): position of the chassis and the heading of the camera projected on the floor."""
        x, y = data.xpos[self.body_id, :2]
        forward = -data.cam_xmat[self.camera_id].reshape(3, 3)[:, 2]
        return float(x), float(y), math.atan2(forward[1], forward[0])
