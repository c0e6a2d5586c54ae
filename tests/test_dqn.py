"""DQN and its demonstration variants: TD targets and the margin loss on hand-made batches, the
per-episode guide of Algorithm 2, weight transfer, the target network's period, the permanent
demonstration buffer, and tiny runs that log, checkpoint and resume."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch

import navsuite  # noqa: F401
from navsuite.learn.dqn import (
    BehaviourPolicy,
    DQNConfig,
    collect_demo_buffer,
    linear_schedule,
    margin_loss,
    td_targets,
    train_dqn,
)
from navsuite.learn.nets import PolicyNet
from navsuite.learn.replay import Batch
from navsuite.learn.runs import PolicyCard, load_checkpoint, policy_from_checkpoint, save_checkpoint

TINY = dict(task="grid5", batch_size=8, buffer_size=500, learning_starts=50, log_every=50, threads=1)


class FixedQ(torch.nn.Module):
    """A 'network' whose Q-values are the next observation's first pixel times (1, 2, 3)."""

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return observations[:, 0, 0, 0, None].float() * torch.tensor([1.0, 2.0, 3.0])


def test_td_targets_bootstrap_only_where_the_episode_did_not_terminate() -> None:
    batch = Batch(
        observations=torch.zeros(3, 1, 1, 1, dtype=torch.uint8),
        actions=torch.zeros(3, dtype=torch.int64),
        rewards=torch.tensor([1.0, -1.0, 0.5]),
        next_observations=torch.tensor([2, 4, 4], dtype=torch.uint8).reshape(3, 1, 1, 1),
        terminated=torch.tensor([0.0, 0.0, 1.0]),
        discounts=torch.tensor([0.9, 0.81, 0.9]),
        is_demo=torch.zeros(3),
    )
    # max_a' Q(s', a') = 3 * pixel: 6 and 12; the third is terminal
    assert td_targets(batch, FixedQ()).tolist() == pytest.approx([1 + 0.9 * 6, -1 + 0.81 * 12, 0.5])


def test_margin_loss_is_zero_only_when_the_demonstrated_action_leads_by_the_margin() -> None:
    q = torch.tensor([[2.0, 1.0, 0.5], [1.0, 0.5, 0.9], [0.0, 3.0, 0.0]])
    actions = torch.tensor([0, 0, 0])
    losses = margin_loss(q, actions, margin=0.8).tolist()
    assert losses[0] == 0.0  # leads by 1.0 >= 0.8
    assert losses[1] == pytest.approx(0.9 + 0.8 - 1.0)  # leads by 0.1 < 0.8
    assert losses[2] == pytest.approx(3.8)  # another action is better


def test_linear_schedule() -> None:
    assert [linear_schedule(1.0, 0.1, 10, t) for t in (0, 5, 10, 50)] == pytest.approx([1.0, 0.55, 0.1, 0.1])


def test_algorithm_2_draws_the_guide_once_per_episode() -> None:
    rng = np.random.default_rng(0)
    policy = BehaviourPolicy(n_envs=1, n_actions=4, rng=rng)
    q = np.array([[0.0, 0.0, 0.0, 9.0]])  # greedy would be 3; the teacher says 1
    teacher = np.array([1])
    guided_episodes = 0
    for _ in range(200):
        guided = policy.start_episode(0, alpha=0.5)
        steps = [policy.act(q, teacher, epsilon=1.0) for _ in range(30)]
        actions = {int(action[0]) for action, _ in steps}
        # within an episode the guide does not change: all teacher actions, or random ones
        assert actions == ({1} if guided else actions) and (guided or len(actions) > 1)
        assert all(bool(from_teacher[0]) == guided for _, from_teacher in steps)
        guided_episodes += guided
    assert 70 < guided_episodes < 130
    policy.start_episode(0, alpha=1.0)
    action, from_teacher = policy.act(q, teacher, epsilon=0.0)
    assert action[0] == 3 and not from_teacher[0]  # ε = 0: greedy whatever the guide


def test_algorithm_2_alpha_decays_over_the_whole_budget(tmp_path: Path) -> None:
    config = DQNConfig(**TINY, steps=400, algo="dqn_demos", run_root=str(tmp_path))
    assert config.resolved().alpha_steps == 400 and config.resolved().exploration_steps == 40
    alphas = {int(row["step"]): float(row["alpha"]) for row in _rows(train_dqn(config, progress=False)) if row["alpha"]}
    assert alphas[200] == pytest.approx(0.25)  # 0.5 -> 0 over 400 steps, long after ε reached its floor


def test_teacher_actions_and_guided_episodes_are_counted(tmp_path: Path) -> None:
    always = dict(alpha_start=1.0, alpha_end=1.0, epsilon_start=1.0, epsilon_end=1.0)  # the teacher acts every step
    state = load_checkpoint(train_dqn(DQNConfig(**TINY, steps=200, algo="dqn_demos", **always, run_root=str(tmp_path)),
                                      progress=False))
    assert state["teacher_actions"] == state["env_steps"] == 200
    assert state["teacher_episodes"] == state["episodes"] + 1  # the unfinished last episode was guided too
    plain = load_checkpoint(train_dqn(DQNConfig(**TINY, steps=100, run_root=str(tmp_path)), progress=False))
    assert plain["teacher_episodes"] == plain["teacher_actions"] == 0


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="unknown algo"):
        DQNConfig(task="grid5", algo="ddpg")
    with pytest.raises(ValueError, match="init_checkpoint"):
        DQNConfig(task="grid5", algo="dqn_init")
    with pytest.raises(ValueError, match="epsilon_end"):
        DQNConfig(task="grid5", epsilon_end=1.5)
    with pytest.raises(ValueError, match="unknown task"):
        DQNConfig(task="grid7")
    with pytest.raises(ValueError, match="alpha_steps"):
        DQNConfig(task="grid5", algo="dqn_demos", alpha_steps=0)


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def test_tiny_run_logs_tests_checkpoints_and_resumes(tmp_path: Path, tensorboard_tags) -> None:
    config = DQNConfig(**TINY, steps=300, epoch_steps=100, run_root=str(tmp_path))
    run_dir = train_dqn(config, progress=False)
    tests = [row for row in _rows(run_dir) if row["test_success"]]
    assert [int(row["epoch"]) for row in tests] == [1, 2, 3]
    assert [int(row["step"]) for row in tests] == [100, 200, 300]
    scores = [int(row["test_score"]) for row in tests]
    assert scores == sorted(scores) and all(float(row["test_success"]) in (0.0, 1.0) for row in tests)
    assert any(row["episode_return"] for row in _rows(run_dir)) and any(row["td_loss"] for row in _rows(run_dir))
    # CleanRL's tags, shared with A3C (test_a3c.py), so the two learners' curves overlay
    assert {"charts/episodic_return", "charts/episodic_length", "charts/SPS", "losses/td_loss"} <= tensorboard_tags(run_dir)
    state = load_checkpoint(run_dir)
    assert state["env_steps"] == 300 and state["updates"] == len(range(52, 301, 4))  # one per 4 steps after 50
    net, _ = policy_from_checkpoint(run_dir)  # the evaluator can load it
    assert net(torch.zeros(2, 84, 84, 1, dtype=torch.uint8)).shape == (2, 4)

    resumed = train_dqn(DQNConfig(**TINY, steps=500, epoch_steps=100, run_root=str(tmp_path)), resume=run_dir,
                        progress=False)
    assert resumed == run_dir
    state = load_checkpoint(run_dir)
    assert state["env_steps"] == 500 and state["epoch"] == 5
    tests = [row for row in _rows(run_dir) if row["test_success"]]
    assert [int(row["step"]) for row in tests] == [100, 200, 300, 400, 500]


def test_resume_refuses_another_algorithm(tmp_path: Path) -> None:
    run_dir = train_dqn(DQNConfig(**TINY, steps=60, run_root=str(tmp_path)), progress=False)
    with pytest.raises(ValueError, match="is a dqn"):
        train_dqn(DQNConfig(**TINY, steps=60, algo="dqn_demos", run_root=str(tmp_path)), resume=run_dir, progress=False)


def _weights(net_state: dict[str, torch.Tensor]) -> torch.Tensor:
    return torch.cat([value.flatten() for value in net_state.values()])


def test_target_network_changes_only_at_its_period(tmp_path: Path) -> None:
    torch.manual_seed(0)
    initial = _weights(PolicyNet("fast", (84, 84, 1), 4).state_dict())
    run_dir = train_dqn(DQNConfig(**TINY, steps=200, target_every=1_000, run_root=str(tmp_path)), progress=False)
    state = load_checkpoint(run_dir)
    assert torch.equal(_weights(state["target"]), initial)  # never copied after the start
    assert not torch.equal(_weights(state["model"]), initial)  # while the online net learned

    run_dir = train_dqn(DQNConfig(**TINY, steps=200, target_every=100, run_root=str(tmp_path)), progress=False)
    state = load_checkpoint(run_dir)
    assert torch.equal(_weights(state["target"]), _weights(state["model"]))  # copied at step 200, the end


def test_dqn_init_starts_from_the_imitation_weights(tmp_path: Path) -> None:
    torch.manual_seed(123)
    imitation = PolicyNet("fast", (84, 84, 1), 4)
    path = tmp_path / "bc.pt"
    save_checkpoint(path, PolicyCard("grid5", "bc", "fast", (84, 84, 1), 4), model=imitation.state_dict())
    frames = torch.randint(0, 256, (5, 84, 84, 1), dtype=torch.uint8)
    # no update happens before learning_starts, so the Q-net is exactly the imitation net
    run_dir = train_dqn(DQNConfig(**{**TINY, "learning_starts": 1_000}, steps=100, algo="dqn_init",
                                  init_checkpoint=str(path), run_root=str(tmp_path)), progress=False)
    q_net, _ = policy_from_checkpoint(run_dir)
    with torch.no_grad():
        assert torch.equal(q_net(frames), imitation.eval()(frames))
    wrong = tmp_path / "paper.pt"
    save_checkpoint(wrong, PolicyCard("grid5", "bc", "paper", (84, 84, 1), 4), model=PolicyNet("paper", (84, 84, 1), 4).state_dict())
    with pytest.raises(ValueError, match="holds a paper net"):
        train_dqn(DQNConfig(**TINY, steps=10, algo="dqn_init", init_checkpoint=str(wrong), run_root=str(tmp_path)),
                  progress=False)


def test_demonstration_buffer_holds_teacher_transitions_for_good() -> None:
    config = DQNConfig(**TINY, algo="dqfd", demo_transitions=40)
    demos = collect_demo_buffer(config.resolved(), (84, 84, 1))
    assert len(demos) == 40
    assert demos.written[0] <= demos.slots  # the ring never wrapped: nothing was overwritten
    batch = demos.sample(200, np.random.default_rng(0))
    assert bool(batch.is_demo.all())
    # the grid teacher fixes the row first (FORWARD=2) then the column (RIGHT=1); it never bumps a wall
    assert set(batch.actions.tolist()) <= {1, 2} and bool((batch.rewards >= 0).all())
    assert float(batch.terminated.sum()) > 0  # episodes reach the target


def test_tiny_dqfd_run_pretrains_and_logs_the_margin_loss(tmp_path: Path) -> None:
    config = DQNConfig(**TINY, steps=200, algo="dqfd", demo_transitions=40, pretrain_updates=20, n_step=3,
                       run_root=str(tmp_path))
    run_dir = train_dqn(config, progress=False)
    rows = _rows(run_dir)
    assert rows[0]["step"] == "0" and float(rows[0]["margin_loss"]) >= 0.0  # the pre-training row
    assert any(row["margin_loss"] for row in rows[1:])
    assert load_checkpoint(run_dir)["pretrained"] is True
