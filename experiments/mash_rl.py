"""DQN and A3C from pixels on the four 3D tasks (paper §5.4, Tables 3 and 4, Figs. 12 and 13).

The paper trains 100 epochs of 250 000 steps (25 M steps per task and algorithm); this runs
``--steps`` env steps per task and algorithm (recorded in every row) and evaluates the final greedy
policy on the evaluation seeds, beside the paper's figures.

    python experiments/mash_rl.py

Results: experiments/results/mash_rl.{json,md} and mash_rl.png (test return against env steps).
"""
from __future__ import annotations

import navsuite  # noqa: F401

import argparse
from pathlib import Path

from navsuite.envs.registration import MUJOCO_TASKS
from navsuite.experiment import counts_disks, final_evaluation, last_checkpoint, outcome, pyplot, run_summary, train
from navsuite.results import ResultTable

PAPER = {  # success rate in % (Table 3), disks eaten over 1000 rounds (Table 4)
    "reach_flag": {"dqn": 6.4, "a3c": 7.6, "imitation": 96.2},
    "reach_correct_object": {"dqn": 6.0, "a3c": 8.9, "imitation": 53.1},
    "follow_line": {"dqn": 0.0, "a3c": 0.0, "imitation": 40.7},
    "eat_all_disks": {"dqn": 51, "a3c": 45, "imitation": 1051},
}


def results_table(path: Path) -> ResultTable:
    """One row per task, algorithm, seed, step budget and evaluation length."""
    return ResultTable(path, ("task", "algo", "seed", "steps", "episodes"))


def write_markdown(record: dict, path: Path) -> None:
    lines = ["# DQN and A3C on the 3D tasks (paper Tables 3 and 4)", "",
             f"Command: `{record['command']}` ({record['date']}). The paper trains 25 M steps per run; the budget "
             "here is the env-steps column. Success (eat_all_disks: disks eaten over all evaluation rounds) of the "
             "final greedy policy on evaluation seeds; paper figures in brackets (success %, or disks over 1000 rounds).",
             "", "| task | method | env steps | eval episodes | result (paper) | mean score | mean steps |",
             "|---|---|---|---|---|---|---|"]
    for row in sorted(record["rows"], key=lambda r: (MUJOCO_TASKS.index(r["task"]), r["algo"])):
        result = row["eval"]
        paper = PAPER[row["task"]][row["algo"]]
        if counts_disks(row["task"]):
            cell = f"{outcome(result, row['task'])} in {result['episodes']} rounds ({paper} in 1000)"
        else:
            low, high = result["success_rate_ci95"]
            cell = f"{100 * result['success_rate']:.1f} % ({100 * low:.1f}–{100 * high:.1f}) ({paper} %)"
        lines.append(f"| {row['task']} | {row['algo']} | {row['env_steps']} | {result['episodes']} | {cell} | "
                     f"{result['mean_score']:.2f} | {result['mean_steps']:.0f} |")
    lines += ["", "Plot: `mash_rl.png` (test return against env steps).", ""]
    path.write_text("\n".join(lines) + "\n")


def plot(record: dict, path: Path) -> None:
    plt = pyplot()
    tasks = [t for t in MUJOCO_TASKS if any(r["task"] == t for r in record["rows"])]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.3), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for row in (r for r in record["rows"] if r["task"] == task):
            ax.plot([p["step"] for p in row["curve"]], [p["test_return"] for p in row["curve"]], marker="o", label=row["algo"])
        ax.set_title(task)
        ax.set_xlabel("env steps")
        ax.set_ylabel("test return")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(MUJOCO_TASKS), choices=MUJOCO_TASKS)
    parser.add_argument("--algos", nargs="+", default=["dqn", "a3c"], choices=["dqn", "a3c"])
    parser.add_argument("--steps", type=int, default=5_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes per final policy")
    parser.add_argument("--test-episodes", type=int, default=5)
    parser.add_argument("--a3c-workers", type=int, default=2)
    parser.add_argument("--runs", default="runs/experiments/mash_rl")
    parser.add_argument("--out", default="experiments/results/mash_rl")
    args = parser.parse_args()

    out = Path(args.out)
    table = results_table(out.with_suffix(".json"))
    for task in args.tasks:
        for algo in args.algos:
            if table.find(task=task, algo=algo, seed=args.seed, steps=args.steps, episodes=args.episodes):
                continue
            extra = {"workers": args.a3c_workers} if algo == "a3c" else {}
            run_dir = train(algo, task=task, steps=args.steps, seed=args.seed, run_root=args.runs,
                            epoch_steps=max(1, args.steps // 5), test_episodes=args.test_episodes, **extra)
            table.upsert({"task": task, "algo": algo, "seed": args.seed, "steps": args.steps, "episodes": args.episodes,
                          **extra, **run_summary(run_dir),
                          "eval": final_evaluation(task, last_checkpoint(run_dir), args.episodes)})
            record = table.save(paper=PAPER)
            write_markdown(record, out.with_suffix(".md"))
            plot(record, out.with_suffix(".png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
