"""Is the trophy's identity in the 120x90 luminance frame at all? (issue #20, diagnosis)

On reach the correct object every failed student episode ends at the distractor. This probe
asks whether a single frame says which of the two golden objects stands on the pedestal in front
of the robot, as a function of distance: for layouts of the task (reset with probe seeds), the
robot is posed facing one pedestal (the trophy or the distractor, within ±8° of its axis) at a
set distance, at a random free spot around it, and the frame it would see is rendered. A CNN (the
fast net, two outputs) learns "trophy or distractor" from frames of training layouts and is
scored on frames of held-out layouts, per distance. 50 % is chance; where the accuracy is high,
a student could tell the objects apart, and a teacher could reveal identity by approaching that
far before it commits.

Two probes, because a negative answer of the first is ambiguous: ``full`` classifies the whole
frame with one of the students' networks (``--net``: what a student could learn from this many
frames), and
``crop`` classifies a ``CROP``-pixel window of the same frame centred where the object projects
(the pixels themselves: is the identity there at all, whatever a network must do to find it).

    python experiments/correct_object_probe.py                       # default scene
    python experiments/correct_object_probe.py --env-kwargs '{"camera_pitch": 0}' --name level

The robot is posed, not driven: a diagnostic of what the camera sees from a place, not an
episode. Results: ``experiments/results/correct_object_probe.json`` (one row per scene), read by
``experiments/results/correct_object.md``.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)
import mujoco
import torch
from navsuite.envs.registration import make_env
from navsuite.learn.nets import NETS, PolicyNet
from navsuite.results import ResultTable
from navsuite.seeds import TEST_SEED_BASE, TRAIN_SEED_BASE

DISTANCES = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
"""Robot centre to pedestal axis, metres (the task's reach radius is 0.7 m)."""
CROP = 24
"""Side of the window of the ``crop`` probe, pixels (an object at 1.5 m spans about 20)."""
OBJECT_CENTRE_ABOVE_TOP = 0.12
"""Height of an object's middle above its pedestal's top, metres."""
YAW_JITTER = math.radians(8.0)
WALL_MARGIN = 0.4
OTHER_CLEARANCE = 0.9
PROBE_SEED_OFFSET = 500_000
"""Probe layouts use seeds from the train and test bases plus this offset, away from the
demonstrations' first seeds (they are posed frames, never episodes)."""
RESULTS = Path(__file__).resolve().parent / "results" / "correct_object_probe.json"


def posed_frames(env_kwargs: dict, seeds: range, rng: np.random.Generator,
                 crop: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """Frames facing the trophy (label 1) or the distractor (label 0) at each distance, per layout;
    with ``crop``, the window around the object in each frame."""
    env = make_env("reach_correct_object", **env_kwargs)
    base = env.unwrapped
    frames, labels, distances, kinds = [], [], [], []
    try:
        for seed in seeds:
            env.reset(seed=seed)
            task = base.task
            half_width, half_depth = (side / 2 for side in task.room)
            for label, target, other in ((1, task.trophy, task.distractor), (0, task.distractor, task.trophy)):
                for distance in DISTANCES:
                    spot = _free_spot(rng, target, other, distance, half_width, half_depth)
                    if spot is None:
                        continue
                    yaw = math.atan2(target[1] - spot[1], target[0] - spot[0]) + rng.uniform(-YAW_JITTER, YAW_JITTER)
                    base.robot.set_pose(base.data, float(spot[0]), float(spot[1]), float(yaw))
                    mujoco.mj_forward(base.model, base.data)
                    frame = base._observation()  # the frame the policy would receive here
                    if crop:
                        height = task.heights[1 - label] + OBJECT_CENTRE_ABOVE_TOP
                        frame = _window(frame, _project(base, (*target, height)))
                    frames.append(frame)
                    labels.append(label)
                    distances.append(distance)
                    kinds.append(task.distractor_kind)
    finally:
        env.close()
    return np.stack(frames), np.array(labels), np.array(distances), kinds


def _project(env, point) -> tuple[float, float]:
    """Pixel (column, row) of a world point in the ego camera's image (MuJoCo cameras look along -z)."""
    camera = env.robot.camera_id
    rotation = env.data.cam_xmat[camera].reshape(3, 3)
    x, y, z = rotation.T @ (np.asarray(point) - env.data.cam_xpos[camera])
    height, width = env.observation_space.shape[:2]
    focal = (height / 2) / math.tan(math.radians(env.model.cam_fovy[camera]) / 2)
    return width / 2 + focal * x / -z, height / 2 - focal * y / -z


def _window(frame: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
    """The ``CROP``-square around ``centre``, padded with zeros where it leaves the frame."""
    padded = np.pad(frame, ((CROP, CROP), (CROP, CROP), (0, 0)))
    column, row = (round(c) + CROP - CROP // 2 for c in centre)
    row = min(max(row, 0), padded.shape[0] - CROP)
    column = min(max(column, 0), padded.shape[1] - CROP)
    return padded[row:row + CROP, column:column + CROP]


def _free_spot(rng, target, other, distance, half_width, half_depth) -> np.ndarray | None:
    for _ in range(64):
        angle = rng.uniform(-math.pi, math.pi)
        spot = target + distance * np.array([math.cos(angle), math.sin(angle)])
        inside = abs(spot[0]) < half_width - WALL_MARGIN and abs(spot[1]) < half_depth - WALL_MARGIN
        if inside and np.linalg.norm(spot - other) > OTHER_CLEARANCE:
            return spot
    return None


def train_probe(frames: np.ndarray, labels: np.ndarray, epochs: int, seed: int, net_name: str = "fast") -> torch.nn.Module:
    torch.manual_seed(seed)
    if frames.shape[1] <= CROP:
        net = _window_net()
    else:
        net = PolicyNet(net_name, tuple(frames.shape[1:]), 2)
    optimizer = torch.optim.Adam(net.parameters(), lr=5e-4)
    x = torch.from_numpy(frames)
    y = torch.from_numpy(labels).long()
    generator = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        net.train()
        for batch in torch.randperm(len(y), generator=generator).split(64):
            loss = torch.nn.functional.cross_entropy(net(x[batch]), y[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    return net.eval()


def _window_net() -> torch.nn.Module:
    """A small CNN for the ``crop`` probe's windows ((N, CROP, CROP, 1) uint8)."""
    layers = torch.nn.Sequential(
        torch.nn.Conv2d(1, 32, 3, padding=1), torch.nn.ReLU(), torch.nn.MaxPool2d(2),
        torch.nn.Conv2d(32, 64, 3, padding=1), torch.nn.ReLU(), torch.nn.MaxPool2d(2),
        torch.nn.Flatten(), torch.nn.Linear(64 * (CROP // 4) ** 2, 128), torch.nn.ReLU(), torch.nn.Linear(128, 2),
    )

    class WindowNet(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.layers = layers

        def forward(self, windows: torch.Tensor) -> torch.Tensor:
            return self.layers(windows.permute(0, 3, 1, 2).float().div(255.0))

    return WindowNet()


def accuracy_by_distance(net: torch.nn.Module, frames, labels, distances) -> dict[str, dict[str, float]]:
    with torch.no_grad():
        predicted = torch.cat([net(batch).argmax(1) for batch in torch.from_numpy(frames).split(512)]).numpy()
    correct = predicted == labels
    return {f"{d:g}": {"accuracy": float(correct[distances == d].mean()), "frames": int((distances == d).sum())}
            for d in DISTANCES if (distances == d).any()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", default="default", help="row name (the scene probed)")
    parser.add_argument("--probe", choices=("full", "crop"), default="full", help="whole frame, or the window at the object")
    parser.add_argument("--env-kwargs", type=json.loads, default={}, help="env options of the scene, as JSON")
    parser.add_argument("--train-layouts", type=int, default=600)
    parser.add_argument("--test-layouts", type=int, default=300)
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--net", choices=NETS, default="fast", help="the full probe's network (navsuite.learn.nets)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    train_seeds = range(TRAIN_SEED_BASE + PROBE_SEED_OFFSET, TRAIN_SEED_BASE + PROBE_SEED_OFFSET + args.train_layouts)
    test_seeds = range(TEST_SEED_BASE + PROBE_SEED_OFFSET, TEST_SEED_BASE + PROBE_SEED_OFFSET + args.test_layouts)
    train = posed_frames(args.env_kwargs, train_seeds, rng, crop=args.probe == "crop")
    test = posed_frames(args.env_kwargs, test_seeds, rng, crop=args.probe == "crop")
    net = train_probe(train[0], train[1], args.epochs, args.seed, args.net)
    overall = accuracy_by_distance(net, *test[:3])
    kinds = np.array(test[3])
    by_kind = {kind: accuracy_by_distance(net, test[0][kinds == kind], test[1][kinds == kind], test[2][kinds == kind])
               for kind in sorted(set(test[3]))}
    row = {
        "name": args.name,
        "probe": "crop" if args.probe == "crop" else f"full/{args.net}", "env_kwargs": args.env_kwargs, "seed": args.seed, "epochs": args.epochs,
        "train_layouts": args.train_layouts, "test_layouts": args.test_layouts,
        "train_seeds": [train_seeds.start, train_seeds.stop], "test_seeds": [test_seeds.start, test_seeds.stop],
        "train_frames": len(train[1]), "test_frames": len(test[1]),
        "accuracy_by_distance": overall, "accuracy_by_distractor": by_kind,
        "wall_time_s": round(time.perf_counter() - start, 1),
    }
    table = ResultTable(RESULTS, key=("name", "probe"), defaults={"probe": "full/fast"})
    table.upsert(row)
    table.save()
    print(args.name, args.probe, {d: f"{v['accuracy']:.1%}" for d, v in overall.items()})


if __name__ == "__main__":
    main()
