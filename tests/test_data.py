"""Demonstration datasets: round trip, determinism, resume, corruption errors, seed ranges.

Small frames (40x30) and reach_flag (60-120 steps an episode) make a 300-sample split span four
episodes, the last one cut, in about a second.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from navsuite.data import DatasetError, SplitWriter, collect_demos, collect_split, dataset_dir, load_split, load_splits
from navsuite.data import demos as demos_module
from navsuite.envs.grid import NO_ACTION
from navsuite.envs.registration import make_env, task_spec
from navsuite.seeds import TEST_SEED_BASE, seed_range_of

SMALL = {"width": 40, "height": 30}
TASK = "reach_flag"
SAMPLES = 300


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted two-worker collection that the other collections must reproduce."""
    directory = tmp_path_factory.mktemp("reference") / "train"
    collect_split(TASK, directory, samples=SAMPLES, seed=0, workers=2, env_kwargs=SMALL, progress=False)
    return directory


@pytest.fixture
def split_copy(reference: Path, tmp_path: Path) -> Path:
    """A private copy of the reference split, to damage."""
    return Path(shutil.copytree(reference, tmp_path / "train"))


def assert_same_demos(directory: Path, reference: Path) -> None:
    got, expected = load_split(directory), load_split(reference)
    np.testing.assert_array_equal(got.frames, expected.frames)
    np.testing.assert_array_equal(got.actions, expected.actions)
    np.testing.assert_array_equal(got.seeds, expected.seeds)
    assert got.manifest["episodes"] == expected.manifest["episodes"]


def episode_path(directory: Path, index: int) -> Path:
    return directory / json.loads((directory / "manifest.json").read_text())["episodes"][index]["file"]


def rewritten_in_place(directory: Path, index: int) -> Path:
    """Episode ``index``'s file, its checksum dropped from the manifest (as in a split written
    before checksums), so that a test rewriting the file reaches the checks behind the checksum."""
    manifest_path = directory / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    del manifest["episodes"][index]["sha256"]
    manifest_path.write_text(json.dumps(manifest))
    return directory / manifest["episodes"][index]["file"]


# -- round trip -------------------------------------------------------------------------------


def test_round_trip_shapes_counts_and_manifest(reference: Path) -> None:
    demos = load_split(reference)
    assert len(demos) == SAMPLES
    assert demos.frames.shape == (SAMPLES, 30, 40, 1) and demos.frames.dtype == np.uint8
    assert demos.actions.shape == demos.seeds.shape == (SAMPLES,)
    assert demos.actions.dtype == demos.seeds.dtype == np.int64
    assert set(np.unique(demos.actions)) <= {0, 1, 2}
    assert all(seed_range_of(int(seed)) == "train" for seed in demos.seeds)
    manifest = demos.manifest
    assert manifest["complete"] and manifest["samples"] == manifest["target_samples"] == SAMPLES
    assert (manifest["task"], manifest["env_id"], manifest["split"]) == (TASK, "navsuite/ReachFlag-v0", "train")
    assert manifest["image_shape"] == [30, 40, 1] and manifest["env_kwargs"] == SMALL
    assert manifest["action_names"] == ["GO_FORWARD", "TURN_LEFT", "TURN_RIGHT"]
    episodes = manifest["episodes"]
    assert len(episodes) >= 2, "the split should span several episodes"
    assert [e["seed"] for e in episodes] == list(range(len(episodes)))
    assert [e["partial"] for e in episodes] == [False] * (len(episodes) - 1) + [True]
    assert sum(e["samples"] for e in episodes) == SAMPLES
    assert not list(reference.glob(".tmp-*"))


def test_frames_and_actions_are_the_teachers(reference: Path) -> None:
    """Replaying the stored actions reproduces the stored frames, and each stored action is the
    teacher's for its frame; full episodes end where the env does."""
    demos = load_split(reference)
    env = make_env(TASK, **SMALL)
    try:
        for entry in demos.manifest["episodes"]:
            mask = demos.seeds == entry["seed"]
            frames, actions = demos.frames[mask], demos.actions[mask]
            observation, info = env.reset(seed=entry["seed"])
            done = False
            for t, (frame, action) in enumerate(zip(frames, actions)):
                if t > 0:
                    assert not done
                    observation, _, terminated, truncated, info = env.step(actions[t - 1])
                    done = terminated or truncated
                np.testing.assert_array_equal(observation, frame)
                assert info["teacher_action"] == action
            assert done == (not entry["partial"])
    finally:
        env.close()


def test_grid_task_keeps_only_valid_labels(tmp_path: Path) -> None:
    manifest = collect_split("grid5", tmp_path / "grid", samples=20, seed=0, workers=1, progress=False)
    demos = load_split(tmp_path / "grid")
    assert demos.frames.shape == (20, 84, 84, 1)
    assert NO_ACTION not in demos.actions and set(np.unique(demos.actions)) <= {0, 1, 2, 3}
    # 7 moves from start to target; the target frame (label NO_ACTION) is not stored.
    assert [e["samples"] for e in manifest["episodes"]] == [7, 7, 6]
    assert manifest["action_names"] == ["LEFT", "RIGHT", "FORWARD", "BACK"]


# -- determinism and resume -------------------------------------------------------------------


def test_one_worker_gives_the_same_split(reference: Path, tmp_path: Path) -> None:
    collect_split(TASK, tmp_path / "train", samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    assert_same_demos(tmp_path / "train", reference)


class Interrupted(Exception):
    pass


def test_resume_after_interruption(reference: Path, tmp_path: Path, monkeypatch) -> None:
    directory = tmp_path / "train"
    original = SplitWriter.add_episode

    def add_then_die(self, *args, **kwargs):
        if len(self.episodes) == 2:
            raise Interrupted
        original(self, *args, **kwargs)

    monkeypatch.setattr(SplitWriter, "add_episode", add_then_die)
    with pytest.raises(Interrupted):
        collect_split(TASK, directory, samples=SAMPLES, seed=0, workers=2, env_kwargs=SMALL, progress=False)
    monkeypatch.setattr(SplitWriter, "add_episode", original)

    with pytest.raises(DatasetError, match="unfinished"):
        load_split(directory)
    partial = load_split(directory, require_complete=False)
    assert sorted(set(partial.seeds.tolist())) == [0, 1] and 0 < len(partial) < SAMPLES

    collect_split(TASK, directory, samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    assert_same_demos(directory, reference)


def test_a_split_rendered_from_other_arena_files_is_not_reopened(split_copy: Path, monkeypatch) -> None:
    """Frames of an older scene (before a rendering fix) must not be resumed into, or reused as,
    a split of the current one; nor a split written before the scene was recorded."""
    import navsuite.sim.model as model

    monkeypatch.setattr(model, "scene_digest", lambda arena: "another-scene")
    with pytest.raises(DatasetError, match="scene: stored '[0-9a-f]{16}', requested 'another-scene'"):
        collect_split(TASK, split_copy, samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    monkeypatch.undo()
    manifest_path = split_copy / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    del manifest["scene"]
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="scene: stored None"):
        collect_split(TASK, split_copy, samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)


def test_a_split_of_an_id_whose_registered_options_changed_is_not_reopened(split_copy: Path, monkeypatch) -> None:
    """An id keeps its name when the options it fixes change (MASH's eating rule for
    eat_all_disks_mash): its old frames must not be resumed into the new rules' split."""
    import navsuite.data.demos as demos

    spec = demos.task_spec(TASK)
    assert json.loads((split_copy / "manifest.json").read_text())["task_options"] == spec.kwargs == {}
    monkeypatch.setattr(demos, "task_spec", lambda task: dataclasses.replace(spec, kwargs={"eating": "mash"}))
    with pytest.raises(DatasetError, match="task_options: stored {}, requested {'eating': 'mash'}"):
        collect_split(TASK, split_copy, samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)


def test_a_scene_is_the_files_its_arena_is_built_from() -> None:
    """A split records the digest of its own arena's files only: the band's texture and light
    belong to follow the line, so changing them leaves the other tasks' datasets valid."""
    from navsuite.sim.model import ASSETS_DIR, arena_files, scene_digest

    def names(arena: str) -> set[str]:
        return {str(path.relative_to(ASSETS_DIR)) for path in arena_files(arena)}

    shared = {"common.xml", "robot.xml"}
    assert names("follow_line") == {"follow_line.xml", *shared, "flag.xml", "textures/hazard_stripes.png"}
    assert names("reach_flag") == {"reach_flag.xml", *shared, "flag.xml"}
    assert names("eat_all_disks") == {"eat_all_disks.xml", *shared}
    digests = {arena: scene_digest(arena) for arena in ("reach_flag", "follow_line", "reach_correct_object")}
    assert len(set(digests.values())) == 3 and all(len(d) == 16 for d in digests.values())
    assert task_spec("follow_line_mash").arena == "follow_line" and task_spec("grid5").arena is None


def test_noisy_demonstrations_are_their_own_dataset(tmp_path: Path) -> None:
    """Training demonstrations driven with random actions (``noise``) differ from the teacher's
    own, are reproducible whatever the number of workers, and a split of another noise is not
    reopened (that their labels are the teacher's is tested in test_rollout.py)."""
    noisy = collect_split(TASK, tmp_path / "noisy", samples=SAMPLES, seed=0, workers=2, env_kwargs=SMALL,
                          progress=False, noise=0.3)
    assert noisy["noise"] == 0.3
    again = collect_split(TASK, tmp_path / "again", samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL,
                          progress=False, noise=0.3)
    assert_same_demos(tmp_path / "again", tmp_path / "noisy")
    assert again["episodes"] == noisy["episodes"]
    clean = collect_split(TASK, tmp_path / "clean", samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    assert clean["noise"] == 0.0
    assert not np.array_equal(load_split(tmp_path / "clean").frames[:200], load_split(tmp_path / "noisy").frames[:200])
    with pytest.raises(DatasetError, match="noise: stored 0.3, requested 0.0"):
        collect_split(TASK, tmp_path / "noisy", samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    with pytest.raises(ValueError, match="noise must be a probability"):
        collect_split(TASK, tmp_path / "bad", samples=SAMPLES, seed=0, env_kwargs=SMALL, progress=False, noise=1.5)
    assert dataset_dir("data", "follow_line_mash", teacher="mash", noise=0.25) == Path("data/follow_line_mash-teacher=mash-noise=0.25")


def test_a_strided_split_keeps_every_kth_frame_of_more_episodes(tmp_path: Path) -> None:
    """``stride=K`` stores frames 0, K, 2K, … of each teacher episode with their labels, so the
    same samples span more episodes; it is part of the split's identity."""
    full = collect_split(TASK, tmp_path / "full", samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    thin = collect_split(TASK, tmp_path / "thin", samples=SAMPLES // 3, seed=0, workers=1, env_kwargs=SMALL,
                         progress=False, stride=3)
    assert thin["stride"] == 3 and full["stride"] == 1 and thin["samples"] == SAMPLES // 3
    first = full["episodes"][0]
    assert thin["episodes"][0]["samples"] == -(-first["samples"] // 3)  # ceil: the first frame is always kept
    dense, sparse = load_split(tmp_path / "full"), load_split(tmp_path / "thin")
    count = thin["episodes"][0]["samples"]
    np.testing.assert_array_equal(sparse.frames[:count], dense.frames[:first["samples"]:3])
    np.testing.assert_array_equal(sparse.actions[:count], dense.actions[:first["samples"]:3])
    assert len(thin["episodes"]) >= len(full["episodes"]) - 1  # a third of the samples, (nearly) as many episodes
    with pytest.raises(DatasetError, match="stride: stored 3, requested 1"):
        collect_split(TASK, tmp_path / "thin", samples=SAMPLES // 3, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    with pytest.raises(ValueError, match="stride must be an integer >= 1"):
        collect_split(TASK, tmp_path / "bad", samples=SAMPLES, seed=0, env_kwargs=SMALL, progress=False, stride=0)
    assert dataset_dir("data", "follow_line_mash", noise=0.25, stride=4) == Path("data/follow_line_mash-noise=0.25-stride=4")


def test_resume_rerecords_a_missing_episode_file(split_copy: Path, reference: Path, caplog) -> None:
    episode_path(split_copy, 1).unlink()
    (split_copy / ".tmp-leftover.npz").write_bytes(b"half a write")
    with caplog.at_level(logging.WARNING, logger="navsuite.data.demos"):
        collect_split(TASK, split_copy, samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    assert "missing" in caplog.text
    assert not list(split_copy.glob(".tmp-*"))
    assert_same_demos(split_copy, reference)


def test_growing_a_split_rerecords_the_cut_episode(reference: Path, tmp_path: Path) -> None:
    directory = tmp_path / "train"
    small = collect_split(TASK, directory, samples=60, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    assert small["complete"] and small["episodes"][-1]["partial"]
    collect_split(TASK, directory, samples=SAMPLES, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    assert_same_demos(directory, reference)
    with pytest.raises(ValueError, match="more than the requested"):
        collect_split(TASK, directory, samples=60, seed=0, workers=1, env_kwargs=SMALL, progress=False)


def test_complete_split_is_returned_without_collecting(split_copy: Path, monkeypatch) -> None:
    def no_collection(*args, **kwargs):
        raise AssertionError("a complete split must not be collected again")

    monkeypatch.setattr(demos_module, "teacher_episodes", no_collection)
    manifest = collect_split(TASK, split_copy, samples=SAMPLES, seed=0, env_kwargs=SMALL, progress=False)
    assert manifest == load_split(split_copy).manifest


# -- errors -----------------------------------------------------------------------------------


def test_truncated_episode_file_is_named(split_copy: Path) -> None:
    path = episode_path(split_copy, 1)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DatasetError, match=str(path)):
        load_split(split_copy)


def test_missing_key_is_named(split_copy: Path) -> None:
    path = rewritten_in_place(split_copy, 0)
    with np.load(path) as archive:
        np.savez_compressed(path, frames=archive["frames"], actions=archive["actions"])
    with pytest.raises(DatasetError, match=f"{path}.*keys"):
        load_split(split_copy)


def test_frames_actions_length_mismatch_is_named(split_copy: Path) -> None:
    path = rewritten_in_place(split_copy, 0)
    with np.load(path) as archive:
        np.savez_compressed(path, frames=archive["frames"], actions=archive["actions"][:-1], seed=archive["seed"])
    with pytest.raises(DatasetError, match=f"{path}.*actions"):
        load_split(split_copy)


def test_manifest_sample_count_mismatch_is_named(split_copy: Path) -> None:
    manifest_path = split_copy / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["episodes"][0]["samples"] += 1
    manifest["samples"] += 1
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=f"{episode_path(split_copy, 0)}.*the manifest says"):
        load_split(split_copy)
    manifest["samples"] += 1
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=f"{manifest_path}.*manifest says"):
        load_split(split_copy)


def test_missing_files_are_named(split_copy: Path, tmp_path: Path) -> None:
    path = episode_path(split_copy, 0)
    path.unlink()
    with pytest.raises(DatasetError, match=f"{path}.*missing"):
        load_split(split_copy)
    with pytest.raises(DatasetError, match=str(tmp_path / "nowhere" / "manifest.json")):
        load_split(tmp_path / "nowhere")
    (split_copy / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="unreadable manifest"):
        load_split(split_copy)


def test_reopening_with_different_settings_raises(split_copy: Path) -> None:
    with pytest.raises(DatasetError, match="env_kwargs"):
        collect_split(TASK, split_copy, samples=SAMPLES, seed=0, env_kwargs={"width": 48, "height": 36})
    with pytest.raises(DatasetError, match="seed_base"):
        collect_split(TASK, split_copy, samples=SAMPLES, seed=5, env_kwargs=SMALL)
    with pytest.raises(DatasetError, match="task"):
        collect_split("follow_line", split_copy, samples=SAMPLES, seed=0, env_kwargs=SMALL)
    with pytest.raises(DatasetError, match="image_shape"):
        SplitWriter(
            split_copy, task=TASK, split="train", seed_base=0, target_samples=SAMPLES, env_kwargs=SMALL,
            image_shape=(30, 40, 3), action_names=["GO_FORWARD", "TURN_LEFT", "TURN_RIGHT"],
        )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"samples": 0}, "samples must be"),
        ({"workers": 0}, "workers must be"),
        ({"seed": -1}, "seed must be"),
        ({"task": "reach_the_moon"}, "unknown task"),
        ({"env_kwargs": {"width": object()}}, "JSON-serialisable"),
    ],
)
def test_bad_arguments_raise(tmp_path: Path, kwargs: dict, message: str) -> None:
    arguments = {"task": TASK, "samples": 10, "seed": 0, "workers": 1, "env_kwargs": SMALL, **kwargs}
    with pytest.raises(ValueError, match=message):
        collect_split(arguments.pop("task"), tmp_path / "train", **arguments)


# -- train/test splits ------------------------------------------------------------------------


def test_collect_demos_uses_disjoint_seed_ranges(tmp_path: Path) -> None:
    manifests = collect_demos(
        TASK, tmp_path, samples=60, test_samples=40, workers=1, env_kwargs=SMALL, progress=False
    )
    train, test = load_split(tmp_path / "train"), load_split(tmp_path / "test")
    assert len(train) == 60 and len(test) == 40
    assert manifests["test"]["seed_base"] == TEST_SEED_BASE and manifests["test"]["split"] == "test"
    assert {seed_range_of(int(s)) for s in train.seeds} == {"train"}
    assert {seed_range_of(int(s)) for s in test.seeds} == {"test"}
    both = load_splits([tmp_path / "train", tmp_path / "test"])
    assert len(both) == 100 and [s["manifest"]["split"] for s in both.manifest["splits"]] == ["train", "test"]
    np.testing.assert_array_equal(both.frames[60:], test.frames)


def test_overlapping_seed_ranges_raise(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="overlap"):
        collect_demos(TASK, tmp_path, samples=60, test_samples=60, seed=0, test_seed=59, env_kwargs=SMALL)
    assert not (tmp_path / "train").exists()


def test_load_splits_requires_the_same_image_shape(reference: Path, tmp_path: Path) -> None:
    collect_split("grid5", tmp_path / "grid", samples=7, seed=0, workers=1, progress=False)
    with pytest.raises(DatasetError, match="image_shape"):
        load_splits([reference, tmp_path / "grid"])


# -- the writer on its own (as active learning uses it) ---------------------------------------


def test_writer_checks_order_and_target_and_keeps_extra(tmp_path: Path) -> None:
    writer = SplitWriter(
        tmp_path / "round1", task="grid5", split="active", seed_base=10, target_samples=5, env_kwargs={},
        image_shape=(2, 2, 1), action_names=["a", "b"], extra={"round": 1},
    )
    frames = np.zeros((3, 2, 2, 1), np.uint8)
    writer.add_episode(11, frames, [0, 1, 1])
    with pytest.raises(ValueError, match="seed order"):
        writer.add_episode(11, frames[:2], [0, 1])
    with pytest.raises(ValueError, match="exceed the target"):
        writer.add_episode(12, frames, [0, 1, 0])
    with pytest.raises(ValueError, match="actions must be"):
        writer.add_episode(12, frames[:2], [0, 2])
    with pytest.raises(ValueError, match="frames must be"):
        writer.add_episode(12, frames[:2].astype(np.float32), [0, 1])
    with pytest.raises(ValueError, match="cannot finish"):
        writer.finish()
    writer.add_episode(14, frames[:2], [1, 0])
    manifest = writer.finish()
    assert manifest["extra"] == {"round": 1} and [e["seed"] for e in manifest["episodes"]] == [11, 14]
    demos = load_split(tmp_path / "round1")
    assert demos.seeds.tolist() == [11, 11, 11, 14, 14] and demos.actions.tolist() == [0, 1, 1, 1, 0]


# -- per-step outcomes ----------------------------------------------------------------------------


def test_each_sample_stores_the_outcome_of_the_step_taken_from_it(reference: Path) -> None:
    """Rewards, terminations and time limits travel with the frames (offline RL, DQfD): each
    episode's rewards add up to its score, and it ends where its last step ended it."""
    demos = load_split(reference)
    assert demos.rewards.dtype == np.float32 and demos.terminated.dtype == bool == demos.truncated.dtype
    env = make_env(TASK, **SMALL)
    for seed in np.unique(demos.seeds)[:-1]:  # the last episode is cut to the sample count
        mine = demos.seeds == seed
        from navsuite.rollout import TeacherPolicy, run_episode

        episode = run_episode(env, TeacherPolicy(), seed=int(seed))
        assert demos.rewards[mine].sum() == pytest.approx(episode.score)
        ended = np.flatnonzero(demos.terminated[mine] | demos.truncated[mine])
        assert list(ended) == [episode.steps - 1], "the step from the next-to-last frame ends it"
        assert bool(demos.terminated[mine][-2]) == (episode.end != "truncated")
        assert demos.rewards[mine][-1] == 0.0, "no step is taken from the final observation"


def test_files_written_before_outcomes_still_load(split_copy: Path) -> None:
    path = rewritten_in_place(split_copy, 0)
    with np.load(path) as archive:
        np.savez_compressed(path, frames=archive["frames"], actions=archive["actions"], seed=archive["seed"])
    demos = load_split(split_copy)
    assert len(demos) == SAMPLES and demos.rewards is None


def test_each_variant_of_a_task_has_its_own_default_dataset_directory() -> None:
    options = ((), (2,), (1, "mash"), (2, "mash"))
    assert [dataset_dir("data", "follow_line_mash", *option).as_posix() for option in options] == [
        "data/follow_line_mash", "data/follow_line_mash-stack2", "data/follow_line_mash-teacher=mash",
        "data/follow_line_mash-stack2-teacher=mash"]
    assert dataset_dir("data", "reach_flag", action_repeat=5) == Path("data/reach_flag-repeat=5")
    assert dataset_dir("data", "reach_flag", stride=4, action_repeat=1) == Path("data/reach_flag-stride=4")
