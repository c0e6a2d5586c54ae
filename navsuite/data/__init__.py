"""Teacher demonstration datasets: collection with resume, the on-disk format, loading.

See :mod:`navsuite.data.demos` and ``docs/data.md``.
"""
from __future__ import annotations

from navsuite.data.demos import (
    DatasetError,
    Demos,
    SplitWriter,
    check_dataset,
    collect_demos,
    collect_split,
    dataset_digest,
    dataset_dir,
    dataset_manifests,
    demonstration,
    episode_filename,
    load_dataset,
    load_split,
    load_splits,
    teacher_episodes,
)

__all__ = [
    "DatasetError",
    "Demos",
    "SplitWriter",
    "check_dataset",
    "collect_demos",
    "collect_split",
    "dataset_digest",
    "dataset_dir",
    "dataset_manifests",
    "demonstration",
    "episode_filename",
    "load_dataset",
    "load_split",
    "load_splits",
    "teacher_episodes",
]
