"""Helpers the benchmark scripts share: the machine a number was measured on, a bare
``mujoco.Renderer`` to hold the env against, and steady-state rates read from a run's metrics.csv.

The scripts run as ``python benchmarks/NAME.py``, which puts this directory on ``sys.path``.
"""
from __future__ import annotations

import csv
import os
import platform
import time
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import gymnasium
import mujoco


def machine() -> dict[str, object]:
    """Where the numbers come from: cores, platform, the libraries that decide the speed, the GL
    backend and the load average when the record is made (the cores are often shared)."""
    versions = {}
    for name in ("torch", "mujoco", "stable-baselines3"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            **versions, "MUJOCO_GL": os.environ.get("MUJOCO_GL"), "load_average_1min": round(os.getloadavg()[0], 2)}


def bare_renderer(env: gymnasium.Env, frame_sized_buffer: bool) -> mujoco.Renderer:
    """A plain ``mujoco.Renderer`` at the env's frame size on the env's model: with the model's
    default 640x480 offscreen buffer, or with one of the frame's size (what the env uses)."""
    model = env.unwrapped.model
    height, width = env.observation_space.shape[:2]
    visual = model.vis.global_
    saved = (visual.offwidth, visual.offheight)
    if frame_sized_buffer:
        visual.offwidth, visual.offheight = width, height
    renderer = mujoco.Renderer(model, height, width)
    visual.offwidth, visual.offheight = saved
    return renderer


def timed_render(renderer: mujoco.Renderer, env: gymnasium.Env) -> float:
    """Seconds the bare renderer takes to draw the env's current state from its robot's camera."""
    start = time.perf_counter()
    renderer.update_scene(env.unwrapped.data, env.unwrapped.robot.camera_id)
    renderer.render()
    return time.perf_counter() - start


def metrics_rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def interval_rate(rows: Iterable[dict[str, str]], warmup_steps: int) -> tuple[float, int, float]:
    """(steps/s, steps, seconds) over training rows whose ``sps`` covers the steps since the row
    before (A3C's metrics), leaving out the rows that end within the first ``warmup_steps``: those
    include spawning the workers, each of which imports torch. Test rows (``epoch`` set) are skipped."""
    steps = seconds = 0.0
    previous = 0
    for row in rows:
        if row.get("epoch") or not row.get("sps"):
            continue
        step, sps = int(row["step"]), float(row["sps"])
        if previous >= warmup_steps and sps > 0:
            steps += step - previous
            seconds += (step - previous) / sps
        previous = step
    if not seconds:
        raise ValueError(f"no training rows after {warmup_steps} steps: raise the budget")
    return steps / seconds, int(steps), seconds


def cumulative_rate(rows: Iterable[dict[str, str]], from_step: int) -> tuple[float, int, float]:
    """(steps/s, steps, seconds) between the first row at or after ``from_step`` and the last one,
    for metrics whose ``sps`` is cumulative since step 0 (DQN's, when no test phase restarts its
    clock): a row at step s with rate r was written s / r seconds after the clock started."""
    marks = [(int(row["step"]), int(row["step"]) / float(row["sps"])) for row in rows
             if not row.get("epoch") and row.get("sps") and float(row["sps"]) > 0 and int(row["step"]) >= from_step]
    if len(marks) < 2:
        raise ValueError(f"fewer than two rate rows after step {from_step}: raise the budget")
    (first_step, first_time), (last_step, last_time) = marks[0], marks[-1]
    return (last_step - first_step) / (last_time - first_time), last_step - first_step, last_time - first_time
