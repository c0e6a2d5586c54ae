"""The experiment drivers' rows (experiments/*.py on navsuite.experiment and navsuite.results):
each driver's key tells the committed rows apart and its Markdown writer reproduces the committed
report from them, a run's summary carries Algorithm 2's teacher counts without clobbering the
row's own fields, stored runs are reused only while their checkpoints exist, active learning
drops rows of an older imitation run, the follow-the-line analysis reads a played episode and grid
imitation trains and plays on the rollout layer.

The drivers are scripts, not a package: they are loaded here from their files, as ``python
experiments/X.py`` runs them, without putting their folder on ``sys.path``."""
from __future__ import annotations

import importlib.util
import json
import sys
from collections import Counter
from collections.abc import Callable
from functools import cache
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from navsuite.experiment import imitation_table, run_summary
from navsuite.learn.runs import PolicyCard, save_checkpoint
from navsuite.results import ResultTable, read_results, write_results
from navsuite.rollout import TeacherPolicy, run_episode
from tests.conftest import small_env

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
RESULTS = EXPERIMENTS / "results"

CARD = PolicyCard("grid5", "dqn", "fast", (84, 84, 1), 4)
"""The card a fake run's checkpoint carries (every checkpoint has one)."""


@cache
def driver(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"experiments.{name}", EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def greedy_table(path: Path) -> ResultTable:
    stored = read_results(path)
    return driver("greedy_actions").results_table(path, stored["frames"], stored["frame_seed_base"])


TABLES: dict[str, tuple[str, Callable[[Path], ResultTable]]] = {
    # results file: (driver, how the driver opens it)
    "active": ("active", lambda path: driver("active").results_table(path)),
    "correct_object": ("correct_object", lambda path: driver("correct_object").results_table(path)),
    "demos_plus_rl": ("demos_plus_rl", lambda path: driver("demos_plus_rl").results_table(path)),
    "follow_line_failures": ("follow_line_failures", lambda path: driver("follow_line_failures").results_table(path)),
    "greedy_actions_reach_flag": ("greedy_actions", greedy_table),
    "grid_rl": ("grid_rl", lambda path: driver("grid_rl").results_table(path)),
    "imitation": ("imitation", imitation_table),
    "mash_rl": ("mash_rl", lambda path: driver("mash_rl").results_table(path)),
    "teachers": ("teachers", lambda path: driver("teachers").results_table(path)),
}


@pytest.mark.parametrize("name", TABLES)
def test_each_committed_row_has_a_key_of_its_own(name: str) -> None:
    """Else an upsert of one row would drop another."""
    path = RESULTS / f"{name}.json"
    table = TABLES[name][1](path)
    assert len(table.rows) == len(read_results(path)["rows"]) > 0
    assert Counter(map(table.identity, table.rows)).most_common(1)[0][1] == 1


@pytest.mark.parametrize("name", TABLES)
def test_the_markdown_of_the_committed_rows_is_the_committed_report(name: str, tmp_path: Path) -> None:
    record = read_results(RESULTS / f"{name}.json")
    driver(TABLES[name][0]).write_markdown(record, tmp_path / f"{name}.md")
    assert (tmp_path / f"{name}.md").read_text() == (RESULTS / f"{name}.md").read_text()


def test_the_plots_draw_the_committed_rows(tmp_path: Path) -> None:
    records = {name: read_results(RESULTS / f"{name}.json") for name in ("active", "demos_plus_rl", "grid_rl",
                                                                         "imitation", "mash_rl")}
    driver("active").plot(records["active"], tmp_path, "follow_line")
    driver("demos_plus_rl").plot(records["demos_plus_rl"], "grid15", tmp_path / "demos_plus_rl_grid15.png")
    driver("grid_rl").plot(records["grid_rl"], tmp_path / "grid_rl.png")
    driver("imitation").plot_sweep(records["imitation"], tmp_path / "imitation_time_limits.png")
    driver("mash_rl").plot(records["mash_rl"], tmp_path / "mash_rl.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["active_follow_line.png", "demos_plus_rl_grid15.png",
                                                          "grid_rl.png", "imitation_time_limits.png", "mash_rl.png"]


def test_run_summary_names_the_training_episodes_apart_from_the_evaluation_episodes(tmp_path: Path) -> None:
    (tmp_path / "metrics.csv").write_text("step,epoch,test_return,test_success,test_score\n100,1,0.5,1.0,1\n")
    save_checkpoint(tmp_path / "checkpoints" / "last.pt", CARD, env_steps=100, episodes=7, teacher_episodes=3,
                    teacher_actions=40)
    summary = run_summary(tmp_path)
    assert (summary["train_episodes"], summary["teacher_episodes"], summary["teacher_actions"]) == (7, 3, 40)
    assert "episodes" not in summary and summary["final_test_success"] == 1.0
    save_checkpoint(tmp_path / "checkpoints" / "last.pt", CARD, env_steps=100, episodes=7)  # an A3C run counts no teacher
    assert "train_episodes" not in run_summary(tmp_path)


def test_a_longer_evaluation_reuses_a_trained_run_only_while_its_checkpoint_exists(tmp_path: Path) -> None:
    demos_plus_rl = driver("demos_plus_rl")
    save_checkpoint(tmp_path / "kept" / "checkpoints" / "last.pt", CARD, env_steps=100)
    table = demos_plus_rl.results_table(tmp_path / "results.json")
    for seed, run in ((0, "gone"), (1, "kept")):
        table.upsert({"task": "reach_flag", "method": "dqfd", "seed": seed, "steps": 100, "episodes": 100,
                      "run_dir": str(tmp_path / run)})
    table.upsert({"task": "reach_flag", "method": "a3c_init", "seed": 1, "steps": 100, "episodes": 100,
                  "action_repeat": 1, "run_dir": str(tmp_path / "kept")})
    default, repeat_1 = {"action_repeat": None, "lr": None}, {"action_repeat": 1, "lr": None}
    assert demos_plus_rl.trained_row(table, "reach_flag", "dqfd", 1, 100, default)["run_dir"] == str(tmp_path / "kept")
    assert demos_plus_rl.trained_row(table, "reach_flag", "dqfd", 0, 100, default) is None  # its checkpoint is gone: train again
    assert demos_plus_rl.trained_row(table, "reach_flag", "dqfd", 1, 200, default) is None
    # a run at another action repeat or learning rate is another training: it is not reused for the default's
    assert demos_plus_rl.trained_row(table, "reach_flag", "a3c_init", 1, 100, default) is None
    assert demos_plus_rl.trained_row(table, "reach_flag", "a3c_init", 1, 100, repeat_1)["action_repeat"] == 1
    assert demos_plus_rl.trained_row(table, "reach_flag", "a3c_init", 1, 100, {**repeat_1, "lr": 1e-5}) is None
    assert demos_plus_rl.method_label("a3c_init", {"action_repeat": 1, "lr": 1e-5}) == "a3c_init (action repeat 1, lr 1e-05)"


def test_an_a3c_method_starts_from_and_learns_from_the_imitation_of_its_demo_repeat(tmp_path: Path) -> None:
    """``--demo-repeat K`` gives the A3C methods the imitation row of K frames per decision, its
    checkpoint (looked up once, by :func:`imitation_start`) and its dataset for the demonstration
    loss; it keys the row but is no A3CConfig field; the other methods and the default keep the
    one-frame imitation."""
    import argparse

    demos_plus_rl = driver("demos_plus_rl")
    imitation = imitation_table(tmp_path / "imitation.json")
    imitation.upsert({"task": "reach_flag", "net": "fast", "run_dir": str(tmp_path / "bc1")})
    imitation.upsert({"task": "reach_flag", "net": "fast", "action_repeat": 5, "run_dir": str(tmp_path / "bc5")})
    imitation.save()
    table = demos_plus_rl.results_table(tmp_path / "dpr.json")
    table.upsert({"task": "reach_flag", "method": "imitation", "seed": 0, "steps": 0, "episodes": 10,
                  "run_dir": str(tmp_path / "bc1")})  # direct imitation evaluated already: nothing to run
    args = argparse.Namespace(task="reach_flag", episodes=10, steps=1000, test_phases=2, test_episodes=2,
                              pretrain_updates=None, a3c_workers=2, action_repeat=None, a3c_lr=None, a3c_anchor=None,
                              demo_repeat=5, imitation=str(imitation.path))
    one_frame, repeat_5 = (tmp_path / run / "checkpoints" / "last.pt" for run in ("bc1", "bc5"))
    inits, samples, row = demos_plus_rl.imitation_start(args, table)
    assert inits == {None: one_frame, 5: repeat_5} and (samples, row) == (0, None)
    a3c_init = inits[demos_plus_rl.a3c_options(args, "a3c_init_demos")["demo_repeat"]]
    config = demos_plus_rl.method_config("a3c_init_demos", "reach_flag", str(a3c_init), "data", args)
    assert config["init_checkpoint"] == str(repeat_5)
    assert config["demo_dir"] == "data/reach_flag-repeat=5" and "demo_repeat" not in config
    assert inits[demos_plus_rl.a3c_options(args, "dqn_init")["demo_repeat"]] == one_frame
    default = argparse.Namespace(**{**vars(args), "demo_repeat": None})
    assert demos_plus_rl.imitation_start(default, table)[0] == {None: one_frame}
    config = demos_plus_rl.method_config("a3c_init_demos", "reach_flag", str(one_frame), "data", default)
    assert (config["init_checkpoint"], config["demo_dir"]) == (str(one_frame), "data/reach_flag")
    assert demos_plus_rl.method_label("a3c_init", {"demo_repeat": 5}) == "a3c_init (imitation at action repeat 5)"


def test_the_anchor_flag_is_refused_for_a3c_methods_without_a_start(monkeypatch, capsys) -> None:
    """``--a3c-anchor`` holds a run near its initial policy: a3c and a3c_demos start from random
    weights, so the driver stops before any row is trained."""
    demos_plus_rl = driver("demos_plus_rl")
    monkeypatch.setattr("sys.argv", ["demos_plus_rl.py", "--methods", "a3c_init", "a3c", "--a3c-anchor", "1"])
    with pytest.raises(SystemExit):
        demos_plus_rl.parse_args()
    assert "only a3c_init and a3c_init_demos" in capsys.readouterr().err
    monkeypatch.setattr("sys.argv", ["demos_plus_rl.py", "--methods", "a3c_init", "a3c_init_demos", "--a3c-anchor", "1"])
    assert demos_plus_rl.parse_args().a3c_anchor == 1.0


def test_greedy_actions_keeps_rows_only_for_the_same_frames(tmp_path: Path) -> None:
    results_table = driver("greedy_actions").results_table
    path = tmp_path / "greedy.json"
    rows = [{"method": "dqn", "run_dir": "runs/a"}, {"method": "dqfd"}]  # the second predates run_dir
    write_results(path, {"frames": 2000, "frame_seed_base": 1_000_000, "rows": rows})
    assert results_table(path, 2000, 1_000_000).rows == rows[:1]
    assert results_table(path, 1000, 1_000_000).rows == [] and results_table(path, 2000, 5).rows == []
    assert results_table(tmp_path / "missing.json", 2000, 1_000_000).rows == []


def test_active_drops_the_rows_of_an_older_imitation_run(tmp_path: Path) -> None:
    """A new imitation run (after a teacher change, say) makes its task's refinements stale."""
    active = driver("active")
    out = tmp_path / "active"
    table = active.results_table(out.with_suffix(".json"))

    def row(query: str, init: str, **fields) -> dict:
        return {"task": "reach_flag", "net": "fast", "frame_stack": 1, "query": query, "budget": 0.1, "episodes": 10,
                "test_error": 0.1, "result": {"success_rate": 0.5, "success_rate_ci95": [0.2, 0.8]},
                "run_dir": f"{init}/{query}", "init_run_dir": init, "command": "python experiments/active.py", **fields}

    active.save(table, row("random", "old", seed=0), out)
    active.save(table, row("random", "old", seed=0, frame_stack=2), out)  # another frame stack: another scope
    active.save(table, row("entropy", "new", seed=0), out)
    stored = read_results(out.with_suffix(".json"))["rows"]
    assert [(r["query"], r["frame_stack"]) for r in stored] == [("entropy", 1), ("random", 2)]
    base = {"run_dir": "new"}
    args = type("Args", (), {"net": "fast", "frame_stack": 1, "episodes": 10, "seed": 0, "teacher": None, "mirror": False,
                             "demo_noise": 0.0, "demo_stride": 1, "sample": False, "action_repeat": 1})()
    assert active.stored(table, args, "reach_flag", "entropy", 0.1, 1, base)
    assert not active.stored(table, args, "reach_flag", "entropy", 0.1, 1, {"run_dir": "old"})
    assert out.with_suffix(".md").exists()


def test_follow_line_failures_reads_where_a_played_episode_ended() -> None:
    failures = driver("follow_line_failures")
    env = small_env("follow_line")
    played = run_episode(env, failures.Probe(TeacherPolicy()), 2_000_000)
    episode = failures.episode(played, np.array(env.unwrapped.task.path))
    env.close()
    assert episode["outcome"] == "success" and episode["where"] == "the flag" and episode["steps"] > 0
    assert episode["first_turn"] in ("left", "right") and episode["turn_reversals"] >= 0
    assert episode["agreement"] == 1.0  # the teacher, asked about its own states
    assert failures.turn_reversals(np.array([1, 2, 0, 2, 2, 1])) == 2  # 1→2 and 2→1; a GO_FORWARD between breaks one
    assert [failures.activity(np.array(tail)) for tail in ([1, 2, 1, 2], [2, 2, 2], [1, 0, 1])] == [
        "cycling", "turning", "driving"]
    assert failures.stretch(39.5, [10.0, 25.0], 40.0) == "the flag" and failures.stretch(12.0, [10.0, 25.0], 40.0) == "corner 1"
    assert json.loads(json.dumps(episode)) == episode  # the row is stored as JSON


def test_grid_imitation_trains_on_its_demonstrations_and_plays_a_greedy_episode(tmp_path: Path) -> None:
    row = driver("grid_rl").imitation_row("grid5", 2, seed=0, runs=str(tmp_path / "runs"), data_root=str(tmp_path))
    assert (tmp_path / "grid5-2demos" / "train").is_dir() and Path(row["run_dir"], "checkpoints", "last.pt").is_file()
    assert row["samples"] % 2 == 0 and row["samples"] > 0  # two shortest paths from the same start
    assert row["episode_steps"] >= 1 and isinstance(row["success"], bool) and row["gamma"] is None


def test_a_driver_takes_up_a_killed_run_from_its_checkpoint_and_reuses_a_finished_one(tmp_path):
    """``experiment.train`` (every RL driver's entry, and a sweep job's after Ray reran it): the
    same configuration and code under the run root is resumed, not started over."""
    from navsuite.experiment import train
    from navsuite.learn.runs import earlier_run
    from navsuite.learn.configs import A3CConfig, DQNConfig
    from navsuite.learn.runs import load_checkpoint

    common = {"task": "grid5", "seed": 0, "epoch_steps": 150, "run_root": str(tmp_path)}
    a3c = {**common, "workers": 1, "n_steps": 10, "log_every": 75}
    run = train("a3c", steps=150, **a3c)
    assert train("a3c", steps=150, **a3c) == run, "a finished run of the same config is reused"
    stored = json.loads((run / "config.json").read_text())  # as if started with 300 steps and killed at 150
    (run / "config.json").write_text(json.dumps({**stored, "steps": 300}))
    assert train("a3c", steps=300, **a3c) == run
    assert load_checkpoint(run / "checkpoints" / "last.pt")["env_steps"] >= 300
    assert earlier_run(A3CConfig(**{**a3c, "seed": 1}, steps=300)) == (None, False), "another config is another run"
    dqn = train("dqn", steps=100, learning_starts=50, **common)  # DQN stores its resolved config
    assert earlier_run(DQNConfig(**common, steps=100, learning_starts=50)) == (dqn, True)
    (dqn / "code").write_text("0123456789abcdef\n")  # as if another package had trained it
    assert earlier_run(DQNConfig(**common, steps=100, learning_starts=50)) == (None, False), \
        "a run of other code is not taken up, though its config is the same"
    (dqn / "code").unlink()
    assert earlier_run(DQNConfig(**common, steps=100, learning_starts=50)) == (None, False), \
        "nor one that predates the record of its code"


def test_label_recall_names_each_frame_by_the_run_of_teacher_labels_it_sits_in() -> None:
    kinds = driver("label_recall").frame_kinds
    forward, left, right = 0, 1, 2
    labels = np.array([forward] * 3 + [left] + [forward] * 2 + [right] * 8 + [forward] + [left, left])
    assert kinds(labels, forward) == (["forward"] * 3 + ["correction"] + ["forward"] * 2
                                      + ["turn start"] * 3 + ["turn middle"] * 2 + ["turn end"] * 3
                                      + ["forward"] + ["correction"] * 2)


def test_the_teachers_stored_evaluation_is_reused_only_under_the_same_rules(tmp_path):
    """imitation.py skips re-running the teacher when a row on the same episodes holds it, but only
    if that row ran under the task's current rules: eat_all_disks_mash's teacher figure changed
    with its eating rule, and an older row must not stand for the new one."""
    import argparse

    from navsuite.envs.registration import task_spec

    imitation = driver("imitation")
    task, rules = "eat_all_disks_mash", task_spec("eat_all_disks_mash").rules
    assert rules["task_options"] == {"profile": "mash", "eating": "mash"}
    table = imitation_table(tmp_path / "imitation.json")
    args = argparse.Namespace(force=False, episodes=20, teacher=None, action_repeat=1)
    base = {"task": task, "episodes": 20, "teacher_option": None, "teacher": {"1.0": {"disks_eaten_total": 41}}}
    for net, row_rules in (("fast", None), ("fine", {**rules, "task_options": {"profile": "mash"}})):
        table.upsert({**base, "net": net, **({"rules": row_rules} if row_rules else {})})
    assert imitation.stored_teacher(task, args, (1.0,), table) is None
    table.upsert({**base, "net": "paper", "rules": rules})
    assert imitation.stored_teacher(task, args, (1.0,), table) == {"1.0": {"disks_eaten_total": 41}}
    assert imitation.stored_teacher(task, argparse.Namespace(**{**vars(args), "force": True}), (1.0,), table) is None


def test_an_imitation_row_of_another_training_seed_stands_beside_seed_zeros(tmp_path):
    """A run with ``--seed 1`` adds its row instead of replacing the headline row (rows without a
    seed count as seed 0), the report labels it, and the drivers that start from an imitation row
    (active learning, the RL experiments) keep reading seed 0's."""
    from navsuite.experiment import imitation_row

    table = imitation_table(tmp_path / "imitation.json")
    table.upsert({"task": "follow_line", "net": "fast", "run_dir": "runs/seed0"})  # predates the seed field
    table.upsert({"task": "follow_line", "net": "fast", "seed": 1, "run_dir": "runs/seed1"})
    assert sorted(row["run_dir"] for row in table.rows) == ["runs/seed0", "runs/seed1"]
    assert imitation_row(table, "follow_line", "fast")["run_dir"] == "runs/seed0"
    table.upsert({"task": "follow_line", "net": "fast", "seed": 0, "run_dir": "runs/seed0-again"})
    assert sorted(row["run_dir"] for row in table.rows) == ["runs/seed0-again", "runs/seed1"]
    labels = {row["run_dir"]: driver("imitation").net_label(row) for row in table.rows}
    assert labels == {"runs/seed0-again": "fast", "runs/seed1": "fast, training seed 1"}
