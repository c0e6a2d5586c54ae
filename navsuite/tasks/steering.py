"""Geometry shared by the teachers: bearings, the steering rule and the field-of-view test.

Angles are in radians, counter-clockwise positive (a positive bearing means the target is to the
robot's left). MASH's teachers use the same rule with the opposite sign convention.
"""
from __future__ import annotations

import math

import numpy as np

from navsuite.sim.robot import Action

Pose = tuple[float, float, float]
"""(x, y, yaw) of the robot on the floor."""


def wrap_angle(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    wrapped = math.remainder(angle, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


def bearing(pose: Pose, target: np.ndarray | tuple[float, float]) -> float:
    """Signed angle from the robot's heading to ``target`` (x, y)."""
    x, y, yaw = pose
    return wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw)


def distance(pose: Pose, target: np.ndarray | tuple[float, float]) -> float:
    return math.hypot(target[0] - pose[0], target[1] - pose[1])


def steer(angle: float, tolerance: float) -> Action:
    """MASH's steering rule: turn toward ``angle`` until it is within ``tolerance``, then go forward."""
    if angle > tolerance:
        return Action.TURN_LEFT
    if angle < -tolerance:
        return Action.TURN_RIGHT
    return Action.GO_FORWARD


def segment_distance(point: np.ndarray, start: np.ndarray, end: np.ndarray) -> float:
    """Distance from ``point`` to the segment ``start``-``end`` (all 2D)."""
    direction = end - start
    length2 = float(direction @ direction)
    t = 0.0 if length2 == 0 else min(1.0, max(0.0, float((point - start) @ direction) / length2))
    return float(np.linalg.norm(start + t * direction - point))
