"""Imitation: the paper's network, training that learns, checkpoints that reload and resume, and
the end-to-end pipeline on a tiny budget (collect, train, save, reload, resume, evaluate)."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from navsuite.data import collect_demos, load_split
from navsuite.eval.evaluate import evaluate, summary_at
from navsuite.learn.imitation import BCConfig, Split, class_weights, classification_error, train_bc
from navsuite.learn.nets import PolicyNet, entropy_bits
from navsuite.learn.runs import load_card, load_checkpoint, policy_from_checkpoint
from navsuite.rollout import Episode
from navsuite.seeds import TRAIN_SEED_BASE
from tests.conftest import SMALL


def test_paper_network_follows_table_2():
    net = PolicyNet("paper", (90, 120, 1), 3)
    convs = [m for m in net.features if isinstance(m, torch.nn.Conv2d)]
    assert [tuple(c.weight.shape) for c in convs] == [(20, 1, 9, 7), (50, 20, 5, 5), (70, 50, 5, 4)]
    assert sum(isinstance(m, torch.nn.MaxPool2d) for m in net.features) == 3
    assert net.head[0].out_features == 500 and net.head[2].out_features == 3
    assert net.head[0].in_features == 70 * 7 * 11  # 90x120 -> conv/pool x3 -> 7x11
    logits = net(torch.zeros(4, 90, 120, 1, dtype=torch.uint8))
    assert logits.shape == (4, 3)


def test_fast_network_is_cheaper():
    paper, fast = PolicyNet("paper", (90, 120, 1), 3), PolicyNet("fast", (90, 120, 1), 3)
    assert fast(torch.zeros(2, 90, 120, 1, dtype=torch.uint8)).shape == (2, 3)
    with pytest.raises(ValueError, match="unknown network"):
        PolicyNet("resnet", (90, 120, 1), 3)
    assert sum(p.numel() for p in fast.parameters()) < sum(p.numel() for p in paper.parameters())


def test_fine_network_reports_each_filter_maximum_wherever_the_pattern_stands():
    """The ``fine`` net's last 64 features are per-filter maxima over the image: a patch moved by
    whole pooling cells (8 px) leaves them unchanged, while the flattened map before them moves."""
    net = PolicyNet("fine", (90, 120, 1), 3)
    frames = torch.zeros(2, 90, 120, 1, dtype=torch.uint8)
    frames[0, 16:32, 16:32], frames[1, 48:64, 72:88] = 255, 255
    with torch.no_grad():
        features = net.features(frames.permute(0, 3, 1, 2).float() / 255)
    assert net(frames).shape == (2, 3)
    torch.testing.assert_close(features[0, -64:], features[1, -64:])
    assert not torch.equal(features[0, :-64], features[1, :-64])


def test_entropy_in_bits():
    probabilities = torch.tensor([[1 / 3, 1 / 3, 1 / 3], [1.0, 0.0, 0.0], [0.5, 0.5, 0.0]])
    np.testing.assert_allclose(entropy_bits(probabilities).numpy(), [np.log2(3), 0.0, 1.0], atol=1e-6)


def synthetic_split(n: int, seed: int) -> Split:
    """Frames whose bright column tells the action: a learnable toy problem."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(3, size=n)
    frames = rng.integers(0, 40, size=(n, 30, 40, 1), dtype=np.uint8)
    for i, action in enumerate(actions):
        frames[i, :, 5 + 13 * action : 12 + 13 * action] = 250
    return Split.from_arrays(frames, actions)


def test_training_learns_and_resumes_exactly(tmp_path):
    train, test = synthetic_split(600, 0), synthetic_split(200, 1)
    config = BCConfig(task="reach_flag", net="fast", epochs=3, lr=1e-3, threads=1, run_root=str(tmp_path / "a"))
    run = train_bc(config, train, test, progress=False)
    net, _ = policy_from_checkpoint(run)
    assert load_checkpoint(run)["epoch"] == 3 and classification_error(net, test) < 0.05
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3] and float(rows[-1]["test_error"]) < 0.05
    assert list(run.glob("events.out.tfevents.*")), "TensorBoard events"

    # Interrupted after 2 epochs, then resumed to 3: same weights as the uninterrupted run.
    short = BCConfig(**{**config.__dict__, "epochs": 2, "run_root": str(tmp_path / "b")})
    partial = train_bc(short, train, test, progress=False)
    resumed = train_bc(config, train, test, resume=partial, progress=False)
    assert resumed == partial
    a, b = load_checkpoint(run)["model"], load_checkpoint(resumed)["model"]
    for key in a:
        torch.testing.assert_close(a[key], b[key])
    assert [int(r["epoch"]) for r in csv.DictReader((resumed / "metrics.csv").open())] == [1, 2, 3]


def test_resume_refuses_another_run(tmp_path):
    train, test = synthetic_split(60, 0), synthetic_split(30, 1)
    run = train_bc(BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(tmp_path)), train, test,
                   progress=False)
    with pytest.raises(ValueError, match="was a fast run on reach_flag"):
        train_bc(BCConfig(task="follow_line", net="fast", epochs=2, threads=1), train, test, resume=run, progress=False)


def test_tiny_end_to_end(tmp_path):
    """Collect demonstrations, train one epoch, reload, resume for another, evaluate on eval seeds."""
    data = tmp_path / "data"
    collect_demos("reach_flag", data, samples=300, test_samples=100, env_kwargs=SMALL, progress=False)
    train, test = load_split(data / "train"), load_split(data / "test")
    assert train.frames.shape == (300, 30, 40, 1)
    assert set(train.seeds) & set(test.seeds) == set()
    config = BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(tmp_path / "runs"),
                      env_kwargs=SMALL, action_names=tuple(train.manifest["action_names"]))
    splits = Split.from_arrays(train.frames, train.actions), Split.from_arrays(test.frames, test.actions)
    run = train_bc(config, *splits, progress=False)
    run = train_bc(BCConfig(**{**config.__dict__, "epochs": 2}), *splits, resume=run, progress=False)
    card = load_card(run)
    assert load_checkpoint(run)["epoch"] == 2 and card.env_kwargs == SMALL
    assert card.action_names == ("GO_FORWARD", "TURN_LEFT", "TURN_RIGHT")
    report = evaluate("reach_flag", str(run / "checkpoints" / "last.pt"), episodes=3, workers=1,
                      time_limit_scales=(0.5, 1.0), env_kwargs=SMALL, progress=False)
    half, full = report["results"]["0.5"], report["results"]["1.0"]
    assert full["episodes"] == 3 and half["time_limit"] == 150 and full["time_limit"] == 300
    assert half["success_rate"] <= full["success_rate"]
    assert all(trace["seed"] >= 2_000_000 for trace in report["traces"])


def test_evaluation_refuses_demonstration_seeds(tmp_path):
    train = synthetic_split(30, 0)
    run = train_bc(BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(tmp_path)), train, train,
                   progress=False)
    with pytest.raises(ValueError, match="not all in the evaluation range"):
        evaluate("reach_flag", str(run), episodes=2, seed=TRAIN_SEED_BASE, workers=1, progress=False)


def test_time_limit_sweep_matches_separate_runs():
    """Reading shorter limits off one long run equals running with the shorter limit."""
    long = evaluate("reach_flag", "teacher", episodes=6, time_limit_scales=(0.2, 1.0), workers=1,
                    env_kwargs=SMALL, progress=False)
    short = evaluate("reach_flag", "teacher", episodes=6, time_limit_scales=(0.2,), workers=1,
                     env_kwargs=SMALL, progress=False)
    assert long["results"]["0.2"] == short["results"]["0.2"]
    assert long["results"]["0.2"]["success_rate"] < long["results"]["1.0"]["success_rate"] == 1.0


def test_summary_separates_failures_from_time_outs():
    traces = [Episode(seed=0, steps=5, end="success"), Episode(seed=1, steps=10, end="failure"),
              Episode(seed=2, steps=20, end="truncated"), Episode(seed=3, steps=12, end="success")]
    late = summary_at(traces, limit=20, counts_disks=False)
    assert (late["success_rate"], late["failure_rate"]) == (0.5, 0.25)
    early = summary_at(traces, limit=8, counts_disks=False)  # the failure at step 10 has not happened yet
    assert (early["success_rate"], early["failure_rate"]) == (0.25, 0.0)


def test_balanced_loss_weights_are_inverse_frequencies() -> None:
    weights = class_weights(torch.tensor([0, 0, 0, 1]), n_actions=3)
    # N / (K * count): 4 / 9 for the common action, 4 / 3 for the rare one, 1 for an unseen one
    assert weights.tolist() == pytest.approx([4 / 9, 4 / 3, 1.0])
    # weighted by these, each seen class contributes the same total to the loss
    counts = torch.tensor([3.0, 1.0])
    assert (weights[:2] * counts).tolist() == pytest.approx([4 / 3, 4 / 3])


ACTIONS = ("GO_FORWARD", "TURN_LEFT", "TURN_RIGHT")


def sided_split(n: int, seed: int, actions: tuple[int, ...]) -> Split:
    """Frames whose bright bar says the action: in the middle for GO_FORWARD, at the left edge for
    TURN_LEFT, at the right edge for TURN_RIGHT (each the mirror of the other)."""
    rng = np.random.default_rng(seed)
    labels = rng.choice(actions, size=n)
    frames = rng.integers(0, 40, size=(n, 30, 40, 1), dtype=np.uint8)
    columns = {0: slice(16, 24), 1: slice(2, 10), 2: slice(30, 38)}
    for i, action in enumerate(labels):
        frames[i, :, columns[int(action)]] = 250
    return Split.from_arrays(frames, labels)


def test_a_mirrored_student_turns_the_way_it_never_saw(tmp_path) -> None:
    """Trained on forward and left turns only, a student that also sees their mirror images
    labels the right turns it was never shown; without the mirror it calls them something else."""
    train, right_turns = sided_split(600, 0, (0, 1)), sided_split(100, 1, (2,))
    errors = {}
    for mirror in (False, True):
        config = BCConfig(task="follow_line", net="fast", epochs=4, lr=1e-3, threads=1, mirror=mirror,
                          action_names=ACTIONS, run_root=str(tmp_path / str(mirror)))
        net, _ = policy_from_checkpoint(train_bc(config, train, train, progress=False))
        errors[mirror] = classification_error(net, right_turns)
    assert errors[False] == 1.0 and errors[True] < 0.05, errors
    with pytest.raises(ValueError, match="TURN_LEFT and TURN_RIGHT"):  # the grid's actions: its digits do not mirror
        train_bc(BCConfig(task="grid5", net="fast", epochs=1, threads=1, mirror=True, run_root=str(tmp_path / "grid"),
                          action_names=("LEFT", "RIGHT", "FORWARD", "BACK")), train, train, progress=False)


def test_mirroring_flips_a_random_half_of_a_batch_with_the_turns_swapped() -> None:
    from navsuite.learn.imitation import Mirror, mirrored_actions

    assert mirrored_actions(("TURN_RIGHT", "GO_FORWARD", "TURN_LEFT", "GO_BACKWARD")).tolist() == [2, 1, 0, 3]
    mirror = Mirror.of(BCConfig(task="reach_correct_object", mirror=True, auxiliary_weight=1.0, action_names=ACTIONS))
    assert mirror.actions.tolist() == [0, 2, 1]
    assert [table.tolist() for table in mirror.auxiliary] == [[0, 5, 4, 3, 2, 1]] * 2 + [[0, 1, 2]]
    split = sided_split(64, 2, (0, 1, 2))
    bins = torch.randint(0, 6, (64, 3), generator=torch.Generator().manual_seed(1)) % torch.tensor([6, 6, 3])
    frames, actions, facts = mirror.half(split.frames, split.actions, bins, torch.Generator().manual_seed(0))
    flipped = 0
    for i in range(64):  # each frame is itself or its mirror, with the labels its picture shows
        same = torch.equal(frames[i], split.frames[i])
        assert same or torch.equal(frames[i], split.frames[i].flip(1))
        assert actions[i] == (split.actions[i] if same else mirror.actions[split.actions[i]])
        assert facts[i].tolist() == (bins[i].tolist() if same else [int(t[b]) for t, b in zip(mirror.auxiliary, bins[i])])
        flipped += not same
    assert 16 < flipped < 48


def test_a_stored_run_is_reused_only_for_the_same_configuration_and_demonstrations(tmp_path):
    """``imitation_run`` returns a finished run of the same configuration and data as it is,
    resumes a stopped one, and trains anew for other data; resuming on other data is refused."""
    from navsuite.data import dataset_digest, dataset_manifests
    from navsuite.learn.imitation import imitation_run, train_bc_on_dataset

    data, other = tmp_path / "data", tmp_path / "other"
    collect_demos("reach_flag", data, samples=60, test_samples=30, env_kwargs=SMALL, workers=1, progress=False)
    collect_demos("reach_flag", other, samples=60, test_samples=30, seed=TRAIN_SEED_BASE + 50, env_kwargs=SMALL,
                  workers=1, progress=False)
    digest = dataset_digest(dataset_manifests(data, "reach_flag"))
    assert digest != dataset_digest(dataset_manifests(other, "reach_flag"))
    config = BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(tmp_path / "runs"))

    run = imitation_run(config, data)
    stamp = (run / "checkpoints" / "last.pt").stat().st_mtime_ns
    assert load_checkpoint(run)["config"]["dataset"] == digest
    assert imitation_run(config, data) == run and (run / "checkpoints" / "last.pt").stat().st_mtime_ns == stamp
    elsewhere = imitation_run(config, other)
    assert elsewhere != run and load_checkpoint(elsewhere)["config"]["dataset"] != digest
    with pytest.raises(ValueError, match="resume it on its own data"):
        train_bc_on_dataset(BCConfig(**{**config.__dict__, "epochs": 2}), other, resume=run)

    # A run stopped after its first of two epochs is resumed, not started again.
    stopped = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**stopped, "epochs": 2}))
    assert imitation_run(BCConfig(**{**config.__dict__, "epochs": 2}), data) == run
    assert load_checkpoint(run)["epoch"] == 2


def test_a_sampling_policy_draws_from_its_distribution_reproducibly():
    """``NetPolicy(sample=True)`` takes each action with the network's probability for it, from a
    generator of (seed, episode seed): the same episode draws the same actions in whichever slot or
    batch it runs, another episode other ones; the greedy policy takes the most probable action."""
    from navsuite.learn.policy import NetPolicy

    torch.manual_seed(0)
    net = PolicyNet("fast", (30, 40, 1), 3)
    with torch.no_grad():  # probabilities softmax(2, 0, -1) = 0.84, 0.11, 0.04 whatever the frame
        net.head[-1].weight.zero_()
        net.head[-1].bias.copy_(torch.tensor([2.0, 0.0, -1.0]))
    frame = synthetic_split(1, 0).frames.numpy()
    greedy = NetPolicy(net)
    probabilities = greedy.probabilities(frame)[0]
    assert greedy.act(frame, [{}], [0])[0] == probabilities.argmax()

    sampling = NetPolicy(net, sample=True, seed=3)
    sampling.begin_episode(0, 2_000_000)
    sampling.begin_episode(1, 2_000_000)
    sampling.begin_episode(2, 2_000_001)
    pairs = np.array([sampling.act(np.concatenate([frame] * 3), [{}] * 3, [0, 1, 2]) for _ in range(4000)])
    assert (pairs[:, 0] == pairs[:, 1]).all(), "one episode, one stream of draws, whatever its slot"
    assert (pairs[:, 0] != pairs[:, 2]).any(), "another episode draws other actions"
    alone = NetPolicy(net, sample=True, seed=3)
    alone.begin_episode(7, 2_000_000)
    assert all(alone.act(frame, [{}], [7])[0] == action for action in pairs[:50, 0]), "batch-independent"
    frequencies = np.bincount(pairs[:, 0], minlength=3) / len(pairs)
    np.testing.assert_allclose(frequencies, probabilities, atol=0.04)  # 4000 draws: 5 standard deviations
