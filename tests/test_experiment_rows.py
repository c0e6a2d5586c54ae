"""The experiment scripts' results rows (experiments/rl_runs.py): stored rows are found by key, two
processes sharing a results file keep each other's rows, a run's summary carries Algorithm 2's
teacher counts without clobbering the row's own fields, and greedy_actions keeps the rows of runs
whose checkpoints are gone."""
from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from demos_plus_rl import trained_row  # noqa: E402
from greedy_actions import _stored_rows  # noqa: E402
from rl_runs import Rows, run_summary  # noqa: E402

from navsuite.learn.runs import save_checkpoint  # noqa: E402

KEY = ("task", "seed")


def test_two_writers_keep_each_others_rows(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    first, second = Rows(path, KEY), Rows(path, KEY)  # both opened before either wrote
    first.add({"task": "grid15", "seed": 0, "value": 1})
    first.save()
    second.add({"task": "grid15", "seed": 1, "value": 2})
    second.save()
    stored = json.loads(path.read_text())["rows"]
    assert sorted((r["seed"], r["value"]) for r in stored) == [(0, 1), (1, 2)]
    assert second.find(task="grid15", seed=0)["value"] == 1  # save brings in the other's rows


def test_a_row_with_the_same_key_replaces_the_stored_one(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    rows = Rows(path, KEY)
    rows.add({"task": "grid15", "seed": 0, "value": 1})
    rows.save()
    again = Rows(path, KEY)
    again.add({"task": "grid15", "seed": 0, "value": 3})
    again.save()
    stored = json.loads(path.read_text())["rows"]
    assert [(r["seed"], r["value"]) for r in stored] == [(0, 3)]
    assert Rows(path, KEY).find(task="grid15", seed=1) is None


def test_run_summary_names_the_training_episodes_apart_from_the_evaluation_episodes(tmp_path: Path) -> None:
    (tmp_path / "metrics.csv").write_text("step,epoch,test_return,test_success,test_score\n100,1,0.5,1.0,1\n")
    save_checkpoint(tmp_path / "checkpoints" / "last.pt", env_steps=100, episodes=7, teacher_episodes=3,
                    teacher_actions=40)
    summary = run_summary(tmp_path)
    assert (summary["train_episodes"], summary["teacher_episodes"], summary["teacher_actions"]) == (7, 3, 40)
    assert "episodes" not in summary and summary["final_test_success"] == 1.0
    save_checkpoint(tmp_path / "checkpoints" / "last.pt", env_steps=100, episodes=7)  # an A3C run counts no teacher
    assert "train_episodes" not in run_summary(tmp_path)


def test_greedy_actions_keeps_rows_only_for_the_same_frames(tmp_path: Path) -> None:
    path = tmp_path / "greedy.json"
    rows = [{"method": "dqn", "run_dir": "runs/a"}, {"method": "dqfd"}]  # the second predates run_dir
    path.write_text(json.dumps({"frames": 2000, "frame_seed_base": 1_000_000, "rows": rows}))
    assert _stored_rows(path, 2000, 1_000_000) == rows[:1]
    assert _stored_rows(path, 1000, 1_000_000) == [] and _stored_rows(path, 2000, 5) == []
    assert _stored_rows(tmp_path / "missing.json", 2000, 1_000_000) == []


def test_a_longer_evaluation_reuses_a_trained_run_only_while_its_checkpoint_exists(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "kept" / "checkpoints" / "last.pt", env_steps=100)
    rows = [{"task": "reach_flag", "method": "dqfd", "seed": 0, "steps": 100, "run_dir": str(tmp_path / "gone")},
            {"task": "reach_flag", "method": "dqfd", "seed": 1, "steps": 100, "run_dir": str(tmp_path / "kept")}]
    assert trained_row(rows, "reach_flag", "dqfd", 1, 100) is rows[1]
    assert trained_row(rows, "reach_flag", "dqfd", 0, 100) is None  # its checkpoint is gone: train again
    assert trained_row(rows, "reach_flag", "dqfd", 1, 200) is None
