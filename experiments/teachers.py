"""Teacher reference rows: success rate, score and episode length of every task's privileged
teacher over 200 evaluation seeds (and MASH's straight-line teacher on reach_correct_object).

    python experiments/teachers.py            # writes experiments/results/teachers.{json,md}
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import navsuite  # noqa: F401
from navsuite.eval.evaluate import evaluate
from navsuite.results import write_results
from navsuite.seeds import EVAL_SEED_BASE

ROWS = [
    ("reach_flag", {}),
    ("follow_line", {}),
    ("reach_correct_object", {"teacher": "avoid"}),
    ("reach_correct_object", {"teacher": "mash"}),
    ("eat_all_disks", {}),
    ("grid5", {}),
    ("grid15", {}),
    ("grid30", {}),
]
PAPER = {"reach_correct_object/mash": "80.2 % (MASH teacher)", "eat_all_disks": "1073 disks over 1000 rounds"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    parser.add_argument("--out", default="experiments/results/teachers")
    args = parser.parse_args()

    rows = []
    for task, kwargs in ROWS:
        label = task + (f"/{kwargs['teacher']}" if kwargs else "")
        report = evaluate(task, "teacher", episodes=args.episodes, seed=args.seed, env_kwargs=kwargs)
        rows.append({"row": label, "task": task, **kwargs, **report["results"]["1.0"]})
    out = Path(args.out)
    write_results(out.with_suffix(".json"), {"seed": args.seed, "episodes": args.episodes, "rows": rows}, indent=2)
    record = json.loads(out.with_suffix(".json").read_text())
    lines = [
        "# Teachers",
        "",
        f"`{record['command']}` — {record['date']}, seeds {args.seed}..{args.seed + args.episodes - 1} (evaluation range).",
        "",
        "| task / teacher | time limit | success (95 % CI) | mean score | mean steps | max steps | disks / episode | paper |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        low, high = row["success_rate_ci95"]
        disks = f"{row['disks_eaten_per_episode']:.2f}" if "disks_eaten_per_episode" in row else "—"
        success = "n/a" if row["task"] == "eat_all_disks" else f"{row['success_rate']:.1%} ({low:.1%}–{high:.1%})"
        lines.append(
            f"| {row['row']} | {row['time_limit']} | {success} | "
            f"{row['mean_score']:.2f} | {row['mean_steps']:.1f} | {row['max_steps']} | {disks} | {PAPER.get(row['row'], '—')} |"
        )
    lines.append("")
    lines.append("eat_all_disks has no success state; its score is the number of disks eaten (+10 each, -1 per new wall contact).")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
