"""Which action each final policy of ``demos_plus_rl.py`` chooses greedily on the held-out
demonstration frames of its task, beside the teacher's choice on the same frames.

A policy whose greedy action is the same on every frame has collapsed: its evaluation then does
not depend on how long it trained, which is why such rows repeat their numbers across budgets.

    python experiments/greedy_actions.py --task reach_flag

Results: experiments/results/greedy_actions_<task>.{json,md}. A run whose checkpoint is gone keeps
the row measured on it before.
"""
from __future__ import annotations

import navsuite  # noqa: F401

import argparse
import json
from pathlib import Path

import numpy as np

from navsuite.data import load_split
from navsuite.eval.policies import NetPolicy
from navsuite.results import command_line, write_results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="reach_flag")
    parser.add_argument("--frames", type=int, default=2000, help="held-out frames (the first N of the test split)")
    parser.add_argument("--results", default="experiments/results/demos_plus_rl.json")
    parser.add_argument("--data-root", default="data")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()

    test = load_split(Path(args.data_root) / args.task / "test")
    frames, teacher = test.frames[: args.frames], test.actions[: args.frames]
    names = list(test.manifest["action_names"])
    rows = [r for r in json.loads(Path(args.results).read_text())["rows"] if r["task"] == args.task]
    out = Path(args.out or f"experiments/results/greedy_actions_{args.task}")
    stored = {r["run_dir"]: r for r in _stored_rows(out.with_suffix(".json"), len(frames), test.manifest["seed_base"])}
    out_rows = []
    for row in sorted(rows, key=lambda r: (r["steps"], r["method"], r["seed"])):
        checkpoint = Path(row["run_dir"]) / "checkpoints" / "last.pt"
        if not checkpoint.exists():
            if row["run_dir"] in stored:  # measured earlier on the same run
                out_rows.append(stored[row["run_dir"]])
            continue
        greedy = NetPolicy(checkpoint).act(frames, [{}] * len(frames))
        counts = np.bincount(greedy, minlength=len(names))
        out_rows.append({"method": row["method"], "steps": row["steps"], "seed": row["seed"], "run_dir": row["run_dir"],
                         "greedy_action_share": {n: round(float(c) / len(frames), 3) for n, c in zip(names, counts)},
                         "agrees_with_teacher": round(float(np.mean(greedy == teacher)), 3),
                         "eval_success_rate": row["eval"]["success_rate"]})
    teacher_share = {n: round(float(c) / len(frames), 3) for n, c in zip(names, np.bincount(teacher, minlength=len(names)))}
    record = write_results(out.with_suffix(".json"), {"task": args.task, "frames": len(frames),
                                                      "frame_seed_base": test.manifest["seed_base"],
                                                      "teacher_share": teacher_share, "rows": out_rows}, indent=1)
    stamped = json.loads(record.read_text())
    lines = [f"# Greedy actions of the demos_plus_rl policies on {args.task}", "",
             f"Command: `{command_line()}` ({stamped['date']}). Frames: the first {len(frames)} of the held-out "
             f"test split (seeds from {test.manifest['seed_base']}).", "",
             "| method | env steps | seed | " + " | ".join(names) + " | agrees with teacher | eval success |",
             "|---|---|---|" + "---|" * len(names) + "---|---|",
             "| teacher | – | – | " + " | ".join(f"{100 * teacher_share[n]:.1f} %" for n in names) + " | 100 % | – |"]
    for r in out_rows:
        lines.append(f"| {r['method']} | {r['steps']} | {r['seed']} | "
                     + " | ".join(f"{100 * r['greedy_action_share'][n]:.1f} %" for n in names)
                     + f" | {100 * r['agrees_with_teacher']:.1f} % | {100 * r['eval_success_rate']:.1f} % |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def _stored_rows(path: Path, frames: int, seed_base: int) -> list[dict]:
    """Rows of an earlier run on the same frames: kept for runs whose checkpoints are gone (a
    fresh checkout has no ``runs/``). A run trained again has a new ``run_dir`` and is measured anew."""
    if not path.exists():
        return []
    record = json.loads(path.read_text())
    same_frames = (record["frames"], record["frame_seed_base"]) == (frames, seed_base)
    return [r for r in record["rows"] if "run_dir" in r] if same_frames else []


if __name__ == "__main__":
    raise SystemExit(main())
