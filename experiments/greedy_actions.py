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
from pathlib import Path

import numpy as np

from navsuite.data import load_split
from navsuite.experiment import last_checkpoint
from navsuite.learn.policy import NetPolicy
from navsuite.results import ResultTable, Row, read_results


def results_table(path: Path, frames: int, seed_base: int) -> ResultTable:
    """One row per run, in the order of demos_plus_rl's tables. Stored rows count only when they
    were measured on the same frames, and only if they name their run (older rows do not): they
    are kept for runs whose checkpoints are gone (a fresh checkout has no ``runs/``), and a run
    trained again has a new ``run_dir`` and is measured anew."""
    table = ResultTable(path, ("run_dir",), order=lambda r: (r["steps"], r["method"], r["seed"]))
    same_frames = (table.header.get("frames"), table.header.get("frame_seed_base")) == (frames, seed_base)
    table.remove(lambda r: not same_frames or "run_dir" not in r)
    return table


def measure(run: Row, frames: np.ndarray, teacher: np.ndarray, names: list[str]) -> Row:
    """The share of each greedy action of ``run``'s final policy on ``frames``, and how often it
    is the teacher's."""
    policy = NetPolicy.from_checkpoint(last_checkpoint(run["run_dir"]))
    greedy = policy.act(frames, [{}] * len(frames), range(len(frames)))
    counts = np.bincount(greedy, minlength=len(names))
    return {"method": run["method"], "steps": run["steps"], "seed": run["seed"], "run_dir": run["run_dir"],
            "greedy_action_share": {n: round(float(c) / len(frames), 3) for n, c in zip(names, counts)},
            "agrees_with_teacher": round(float(np.mean(greedy == teacher)), 3),
            "eval_success_rate": run["eval"]["success_rate"]}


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
    names, seed_base = list(test.manifest["action_names"]), test.manifest["seed_base"]
    # one row per run: a longer evaluation of the same run adds a row to demos_plus_rl; its rate counts
    runs = {r["run_dir"]: r for r in sorted((r for r in read_results(args.results)["rows"] if r["task"] == args.task),
                                            key=lambda r: r["episodes"])}
    out = Path(args.out or f"experiments/results/greedy_actions_{args.task}")
    table = results_table(out.with_suffix(".json"), len(frames), seed_base)
    table.remove(lambda r: r["run_dir"] not in runs)
    for run in runs.values():
        if last_checkpoint(run["run_dir"]).exists():  # else the row measured earlier on it, if any, stays
            table.upsert(measure(run, frames, teacher, names))
    teacher_share = {n: round(float(c) / len(frames), 3) for n, c in zip(names, np.bincount(teacher, minlength=len(names)))}
    record = table.save(task=args.task, frames=len(frames), frame_seed_base=seed_base, teacher_share=teacher_share)
    write_markdown(record, out.with_suffix(".md"))
    print(out.with_suffix(".md").read_text())
    return 0


def write_markdown(record: dict, path: Path) -> None:
    share = record["teacher_share"]
    names = list(share)
    lines = [f"# Greedy actions of the demos_plus_rl policies on {record['task']}", "",
             f"Command: `{record['command']}` ({record['date']}). Frames: the first {record['frames']} of the held-out "
             f"test split (seeds from {record['frame_seed_base']}).", "",
             "| method | env steps | seed | " + " | ".join(names) + " | agrees with teacher | eval success |",
             "|---|---|---|" + "---|" * len(names) + "---|---|",
             "| teacher | – | – | " + " | ".join(f"{100 * share[n]:.1f} %" for n in names) + " | 100 % | – |"]
    for r in record["rows"]:
        lines.append(f"| {r['method']} | {r['steps']} | {r['seed']} | "
                     + " | ".join(f"{100 * r['greedy_action_share'][n]:.1f} %" for n in names)
                     + f" | {100 * r['agrees_with_teacher']:.1f} % | {100 * r['eval_success_rate']:.1f} % |")
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
