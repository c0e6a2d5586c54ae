"""Export a split of teacher demonstrations as a Minari dataset (the offline-RL standard).

Our ``.npz`` split stays the primary format (``docs/data.md``); this writes a copy that Minari's
loaders, and the offline-RL libraries built on them, read as they are.

Minari wants, per episode, every observation (the final one included), the actions *taken* and
each step's reward, termination and truncation. A split does not hold all of that: the grid's
final observation (where the teacher has no action) is not stored, the last sample of a room
episode is a label at the final observation rather than an action taken, and files written before
per-step outcomes have none. So the exporter **replays** each episode: it resets a fresh env built
from the split's task and env options with the episode's seed, takes the stored actions and
checks that every observation it sees equals the stored frame (and every outcome the stored
one). The envs are deterministic, so a replay that differs means the split was recorded by other
code or physics, or holds labels rather than actions taken (active-learning splits), and the
export stops with :class:`~navsuite.data.demos.DatasetError` instead of writing a dataset that
does not match its env. An episode the split's sample target cut short ends with
``truncation=True`` at its last stored action: a non-terminal end, as Gymnasium defines it.

Frames are stored as raw arrays (``jpeg_encoding=False``): Minari's default re-encodes image
observations as JPEG, which is lossy, and fails on single-channel frames. The recorded env spec
carries the env options and the resolved time limit, so ``recover_environment()`` rebuilds the
env the data came from, and ``recover_environment(eval_env=True)`` the same env with
``privileged=False``, which computes no teacher (what learned policies are evaluated on here). Minari is imported only here (extra ``[minari]``).
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium
import mujoco
import numpy as np
from tqdm.auto import tqdm

import navsuite
from navsuite.data.demos import DatasetError, StoredEpisode, split_episodes
from navsuite.envs.registration import make_env

if TYPE_CHECKING:
    from minari import MinariDataset
    from minari.data_collector import EpisodeBuffer

CHUNK_EPISODES = 64
"""Episodes replayed before they are appended to the dataset, so memory stays bounded."""


def export_minari(
    directory: str | os.PathLike[str],
    dataset_id: str,
    *,
    data_format: str = "hdf5",
    author: str | None = None,
    author_email: str | None = None,
    code_permalink: str | None = None,
    progress: bool = True,
) -> MinariDataset:
    """Write the split in ``directory`` as the local Minari dataset ``dataset_id`` (e.g.
    ``navsuite/reach_flag/teacher-v0``, under ``MINARI_DATASETS_PATH``) and return it.

    Raises :class:`DatasetError` for a split that does not replay (see the module docstring),
    ``ValueError`` for an id Minari refuses or that already exists, and ``ImportError`` naming the
    extra when Minari is missing."""
    minari = _import_minari()
    if dataset_id in minari.list_local_datasets():
        raise ValueError(f"a Minari dataset {dataset_id!r} exists already; delete it or choose another id")
    manifest, episodes = split_episodes(directory)
    env = make_env(manifest["task"], **manifest["env_kwargs"])
    metadata = {
        "env": env,
        # the same env without the teacher: what a learned policy is evaluated on
        "eval_env": dataclasses.replace(env.spec, kwargs={**env.spec.kwargs, "privileged": False}),
        "algorithm_name": f"navsuite privileged teacher ({manifest['task']})",
        "author": author,
        "author_email": author_email,
        "code_permalink": code_permalink,
        "description": _description(manifest, Path(directory)),
        "requirements": [f"navsuite=={navsuite.__version__}", f"mujoco=={mujoco.__version__}",
                         f"gymnasium=={gymnasium.__version__}"],
        "data_format": data_format,
        "jpeg_encoding": False,
    }
    dataset = None
    bar = tqdm(episodes, total=len(manifest["episodes"]), unit="episode", desc=f"minari {dataset_id}",
               disable=not progress)
    with contextlib.closing(env), bar:
        chunk: list[EpisodeBuffer] = []
        for index, episode in enumerate(bar):
            chunk.append(replay(env, episode, index, Path(directory)))
            if len(chunk) == CHUNK_EPISODES or index == len(manifest["episodes"]) - 1:
                if dataset is None:
                    dataset = minari.create_dataset_from_buffers(dataset_id, chunk, **metadata)
                else:
                    dataset.update_dataset_from_buffer(chunk)
                chunk = []
    if dataset is None:
        raise DatasetError(f"{directory}: the split holds no episodes")
    return dataset


def replay(env: gymnasium.Env, episode: StoredEpisode, index: int, where: Path) -> EpisodeBuffer:
    """The Minari episode of a stored one: its stored actions taken again from ``reset(seed)``,
    every observation checked against the stored frames, the final one included."""
    from minari.data_collector import EpisodeBuffer

    observation, _ = env.reset(seed=episode.seed)
    observations, rewards, terminations, truncations = [observation], [], [], []
    for step, action in enumerate(episode.actions):
        _check_frame(episode, step, observation, where)
        observation, reward, terminated, truncated, _ = env.step(int(action))
        observations.append(observation)
        rewards.append(float(reward))
        terminations.append(bool(terminated))
        truncations.append(bool(truncated))
        if terminated or truncated:
            break
    steps = len(rewards)
    if steps < len(episode.frames):  # the final observation is stored too, with no action taken from it
        _check_frame(episode, steps, observation, where)
    if len(episode.frames) > steps + 1:
        raise _diverged(episode, where, f"the episode ended after {steps} steps but {len(episode.frames)} samples are stored")
    if episode.outcomes is not None:
        stored = (episode.outcomes["rewards"][:steps], episode.outcomes["terminated"][:steps],
                  episode.outcomes["truncated"][:steps])
        if not (np.allclose(stored[0], rewards) and np.array_equal(stored[1], terminations)
                and np.array_equal(stored[2], truncations)):
            raise _diverged(episode, where, "the replayed rewards or episode ends differ from the stored ones")
    if not (terminations[-1] or truncations[-1]):
        if not episode.partial:
            raise _diverged(episode, where, f"all {steps} stored actions were taken and the episode had not ended")
        truncations[-1] = True  # cut by the split's sample target
    return EpisodeBuffer(id=index, seed=episode.seed, observations=np.stack(observations),
                         actions=np.asarray(episode.actions[:steps]), rewards=rewards,
                         terminations=terminations, truncations=truncations)


def _check_frame(episode: StoredEpisode, step: int, observation: np.ndarray, where: Path) -> None:
    if not np.array_equal(observation, episode.frames[step]):
        raise _diverged(episode, where, f"the observation at step {step} differs from the stored frame")


def _diverged(episode: StoredEpisode, where: Path, what: str) -> DatasetError:
    return DatasetError(
        f"{where}: replaying episode {episode.seed}: {what}. The split was recorded by other code or physics, "
        "or stores labels rather than the actions taken (an active-learning split); it cannot be exported "
        "as it is"
    )


def _description(manifest: dict[str, Any], where: Path) -> str:
    return (
        f"Teacher demonstrations of navsuite's {manifest['task']} ({manifest['env_id']}), exported from the "
        f"split {where.name!r}: {manifest['samples']} samples in {len(manifest['episodes'])} episodes, seeds from "
        f"{manifest['seed_base']}, env options {manifest['env_kwargs']}, recorded by navsuite "
        f"{manifest['navsuite_version']}. Observations are {manifest['image_shape']} uint8 frames; actions "
        f"{manifest['action_names']}."
    )


def _import_minari() -> Any:
    try:
        import minari
    except ImportError as error:
        raise ImportError("the Minari export needs the [minari] extra: pip install 'navsuite[minari]'") from error
    return minari
