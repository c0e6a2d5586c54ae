"""Teacher reference rows: success rate, score and episode length of every task's privileged
teacher over 200 evaluation seeds (and MASH's teachers where a task has another: the waypoint teacher
of follow_line, the straight-line teacher of reach_correct_object),
under the default agent profile and under MASH's (the ``*_mash`` tasks: 0.033 m and 3° per action),
and at A3C's action repeat of 5 (its time limits in decisions, ``ceil(frames / 5)``).

    python experiments/teachers.py                 # writes experiments/results/teachers.{json,md}
    python experiments/teachers.py --workers 1     # the same rows on one core
    python experiments/teachers.py --rows follow_line_mash --out /tmp/teachers   # a try-out of one row
"""
from __future__ import annotations

import navsuite  # noqa: F401

import argparse
from pathlib import Path

from navsuite.eval.evaluate import evaluate
from navsuite.experiment import counts_disks, outcome, row_command
from navsuite.results import ResultTable, timed
from navsuite.seeds import EVAL_SEED_BASE

ROWS = [
    ("reach_flag", {}),
    ("follow_line", {}),
    ("follow_line", {"teacher": "mash"}),
    ("reach_correct_object", {"teacher": "avoid"}),
    ("reach_correct_object", {"teacher": "mash"}),
    ("eat_all_disks", {}),
    ("grid5", {}),
    ("grid15", {}),
    ("grid30", {}),
    ("reach_flag_mash", {}),
    ("follow_line_mash", {}),
    ("follow_line_mash", {"teacher": "mash"}),
    ("reach_correct_object_mash", {"teacher": "avoid"}),
    ("reach_correct_object_mash", {"teacher": "mash"}),
    ("eat_all_disks_mash", {}),
    # at A3C's control rate (docs/tasks.md: the tolerance follows the action repeat)
    ("reach_flag", {"action_repeat": 5}),
    ("follow_line", {"action_repeat": 5}),
    ("reach_correct_object", {"action_repeat": 5}),
    ("eat_all_disks", {"action_repeat": 5}),
    ("reach_flag_mash", {"action_repeat": 5}),
    ("follow_line_mash", {"action_repeat": 5}),
]
LABELS = [task + (f"/{kwargs['teacher']}" if "teacher" in kwargs else "")
          + (f", action repeat {kwargs['action_repeat']}" if "action_repeat" in kwargs else "") for task, kwargs in ROWS]
"""Each row's name: its task, the teacher where a task has several, and the frames per decision
where they are more than one."""
PAPER = {
    "reach_correct_object/mash": "80.2 % (MASH teacher)",
    "reach_correct_object_mash/mash": "80.2 % (MASH teacher)",
    "eat_all_disks": "1073 disks over 1000 rounds",
    "eat_all_disks_mash": "1073 disks over 1000 rounds",
}


def results_table(path: Path) -> ResultTable:
    """One row per entry of ``ROWS``, in its order; a row no longer in ``ROWS`` is dropped."""
    table = ResultTable(path, ("row",), order=lambda r: LABELS.index(r["row"]))
    table.remove(lambda r: r["row"] not in LABELS)
    return table


def teacher_row(label: str, task: str, env_kwargs: dict, args: argparse.Namespace) -> dict:
    report = evaluate(task, "teacher", episodes=args.episodes, seed=args.seed, env_kwargs=env_kwargs,
                      workers=args.workers)
    return {"row": label, "task": task, **env_kwargs, **report["results"]["1.0"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    parser.add_argument("--out", default="experiments/results/teachers")
    parser.add_argument("--workers", type=int, default=2, help="evaluation processes (one per core)")
    parser.add_argument("--rows", nargs="+", default=LABELS, choices=LABELS, help="rows to (re)measure")
    args = parser.parse_args()

    out = Path(args.out)
    table = results_table(out.with_suffix(".json"))
    for (task, kwargs), label in zip(ROWS, LABELS):
        if label not in args.rows:
            continue
        table.upsert(timed(teacher_row, label, task, kwargs, args))
    record = table.save(seed=args.seed, episodes=args.episodes)
    write_markdown(record, out.with_suffix(".md"))
    print(out.with_suffix(".md").read_text())
    return 0


def write_markdown(record: dict, path: Path) -> None:
    first, last = record["seed"], record["seed"] + record["episodes"] - 1
    lines = [
        "# Teachers",
        "",
        f"File last written by `{record['command']}` ({record['date']}); each row's own command is in its last "
        f"column. Seeds {first}..{last} (evaluation range).",
        "",
        "| task / teacher | time limit | success (95 % CI) | mean score | mean steps | max steps | disks / episode | paper "
        "| command (date) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in record["rows"]:
        disks = f"{row['disks_eaten_per_episode']:.2f}" if "disks_eaten_per_episode" in row else "—"
        success = "n/a" if counts_disks(row["task"]) else outcome(row, row["task"])
        source = row_command(row) + (f" ({row['date'][:10]})" if "command" in row else "")
        lines.append(
            f"| {row['row']} | {row['time_limit']} | {success} | "
            f"{row['mean_score']:.2f} | {row['mean_steps']:.1f} | {row['max_steps']} | {disks} | {PAPER.get(row['row'], '—')} "
            f"| {source} |"
        )
    lines.append("")
    lines.append("eat_all_disks has no success state; its score is the number of disks eaten (+10 each, -1 per new wall contact).")
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
