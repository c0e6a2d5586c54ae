"""Agent profiles: the robot's motion per action and its camera mount as one named choice, so
that "MASH's agent" is one option (``profile="mash"``) rather than several numbers a user must get
right together.

- ``default``: navsuite's own agent, 0.15 m per GO_FORWARD and 10° per turn, camera 1.5 m high and
  pitched 10° down (the mount in ``assets/xml/robot.xml``). Short steps would make follow-the-line
  episodes four times longer; the pitch shows the floor band from 2.35 m on.
- ``mash``: MASH's agent (``shared/reference/mash-tasks.md`` §1.2): 3° per turn; 0.033 m per
  GO_FORWARD, the *effective* distance of a MASH move (2 m/s, but its engine simulates one 1/60 s
  physics step per 100 ms action); camera 1.75 m high, level, FOVy 45°.

Both drive the same physics robot (wheels on actuated hinge joints, moved by friction): a profile
sets the wheel-speed targets, not the pose. The control period stays MASH's 100 ms per action.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from navsuite.sim.robot import RobotConfig


@dataclass(frozen=True)
class CameraMount:
    """Where the egocentric camera sits on the robot; it stays on the chassis' axis of symmetry
    in plan, at the MJCF's forward offset."""

    height: float
    """Metres above the floor (the robot's frame is on the floor)."""
    pitch: float
    """Degrees below the horizon (0: level)."""
    fovy: float
    """Vertical field of view in degrees."""


@dataclass(frozen=True)
class Profile:
    """An agent: motion per action and camera."""

    robot: RobotConfig
    camera: CameraMount | None
    """``None`` keeps the MJCF's mount untouched, so default-profile frames stay bit-identical to
    those of every existing dataset."""


MASH_STEP_LENGTH = 2.0 / 60
"""MASH: 2 m/s for the single 1/60 s physics step simulated per action."""
PROFILES: dict[str, Profile] = {
    "default": Profile(RobotConfig(), None),
    "mash": Profile(RobotConfig(step_length=MASH_STEP_LENGTH, turn_angle=3.0), CameraMount(1.75, 0.0, 45.0)),
}


def get_profile(name: object) -> Profile:
    """The profile called ``name``; ``ValueError`` naming the valid ones otherwise."""
    if not isinstance(name, str) or name not in PROFILES:
        raise ValueError(f"profile must be one of {tuple(PROFILES)}, got {name!r}")
    return PROFILES[name]


def mount_camera(model: mujoco.MjModel, camera_id: int, mount: CameraMount) -> None:
    """Move camera ``camera_id`` (a child of the robot's body, looking along body +x) to ``mount``.
    Only the model changes, so it must run before any ``MjData`` is stepped or rendered."""
    pitch = math.radians(mount.pitch)
    # Camera axes in the body frame: x right (body -y), y up tilted forward, looking along -z.
    right = np.array([0.0, -1.0, 0.0])
    up = np.array([math.sin(pitch), 0.0, math.cos(pitch)])
    axes = np.column_stack([right, up, np.cross(right, up)])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, axes.flatten())
    model.cam_pos[camera_id, 2] = mount.height
    model.cam_quat[camera_id] = quat
    model.cam_fovy[camera_id] = mount.fovy
