"""A3C: the pure pieces (returns, demonstration schedule, frame skip), the shared optimizer, the
weight transfer from imitation, and tiny grid5 runs that write metrics and checkpoints, resume,
pre-train the value head with a frozen policy and add the demonstration loss."""
from __future__ import annotations

import csv
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
import torch.nn.functional as F

from navsuite.data import DatasetError, collect_split, load_split
from navsuite.learn import a3c
from navsuite.envs.registration import make_env
from navsuite.learn.a3c import (
    FIELDS,
    A3CConfig,
    ActorCritic,
    SharedAdam,
    demo_weight,
    train_a3c,
    training_factory,
    worker_ranks,
)
from navsuite.experiment import run_summary
from navsuite.learn.imitation import BCConfig, Split, train_bc
from navsuite.learn.nets import PolicyNet
from navsuite.learn.runs import load_checkpoint, policy_from_checkpoint
from navsuite.learn.returns import n_step_returns
from navsuite.learn.value_fit import ValueFit, episode_returns, fit_value_head

TINY = {"task": "grid5", "workers": 2, "n_steps": 10, "epoch_steps": 150, "log_every": 75}


def rows_of(run) -> list[dict[str, str]]:
    with (run / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def phase_rows(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [row for row in rows if row["epoch"]]


@pytest.fixture(scope="module")
def grid5_demos(tmp_path_factory):
    """100 teacher samples on grid5 and a behavioural-cloning checkpoint trained on them."""
    root = tmp_path_factory.mktemp("grid5_demos")
    collect_split("grid5", root / "data" / "train", samples=100, seed=0, workers=1, progress=False)
    demos = load_split(root / "data" / "train")
    split = Split.from_arrays(demos.frames, demos.actions)
    config = BCConfig(task="grid5", net="fast", epochs=2, lr=1e-3, threads=1, run_root=str(root / "runs"),
                      action_names=tuple(demos.manifest["action_names"]))
    return root / "data", train_bc(config, split, split, progress=False)


# -- pure pieces ----------------------------------------------------------------------------------


NO_CUT = np.nan


def column(values):
    return np.array(values, dtype=float)[:, None]


def test_n_step_returns_termination_ignores_bootstrap():
    returns = n_step_returns(column([0.0, -1.0, 1.0]), column([0, 0, 1]).astype(bool), column([NO_CUT] * 3),
                             np.array([5.0]), gamma=0.9)
    np.testing.assert_allclose(returns[:, 0], [-0.9 + 0.81, -1.0 + 0.9, 1.0])


def test_n_step_returns_bootstrap_from_next_value_and_from_a_truncated_final_frame():
    returns = n_step_returns(column([0.0, -1.0]), column([0, 0]).astype(bool), column([NO_CUT] * 2),
                             np.array([2.0]), gamma=0.5)
    np.testing.assert_allclose(returns[:, 0], [-0.5 + 0.5, -1.0 + 1.0])
    # truncated after the first decision: that return bootstraps from V(final frame) = 4, not from the next episode
    cut = n_step_returns(column([1.0, 0.0]), column([0, 0]).astype(bool), column([4.0, NO_CUT]), np.array([2.0]), 0.5)
    np.testing.assert_allclose(cut[:, 0], [1.0 + 0.5 * 4.0, 0.0 + 0.5 * 2.0])
    assert n_step_returns(np.zeros((0, 1)), np.zeros((0, 1), bool), np.zeros((0, 1)), np.array([3.0]), 0.9).shape == (0, 1)


def test_n_step_returns_keep_envs_apart():
    """Two envs in one segment: one terminates mid-segment (its return restarts from 0 there), the
    other bootstraps from its own next value."""
    rewards = np.array([[1.0, 0.0], [0.0, 0.0]])
    terminated = np.array([[True, False], [False, False]])
    returns = n_step_returns(rewards, terminated, np.full((2, 2), np.nan), np.array([10.0, 20.0]), gamma=0.5)
    np.testing.assert_allclose(returns, [[1.0, 0.5 * 0.5 * 20.0], [0.5 * 10.0, 0.5 * 20.0]])


def test_episode_returns_run_to_the_episode_end_without_bootstrap():
    """The value fit's targets: what follows the last decision is worth 0, time-out or not."""
    np.testing.assert_allclose(episode_returns([0.0, -1.0, 2.0], gamma=0.5), [-0.5 + 0.5, -1.0 + 1.0, 2.0])
    np.testing.assert_allclose(episode_returns([3.0], gamma=0.9), [3.0])


def test_demo_weight_decays_linearly_to_zero():
    config = A3CConfig(task="grid5", algo="a3c_demos", demo_dir="unused", demo_coef=0.8, demo_decay_steps=1000)
    assert demo_weight(0, config) == pytest.approx(0.8)
    assert demo_weight(500, config) == pytest.approx(0.4)
    assert demo_weight(1000, config) == 0.0
    assert demo_weight(5000, config) == 0.0
    assert demo_weight(0, A3CConfig(task="grid5")) == 0.0  # no demonstrations, no demonstration loss


def test_action_repeat_sums_rewards_counts_frames_and_stops_at_termination():
    env = make_env("grid5", action_repeat=3)
    env.reset(seed=0, options={"start": 1})
    _, reward, terminated, truncated, info = env.step(0)  # LEFT into the wall three times
    assert (reward, terminated, truncated, info["frames"]) == (-3.0, False, False, 3)
    env.reset(options={"start": 23})  # target is 24: one RIGHT ends the episode
    _, reward, terminated, _, info = env.step(1)
    assert (reward, terminated, info["frames"]) == (1.0, True, 1)


def test_action_repeat_counts_the_time_limit_in_decisions():
    """The registered limit is in frames: 7 frames under repeat 5 is ceil(7 / 5) = 2 decisions."""
    env = make_env("grid5", max_episode_steps=7, action_repeat=5)
    env.reset(seed=0)
    _, _, _, truncated, info = env.step(0)
    assert not truncated and info["frames"] == 5
    _, reward, _, truncated, info = env.step(0)
    assert truncated and info["frames"] == 5 and reward == -5.0


def test_config_defaults_follow_the_task_and_bad_values_are_refused():
    grid, mujoco = A3CConfig(task="navsuite/Grid5-v0"), A3CConfig(task="reach_flag")
    assert grid.task == "grid5"
    assert (grid.action_repeat, grid.n_steps, grid.epoch_steps, grid.test_episodes) == (1, 20, 2500, 1)
    assert (mujoco.action_repeat, mujoco.n_steps, mujoco.epoch_steps, mujoco.test_episodes) == (5, 5, 25_000, 10)
    assert A3CConfig(task="grid5", action_repeat=2).action_repeat == 2
    for kwargs, message in [
        ({"task": "grid7"}, "unknown task"),
        ({"task": "grid5", "net": "resnet"}, "unknown network"),
        ({"task": "grid5", "workers": 0}, "workers must be an integer >= 1"),
        ({"task": "grid5", "steps": 1.5}, "steps must be an integer"),
        ({"task": "grid5", "lr": 0.0}, "lr must be > 0"),
        ({"task": "grid5", "gamma": 1.5}, "gamma must be in"),
        ({"task": "grid5", "entropy_coef": -0.1}, "entropy_coef must be >= 0"),
        ({"task": "grid5", "seed": 1000}, "test range"),
        ({"task": "grid5", "algo": "ppo"}, "unknown algo"),
        ({"task": "grid5", "init_checkpoint": "x.pt"}, "a3c_init"),
        ({"task": "grid5", "algo": "a3c_init"}, "needs init_checkpoint"),
        ({"task": "grid5", "algo": "a3c_demos"}, "needs demo_dir"),
    ]:
        with pytest.raises(ValueError, match=message):
            A3CConfig(**kwargs)


# -- network and optimizer ------------------------------------------------------------------------


def test_actor_critic_keeps_the_policy_probabilities_exactly():
    torch.manual_seed(3)
    policy = PolicyNet("fast", (84, 84, 1), 4)
    frames = torch.randint(0, 256, (6, 84, 84, 1), dtype=torch.uint8)
    expected = torch.softmax(policy(frames), dim=1)
    model = ActorCritic(policy)
    logits, values = model(frames)
    assert torch.equal(torch.softmax(logits, dim=1), expected)
    assert values.shape == (6,)
    assert model.policy is policy and model.value.in_features == policy.head[0].out_features


def _step_in_child(optimizer: SharedAdam, model: torch.nn.Module) -> None:
    for parameter in model.parameters():
        parameter.grad = torch.ones_like(parameter)
    optimizer.step()


def test_shared_adam_statistics_are_shared_with_a_spawned_process():
    model = torch.nn.Linear(3, 2)
    model.share_memory()
    optimizer = SharedAdam(model.parameters(), lr=0.1)
    assert all(tensor.is_shared() for state in optimizer.state.values() for tensor in state.values())
    before = model.weight.detach().clone()
    child = mp.get_context("spawn").Process(target=_step_in_child, args=(optimizer, model))
    child.start()
    child.join(timeout=600)  # spawning imports torch again: slow on a loaded machine, never a failure
    assert child.exitcode == 0
    state = optimizer.state[model.weight]
    assert float(state["step"]) == 1.0  # the child's step is this process's statistics
    torch.testing.assert_close(state["exp_avg"], torch.full((2, 3), 0.1))
    torch.testing.assert_close(model.weight.detach(), before - 0.1)  # Adam's first step: lr * sign(grad)


def test_workers_are_spread_over_processes():
    assert A3CConfig(task="grid5").processes == 8  # one env per process where envs cost nothing
    mujoco = A3CConfig(task="reach_flag")
    assert 1 <= mujoco.processes <= min(8, os.cpu_count() or 1)
    config = A3CConfig(task="reach_flag", workers=8, processes=3)
    ranks = [worker_ranks(config, p) for p in range(3)]
    assert sorted(r for group in ranks for r in group) == list(range(8)) and [len(g) for g in ranks] == [3, 3, 2]
    for bad in (0, 9, True):
        with pytest.raises(ValueError, match="processes must be an integer in"):
            A3CConfig(task="grid5", workers=8, processes=bad)


def test_several_workers_per_process_with_episodes_cut_by_the_time_limit(tmp_path):
    """Three workers in two processes, episodes of at most 6 moves: segments hold episode ends of
    both kinds (target reached, time limit) and the run completes with every frame counted."""
    config = A3CConfig(**{**TINY, "workers": 3, "processes": 2}, steps=300, run_root=str(tmp_path),
                       env_kwargs={"max_episode_steps": 6, "random_start": True})
    run = train_a3c(config, progress=False)
    state = load_checkpoint(run)
    assert state["env_steps"] >= 300 and state["updates"] > 0
    training = [row for row in rows_of(run) if not row["epoch"] and row["episode_length"]]
    assert training and all(float(row["episode_length"]) <= 6 for row in training)


# -- runs -----------------------------------------------------------------------------------------


def test_one_process_runs_here_with_the_updates_of_a_spawned_one(tmp_path, monkeypatch):
    """``processes=1`` trains in this process (no process start); its weights, step and update
    counts equal those of the same run in one spawned Hogwild process."""
    config = A3CConfig(**{**TINY, "workers": 1}, steps=200)
    here = load_checkpoint(train_a3c(replace(config, run_root=str(tmp_path / "here")), progress=False))
    monkeypatch.setattr(a3c, "InProcess", a3c.Hogwild)
    spawned = load_checkpoint(train_a3c(replace(config, run_root=str(tmp_path / "spawned")), progress=False))
    assert here["env_steps"] == spawned["env_steps"] >= 200 and here["updates"] == spawned["updates"] > 0
    for key, value in here["actor_critic"].items():
        torch.testing.assert_close(value, spawned["actor_critic"][key], rtol=0, atol=0)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """300 env steps of A3C with 2 workers on grid5, tested every 150."""
    return train_a3c(A3CConfig(**TINY, steps=300, run_root=str(tmp_path_factory.mktemp("a3c"))), progress=False)


def test_tiny_run_tests_each_epoch_and_leaves_a_loadable_checkpoint(tiny_run, tensorboard_tags):
    rows = rows_of(tiny_run)
    assert list(rows[0]) == FIELDS
    tests = phase_rows(rows)
    assert [int(row["epoch"]) for row in tests] == [1, 2]
    assert all(int(row["step"]) >= 150 * int(row["epoch"]) for row in tests)
    assert [int(row["test_score"]) for row in tests] == [
        sum(float(row["test_success"]) == 1.0 for row in tests[: i + 1]) for i in range(len(tests))
    ]
    training = [row for row in rows if not row["epoch"]]
    assert training and all(row["sps"] for row in training) and any(row["entropy"] for row in training)
    assert any(row["episode_return"] for row in training)
    assert {"charts/episodic_return", "charts/episodic_length", "charts/SPS", "losses/policy_loss"} <= tensorboard_tags(tiny_run)

    checkpoint = load_checkpoint(tiny_run)
    assert checkpoint["env_steps"] >= 300 and checkpoint["epoch"] == 2
    net, card = policy_from_checkpoint(tiny_run)  # what `navsuite eval --checkpoint` loads
    assert (card.task, card.algo, card.action_names) == ("grid5", "a3c", ("LEFT", "RIGHT", "FORWARD", "BACK"))
    assert card.env_kwargs == {"action_repeat": 1}  # evaluation repeats actions as training did
    model = ActorCritic(PolicyNet("fast", (84, 84, 1), 4))
    model.load_state_dict(checkpoint["actor_critic"])
    frames = torch.randint(0, 256, (3, 84, 84, 1), dtype=torch.uint8)
    assert torch.equal(net(frames), model(frames)[0])
    torch.manual_seed(0)
    untrained = ActorCritic(PolicyNet("fast", (84, 84, 1), 4))
    assert not torch.equal(untrained.value.weight, model.value.weight)  # the workers' updates reached it


def test_resume_continues_the_step_count_epochs_and_optimizer(tiny_run, tmp_path):
    run = Path(shutil.copytree(tiny_run, tmp_path / "run"))
    before, old_rows = load_checkpoint(run), rows_of(run)
    resumed = train_a3c(A3CConfig(**TINY, steps=600, run_root=str(tmp_path)), resume=run, progress=False)
    assert resumed == run
    after = load_checkpoint(run)
    assert after["env_steps"] >= 600 and after["updates"] > before["updates"]
    new_rows = rows_of(run)[len(old_rows):]
    assert min(int(row["step"]) for row in new_rows) > before["env_steps"]  # continues, not restarts
    assert [int(row["epoch"]) for row in phase_rows(new_rows)] == [3, 4]
    assert int(phase_rows(new_rows)[0]["test_score"]) >= int(phase_rows(old_rows)[-1]["test_score"])
    step_counts = [float(state["step"]) for state in after["optimizer"]["state"].values()]
    assert min(step_counts) > before["updates"]  # Adam's statistics continued too
    with pytest.raises(ValueError, match="'grid5' run, not 'grid15'"):
        train_a3c(A3CConfig(**{**TINY, "task": "grid15"}, steps=800), resume=run, progress=False)


def test_the_value_head_is_fitted_to_the_initial_policy_by_least_squares(grid5_demos):
    """The fit moves the value head only, lowers the squared advantage of the policy's own
    decisions to the least-squares optimum (no worse than the best constant: R² >= 0), and is
    the same for the same seed."""
    _, bc_run = grid5_demos
    config = A3CConfig(**TINY, algo="a3c_init", init_checkpoint=str(bc_run))

    def fitted(seed: int) -> tuple[ActorCritic, ValueFit]:
        torch.manual_seed(0)
        model = ActorCritic(PolicyNet("fast", (84, 84, 1), 4))
        model.policy.load_state_dict(load_checkpoint(bc_run)["model"])
        return model, fit_value_head(model, training_factory(config), 12, 10_000, config.gamma, seed)

    model, fit = fitted(seed=5)
    assert fit.episodes == 12 and fit.decisions > 12 and fit.frames >= fit.decisions
    assert fit.mse_after < fit.mse_before and fit.r2 >= 0.0
    bc = load_checkpoint(bc_run)["model"]
    assert all(torch.equal(bc[key], value) for key, value in model.policy.state_dict().items())
    again, _ = fitted(seed=5)
    assert torch.equal(again.value.weight, model.value.weight) and torch.equal(again.value.bias, model.value.bias)


def test_an_initialised_run_fits_its_critic_first_and_counts_the_frames(tmp_path, grid5_demos):
    _, bc_run = grid5_demos
    config = A3CConfig(**{**TINY, "workers": 1}, steps=3000, algo="a3c_init", init_checkpoint=str(bc_run), value_fit_episodes=8,
                       run_root=str(tmp_path))
    run = train_a3c(config, progress=False)
    fit, after = json.loads((run / "value_fit.json").read_text()), load_checkpoint(run)
    assert fit["episodes"] == 8 and 0 < fit["frames"] <= after["env_steps"]
    assert after["updates"] > 0 and run_summary(run)["value_fit"] == fit
    assert not all(torch.equal(value, after["model"][key]) for key, value in load_checkpoint(bc_run)["model"].items())
    refused = A3CConfig(**TINY, net="paper", algo="a3c_init", init_checkpoint=str(bc_run), run_root=str(tmp_path / "no"))
    with pytest.raises(ValueError, match="this run needs"):
        train_a3c(refused, progress=False)
    assert not (tmp_path / "no").exists()  # refused before a run directory was made


def test_the_anchor_holds_an_initialised_actor_near_its_start(tmp_path, grid5_demos):
    """``anchor_coef``: the same run (one worker: no Hogwild races) ends much nearer the initial
    policy with the KL term than without, logs the term, and refuses to run without a start."""
    data, bc_run = grid5_demos
    frames = torch.from_numpy(load_split(data / "train").frames)
    start = F.log_softmax(policy_from_checkpoint(bc_run)[0](frames), dim=1).detach()

    def kl_to_start(anchor_coef: float) -> tuple[float, Path]:
        config = A3CConfig(**{**TINY, "workers": 1}, steps=3000, lr=1e-3, algo="a3c_init", init_checkpoint=str(bc_run),
                           value_fit_episodes=8, anchor_coef=anchor_coef, run_root=str(tmp_path / str(anchor_coef)))
        run = train_a3c(config, progress=False)
        net = PolicyNet("fast", (84, 84, 1), 4)
        net.load_state_dict(load_checkpoint(run)["model"])
        with torch.no_grad():
            return float((start.exp() * (start - F.log_softmax(net(frames), dim=1))).sum(dim=1).mean()), run

    free, free_run = kl_to_start(0.0)
    anchored, run = kl_to_start(10.0)
    assert anchored < 0.5 * free, (anchored, free)
    logged = [float(row["anchor_kl"]) for row in rows_of(run) if row["anchor_kl"]]
    assert logged and all(value >= 0 for value in logged)
    assert not any(row["anchor_kl"] for row in rows_of(free_run))
    with pytest.raises(ValueError, match="needs init_checkpoint"):
        A3CConfig(task="grid5", algo="a3c", anchor_coef=1.0)


def test_the_value_fit_leaves_the_actor_most_of_the_budget(tmp_path, grid5_demos):
    """Gradient pre-training on whole episodes once took the whole budget, and the policy never
    changed: the fit starts no episode past 10 % of the budget."""
    _, bc_run = grid5_demos
    config = A3CConfig(**{**TINY, "workers": 1}, steps=400, algo="a3c_init", init_checkpoint=str(bc_run),
                       value_fit_episodes=10_000, run_root=str(tmp_path))
    run = train_a3c(config, progress=False)
    fit = json.loads((run / "value_fit.json").read_text())
    assert fit["episodes"] < 10_000 and fit["frames"] < 0.1 * 400 + 100  # the last episode may run past the share
    assert load_checkpoint(run)["updates"] > 0
    with pytest.raises(ValueError, match="value_fit_episodes"):
        A3CConfig(task="grid5", value_fit_episodes=-1)


def test_demonstration_run_logs_its_loss_and_resumes(tmp_path, grid5_demos):
    data, _ = grid5_demos
    config = A3CConfig(**{**TINY, "workers": 1}, steps=300, algo="a3c_demos", demo_dir=str(data), demo_coef=0.5, demo_decay_steps=500,
                       run_root=str(tmp_path))
    run = train_a3c(config, progress=False)
    rows = [row for row in rows_of(run) if row["demo_loss"]]
    assert rows and all(float(row["demo_loss"]) > 0 for row in rows)
    weights = [float(row["demo_coef"]) for row in rows]
    assert weights == sorted(weights, reverse=True) and 0 < weights[-1] < 0.5
    first = load_checkpoint(run)
    train_a3c(replace(config, steps=600), resume=run, progress=False)
    assert load_checkpoint(run)["env_steps"] >= 600 > first["env_steps"]
    late = [row for row in rows_of(run) if row["demo_loss"] and int(row["step"]) > first["env_steps"]]
    assert late and all(float(row["demo_coef"]) <= weights[-1] for row in late)  # the schedule continued, not restarted


def test_demonstrations_of_another_action_repeat_feed_the_demonstration_loss(tmp_path):
    """A frame looks the same at any control rate: demonstrations decided every 3 moves train a run
    of one move per decision (experiments/demos_plus_rl.py --demo-repeat); another task's do not."""
    collect_split("grid5", tmp_path / "repeat3" / "train", samples=40, seed=0, workers=1, progress=False,
                  env_kwargs={"action_repeat": 3})
    config = A3CConfig(**{**TINY, "workers": 1}, steps=100, algo="a3c_demos", demo_dir=str(tmp_path / "repeat3"),
                       run_root=str(tmp_path / "runs"))
    assert [row for row in rows_of(train_a3c(config, progress=False)) if row["demo_loss"]]
    with pytest.raises(DatasetError, match="holds grid5 demonstrations"):
        train_a3c(replace(config, task="grid15"), progress=False)


def test_a_worker_error_surfaces_in_the_main_process(tmp_path, grid5_demos):
    _, bc_run = grid5_demos
    broken = load_checkpoint(bc_run)
    broken["model"]["head.2.bias"][0] = float("nan")  # the main process loads it; a worker cannot sample from it
    torch.save(broken, tmp_path / "nan.pt")
    config = A3CConfig(**{**TINY, "workers": 1}, steps=200, algo="a3c_init", init_checkpoint=str(tmp_path / "nan.pt"),
                       value_fit_episodes=0, run_root=str(tmp_path))  # the fit would sample from it first, here
    with pytest.raises(RuntimeError, match="(?s)A3C worker 0 failed:.*Traceback.*probability tensor"):
        train_a3c(config, progress=False)
