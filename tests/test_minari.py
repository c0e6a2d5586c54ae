"""The Minari export (``navsuite demos --export minari``): a round trip through Minari gives back
the stored frames, actions and outcomes, the recovered env is the one the data came from, and a
split that does not replay is refused rather than exported."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from navsuite.cli import main
from navsuite.data import DatasetError, SplitWriter, load_split
from navsuite.data.demos import split_episodes
from navsuite.data.minari_export import export_minari

minari = pytest.importorskip("minari")
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning:minari")

@pytest.fixture(autouse=True)
def minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


def _demos(tmp_path: Path, task: str, samples: int, *extra: str) -> tuple[Path, str]:
    out = tmp_path / task
    args = ["demos", "--task", task, "--samples", str(samples), "--test-samples", "8", "--seed", "1000",
            "--test-seed", "900000", "--workers", "1", "--out", str(out), *extra]
    assert main(args) == 0
    return out, f"navsuite/{task}"


@pytest.mark.parametrize("task,samples", [("grid5", 40), ("reach_flag", 90)])
def test_a_split_round_trips_through_minari(tmp_path, capsys, task, samples):
    out, namespace = _demos(tmp_path, task, samples, "--export", "minari")
    printed = capsys.readouterr().out
    assert f"train: Minari dataset {namespace}/train-v0" in printed and f"{namespace}/test-v0" in printed
    stored = load_split(out / "train")
    dataset = minari.load_dataset(f"{namespace}/train-v0")
    episodes = list(dataset.iterate_episodes())
    assert dataset.total_episodes == len(stored.manifest["episodes"]) == len(episodes)

    offset = 0
    for entry, episode in zip(stored.manifest["episodes"], episodes):
        samples_here = entry["samples"]
        frames = stored.frames[offset:offset + samples_here]
        actions = stored.actions[offset:offset + samples_here]
        steps = len(episode.actions)
        assert episode.observations.shape == (steps + 1, *stored.manifest["image_shape"])
        assert episode.observations.dtype == np.uint8
        np.testing.assert_array_equal(episode.observations[:samples_here], frames[:steps + 1])
        np.testing.assert_array_equal(episode.actions, actions[:steps])
        np.testing.assert_allclose(episode.rewards, stored.rewards[offset:offset + steps])
        np.testing.assert_array_equal(episode.terminations, stored.terminated[offset:offset + steps])
        if entry["partial"]:
            assert episode.truncations[-1] and not episode.terminations[-1]  # cut by the sample target
        else:
            assert episode.terminations[-1], "every full teacher episode here reaches its goal"
        assert next(iter(dataset.storage.get_episode_metadata([episode.id])))["seed"] == entry["seed"]
        offset += samples_here
    assert stored.manifest["episodes"][-1]["partial"], "the sizes above cut the last episode"

    env = dataset.recover_environment()
    assert env.spec.kwargs["max_episode_frames"] == env.spec.max_episode_steps
    observation, _ = env.reset(seed=stored.manifest["episodes"][0]["seed"])
    np.testing.assert_array_equal(observation, stored.frames[0])
    assert "teacher_action" in env.step(int(stored.actions[0]))[4]
    evaluation = dataset.recover_environment(eval_env=True)
    assert evaluation.spec.kwargs["privileged"] is False
    assert "teacher_action" not in evaluation.reset(seed=0)[1]


def test_files_without_outcomes_export_the_same(tmp_path):
    out, _ = _demos(tmp_path, "grid5", 30)
    manifest, episodes = split_episodes(out / "train")
    old = SplitWriter(tmp_path / "old", task="grid5", split="train", seed_base=manifest["seed_base"],
                      target_samples=manifest["samples"], env_kwargs={}, image_shape=manifest["image_shape"],
                      action_names=manifest["action_names"])
    for episode in episodes:
        old.add_episode(episode.seed, episode.frames, episode.actions, partial=episode.partial)
    old.finish()
    assert load_split(tmp_path / "old").rewards is None
    new, older = (list(export_minari(path, f"navsuite/{name}-v0", progress=False).iterate_episodes())
                  for path, name in ((out / "train", "new"), (tmp_path / "old", "old")))
    for first, second in zip(new, older, strict=True):
        for field in ("observations", "actions", "rewards", "terminations", "truncations"):
            np.testing.assert_array_equal(getattr(first, field), getattr(second, field))


def test_a_split_that_does_not_replay_is_refused(tmp_path):
    """Labels that are not the actions taken (as in an active-learning split) diverge on replay."""
    out, _ = _demos(tmp_path, "grid5", 20)
    manifest, episodes = split_episodes(out / "train")
    episode = next(episodes)
    actions = episode.actions.copy()
    actions[1] = (actions[1] + 1) % len(manifest["action_names"])
    writer = SplitWriter(tmp_path / "relabelled", task="grid5", split="active", seed_base=episode.seed,
                         target_samples=len(actions), env_kwargs={}, image_shape=manifest["image_shape"],
                         action_names=manifest["action_names"])
    writer.add_episode(episode.seed, episode.frames, actions)
    writer.finish()
    with pytest.raises(DatasetError, match=r"replaying episode \d+: the observation at step 2 differs"):
        export_minari(tmp_path / "relabelled", "navsuite/relabelled-v0", progress=False)
    assert "navsuite/relabelled-v0" not in minari.list_local_datasets()


def test_an_existing_dataset_is_not_overwritten(tmp_path, capsys):
    out, _ = _demos(tmp_path, "grid5", 10)
    export_minari(out / "train", "navsuite/once-v0", progress=False)
    with pytest.raises(ValueError, match="exists already"):
        export_minari(out / "train", "navsuite/once-v0", progress=False)
    assert main(["demos", "--task", "grid5", "--samples", "10", "--test-samples", "8", "--seed", "1000",
                 "--test-seed", "900000", "--out", str(out), "--export", "minari",
                 "--minari-namespace", "navsuite"]) == 0
    assert main(["demos", "--task", "grid5", "--samples", "10", "--test-samples", "8", "--seed", "1000",
                 "--test-seed", "900000", "--out", str(out), "--export", "minari",
                 "--minari-namespace", "navsuite"]) == 2
    assert "exists already" in capsys.readouterr().err
