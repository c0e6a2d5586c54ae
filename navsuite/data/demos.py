"""Teacher demonstrations on disk: collecting, resuming and loading (paper §4.1, §5.2).

A demonstration is a (frame, teacher action) pair seen from the agent's point of view while the
teacher drives. A *split* (``data/follow_line/train/``) is a directory of one compressed ``.npz``
per episode plus a ``manifest.json`` that lists them in seed order. Every file is written
atomically and the manifest is rewritten after every episode, so a collection killed at any point
leaves a readable split that :func:`collect_split` resumes where it stopped. The on-disk schema is
documented in ``docs/data.md``.

A split depends only on (task, env_kwargs, first seed, sample count): episodes use seeds
``seed, seed+1, …`` in order and the last one is cut to the exact count, whatever the number of
workers or their timing.
"""
from __future__ import annotations

import contextlib
import copy
import functools
import hashlib
import io
import itertools
import json
import logging
import os
import tempfile
import time
import zipfile
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np
from tqdm.auto import tqdm

import navsuite
from navsuite.envs.registration import task_spec
from navsuite.rollout import EnvFactory, Episode, NoisyTeacherPolicy, TeacherPolicy, action_count, episode_stream
from navsuite.seeds import TEST_SEED_BASE, TRAIN_SEED_BASE

logger = logging.getLogger(__name__)

FORMAT = 1
"""Version of the on-disk layout; bumped on any incompatible change."""
MANIFEST = "manifest.json"
EPISODE_KEYS = frozenset({"frames", "actions", "seed"})
STEP_KEYS = frozenset({"rewards", "terminated", "truncated"})
"""Per-sample outcome of the step taken from each frame, in teacher demonstrations (files written
before they were stored hold :data:`EPISODE_KEYS` only, and still load)."""
AUXILIARY_KEY = "auxiliary"
"""Optional ``(T, K)`` int64: the task's privileged auxiliary targets of each frame, in splits of
tasks that define them (the manifest's ``auxiliary_classes`` gives each target's class count)."""
_TEMP_PREFIX = ".tmp-"
_IDENTITY = ("task", "env_id", "task_options", "split", "seed_base", "image_shape", "action_names", "env_kwargs",
             "auxiliary_classes", "scene", "noise", "stride")
"""Manifest fields that define what a split contains; a writer reopening a split must agree on all
(``auxiliary_classes`` is absent, meaning none, from splits of tasks without auxiliary targets and
from splits written before they were stored; ``scene``, the digest of the arena files the frames
were rendered from (None for the grid, which has no arena), is absent from splits written before
it was stored, which are therefore refused: their scene is unknown; ``noise``, the share of
random actions the teacher's episodes took, is absent, meaning none, from splits written before
it was stored; ``task_options``, the options the registered id fixes (a profile, a rule such as
``eating="mash"``, the grid's size), so that changing what an id means refuses its old splits, is
absent, meaning none, from splits written before it was stored: those of ids that fix options are
therefore refused once; ``stride``, the K of keeping every K-th frame of each episode, is absent,
meaning every frame, from splits written before it was stored)."""
_ABSENT = {"task_options": {}, "auxiliary_classes": [], "scene": None, "noise": 0.0, "stride": 1}
"""What an identity field absent from a stored manifest means."""

class Demonstration(NamedTuple):
    """One teacher episode's samples, aligned: sample ``i`` is a frame, the teacher's action there
    and the outcome of the step taken from it."""

    seed: int
    frames: np.ndarray
    """(T, H, W, C) uint8."""
    actions: np.ndarray
    """(T,) int64: the teacher's action, which is also the one taken."""
    rewards: np.ndarray
    """(T,) float32: the reward of the step taken from the frame; 0 for the episode's final
    observation, from which no step was taken."""
    terminated: np.ndarray
    """(T,) bool: that step ended the episode (the goal reached, or failed)."""
    truncated: np.ndarray
    """(T,) bool: that step hit the time limit."""
    auxiliary: np.ndarray | None = None
    """(T, K) int64: the task's auxiliary targets of each frame, on tasks that define them."""

    def every(self, stride: int) -> "Demonstration":
        """Samples ``0, stride, 2 * stride, …`` of the episode, each with the outcome of the one
        step taken from it (consecutive samples are then no longer one step apart)."""
        if stride == 1:
            return self
        return Demonstration(self.seed, *(None if array is None else array[::stride] for array in self[1:]))


class DatasetError(ValueError):
    """A split on disk is missing, corrupt or does not match what was asked for; the message
    names the offending file."""


def dataset_dir(root: str | Path, task: str, frame_stack: int = 1, teacher: str | None = None,
                noise: float = 0.0, stride: int = 1, action_repeat: int = 1) -> Path:
    """Where a task's demonstrations live by default: ``ROOT/TASK``, ``ROOT/TASK-stackK`` for
    observations of K frames, ``ROOT/TASK-teacher=NAME`` for another of the task's teachers,
    ``ROOT/TASK-noise=P`` for training demonstrations with noise ``P``, ``ROOT/TASK-stride=K``
    for training demonstrations of every K-th frame (:func:`collect_demos`) and
    ``ROOT/TASK-repeat=K`` for demonstrations of K frames per decision (the env's
    ``action_repeat``), in that order when combined
    (``ROOT/TASK-stackK-teacher=NAME-noise=P-stride=K-repeat=K``), so the datasets can sit side by
    side."""
    name = f"{task}-stack{frame_stack}" if frame_stack > 1 else task
    name = f"{name}-teacher={teacher}" if teacher is not None else name
    name = f"{name}-noise={noise:g}" if noise else name
    name = f"{name}-stride={stride}" if stride > 1 else name
    return Path(root) / (f"{name}-repeat={action_repeat}" if action_repeat > 1 else name)


def episode_filename(seed: int) -> str:
    """The file of the episode with ``seed`` (zero-padded so names sort in seed order)."""
    return f"episode_{seed:08d}.npz"


@dataclass(frozen=True)
class Demos:
    """Demonstration samples in memory, in the order they were stored (seed order)."""

    frames: np.ndarray
    """(N, H, W, C) uint8 observations."""
    actions: np.ndarray
    """(N,) int64: the teacher's action for each frame."""
    seeds: np.ndarray
    """(N,) int64: the episode seed of each sample, to group or split samples by episode."""
    manifest: dict[str, Any]
    """The split's manifest (for :func:`load_splits`, a summary holding each split's manifest)."""

    rewards: np.ndarray | None = None
    """(N,) float32, the reward of the step taken from each frame (see :class:`Demonstration`);
    None when some episode file predates per-step outcomes (or holds active-learning samples)."""
    terminated: np.ndarray | None = None
    truncated: np.ndarray | None = None
    auxiliary: np.ndarray | None = None
    """(N, K) int64, the task's auxiliary targets of each frame (:data:`AUXILIARY_KEY`); None unless
    every episode holds them."""

    @property
    def auxiliary_classes(self) -> tuple[int, ...]:
        """Class count of each auxiliary target, from the manifest (empty without targets)."""
        return tuple(self.manifest.get("auxiliary_classes", ())) if self.auxiliary is not None else ()

    def __len__(self) -> int:
        return len(self.actions)


# -- writing ------------------------------------------------------------------------------------


class SplitWriter:
    """Appends episodes to a split directory, keeping the manifest on disk current.

    Opening a directory that already holds a manifest resumes it: its identity (task, env id,
    split, seed base, image shape, action names, env kwargs) must equal the arguments, otherwise
    :class:`DatasetError` is raised rather than mixing two datasets. Entries whose files have
    disappeared are dropped with everything after them, so the stored episodes always form a
    readable prefix. A different ``target_samples`` is accepted (the split is reopened for
    growth) unless the split already holds more samples than that.

    ``extra`` is free-form JSON stored under ``manifest["extra"]`` (e.g. an active-learning
    round); when given it replaces the stored one. ``auxiliary_classes`` (the task's
    :attr:`~navsuite.tasks.base.Task.auxiliary_classes`) lets episodes carry auxiliary targets.
    ``noise`` records the share of random actions the episodes were driven with (labels stay the
    teacher's), ``stride`` that every ``stride``-th frame of each episode was kept.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        task: str,
        split: str,
        seed_base: int,
        target_samples: int,
        env_kwargs: dict[str, Any],
        image_shape: Sequence[int],
        action_names: Sequence[str],
        extra: dict[str, Any] | None = None,
        auxiliary_classes: Sequence[int] = (),
        noise: float = 0.0,
        stride: int = 1,
    ) -> None:
        _check_count("target_samples", target_samples)
        _check_count("stride", stride)
        spec = task_spec(task)
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / MANIFEST
        identity = {
            "task": spec.slug,
            "env_id": spec.env_id,
            **spec.rules,
            "split": split,
            "seed_base": int(seed_base),
            "image_shape": [int(n) for n in image_shape],
            "action_names": [str(name) for name in action_names],
            "env_kwargs": _json_normalised("env_kwargs", env_kwargs),
            "auxiliary_classes": [int(n) for n in auxiliary_classes],
            "noise": float(noise),
            "stride": int(stride),
        }
        if self.path.exists():
            self._manifest = self._reopen(identity, target_samples)
        else:
            self._manifest = _new_manifest(identity, target_samples)
        if extra is not None:
            self._manifest["extra"] = _json_normalised("extra", extra)
        self._remove_temp_files()
        self._write_manifest()

    # -- state ------------------------------------------------------------------------------
    @property
    def manifest(self) -> dict[str, Any]:
        """A copy of the manifest as it is on disk."""
        return copy.deepcopy(self._manifest)

    @property
    def samples(self) -> int:
        return self._manifest["samples"]

    @property
    def target_samples(self) -> int:
        return self._manifest["target_samples"]

    @property
    def complete(self) -> bool:
        return self._manifest["complete"]

    @property
    def episodes(self) -> list[dict[str, Any]]:
        """A copy of the episode entries, in seed order."""
        return copy.deepcopy(self._manifest["episodes"])

    # -- changes ----------------------------------------------------------------------------
    def add_episode(self, seed: int, frames: np.ndarray, actions: np.ndarray, *, partial: bool = False,
                    outcomes: dict[str, np.ndarray] | None = None, auxiliary: np.ndarray | None = None) -> None:
        """Store one episode's samples; ``partial`` marks an episode cut short of its end, which
        a later, larger collection must re-record in full. ``outcomes`` holds the per-sample
        ``rewards``, ``terminated`` and ``truncated`` (:class:`Demonstration`), when known;
        ``auxiliary`` the auxiliary targets, in a split opened with ``auxiliary_classes``."""
        seed = int(seed)
        self._check_episode(seed, frames, actions)
        steps = _checked_outcomes(outcomes, len(frames)) if outcomes is not None else {}
        if auxiliary is not None:
            steps[AUXILIARY_KEY] = self._checked_auxiliary(auxiliary, len(frames))
        path = self.directory / episode_filename(seed)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, frames=frames, actions=np.asarray(actions, np.int64), seed=np.int64(seed), **steps)
        content = buffer.getvalue()
        _atomic_write(path, lambda file: file.write(content))
        entry = {"file": path.name, "seed": seed, "samples": len(actions), "partial": bool(partial),
                 "sha256": hashlib.sha256(content).hexdigest()}
        self._manifest["episodes"].append(entry)
        self._manifest["samples"] += len(actions)
        self._write_manifest()

    def update_extra(self, **values: Any) -> None:
        """Merge ``values`` into ``manifest["extra"]`` and write the manifest (e.g. a collector's
        running statistics, so that a resumed collection continues them)."""
        extra = {**self._manifest.get("extra", {}), **values}
        self._manifest["extra"] = _json_normalised("extra", extra)
        self._write_manifest()

    def truncate(self, episodes: int) -> None:
        """Keep only the first ``episodes`` entries, deleting the others' files."""
        removed = self._manifest["episodes"][episodes:]
        if not removed:
            return
        del self._manifest["episodes"][episodes:]
        self._manifest["samples"] -= sum(entry["samples"] for entry in removed)
        self._manifest["complete"] = False
        self._write_manifest()
        for entry in removed:
            (self.directory / entry["file"]).unlink(missing_ok=True)

    def finish(self) -> dict[str, Any]:
        """Mark the split complete (it must hold exactly ``target_samples``); returns the manifest."""
        if self.samples != self.target_samples:
            raise ValueError(
                f"{self.path}: cannot finish with {self.samples} samples, the target is {self.target_samples}"
            )
        self._manifest["complete"] = True
        self._write_manifest()
        return self.manifest

    # -- internals --------------------------------------------------------------------------
    def _reopen(self, identity: dict[str, Any], target_samples: int) -> dict[str, Any]:
        manifest = _read_manifest(self.path)
        stored = {key: manifest[key] if key in manifest or key not in _ABSENT else _ABSENT[key] for key in _IDENTITY}
        differing = [key for key in _IDENTITY if stored[key] != identity[key]]
        if differing:
            details = "; ".join(
                f"{key}: stored {stored[key]!r}, requested {identity[key]!r}" for key in differing
            )
            raise DatasetError(
                f"{self.path} describes a different dataset ({details}); use another directory or delete this one"
            )
        if manifest["navsuite_version"] != navsuite.__version__:
            logger.warning(
                "%s was started by navsuite %s, continuing with %s",
                self.path, manifest["navsuite_version"], navsuite.__version__,
            )
        self._manifest = manifest
        self.truncate(self._stored_prefix())
        if manifest["target_samples"] != target_samples:
            if manifest["samples"] > target_samples:
                raise ValueError(
                    f"{self.path} already holds {manifest['samples']} samples, more than the requested "
                    f"{target_samples}; collect into another directory"
                )
            manifest["target_samples"] = target_samples
            manifest["complete"] = False
        return manifest

    def _stored_prefix(self) -> int:
        """How many leading entries have their file on disk, intact: the checksum the manifest
        stores for it (entries written before checksums: the file reads and fits its entry)."""
        for index, entry in enumerate(self._manifest["episodes"]):
            path = self.directory / entry["file"]
            try:  # a matching checksum says it all; only older entries need the file decompressed
                _episode_bytes(path, entry) if "sha256" in entry else _read_episode(path, entry, self._manifest)
            except DatasetError as error:
                logger.warning("%s; re-recording from seed %d on", error, entry["seed"])
                return index
        return len(self._manifest["episodes"])

    def _check_episode(self, seed: int, frames: np.ndarray, actions: np.ndarray) -> None:
        if self.complete:
            raise ValueError(f"{self.path} is complete; reopen it with a larger target_samples to add episodes")
        shape = tuple(self._manifest["image_shape"])
        if not isinstance(frames, np.ndarray) or frames.dtype != np.uint8 or frames.shape[1:] != shape:
            got = (getattr(frames, "dtype", type(frames)), getattr(frames, "shape", None))
            raise ValueError(f"frames must be a uint8 array of shape (T, {', '.join(map(str, shape))}), got {got}")
        actions = np.asarray(actions)
        if actions.ndim != 1 or len(actions) != len(frames) or len(actions) == 0:
            raise ValueError(
                f"need one action per frame and at least one frame, got {actions.shape} for {frames.shape}"
            )
        if not np.issubdtype(actions.dtype, np.integer) or not _actions_in_range(actions, self._manifest):
            raise ValueError(f"actions must be integers in [0, {len(self._manifest['action_names'])})")
        entries = self._manifest["episodes"]
        first = entries[-1]["seed"] + 1 if entries else self._manifest["seed_base"]
        if seed < first:
            raise ValueError(f"episodes are stored in seed order: seed {seed} must be >= {first}")
        if self.samples + len(actions) > self.target_samples:
            raise ValueError(
                f"{len(actions)} more samples would exceed the target of {self.target_samples} "
                f"({self.samples} stored)"
            )

    def _checked_auxiliary(self, auxiliary: np.ndarray, samples: int) -> np.ndarray:
        classes = self._manifest.get("auxiliary_classes")
        if not classes:
            raise ValueError(f"{self.path}: auxiliary targets need a split opened with auxiliary_classes")
        auxiliary = np.asarray(auxiliary)
        if (auxiliary.shape != (samples, len(classes)) or not np.issubdtype(auxiliary.dtype, np.integer)
                or not _auxiliary_in_range(auxiliary, classes)):
            raise ValueError(f"auxiliary targets must be integers of shape ({samples}, {len(classes)}) below "
                             f"{classes}, got {auxiliary.dtype}{list(auxiliary.shape)}")
        return auxiliary.astype(np.int64)

    def _write_manifest(self) -> None:
        text = json.dumps(self._manifest, indent=1) + "\n"
        _atomic_write(self.path, lambda file: file.write(text.encode()))

    def _remove_temp_files(self) -> None:
        """Temporary files are left only by a write that was killed; none is ever reused."""
        for path in self.directory.glob(_TEMP_PREFIX + "*"):
            logger.info("removing %s, left by an interrupted write", path)
            path.unlink(missing_ok=True)


def _new_manifest(identity: dict[str, Any], target_samples: int) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "task": identity["task"],
        "env_id": identity["env_id"],
        "task_options": identity["task_options"],
        "navsuite_version": navsuite.__version__,
        "split": identity["split"],
        "seed_base": identity["seed_base"],
        "target_samples": target_samples,
        "samples": 0,
        "complete": False,
        "image_shape": identity["image_shape"],
        "action_names": identity["action_names"],
        "env_kwargs": identity["env_kwargs"],
        **({"auxiliary_classes": identity["auxiliary_classes"]} if identity["auxiliary_classes"] else {}),
        "scene": identity["scene"],
        "noise": identity["noise"],
        "stride": identity["stride"],
        "extra": {},
        "episodes": [],
    }


def _atomic_write(path: Path, write: Callable[[IO[bytes]], Any]) -> None:
    """Write ``path`` so that it is either the old file or the whole new one, even after a crash:
    a temporary file in the same directory, flushed to disk, then renamed over ``path``."""
    handle, temp = tempfile.mkstemp(prefix=_TEMP_PREFIX, suffix=path.suffix, dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temp, path)
    except BaseException:
        Path(temp).unlink(missing_ok=True)
        raise
    _fsync_directory(path.parent)


def _fsync_directory(directory: Path) -> None:
    """Make the rename itself durable (POSIX); a no-op where directories cannot be opened."""
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _checked_outcomes(outcomes: dict[str, np.ndarray], samples: int) -> dict[str, np.ndarray]:
    if set(outcomes) != STEP_KEYS:
        raise ValueError(f"outcomes must have exactly {sorted(STEP_KEYS)}, got {sorted(outcomes)}")
    checked = {"rewards": np.asarray(outcomes["rewards"], np.float32),
               "terminated": np.asarray(outcomes["terminated"], bool), "truncated": np.asarray(outcomes["truncated"], bool)}
    if any(array.shape != (samples,) for array in checked.values()):
        raise ValueError(f"outcomes need one value per sample ({samples})")
    return checked


def _json_normalised(name: str, value: dict[str, Any]) -> dict[str, Any]:
    """``value`` as it reads back from JSON (tuples become lists), so stored and requested compare equal."""
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be a dict, got {type(value).__name__}")
    try:
        return json.loads(json.dumps(value, sort_keys=True))
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be JSON-serialisable: {error}") from None


def _check_count(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def _check_seed(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")


def _actions_in_range(actions: np.ndarray, manifest: dict[str, Any]) -> bool:
    return bool(len(actions) == 0 or (actions.min() >= 0 and actions.max() < len(manifest["action_names"])))


def _auxiliary_in_range(auxiliary: np.ndarray, classes: Sequence[int]) -> bool:
    return bool(len(auxiliary) == 0 or ((auxiliary >= 0).all() and (auxiliary < np.asarray(classes)).all()))


# -- collecting ---------------------------------------------------------------------------------


def demonstration(episode: Episode) -> Demonstration:
    """The samples of a recorded teacher episode: every frame that has a valid teacher label, the
    last one included (the teacher still has an opinion there), each with the outcome of the step
    taken from it.

    Frames whose label is outside the action space are skipped: the grid teacher's ``NO_ACTION``
    on the target, where the episode is already over."""
    assert episode.observations is not None and episode.teacher_actions is not None, "record a privileged episode"
    labels = episode.teacher_actions
    valid = labels >= 0
    if not valid[:-1].all():
        step = int(np.flatnonzero(~valid[:-1])[0])
        raise RuntimeError(f"episode {episode.seed}: the teacher gave no valid action ({labels[step]}) before its end")
    if not valid.any():
        raise RuntimeError(f"episode {episode.seed} has no frame with a valid teacher action")
    rewards = np.zeros(episode.steps + 1, np.float32)  # per observation: the reward of the step taken from it
    for step, reward in episode.rewards:
        rewards[step - 1] += reward
    ended = np.zeros(episode.steps + 1, bool)
    if episode.steps:
        ended[episode.steps - 1] = True
    terminated = ended if episode.end != "truncated" else np.zeros_like(ended)
    truncated = ended if episode.end == "truncated" else np.zeros_like(ended)
    auxiliary = episode.auxiliary_targets[valid] if episode.auxiliary_targets is not None else None
    return Demonstration(episode.seed, episode.observations[valid], labels[valid], rewards[valid], terminated[valid],
                         truncated[valid], auxiliary)


def teacher_episodes(factory: EnvFactory, first_seed: int, workers: int, noise: float = 0.0) -> Iterator[Demonstration]:
    """Teacher demonstrations with seeds ``first_seed, first_seed+1, …`` in seed order, endlessly
    (:func:`navsuite.rollout.episode_stream`; closing the iterator stops its workers). With
    ``noise``, the robot takes a random action instead of the teacher's with that probability
    (:class:`~navsuite.rollout.NoisyTeacherPolicy`); every frame is still labelled by the teacher."""
    policy = functools.partial(NoisyTeacherPolicy, action_count(factory), noise) if noise else TeacherPolicy
    stream = episode_stream(factory, policy, itertools.count(first_seed), workers=workers, record=True)
    try:
        yield from map(demonstration, stream)
    finally:
        stream.close()


def collect_split(
    task: str,
    directory: str | os.PathLike[str],
    *,
    samples: int,
    seed: int,
    workers: int = 2,
    env_kwargs: dict[str, Any] | None = None,
    split: str | None = None,
    remote: str | None = None,
    progress: bool = True,
    noise: float = 0.0,
    stride: int = 1,
) -> dict[str, Any]:
    """Record ``samples`` teacher demonstrations of ``task`` into ``directory``; returns the manifest.

    Episodes use seeds ``seed, seed+1, …``; the last is cut so the split holds exactly ``samples``.
    An existing split is resumed after its last stored episode (and grown if ``samples`` is
    larger than before); a complete one with the same target is returned as is. ``split`` names
    the split in the manifest (default: the directory's name). ``noise`` drives the episodes with
    that share of random actions (:func:`teacher_episodes`), labelled by the teacher all the same;
    ``stride`` keeps every ``stride``-th frame of each episode (:meth:`Demonstration.every`), so
    that as many samples come from ``stride`` times as many episodes: under MASH's motion an
    action moves 3 cm or turns 3°, and consecutive frames nearly repeat each other.
    """
    _check_count("samples", samples)
    _check_count("workers", workers)
    _check_seed("seed", seed)
    if not 0.0 <= noise <= 1.0:  # checked here too: the policy is built in the workers
        raise ValueError(f"noise must be a probability in [0, 1], got {noise!r}")
    env_kwargs = _json_normalised("env_kwargs", env_kwargs or {})
    spec = task_spec(task)
    factory = EnvFactory(spec.slug, env_kwargs, remote=remote)
    image_shape, action_names = _env_metadata(factory)
    writer = SplitWriter(
        directory,
        task=spec.slug,
        split=split or Path(directory).name,
        seed_base=int(seed),
        target_samples=int(samples),
        env_kwargs=env_kwargs,
        image_shape=image_shape,
        action_names=action_names,
        auxiliary_classes=spec.auxiliary_classes,
        noise=noise,
        stride=stride,
    )
    if writer.complete:
        logger.info("%s is complete (%d samples)", writer.path, writer.samples)
        return writer.manifest
    if writer.samples < writer.target_samples:
        episodes = writer.episodes
        if episodes and episodes[-1]["partial"]:  # cut for a smaller target: record it in full
            writer.truncate(len(episodes) - 1)
            episodes.pop()
        first_seed = episodes[-1]["seed"] + 1 if episodes else int(seed)
        _fill(writer, factory, first_seed, workers, progress, noise, stride)
    return writer.finish()


def _fill(writer: SplitWriter, factory: EnvFactory, first_seed: int, workers: int, progress: bool,
          noise: float = 0.0, stride: int = 1) -> None:
    """Add teacher episodes from ``first_seed`` on until the writer holds its target."""
    logger.info(
        "collecting %s into %s: %d/%d samples stored, next seed %d, %d worker(s)",
        factory.task, writer.directory, writer.samples, writer.target_samples, first_seed, workers,
    )
    start, start_samples = time.perf_counter(), writer.samples
    bar = tqdm(
        total=writer.target_samples, initial=writer.samples, unit="sample",
        desc=f"{factory.task}/{writer.directory.name}", disable=not progress,
    )
    with bar, contextlib.closing(teacher_episodes(factory, first_seed, workers, noise)) as stream:
        for demo in (episode.every(stride) for episode in stream):
            keep = min(len(demo.actions), writer.target_samples - writer.samples)
            outcomes = {"rewards": demo.rewards[:keep], "terminated": demo.terminated[:keep], "truncated": demo.truncated[:keep]}
            auxiliary = demo.auxiliary[:keep] if demo.auxiliary is not None else None
            writer.add_episode(demo.seed, demo.frames[:keep], demo.actions[:keep], partial=keep < len(demo.actions),
                               outcomes=outcomes, auxiliary=auxiliary)
            bar.update(keep)
            if writer.samples == writer.target_samples:
                break
    added, elapsed = writer.samples - start_samples, time.perf_counter() - start
    logger.info("%s: %d samples in %.1f s (%.0f samples/s)", writer.directory, added, elapsed, added / elapsed)


def _env_metadata(factory: EnvFactory) -> tuple[tuple[int, ...], list[str]]:
    """Observation shape and action names of the env; building it here also reports bad
    ``env_kwargs`` before any worker starts. Nothing is rendered, so no GL context is made."""
    env = factory.make()
    try:
        names = getattr(env.unwrapped, "action_names", None) or [str(i) for i in range(env.action_space.n)]
        return tuple(env.observation_space.shape), list(names)
    finally:
        env.close()


def collect_demos(
    task: str,
    out_dir: str | os.PathLike[str],
    *,
    samples: int = 20_000,
    test_samples: int = 20_000,
    seed: int = TRAIN_SEED_BASE,
    test_seed: int = TEST_SEED_BASE,
    workers: int = 2,
    env_kwargs: dict[str, Any] | None = None,
    remote: str | None = None,
    progress: bool = True,
    noise: float = 0.0,
    stride: int = 1,
) -> dict[str, dict[str, Any]]:
    """Collect ``out_dir/train`` and the held-out ``out_dir/test`` (paper §5.2: 20 000 each).

    Every episode gives at least one sample, so a split of ``n`` samples uses at most ``n``
    seeds; the two seed ranges ``[seed, seed+samples)`` and ``[test_seed, test_seed+test_samples)``
    must be disjoint, so that no test episode replays a training one. ``noise`` and ``stride``
    apply to the training split only (:func:`collect_split`): the test split stays every frame of
    the teacher's own episodes, so test errors compare across training sets.
    """
    _check_count("samples", samples)
    _check_count("test_samples", test_samples)
    _check_seed("seed", seed)
    _check_seed("test_seed", test_seed)
    if seed < test_seed + test_samples and test_seed < seed + samples:
        raise ValueError(
            f"train seeds [{seed}, {seed + samples}) and test seeds [{test_seed}, {test_seed + test_samples}) "
            "may overlap; choose seeds further apart"
        )
    out = Path(out_dir)
    common = {"workers": workers, "env_kwargs": env_kwargs, "remote": remote, "progress": progress}
    return {
        "train": collect_split(task, out / "train", samples=samples, seed=seed, noise=noise, stride=stride, **common),
        "test": collect_split(task, out / "test", samples=test_samples, seed=test_seed, **common),
    }


# -- loading ------------------------------------------------------------------------------------


class StoredEpisode(NamedTuple):
    """One episode file of a split, as stored and checked (:func:`split_episodes`)."""

    seed: int
    partial: bool
    """The split's sample target cut this episode short."""
    frames: np.ndarray
    actions: np.ndarray
    outcomes: dict[str, np.ndarray] | None
    """``rewards``, ``terminated``, ``truncated`` per sample; None in files written before them."""
    auxiliary: np.ndarray | None = None
    """The auxiliary targets per sample, in splits of tasks that define them."""


def split_episodes(directory: str | os.PathLike[str], *,
                   require_complete: bool = True) -> tuple[dict[str, Any], Iterator[StoredEpisode]]:
    """A split's manifest and its episodes, read one at a time in seed order, each checked
    against the manifest like :func:`load_split` checks them (the manifest is checked at once)."""
    directory = Path(directory)
    path = directory / MANIFEST
    manifest = _read_manifest(path)
    if require_complete and not manifest["complete"]:
        raise DatasetError(
            f"{path}: the collection is unfinished ({manifest['samples']}/{manifest['target_samples']} "
            "samples); resume it with collect_split, or pass require_complete=False"
        )
    listed = sum(entry["samples"] for entry in manifest["episodes"])
    if listed != manifest["samples"]:
        raise DatasetError(f"{path}: episodes list {listed} samples but the manifest says {manifest['samples']}")

    def episodes() -> Iterator[StoredEpisode]:
        for entry in manifest["episodes"]:
            frames, actions, outcomes, auxiliary = _read_episode(directory / entry["file"], entry, manifest)
            yield StoredEpisode(entry["seed"], entry["partial"], frames, actions, outcomes, auxiliary)

    return manifest, episodes()


def load_split(directory: str | os.PathLike[str], *, require_complete: bool = True) -> Demos:
    """Load a split, checking every file against the manifest.

    Raises :class:`DatasetError` naming the file for a missing manifest or episode file, an
    unreadable or truncated ``.npz``, wrong keys, dtypes or shapes, or counts that disagree with
    the manifest. An unfinished split is refused unless ``require_complete=False``.
    """
    manifest, episodes = split_episodes(directory, require_complete=require_complete)
    total = manifest["samples"]
    frames = np.empty((total, *manifest["image_shape"]), dtype=np.uint8)
    actions = np.empty(total, dtype=np.int64)
    seeds = np.empty(total, dtype=np.int64)
    steps, auxiliary = [], []
    offset = 0
    for episode in episodes:
        end = offset + len(episode.actions)
        frames[offset:end], actions[offset:end], seeds[offset:end] = episode.frames, episode.actions, episode.seed
        offset = end
        steps.append(episode.outcomes)
        auxiliary.append(episode.auxiliary)
    outcomes: dict[str, Any] = {}
    if steps and all(episode is not None for episode in steps):  # else some file predates them
        outcomes = {key: np.concatenate([episode[key] for episode in steps]) for key in sorted(STEP_KEYS)}
    if auxiliary and all(targets is not None for targets in auxiliary):
        outcomes["auxiliary"] = np.concatenate(auxiliary)
    return Demos(frames, actions, seeds, manifest, **outcomes)


def load_splits(directories: Sequence[str | os.PathLike[str]], *, require_complete: bool = True) -> Demos:
    """Concatenate several splits (e.g. demonstrations and active-learning rounds) in the order
    given. They must share image shape and action names; the manifest returned holds each split's
    manifest under ``splits``."""
    if not directories:
        raise ValueError("load_splits needs at least one directory")
    parts = [load_split(directory, require_complete=require_complete) for directory in directories]
    first = parts[0].manifest
    for directory, part in zip(directories, parts):
        for key in ("image_shape", "action_names"):
            if part.manifest[key] != first[key]:
                raise DatasetError(
                    f"{Path(directory) / MANIFEST}: {key} {part.manifest[key]!r} differs from "
                    f"{first[key]!r} in {Path(directories[0]) / MANIFEST}"
                )
    manifest = {
        "format": FORMAT,
        "samples": sum(len(part) for part in parts),
        "image_shape": first["image_shape"],
        "action_names": first["action_names"],
        "splits": [{"directory": str(d), "manifest": part.manifest} for d, part in zip(directories, parts)],
    }
    outcomes = {key: np.concatenate([getattr(part, key) for part in parts]) for key in sorted(STEP_KEYS)
                if all(getattr(part, key) is not None for part in parts)}
    auxiliary_classes = {part.auxiliary_classes for part in parts}
    if len(auxiliary_classes) == 1 and () not in auxiliary_classes:  # every part has the same targets
        manifest["auxiliary_classes"] = list(auxiliary_classes.pop())
        outcomes["auxiliary"] = np.concatenate([part.auxiliary for part in parts])
    return Demos(
        np.concatenate([part.frames for part in parts]),
        np.concatenate([part.actions for part in parts]),
        np.concatenate([part.seeds for part in parts]),
        manifest,
        **outcomes,
    )


_MANIFEST_TYPES: dict[str, type | tuple[type, ...]] = {
    "format": int, "task": str, "env_id": str, "navsuite_version": str, "split": str, "seed_base": int,
    "target_samples": int, "samples": int, "complete": bool, "image_shape": list, "action_names": list,
    "env_kwargs": dict, "extra": dict, "episodes": list,
}
_ENTRY_TYPES: dict[str, type] = {"file": str, "seed": int, "samples": int, "partial": bool}


def load_dataset(directory: str | os.PathLike[str], task: str, env_kwargs: dict[str, Any] | None = None) -> tuple[Demos, Demos]:
    """The ``train`` and ``test`` splits of a dataset directory, checked to hold demonstrations of
    ``task`` recorded with the same env options (and with ``env_kwargs``, when given): a run must
    not learn one task's frames under another's name. :class:`DatasetError` names both sides, or
    says how to record the dataset when there is none."""
    directory = Path(directory)
    dataset_manifests(directory, task, env_kwargs)  # refuse another task's or options' data before reading a frame
    return load_split(directory / "train"), load_split(directory / "test")


def dataset_manifests(directory: str | os.PathLike[str], task: str,
                      env_kwargs: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The manifests of a dataset directory's ``train`` and ``test`` splits, checked as
    :func:`load_dataset` checks them, without reading a frame."""
    directory = Path(directory)
    slug = task_spec(task).slug
    if not (directory / "train" / MANIFEST).is_file():
        raise DatasetError(f"{directory}: no demonstrations there (no train/{MANIFEST}); record them first: "
                           f"navsuite demos --task {slug} --out {directory}")
    train = _read_manifest(directory / "train" / MANIFEST)
    check_dataset(train, directory / "train", slug, env_kwargs)
    test = _read_manifest(directory / "test" / MANIFEST)
    check_dataset(test, directory / "test", slug, train["env_kwargs"])
    return train, test


def dataset_digest(manifests: Sequence[dict[str, Any]]) -> str:
    """16 hex digits that name what the splits of ``manifests`` hold: each one's identity fields
    and its episodes (seed, samples, cut short or not). An episode's frames and labels are a
    function of its seed under a split's identity (collection is deterministic, tested), so two
    datasets with one digest hold the same demonstrations; a run records the digest of the data it
    learnt from, and a stored run is reused only for the same data."""
    content = [{**{key: manifest.get(key, _ABSENT.get(key)) for key in _IDENTITY},
                "episodes": [(entry["seed"], entry["samples"], entry["partial"]) for entry in manifest["episodes"]]}
               for manifest in manifests]
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


def check_dataset(manifest: dict[str, Any], where: str | os.PathLike[str], task: str,
                  env_kwargs: dict[str, Any] | None = None) -> None:
    """Raise :class:`DatasetError` unless the split of ``manifest`` (at ``where``) holds ``task``'s
    demonstrations recorded with ``env_kwargs`` (None: any options)."""
    slug = task_spec(task).slug
    if manifest["task"] != slug:
        raise DatasetError(f"{where} holds {manifest['task']} demonstrations, but the run is on {slug}")
    if env_kwargs is not None and manifest["env_kwargs"] != _json_normalised("env_kwargs", env_kwargs):
        raise DatasetError(f"{where} was recorded with env options {manifest['env_kwargs']}, "
                           f"but the run uses {_json_normalised('env_kwargs', env_kwargs)}")


def _read_manifest(path: Path) -> dict[str, Any]:
    """The manifest at ``path``, with its fields and episode entries type-checked."""
    if not path.is_file():
        raise DatasetError(f"{path} not found: not a navsuite split, or its collection never started")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DatasetError(f"{path}: unreadable manifest ({error})") from error
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise DatasetError(f"{path}: expected a manifest of format {FORMAT}, found format {found!r}")
    _check_fields(path, "manifest", manifest, _MANIFEST_TYPES)
    for index, entry in enumerate(manifest["episodes"]):
        _check_fields(path, f"episodes[{index}]", entry, _ENTRY_TYPES)
    return manifest


def _check_fields(path: Path, where: str, mapping: Any, types: dict[str, type | tuple[type, ...]]) -> None:
    if not isinstance(mapping, dict):
        raise DatasetError(f"{path}: {where} must be an object")
    for key, kind in types.items():
        value = mapping.get(key)
        # bool is an int in Python; an int field holding true/false is still malformed.
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            expected = getattr(kind, "__name__", kind)
            raise DatasetError(f"{path}: {where}[{key!r}] must be {expected}, got {value!r}")


def _episode_bytes(path: Path, entry: dict[str, Any]) -> bytes:
    """The bytes of an episode file, checked against the entry's sha256 when it has one."""
    if not path.is_file():
        raise DatasetError(f"{path}: episode file listed in the manifest is missing")
    try:
        content = path.read_bytes()
    except OSError as error:
        raise DatasetError(f"{path}: unreadable episode file ({error})") from error
    checksum = entry.get("sha256")
    if checksum is not None and hashlib.sha256(content).hexdigest() != checksum:
        raise DatasetError(f"{path}: checksum mismatch: the file is not the one the manifest recorded "
                           "(corrupt, or replaced by another)")
    return content


def _read_episode(path: Path, entry: dict[str, Any], manifest: dict[str, Any],
                  ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray] | None, np.ndarray | None]:
    """An episode's frames, actions, per-sample outcomes (None in files written before them) and
    auxiliary targets (None unless stored), validated against its manifest entry and checksum."""
    content = _episode_bytes(path, entry)
    try:
        with np.load(io.BytesIO(content), allow_pickle=False) as archive:
            keys = set(archive.files)
            if keys - {AUXILIARY_KEY} not in (EPISODE_KEYS, EPISODE_KEYS | STEP_KEYS):
                raise DatasetError(f"{path}: keys {sorted(keys)}, expected {sorted(EPISODE_KEYS)} "
                                   f"(and, since they are stored, {sorted(STEP_KEYS)} and {AUXILIARY_KEY!r})")
            frames, actions, seed = archive["frames"], archive["actions"], archive["seed"]
            steps = {key: archive[key] for key in sorted(STEP_KEYS)} if STEP_KEYS <= keys else None
            auxiliary = archive[AUXILIARY_KEY] if AUXILIARY_KEY in keys else None
    except DatasetError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error) as error:
        reason = f"{type(error).__name__}: {error}"
        raise DatasetError(f"{path}: unreadable or truncated episode file ({reason})") from error
    shape = tuple(manifest["image_shape"])
    problems = []
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != shape:
        expected = ", ".join(map(str, shape))
        problems.append(f"frames are {frames.dtype}{list(frames.shape)}, expected uint8[T, {expected}]")
    if actions.dtype != np.int64 or actions.ndim != 1 or len(actions) != len(frames):
        problems.append(f"actions are {actions.dtype}{list(actions.shape)} for {len(frames)} frames")
    elif not _actions_in_range(actions, manifest):
        problems.append(f"actions outside [0, {len(manifest['action_names'])})")
    if len(frames) != entry["samples"]:
        problems.append(f"{len(frames)} samples, the manifest says {entry['samples']}")
    if seed.shape != () or int(seed) != entry["seed"]:
        problems.append(f"seed {seed!r}, the manifest says {entry['seed']}")
    if steps is not None and any(values.shape != (len(frames),) for values in steps.values()):
        problems.append(f"rewards, terminated and truncated must hold one value per frame ({len(frames)})")
    if auxiliary is not None:
        classes = manifest.get("auxiliary_classes") or []
        if (auxiliary.dtype != np.int64 or auxiliary.shape != (len(frames), len(classes))
                or not _auxiliary_in_range(auxiliary, classes)):
            problems.append(f"auxiliary targets are {auxiliary.dtype}{list(auxiliary.shape)}, expected int64 "
                            f"[{len(frames)}, {len(classes)}] below the manifest's auxiliary_classes {classes}")
    if problems:
        raise DatasetError(f"{path}: " + "; ".join(problems))
    return frames, actions, steps, auxiliary
