"""Checkpoints as data: every one carries a PolicyCard, loading runs no code, an env that does not
fit the policy is refused by name, and algorithms are looked up in one registry."""
from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from navsuite.eval.evaluate import evaluate
from navsuite.learn.algorithms import ALGORITHMS, algorithm, slugs
from navsuite.learn.nets import PolicyNet
from navsuite.learn.runs import CheckpointError, PolicyCard, PolicyMismatch, load_card, policy_from_checkpoint, save_checkpoint
from navsuite.seeds import EVAL_SEED_BASE

REACH_FLAG = PolicyCard("reach_flag", "bc", "fast", (30, 40, 1), 3, ("GO_FORWARD", "TURN_LEFT", "TURN_RIGHT"),
                        {"width": 40, "height": 30})


def saved(tmp_path: Path, card: PolicyCard = REACH_FLAG) -> Path:
    path = tmp_path / f"{card.task}.pt"
    save_checkpoint(path, card, model=PolicyNet(card.net, card.obs_shape, card.n_actions).state_dict())
    return path


def test_the_card_round_trips_and_the_net_loads(tmp_path):
    path = saved(tmp_path)
    assert load_card(path) == REACH_FLAG
    net, card = policy_from_checkpoint(path)
    assert card == REACH_FLAG and net.obs_shape == (30, 40, 1)


def test_a_checkpoint_written_before_cards_still_reads(tmp_path):
    path = tmp_path / "old.pt"
    torch.save({"net": "fast", "obs_shape": [84, 84, 1], "n_actions": 4, "task": "grid5", "algo": "dqn",
                "env_kwargs": {}, "model": PolicyNet("fast", (84, 84, 1), 4).state_dict()}, path)
    assert load_card(path) == PolicyCard("grid5", "dqn", "fast", (84, 84, 1), 4)


class _Payload:
    """What an attacker's checkpoint pickles: unpickling it would run a command."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_loading_a_checkpoint_runs_no_code(tmp_path):
    marker, path = tmp_path / "pwned", tmp_path / "evil.pt"
    torch.save({"card": REACH_FLAG.to_state(), "model": _Payload(marker)}, path)
    with pytest.raises(CheckpointError, match=str(path)):
        load_card(path)
    assert not marker.exists()


@pytest.mark.parametrize("content", [b"", b"not a checkpoint", pickle.dumps([1, 2, 3])])
def test_unreadable_checkpoints_name_their_path(tmp_path, content):
    path = tmp_path / "broken.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match="broken.pt"):
        load_card(path)


def test_a_truncated_checkpoint_names_its_path(tmp_path):
    path = saved(tmp_path)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="reach_flag.pt"):
        policy_from_checkpoint(path)


def test_evaluation_refuses_an_env_the_policy_does_not_fit(tmp_path):
    path = saved(tmp_path)
    with pytest.raises(PolicyMismatch, match=r"observation shape: the policy sees \(30, 40, 1\).*gives \(90, 120, 1\)"):
        evaluate("reach_flag", str(path), episodes=1, workers=1, env_kwargs={}, progress=False)
    with pytest.raises(PolicyMismatch, match="actions:"):
        evaluate("reach_flag", str(path), episodes=1, workers=1, env_kwargs={**REACH_FLAG.env_kwargs, "backward": True},
                 progress=False)
    grid = saved(tmp_path, PolicyCard("grid5", "dqn", "fast", (84, 84, 1), 4))
    with pytest.raises(PolicyMismatch, match="task: the policy's is grid5, the env's reach_flag"):
        evaluate("reach_flag", str(grid), episodes=1, workers=1, progress=False)
    report = evaluate("reach_flag", str(path), episodes=1, workers=1, progress=False, seed=EVAL_SEED_BASE)
    assert report["env_kwargs"] == REACH_FLAG.env_kwargs  # the card's env, when none is given


def test_algorithms_come_from_one_registry():
    assert slugs("dqn") == ("dqn", "dqn_init", "dqn_demos", "dqfd")
    assert slugs("a3c") == ("a3c", "a3c_init", "a3c_demos")
    assert {slug for slug, entry in ALGORITHMS.items() if entry.starts_from_policy} == {"active", "dqn_init", "a3c_init"}
    config, train = algorithm("dqfd").trainer()
    assert (config.__name__, train.__name__) == ("DQNConfig", "train_dqn")
    with pytest.raises(ValueError, match="unknown algorithm 'ppo'; valid algorithms: bc, active, dqn"):
        algorithm("ppo")


def test_cli_refuses_an_unknown_algorithm():
    result = subprocess.run([sys.executable, "-m", "navsuite", "train", "--task", "grid5", "--algo", "ppo"],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "invalid choice: 'ppo'" in result.stderr
