"""DQN and A3C on the 2D grid (paper §5.1, Fig. 10), beside imitation from 5 demonstrations.

The paper trains 1000 epochs of 2500 steps and, after each epoch, plays one greedy test episode;
its Fig. 10 plots the running count of successful test episodes. Two cores do not run 2.5 M steps
per grid per algorithm in a session, so the budget is ``--steps`` per grid (default below,
recorded in every row); the epoch (2500 steps) and the test protocol are the paper's.

    python experiments/grid_rl.py

Results: experiments/results/grid_rl.{json,md} and grid_rl.png. Finished rows are kept, so an
interrupted run resumes (``--force`` recomputes).
"""
from __future__ import annotations

import navsuite  # noqa: F401

import argparse
from pathlib import Path
from typing import Any

from navsuite.envs.registration import GRID_TASKS, task_spec
from navsuite.experiment import GRID_IMITATION_DEMOS, grid_imitation, pyplot, row_command, run_summary, train
from navsuite.learn.policy import NetPolicy
from navsuite.results import ResultTable, Row, timed
from navsuite.rollout import EnvFactory, run_episode
from navsuite.seeds import EVAL_SEED_BASE

DEFAULT_STEPS = dict.fromkeys(GRID_TASKS, 30_000)
PAPER = "DQN and A3C solve 5x5 and 15x15 (A3C later); on 30x30 A3C never succeeds (Fig. 10); imitation solves all from 5 demonstrations"


def results_table(path: Path) -> ResultTable:
    """One row per grid, method, seed, step budget and discount (imitation: 0 steps, no discount)."""
    return ResultTable(path, ("task", "algo", "seed", "steps", "gamma"))


def grid_size(task: str) -> int:
    return task_spec(task).kwargs["size"]


def imitation_row(task: str, demonstrations: int, seed: int, runs: str, data_root: str) -> Row:
    """BC on ``demonstrations`` teacher episodes, then one greedy episode from the start."""
    data_dir = Path(data_root) / (task if demonstrations == GRID_IMITATION_DEMOS else f"{task}-{demonstrations}demos")
    run_dir, samples = grid_imitation(task, data_dir, seed, runs, demonstrations)
    env = EnvFactory(task).make(privileged=False)
    result = run_episode(env, NetPolicy.from_checkpoint(run_dir), seed=EVAL_SEED_BASE)
    env.close()
    return {"task": task, "algo": "imitation", "seed": seed, "steps": 0, "gamma": None,
            "demonstrations": demonstrations, "samples": samples, "success": result.success,
            "episode_steps": result.steps, "run_dir": str(run_dir)}


def write_markdown(record: dict, path: Path) -> None:
    """Each row with its own command and wall time (rows come from different invocations)."""
    lines = ["# DQN and A3C on the grid (paper §5.1, Fig. 10)", "",
             "Test protocol: after every epoch of 2500 env steps, one greedy episode from the start cell on test "
             f"seeds; score = successful test episodes so far. Paper: {PAPER}.", "",
             "| grid | method | env steps | epochs | test successes (score) | last test | first success at epoch | "
             "wall time | command |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in sorted(record["rows"], key=lambda r: (GRID_TASKS.index(r["task"]), r["algo"], r["steps"], r["seed"])):
        wall = f"{row['wall_s'] / 60:.1f} min" if "wall_s" in row else "not recorded"
        if row["algo"] == "imitation":
            lines.append(f"| {row['task']} | imitation ({row['demonstrations']} demos, {row['samples']} samples) | 0 | – | – | "
                         f"{'success' if row['success'] else 'failure'} ({row['episode_steps']} steps) | – | {wall} | "
                         f"{row_command(row)} |")
            continue
        curve = row["curve"]
        score = int(curve[-1]["test_score"]) if curve else 0
        first = next((int(p["epoch"]) for p in curve if p["test_success"] > 0), None)
        lines.append(f"| {row['task']} | {row['algo']} (seed {row['seed']}, γ {row.get('gamma', 0.99)}) | {row['env_steps']} | {len(curve)} | "
                     f"{score} / {len(curve)} | {'success' if curve and curve[-1]['test_success'] else 'failure'} | "
                     f"{first if first is not None else 'never'} | {wall} | {row_command(row)} |")
    lines += ["", f"Versions: {record.get('versions', 'not recorded')}; file last written {record['date']}.", "",
              "Plot: `grid_rl.png`.", ""]
    path.write_text("\n".join(lines) + "\n")


def plot(record: dict, path: Path) -> None:
    plt = pyplot()
    tasks = sorted({r["task"] for r in record["rows"] if r["algo"] != "imitation"}, key=GRID_TASKS.index)
    if not tasks:
        return
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for row in (r for r in record["rows"] if r["task"] == task and r["algo"] != "imitation"):
            curve = row["curve"]
            ax.plot([p["epoch"] for p in curve], [p["test_score"] for p in curve],
                    linestyle="-" if row["algo"] == "dqn" else "--", marker="o" if row["algo"] == "dqn" else "x",
                    label=f"{row['algo']} (seed {row['seed']}, γ {row.get('gamma', 0.99)}, {row['env_steps']:,} steps)")
        ax.set_title(f"{grid_size(task)}x{grid_size(task)} grid")
        ax.set_xlabel("epoch (2500 env steps)")
        ax.set_ylabel("score (successful test episodes)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(DEFAULT_STEPS), choices=list(DEFAULT_STEPS))
    parser.add_argument("--algos", nargs="+", default=["dqn", "a3c"], choices=["dqn", "a3c"])
    parser.add_argument("--steps", type=int, help="env steps per run (default: per grid, see DEFAULT_STEPS)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--epoch-steps", type=int, help="env steps between test episodes (default: the paper's 2500)")
    parser.add_argument("--a3c-workers", type=int, default=2, help="A3C processes (the paper's 8; 2 cores here)")
    parser.add_argument("--demonstrations", type=int, default=GRID_IMITATION_DEMOS)
    parser.add_argument("--data-root", default="data", help="the grid demonstrations go to DATA_ROOT/<grid>")
    parser.add_argument("--gamma", type=float, default=0.9,
                        help="discount; 0.9 because at 0.99 adjacent cells' values differ by 1 %% and DQN's greedy "
                             "policy on 5x5 broke down after learning it (the gamma 0.99 row in the results)")
    parser.add_argument("--runs", default="runs/experiments/grid_rl")
    parser.add_argument("--out", default="experiments/results/grid_rl")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()

    out = Path(args.out)
    table = results_table(out.with_suffix(".json"))
    for task in args.tasks:
        for seed in args.seeds:
            if args.force or table.find_current(task=task, algo="imitation", seed=seed, steps=0, gamma=None) is None:
                table.upsert(timed(imitation_row, task, args.demonstrations, seed, args.runs, args.data_root))
                report(table, out, figures=False)
            for algo in args.algos:
                steps = args.steps or DEFAULT_STEPS[task]
                if args.force or not table.find_current(task=task, algo=algo, seed=seed, steps=steps, gamma=args.gamma):
                    table.upsert(timed(rl_row, task, algo, seed, steps, args))
                    report(table, out, figures=False)
    report(table, out)  # also when every row was stored: the report then names this command
    return 0


def rl_row(task: str, algo: str, seed: int, steps: int, args: argparse.Namespace) -> Row:
    # DQN's ε decays over a third of the budget: the default tenth (3000 steps on 5x5) left too
    # little exploration at these short budgets
    extra: dict[str, Any] = {"workers": args.a3c_workers} if algo == "a3c" else {"exploration_steps": steps // 3}
    if args.epoch_steps:
        extra["epoch_steps"] = args.epoch_steps
    run_dir = train(algo, task=task, steps=steps, seed=seed, run_root=args.runs, gamma=args.gamma, **extra)
    return {"task": task, "algo": algo, "seed": seed, "steps": steps, "gamma": args.gamma, **extra, **run_summary(run_dir)}


def report(table: ResultTable, out: Path, figures: bool = True) -> None:
    """Save the rows and rewrite the Markdown; with ``figures``, redraw the PNG too (once, at the
    end of a run: a plot per row cost seconds each)."""
    record = table.save(paper=PAPER)
    write_markdown(record, out.with_suffix(".md"))
    if figures:
        plot(record, out.with_suffix(".png"))


if __name__ == "__main__":
    raise SystemExit(main())
