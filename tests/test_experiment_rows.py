"""The experiment scripts' results rows (experiments/rl_runs.py): stored rows are found by key, and
two processes sharing a results file keep each other's rows."""
from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from rl_runs import Rows  # noqa: E402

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
