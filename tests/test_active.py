"""Active learning: the corrected query rule, a tiny round that keeps the demonstrations and
starts from the previous weights, and resume after an interrupted round."""
from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from navsuite.data import collect_demos, load_split
from navsuite.learn.active import ActiveConfig, ActivePolicy, Rule, should_query, train_active
from navsuite.learn.imitation import BCConfig, Split, train_bc
from navsuite.learn.runs import load_card, load_checkpoint
from tests.conftest import SMALL


def test_uniform_distribution_queries_one_hot_does_not():
    assert should_query(np.array([1 / 3, 1 / 3, 1 / 3]), beta=1.0)
    assert not should_query(np.array([1.0, 0.0, 0.0]), beta=1.0)
    assert not should_query(np.array([0.5, 0.5, 0.0]), beta=1.0)  # exactly 1 bit is not above 1 bit
    assert should_query(np.array([0.5, 0.5, 0.0]), beta=0.99)


def test_rules():
    rng = np.random.default_rng(0)
    sure, unsure = np.array([0.98, 0.01, 0.01]), np.array([0.4, 0.3, 0.3])
    entropy = Rule("entropy", beta=0.5)
    assert entropy.decide(unsure, rng) == (True, True) and entropy.decide(sure, rng) == (False, False)
    random_rule = Rule("random", rate=0.25)
    decisions = [random_rule.decide(sure, rng) for _ in range(4000)]
    assert all(label == acts for label, acts in decisions)
    assert 0.2 < np.mean([label for label, _ in decisions]) < 0.3
    dagger = Rule("dagger", teacher_control=0.5)
    decisions = [dagger.decide(sure, rng) for _ in range(4000)]
    assert all(label for label, _ in decisions) and 0.45 < np.mean([acts for _, acts in decisions]) < 0.55
    with pytest.raises(ValueError, match="query must be one of"):
        ActiveConfig(task="reach_flag", init_checkpoint="x", data_dir="d", query="margin")


@pytest.fixture(scope="module")
def demos_and_policy(tmp_path_factory):
    root = tmp_path_factory.mktemp("active")
    data = root / "data"
    collect_demos("reach_flag", data, samples=200, test_samples=100, env_kwargs=SMALL, progress=False)
    train, test = load_split(data / "train"), load_split(data / "test")
    config = BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(root / "runs"),
                      env_kwargs=SMALL, action_names=tuple(train.manifest["action_names"]))
    run = train_bc(config, Split.from_arrays(train.frames, train.actions), Split.from_arrays(test.frames, test.actions),
                   progress=False)
    return root, data, str(run / "checkpoints" / "last.pt")


@pytest.mark.parametrize("query", ["entropy", "random", "dagger"])
def test_round_collects_budget_and_fine_tunes_on_the_union(demos_and_policy, query, monkeypatch):
    root, data, init = demos_and_policy
    seen = {}
    import navsuite.learn.active as active

    original = active.train_bc

    def spy(config, train, test, **kwargs):
        seen["samples"], seen["init"] = len(train), config.init_checkpoint
        return original(config, train, test, **kwargs)

    monkeypatch.setattr(active, "train_bc", spy)
    config = ActiveConfig(task="reach_flag", init_checkpoint=init, data_dir=str(data), budget=0.1, query=query,
                          beta=0.0 if query == "entropy" else None, epochs=1, workers=1,
                          run_root=str(root / query), env_kwargs=SMALL)
    run = train_active(config)
    samples = load_split(run / "round_1" / "samples")
    assert len(samples) == 20  # 10 % of 200 demonstrations
    assert samples.seeds.min() >= active.ACTIVE_SEED_BASE
    assert seen == {"samples": 220, "init": init}  # demonstrations kept, previous weights
    row = next(csv.DictReader((run / "metrics.csv").open()))
    assert row["query"] == query and float(row["query_rate"]) > 0
    assert load_card(run).algo == "active"


def test_fine_tuning_starts_from_the_previous_weights(demos_and_policy):
    root, data, init = demos_and_policy
    config = ActiveConfig(task="reach_flag", init_checkpoint=init, data_dir=str(data), budget=0.05, beta=0.0,
                          epochs=1, lr=1e-12, workers=1, run_root=str(root / "tiny-lr"), env_kwargs=SMALL)
    run = train_active(config)
    before, after = load_checkpoint(init)["model"], load_checkpoint(run)["model"]
    for key in before:  # with a vanishing learning rate, the weights are the initial policy's
        torch.testing.assert_close(before[key], after[key], atol=1e-6, rtol=0)


def test_resume_after_an_interrupted_round(demos_and_policy):
    root, data, init = demos_and_policy
    config = ActiveConfig(task="reach_flag", init_checkpoint=init, data_dir=str(data), budget=0.1, beta=0.0,
                          epochs=1, workers=1, run_root=str(root / "resume"), env_kwargs=SMALL)
    run = train_active(config)
    reference = load_split(run / "round_1" / "samples")
    # Interrupt: drop the fine-tuned model and the last stored episode, as a crash mid-round would.
    import shutil

    from navsuite.data import SplitWriter

    shutil.rmtree(run / "round_1" / "train")
    (run / "checkpoints" / "last.pt").unlink()
    manifest = load_split(run / "round_1" / "samples").manifest
    writer = SplitWriter(run / "round_1" / "samples", task="reach_flag", split="active",
                         seed_base=manifest["seed_base"], target_samples=manifest["target_samples"],
                         env_kwargs=SMALL, image_shape=manifest["image_shape"], action_names=manifest["action_names"])
    writer.truncate(len(writer.episodes) - 1)
    writer.update_extra(next_seed=writer.episodes[-1]["seed"] + 1 if writer.episodes else manifest["seed_base"])
    resumed = train_active(config, resume=run)
    assert resumed == run
    again = load_split(run / "round_1" / "samples")
    np.testing.assert_array_equal(again.actions, reference.actions)
    np.testing.assert_array_equal(again.frames, reference.frames)
    assert (run / "checkpoints" / "last.pt").is_file()


def test_more_rounds_extend_a_finished_run(demos_and_policy):
    """Resuming with a larger ``rounds`` keeps the finished rounds and logs each round once."""
    root, data, init = demos_and_policy
    config = ActiveConfig(task="reach_flag", init_checkpoint=init, data_dir=str(data), budget=0.1, query="dagger",
                          epochs=1, workers=1, run_root=str(root / "extend"), env_kwargs=SMALL)
    run = train_active(config)
    first = load_split(run / "round_1" / "samples")
    train_active(ActiveConfig(**{**config.__dict__, "rounds": 2}), resume=run)
    with (run / "metrics.csv").open() as rows:
        assert [int(row["round"]) for row in csv.DictReader(rows)] == [1, 2]
    np.testing.assert_array_equal(load_split(run / "round_1" / "samples").actions, first.actions)
    assert load_split(run / "round_2" / "samples").manifest["complete"]


def test_a_sampling_student_draws_the_actions_the_teacher_does_not_take(tmp_path):
    """``ActiveConfig.sample``: where the rule leaves the step to the student, it draws from its
    distribution (greedy: always the most probable), from the episode's generator, so one episode
    acts the same in any slot."""
    from navsuite.learn.nets import PolicyNet
    from navsuite.learn.runs import PolicyCard, save_checkpoint

    net = PolicyNet("fast", (30, 40, 1), 3)
    with torch.no_grad():  # probabilities softmax(2, 0, -1) = 0.84, 0.11, 0.04 whatever the frame
        net.head[-1].weight.zero_()
        net.head[-1].bias.copy_(torch.tensor([2.0, 0.0, -1.0]))
    checkpoint = tmp_path / "student.pt"
    save_checkpoint(checkpoint, PolicyCard("reach_flag", "bc", "fast", (30, 40, 1), 3), model=net.state_dict())
    never = Rule("random", rate=0.0)  # no query: the student acts at every step
    frames, infos = np.zeros((2, 30, 40, 1), np.uint8), [{"teacher_action": 2}] * 2
    actions = {}
    for sample in (False, True):
        policy = ActivePolicy(str(checkpoint), never, rng_seed=0, sample=sample)
        policy.begin_episode(0, 7)
        policy.begin_episode(1, 7)
        actions[sample] = np.array([policy.act(frames, infos, [0, 1]) for _ in range(2000)])
    assert (actions[False] == 0).all()
    assert (actions[True][:, 0] == actions[True][:, 1]).all()
    np.testing.assert_allclose(np.bincount(actions[True][:, 0], minlength=3) / 2000, [0.84, 0.11, 0.04], atol=0.04)
