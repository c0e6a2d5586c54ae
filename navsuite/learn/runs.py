"""Run directories, metrics and checkpoints shared by every learner.

A run lives in ``runs/{task}/{algo}/{seed}-{timestamp}/`` with ``config.json``, ``metrics.csv``,
TensorBoard event files and ``checkpoints/last.pt``. Checkpoints are written atomically (temp file
then rename), so an interrupted run always leaves a loadable one, and ``--resume`` continues it.
"""
from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import torch
from torch.utils.tensorboard import SummaryWriter

from navsuite.learn.nets import PolicyNet


def new_run_dir(root: str | Path, task: str, algo: str, seed: int) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path(root) / task / algo / f"{seed}-{stamp}"
    suffix = 1
    while path.exists():
        suffix += 1
        path = Path(root) / task / algo / f"{seed}-{stamp}-{suffix}"
    (path / "checkpoints").mkdir(parents=True)
    return path


def write_config(run_dir: Path, config: Any) -> None:
    data = asdict(config) if is_dataclass(config) else dict(config)
    (run_dir / "config.json").write_text(json.dumps(data, indent=2, default=str) + "\n")


def read_config(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no config.json)")
    return json.loads(path.read_text())


class MetricsLog:
    """One row per call to :meth:`log`, to ``metrics.csv`` and TensorBoard. TensorBoard tags follow
    CleanRL (``losses/...``, ``charts/...``): ``tags`` maps a field to its tag, others go to charts."""

    def __init__(self, run_dir: Path, fields: list[str], tags: dict[str, str] | None = None) -> None:
        self.path = run_dir / "metrics.csv"
        self.fields = fields
        self.tags = tags or {}
        if not self.path.exists():
            with self.path.open("w", newline="") as f:
                csv.writer(f).writerow(fields)
        self.tensorboard = SummaryWriter(str(run_dir))

    def log(self, step: int, **values: float) -> None:
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([values.get(field, step if field == "step" else "") for field in self.fields])
        for key, value in values.items():
            if isinstance(value, (int, float)):
                self.tensorboard.add_scalar(self.tags.get(key, f"charts/{key}"), value, step)
        self.tensorboard.flush()

    def close(self) -> None:
        self.tensorboard.close()


def save_checkpoint(path: Path, **state: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".tmp")
    torch.save(state, temporary)
    os.replace(temporary, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():  # a run directory
        path = path / "checkpoints" / "last.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    return torch.load(path, map_location="cpu", weights_only=False)


def policy_from_checkpoint(path: str | Path) -> tuple[PolicyNet, dict[str, Any]]:
    """The network stored in a checkpoint (or a run directory's last one) and its metadata."""
    checkpoint = load_checkpoint(path)
    net = PolicyNet(checkpoint["net"], tuple(checkpoint["obs_shape"]), checkpoint["n_actions"])
    net.load_state_dict(checkpoint["model"])
    net.eval()
    return net, checkpoint
