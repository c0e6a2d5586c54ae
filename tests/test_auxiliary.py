"""Privileged auxiliary targets (issue #20): the task says where each object stands in the frame,
demonstrations store it beside the teacher's action, and behavioural cloning can learn it through
a training-only head while the checkpoint stays a plain policy."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from navsuite.data import DatasetError, SplitWriter, collect_demos, load_dataset, load_split, load_splits
from navsuite.envs.registration import task_spec
from navsuite.learn.imitation import (BCConfig, Split, auxiliary_head_from_checkpoint, frame_weights, predict_auxiliary,
                                     train_bc, train_bc_on_dataset, train_epoch)
from navsuite.learn.nets import AuxiliaryHead, PolicyNet
from navsuite.learn.runs import load_checkpoint, policy_from_checkpoint
from navsuite.seeds import EVAL_SEED_BASE
from navsuite.tasks.reach_correct_object import BEARING_BINS, REVEAL_DISTANCE
from tests.conftest import SMALL, small_env

TASK = "reach_correct_object"


def test_bearing_bins_follow_each_object_across_the_field_of_view():
    """Facing an object puts it in the middle bin, the view's left edge in the last, its right
    edge in the first, and behind the robot in 0 (out of view); the distractor's bin is its own."""
    env = small_env(TASK)
    env.reset(seed=EVAL_SEED_BASE)
    task, data = env.unwrapped.task, env.unwrapped.data
    x, y, _ = task.robot.pose(data)
    half = task.view.half_fov
    to_trophy = math.atan2(task.trophy[1] - y, task.trophy[0] - x)
    for offset, expected in ((0.0, 1 + BEARING_BINS // 2), (0.95 * half, 1), (-0.95 * half, BEARING_BINS),
                             (math.pi, 0)):
        task.robot.set_pose(data, x, y, to_trophy + offset)  # the trophy at -offset from the heading
        mujoco.mj_forward(env.unwrapped.model, data)
        assert task.auxiliary_targets(data)[0] == expected, offset
    info = env.step(1)[-1]
    assert len(info["auxiliary_targets"]) == 3 and all(0 <= t <= BEARING_BINS for t in info["auxiliary_targets"])


def test_the_close_target_names_the_object_in_view_within_recognising_distance():
    """0 with neither pedestal in view within REVEAL_DISTANCE, 1 facing the trophy that close,
    2 facing the distractor that close; farther away, 0 again."""
    env = small_env(TASK)
    env.reset(seed=EVAL_SEED_BASE)
    task, data, model = env.unwrapped.task, env.unwrapped.data, env.unwrapped.model
    for kind, (xy, other) in enumerate(((task.trophy, task.distractor), (task.distractor, task.trophy)), 1):
        away = (xy - other) / np.linalg.norm(xy - other)  # stand on the far side, the other one behind
        for gap, expected in ((0.8 * REVEAL_DISTANCE, kind), (1.5 * REVEAL_DISTANCE, 0)):
            x, y = xy + gap * away
            task.robot.set_pose(data, float(x), float(y), math.atan2(-away[1], -away[0]))
            mujoco.mj_forward(model, data)
            assert task.auxiliary_targets(data)[2] == expected, (kind, gap)


def test_only_privileged_envs_of_tasks_with_targets_report_them():
    assert "auxiliary_targets" not in small_env(TASK, privileged=False).reset(seed=EVAL_SEED_BASE)[1]
    assert "auxiliary_targets" not in small_env("reach_flag").reset(seed=EVAL_SEED_BASE)[1]
    # The spec knows them without building an env (a remote env's collection needs that).
    assert task_spec(TASK).auxiliary_classes == (BEARING_BINS + 1, BEARING_BINS + 1, 3)
    assert task_spec("reach_flag").auxiliary_classes == () == task_spec("grid5").auxiliary_classes


def test_demonstrations_store_the_targets_and_refuse_bad_ones(tmp_path):
    collect_demos(TASK, tmp_path / "data", samples=120, test_samples=40, env_kwargs=SMALL, workers=1, progress=False)
    train, test = load_dataset(tmp_path / "data", TASK)
    assert train.auxiliary.shape == (120, 3) and train.auxiliary_classes == (BEARING_BINS + 1, BEARING_BINS + 1, 3)
    assert test.auxiliary.shape == (40, 3)
    assert (train.auxiliary[:, 0] > 0).any(), "the trophy is in view somewhere along a teacher episode"
    both = load_splits([tmp_path / "data" / "train", tmp_path / "data" / "test"])
    assert both.auxiliary.shape == (160, 3) and both.auxiliary_classes == train.auxiliary_classes
    with pytest.raises(DatasetError, match="auxiliary_classes: stored"):  # targets of another definition
        SplitWriter(tmp_path / "data" / "train", task=TASK, split="train", seed_base=0, target_samples=120,
                    env_kwargs=SMALL, image_shape=(30, 40, 1), action_names=("GO_FORWARD", "TURN_LEFT", "TURN_RIGHT"),
                    auxiliary_classes=(6, 6))

    plain = collect_demos("reach_flag", tmp_path / "flag", samples=30, test_samples=10, env_kwargs=SMALL, workers=1,
                          progress=False)
    assert "auxiliary_classes" not in plain["train"] and load_split(tmp_path / "flag" / "train").auxiliary is None

    writer = SplitWriter(tmp_path / "bad", task=TASK, split="train", seed_base=0, target_samples=4, env_kwargs={},
                         image_shape=(30, 40, 1), action_names=("a", "b", "c"), auxiliary_classes=(6, 6))
    frames, actions = np.zeros((2, 30, 40, 1), np.uint8), np.zeros(2, np.int64)
    with pytest.raises(ValueError, match="auxiliary targets must be"):
        writer.add_episode(0, frames, actions, auxiliary=np.array([[0, 6], [0, 0]]))
    writer.add_episode(0, frames, actions, auxiliary=np.array([[0, 5], [1, 0]]))
    entry = writer.episodes[0]
    np.savez_compressed(tmp_path / "bad" / entry["file"], frames=frames, actions=actions, seed=np.int64(0),
                        auxiliary=np.zeros((2, 3), np.int64))
    manifest = (tmp_path / "bad" / "manifest.json")
    manifest.write_text(manifest.read_text().replace(f'"sha256": "{entry["sha256"]}"', '"sha256": null'))
    with pytest.raises(DatasetError, match="auxiliary targets are int64"):
        load_split(tmp_path / "bad", require_complete=False)


def _located_split(n: int, seed: int) -> Split:
    """Frames with a bright square in one of three columns: the action says nothing of it, the
    one auxiliary target says which column."""
    rng = np.random.default_rng(seed)
    where = rng.integers(3, size=n)
    frames = rng.integers(0, 40, size=(n, 30, 40, 1), dtype=np.uint8)
    for i, column in enumerate(where):
        frames[i, 10:20, 3 + 13 * column : 11 + 13 * column] = 250
    return Split.from_arrays(frames, rng.integers(3, size=n), where[:, None], (3,))


def test_the_auxiliary_head_learns_its_target_and_stays_out_of_the_policy(tmp_path):
    train, test = _located_split(600, 0), _located_split(200, 1)
    config = BCConfig(task=TASK, net="fast", epochs=3, lr=1e-3, threads=1, run_root=str(tmp_path / "a"),
                      auxiliary_weight=1.0)
    run = train_bc(config, train, test, progress=False)
    state = load_checkpoint(run)
    assert state["metrics"]["test_auxiliary_error"] < 0.1, "the head finds the square (chance: 67 % wrong)"
    net, _ = policy_from_checkpoint(run)  # a plain PolicyNet: the head is not part of the policy
    assert not any(key.startswith("auxiliary") for key in state["model"])
    assert isinstance(net, PolicyNet) and net(test.frames[:4]).shape == (4, 3)
    net, head = auxiliary_head_from_checkpoint(run)
    assert float((predict_auxiliary(net, head, test.frames) == test.auxiliary).float().mean()) > 0.9

    # Resuming restores the head as well: two epochs, then a third, equal three at once.
    short = BCConfig(**{**config.__dict__, "epochs": 2, "run_root": str(tmp_path / "b")})
    resumed = train_bc(config, train, test, resume=train_bc(short, train, test, progress=False), progress=False)
    for key, value in load_checkpoint(resumed)["auxiliary_head"].items():
        torch.testing.assert_close(value, state["auxiliary_head"][key])


def test_an_auxiliary_weight_needs_targets_in_the_data(tmp_path):
    plain = Split.from_arrays(np.zeros((8, 30, 40, 1), np.uint8), np.zeros(8, np.int64))
    config = BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(tmp_path), auxiliary_weight=0.5)
    with pytest.raises(ValueError, match="needs auxiliary targets"):
        train_bc(config, plain, plain, progress=False)
    with pytest.raises(ValueError, match="auxiliary_weight must be >= 0"):
        BCConfig(task="reach_flag", auxiliary_weight=-1.0)
    with pytest.raises(ValueError, match="at least two classes"):
        AuxiliaryHead(16, (1,))
    without = train_bc(BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(tmp_path)), plain, plain,
                       progress=False)
    with pytest.raises(ValueError, match="trained without auxiliary targets"):
        auxiliary_head_from_checkpoint(without)


def test_training_on_recorded_targets_end_to_end(tmp_path):
    collect_demos(TASK, tmp_path / "data", samples=150, test_samples=50, env_kwargs=SMALL, workers=1, progress=False)
    config = BCConfig(task=TASK, net="fast", epochs=1, threads=1, run_root=str(tmp_path / "runs"), auxiliary_weight=1.0)
    run = train_bc_on_dataset(config, tmp_path / "data")
    assert 0.0 <= load_checkpoint(run)["metrics"]["test_auxiliary_error"] <= 1.0


def test_a_run_may_learn_some_of_the_targets(tmp_path):
    """``auxiliary_targets`` picks targets by index: the head is sized for those alone, and an
    index the data does not hold is refused."""
    located = _located_split(200, 0)
    two = Split.from_arrays(located.frames.numpy(), located.actions.numpy(),
                            np.concatenate([np.zeros((200, 1), np.int64), located.auxiliary.numpy()], axis=1), (2, 3))
    config = BCConfig(task=TASK, net="fast", epochs=1, threads=1, run_root=str(tmp_path), auxiliary_weight=1.0,
                      auxiliary_targets=("1",))  # as the command line passes it
    assert config.auxiliary_targets == (1,)
    _, head = auxiliary_head_from_checkpoint(train_bc(config, two, two, progress=False))
    assert head.classes == (3,)
    with pytest.raises(ValueError, match=r"auxiliary_targets \[2\] out of range"):
        train_bc(BCConfig(**{**config.__dict__, "auxiliary_targets": (2,)}), two, two, progress=False)


def test_balancing_a_target_gives_each_of_its_classes_an_equal_share_of_the_action_loss(tmp_path):
    """``balance_target``: a frame of a class that holds n of the N frames weighs N / (K n), so the
    rare frames (on reach the correct object, the teacher turning away from a nearby distractor)
    count as much in sum as the common ones; the loss trained on is the weighted mean of the
    frames' cross-entropies."""
    rng = np.random.default_rng(0)
    where = np.array([0] * 60 + [1] * 30 + [2] * 10)
    split = Split.from_arrays(rng.integers(0, 255, size=(100, 30, 40, 1), dtype=np.uint8), rng.integers(3, size=100),
                              np.stack([where, np.zeros(100, np.int64)], axis=1), (3, 2))
    config = BCConfig(task=TASK, net="fast", epochs=1, threads=1, run_root=str(tmp_path), balance_target=0)
    weights = frame_weights(config, split)
    assert torch.allclose(weights[[0, 60, 90]], torch.tensor([100 / 180, 100 / 90, 100 / 30]))
    for kind in range(3):  # each class's share of the total weight is a third
        assert float(weights[torch.from_numpy(where == kind)].sum()) == pytest.approx(100 / 3)
    assert frame_weights(BCConfig(task=TASK), split) is None, "no target named: every frame weighs the same"

    torch.manual_seed(0)
    net = PolicyNet("fast", (30, 40, 1), 3)
    with torch.no_grad():
        per_frame = torch.nn.functional.cross_entropy(net(split.frames), split.actions, reduction="none")
    optimizer = torch.optim.SGD(net.parameters(), lr=0.0)
    loss, _, _ = train_epoch(net, optimizer, split, 100, torch.Generator().manual_seed(0), frame_weights=weights)
    assert loss == pytest.approx(float((per_frame * weights).sum() / weights.sum()), rel=1e-5)
    assert loss != pytest.approx(float(per_frame.mean()), rel=1e-5)

    with pytest.raises(ValueError, match="balance_target 2 out of range"):
        train_bc(BCConfig(**{**config.__dict__, "balance_target": 2}), split, split, progress=False)
    plain = Split.from_arrays(split.frames.numpy(), split.actions.numpy())
    with pytest.raises(ValueError, match="needs auxiliary targets"):
        train_bc(config, plain, plain, progress=False)
    with pytest.raises(ValueError, match="balance_target must be"):
        BCConfig(task=TASK, balance_target=-1)


def test_a_bearing_slice_mirrors_to_the_slice_on_the_other_side() -> None:
    """``auxiliary_mirrors``: an object at bearing a falls in the slice that the table maps the
    slice of -a to (BCConfig.mirror trains on mirrored frames with these targets)."""
    env = small_env("reach_correct_object")
    task = env.unwrapped.task
    table = task.auxiliary_mirrors[0]
    half = task.view.half_fov
    for angle in (np.arange(-60, 60) + 0.5) * 0.02 * half:  # none on a slice's edge
        assert table[task._bearing_bin(angle)] == task._bearing_bin(-angle), angle
    assert task.auxiliary_mirrors[2] == (0, 1, 2)  # which object is close does not change sides


def test_active_rounds_record_the_targets_and_fine_tune_with_the_initial_loss(tmp_path, monkeypatch):
    """A student trained with the auxiliary head (and balanced frames) is fine-tuned by each
    active round with the same loss: the queried frames carry their targets, the round's config
    inherits the loss options, and the head starts from the initial policy's (a vanishing
    learning rate leaves it as it was)."""
    import navsuite.learn.active as active
    from navsuite.learn.active import ActiveConfig, train_active

    data = tmp_path / "data"
    collect_demos(TASK, data, samples=150, test_samples=50, env_kwargs=SMALL, workers=1, progress=False)
    config = BCConfig(task=TASK, net="fast", epochs=1, threads=1, run_root=str(tmp_path / "runs"), env_kwargs=SMALL,
                      auxiliary_weight=0.5, balance_target=2)
    init = train_bc_on_dataset(config, data) / "checkpoints" / "last.pt"
    seen = {}
    original = active.train_bc

    def spy(bc, train, test, **kwargs):
        seen["config"], seen["train"] = bc, train
        return original(bc, train, test, **kwargs)

    monkeypatch.setattr(active, "train_bc", spy)
    run = train_active(ActiveConfig(task=TASK, init_checkpoint=str(init), data_dir=str(data), budget=0.1, query="dagger",
                                    epochs=1, lr=1e-12, workers=1, run_root=str(tmp_path / "active"), env_kwargs=SMALL))
    samples = load_split(run / "round_1" / "samples")
    assert samples.auxiliary is not None and samples.auxiliary.shape == (len(samples), 3)
    assert (seen["config"].auxiliary_weight, seen["config"].balance_target) == (0.5, 2)
    assert seen["train"].auxiliary is not None and len(seen["train"]) == 150 + len(samples)
    before = load_checkpoint(init)["auxiliary_head"]
    after = load_checkpoint(run / "round_1" / "train" / "checkpoints" / "last.pt")["auxiliary_head"]
    for key in before:
        torch.testing.assert_close(before[key], after[key], atol=1e-6, rtol=0)
