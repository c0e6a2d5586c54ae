"""Observations of the last k frames (``make_env(..., frame_stack=k)``): what the stack holds, and
that a stacked dataset's policy is trained and evaluated in the stacked env without being told."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import SMALL, small_env
from navsuite.data import collect_demos, load_split
from navsuite.eval.evaluate import evaluate
from navsuite.learn.imitation import BCConfig, Split, train_bc
from navsuite.learn.runs import load_card


def test_stack_holds_the_last_frames_oldest_first() -> None:
    single, stacked = small_env("follow_line"), small_env("follow_line", frame_stack=3)
    frames = [single.reset(seed=7)[0]]
    observation, _ = stacked.reset(seed=7)
    assert stacked.observation_space.shape == (30, 40, 3) and observation.shape == (30, 40, 3)
    assert all(np.array_equal(observation[..., i], frames[0][..., 0]) for i in range(3))  # the reset frame repeated
    for action in (1, 1, 0, 2):
        frames.append(single.step(action)[0])
        observation = stacked.step(action)[0]
        expected = np.concatenate([frames[max(0, len(frames) - 3 + i)] for i in range(3)], axis=-1)
        assert np.array_equal(observation, expected)
    assert stacked.observation_space.contains(observation)


@pytest.mark.parametrize("frames", [0, -1, 1.5, True])
def test_frame_stack_rejects_what_is_not_a_count(frames) -> None:
    with pytest.raises(ValueError, match="frame_stack must be an integer >= 1"):
        small_env("reach_flag", frame_stack=frames)


def test_frame_stack_of_one_is_the_plain_env() -> None:
    assert small_env("reach_flag", frame_stack=1).observation_space.shape == (30, 40, 1)


def test_stacked_dataset_trains_and_evaluates_in_its_own_env(tmp_path) -> None:
    kwargs = {**SMALL, "frame_stack": 2}
    collect_demos("reach_flag", tmp_path / "data", samples=200, test_samples=60, env_kwargs=kwargs, progress=False)
    train, test = load_split(tmp_path / "data" / "train"), load_split(tmp_path / "data" / "test")
    assert train.frames.shape == (200, 30, 40, 2) and train.manifest["env_kwargs"] == kwargs
    assert not np.array_equal(train.frames[5, ..., 0], train.frames[5, ..., 1])  # two different moments
    config = BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(tmp_path / "runs"),
                      env_kwargs=train.manifest["env_kwargs"], action_names=tuple(train.manifest["action_names"]))
    run = train_bc(config, Split.from_arrays(train.frames, train.actions), Split.from_arrays(test.frames, test.actions),
                   progress=False)
    assert load_card(run).obs_shape == (30, 40, 2)
    # No env_kwargs: the evaluator builds the env the checkpoint was trained in (a one-frame env
    # would not fit the network's two input channels).
    report = evaluate("reach_flag", str(run), episodes=2, workers=1, progress=False)
    assert report["env_kwargs"] == kwargs and report["results"]["1.0"]["episodes"] == 2
