"""The result table (navsuite/results.py): a row's key decides what it replaces, a save merges
into the file as it is then (so two experiment processes sharing a file keep each other's rows),
every file carries the command, date and library versions, and the committed results load."""
from __future__ import annotations

import json
import multiprocessing as mp
from datetime import datetime
from pathlib import Path

import pytest

from navsuite.results import ResultTable, read_results, write_results

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results"
KEY = ("task", "seed")
ROWS_PER_WRITER = 8


def test_a_row_with_the_same_key_replaces_the_stored_one(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    table = ResultTable(path, KEY)
    table.upsert({"task": "grid15", "seed": 0, "value": 1})
    table.upsert({"task": "grid15", "seed": 1, "value": 2})
    table.upsert({"task": "grid15", "seed": 0, "value": 3})
    assert [(r["seed"], r["value"]) for r in table.rows] == [(1, 2), (0, 3)]
    table.save()
    again = ResultTable(path, KEY)
    again.upsert({"task": "grid15", "seed": 1, "value": 4})
    again.save()
    assert sorted((r["seed"], r["value"]) for r in read_results(path)["rows"]) == [(0, 3), (1, 4)]
    assert ResultTable(path, KEY).find(task="grid15", seed=2) is None


def test_defaults_give_rows_that_predate_a_field_their_key(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    write_results(path, {"rows": [{"task": "follow_line", "net": "fast", "value": 1}]})  # written before frame_stack
    table = ResultTable(path, ("task", "net", "frame_stack"), defaults={"frame_stack": 1})
    assert table.find(task="follow_line", net="fast")["value"] == 1
    assert table.select(task="follow_line", frame_stack=1) == table.rows
    table.upsert({"task": "follow_line", "net": "fast", "frame_stack": 1, "value": 2})
    table.upsert({"task": "follow_line", "net": "fast", "frame_stack": 2, "value": 3})
    assert sorted(r["value"] for r in table.save()["rows"]) == [2, 3]


def test_find_wants_the_whole_key(tmp_path: Path) -> None:
    table = ResultTable(tmp_path / "results.json", KEY)
    with pytest.raises(TypeError, match="missing"):
        table.find(task="grid15")
    with pytest.raises(TypeError, match="unknown"):
        table.find(task="grid15", seed=0, value=1)


def test_a_save_keeps_the_rows_another_table_saved_meanwhile(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    first, second = ResultTable(path, KEY), ResultTable(path, KEY)  # both opened before either wrote
    first.upsert({"task": "grid15", "seed": 0})
    first.save()
    second.upsert({"task": "grid15", "seed": 1})
    second.save()
    assert sorted(r["seed"] for r in read_results(path)["rows"]) == [0, 1]
    assert second.find(task="grid15", seed=0) is not None  # a save brings in the other's rows


def test_a_removal_applies_to_rows_saved_after_the_table_was_opened(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    stale, other = ResultTable(path, KEY), ResultTable(path, KEY)
    other.upsert({"task": "grid15", "seed": 0, "run": "old"})
    other.upsert({"task": "grid5", "seed": 0, "run": "old"})
    other.save()
    stale.remove(lambda r: r["task"] == "grid15" and r["run"] == "old")
    stale.upsert({"task": "grid15", "seed": 1, "run": "new"})
    record = stale.save()
    assert sorted((r["task"], r["seed"]) for r in record["rows"]) == [("grid15", 1), ("grid5", 0)]


def test_order_sorts_the_rows_as_written(tmp_path: Path) -> None:
    table = ResultTable(tmp_path / "results.json", KEY, order=lambda r: r["seed"])
    for seed in (2, 0, 1):
        table.upsert({"task": "grid5", "seed": seed})
    assert [r["seed"] for r in table.save()["rows"]] == [0, 1, 2]


def _write_rows(path: str, writer: int, barrier) -> None:
    """A process with a stale view of the file (opened before the other one wrote) saving its
    rows one at a time, as an experiment saves after every run."""
    table = ResultTable(path, ("writer", "index"))
    barrier.wait()
    for index in range(ROWS_PER_WRITER):
        table.upsert({"writer": writer, "index": index})
        table.save(note="shared")


def test_two_processes_writing_one_file_keep_each_others_rows(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    context = mp.get_context("spawn")
    barrier = context.Barrier(2)
    writers = [context.Process(target=_write_rows, args=(str(path), writer, barrier)) for writer in (0, 1)]
    for process in writers:
        process.start()
    for process in writers:
        process.join()
    assert [process.exitcode for process in writers] == [0, 0]
    rows = read_results(path)["rows"]
    assert sorted((r["writer"], r["index"]) for r in rows) == [(w, i) for w in (0, 1) for i in range(ROWS_PER_WRITER)]
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".tmp"] == []  # every write was renamed into place


def test_a_saved_file_and_its_rows_name_their_command_date_library_versions_and_code(tmp_path: Path) -> None:
    table = ResultTable(tmp_path / "results.json", KEY)
    table.upsert({"task": "grid5", "seed": 0})
    record = table.save(paper="Fig. 10")
    stored = json.loads((tmp_path / "results.json").read_text())
    assert stored == record
    assert stored["command"].startswith("python ") and datetime.fromisoformat(stored["date"]).tzinfo is not None
    assert {"numpy", "gymnasium"} <= set(stored["versions"])
    assert stored["paper"] == "Fig. 10" and stored["code"] == stored["rows"][0]["code"]
    [row] = stored["rows"]
    # The row is stamped when it is upserted, the file when it is saved: a second may pass between.
    assert row == {"task": "grid5", "seed": 0, "date": row["date"], **{k: stored[k] for k in ("command", "versions", "code")}}
    assert datetime.fromisoformat(row["date"]) <= datetime.fromisoformat(stored["date"])
    assert table.header["paper"] == "Fig. 10"


COMMITTED = sorted(path for path in RESULTS.glob("*.json") if "rows" in json.loads(path.read_text()))


def test_committed_results_are_found() -> None:
    assert {path.stem for path in COMMITTED} >= {"active", "demos_plus_rl", "grid_rl", "imitation", "mash_rl",
                                                 "teachers", "follow_line_failures"}


@pytest.mark.parametrize("path", COMMITTED, ids=lambda path: path.stem)
def test_committed_results_load_and_keep_their_rows_through_a_save(path: Path, tmp_path: Path) -> None:
    stored = json.loads(path.read_text())
    table = ResultTable(path, ())
    assert table.rows == stored["rows"] and table.header["command"] == stored["command"]
    copy = tmp_path / path.name
    copy.write_text(path.read_text())
    stamp = {"command": None, "date": None, "versions": None, "code": None}  # the header of the save
    extras = {name: value for name, value in table.header.items() if name not in stamp}
    ResultTable(copy, ()).save(**extras)
    assert read_results(copy) | stamp == stored | stamp
