"""DQN and A3C from pixels on the four 3D tasks (paper §5.4, Tables 3 and 4, Figs. 12 and 13),
beside a uniformly random policy.

The paper trains 100 epochs of 250 000 steps (25 M steps per task and algorithm) and tests after
each epoch; this runs ``--steps`` env frames per task and algorithm (recorded in every row), tests
every ``--epoch-steps`` frames (250 000, the paper's epoch, or a fifth of a smaller budget) and
evaluates the final greedy policy on the evaluation seeds, beside the paper's figures. A3C is
evaluated with its training action repeat (the checkpoint's env options carry it). Tasks may be
the ``*_mash`` ones (MASH's motion and camera); they are compared with the same paper figures.

    python experiments/mash_rl.py                                      # 5 000 frames, all tasks
    python experiments/mash_rl.py --tasks reach_flag --algos a3c random --steps 2500000 \\
        --a3c-workers 8 --episodes 1000

Results: experiments/results/mash_rl.{json,md} and mash_rl.png (test return per epoch).
"""
from __future__ import annotations

import navsuite  # noqa: F401

import argparse
from pathlib import Path

from navsuite.envs.registration import MUJOCO_TASKS, frame_limit, task_spec
from navsuite.eval.evaluate import evaluate
from navsuite.experiment import (
    EXPERIMENT_TASKS,
    PAPER,
    counts_disks,
    final_evaluation,
    last_checkpoint,
    outcome,
    paper_figures,
    pyplot,
    row_command,
    run_summary,
    train,
)
from navsuite.results import ResultTable, timed
from navsuite.seeds import EVAL_SEED_BASE

ALGOS = ("dqn", "a3c", "random")
PAPER_EPOCH = 250_000
"""Env steps per epoch in the paper: each test phase follows one."""


def paper_value(task: str, algo: str) -> float | None:
    return paper_figures(task).get(algo)


def results_table(path: Path) -> ResultTable:
    """One row per task, algorithm, seed, step budget and evaluation length (random: 0 steps)."""
    return ResultTable(path, ("task", "algo", "seed", "steps", "episodes"),
                       order=lambda r: (EXPERIMENT_TASKS.index(r["task"]), ALGOS.index(r["algo"]), r["steps"], r["seed"]))


def epoch_steps(steps: int, requested: int | None) -> int:
    """Frames between test phases: as asked, else the paper's epoch, but at least 5 phases per run."""
    return requested or max(1, min(PAPER_EPOCH, steps // 5))


def episode_length(row: dict) -> str:
    """The mean evaluation episode's length: frames, or for a policy evaluated with an action
    repeat (A3C's rows since 2026-12-17) decisions, each that many frames. The repeat is the
    task's frame limit over the evaluation's time limit, which the row records in decisions."""
    result = row["eval"]
    repeat = round(frame_limit(task_spec(row["task"])) / result["time_limit"])
    if repeat <= 1:
        return f"{result['mean_steps']:.0f} frames"
    return f"{result['mean_steps']:.0f} decisions × {repeat} frames"


def write_markdown(record: dict, path: Path) -> None:
    lines = ["# DQN and A3C on the 3D tasks (paper Tables 3 and 4)", "",
             "The paper trains 25 M frames per run and tests after every 250 000; the budget here is the env-frames "
             "column. Success (eat_all_disks: disks eaten over all evaluation rounds) of the final greedy policy on "
             "evaluation seeds from 2000000, A3C with its training action repeat (5); paper figures in brackets "
             "(success %, or disks over 1000 rounds). `random`: a uniformly random policy, one action per frame.",
             "", "| task | method | env frames | test phases | eval episodes | result (paper) | mean score | "
             "mean episode length | wall time | command |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in record["rows"]:
        result = row["eval"]
        paper = paper_value(row["task"], row["algo"])
        if counts_disks(row["task"]):
            cell = f"{outcome(result, row['task'])} in {result['episodes']} rounds"
            cell += f" ({paper} in 1000)" if paper is not None else ""
        else:
            low, high = result["success_rate_ci95"]
            cell = f"{100 * result['success_rate']:.1f} % ({100 * low:.1f}–{100 * high:.1f})"
            cell += f" ({paper} %)" if paper is not None else ""
        wall = f"{row['wall_s'] / 60:.0f} min" if "wall_s" in row else "not recorded"
        command = row_command(row)
        lines.append(f"| {row['task']} | {row['algo']} | {row['env_steps']} | {len(row.get('curve', []))} | "
                     f"{result['episodes']} | {cell} | {result['mean_score']:.2f} | {episode_length(row)} | "
                     f"{wall} | {command} |")
    lines += ["", f"Versions: {record.get('versions', 'not recorded')}; file last written {record['date']}.", "",
              "Plot: `mash_rl.png` (test return per epoch, as the paper's Figs. 12 and 13 draw it).", ""]
    path.write_text("\n".join(lines) + "\n")


def plot(record: dict, path: Path) -> None:
    """Test return after each epoch, per task (Figs. 12 and 13), one line per algorithm and budget."""
    plt = pyplot()
    trained = [r for r in record["rows"] if r.get("curve")]
    tasks = [t for t in EXPERIMENT_TASKS if any(r["task"] == t for r in trained)]
    if not tasks:
        return
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.3), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for row in (r for r in trained if r["task"] == task):
            ax.plot([p["epoch"] for p in row["curve"]], [p["test_return"] for p in row["curve"]], marker="o",
                    label=f"{row['algo']} ({row['env_steps']:,} frames)")
        ax.set_title(task)
        ax.set_xlabel("epoch")
        ax.set_ylabel("test return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def measure(task: str, algo: str, args: argparse.Namespace) -> dict:
    """One row's measurement: a random policy's evaluation, or a training run and its final policy's."""
    if algo == "random":
        result = evaluate(task, "random", episodes=args.episodes, seed=EVAL_SEED_BASE, workers=args.eval_workers,
                          progress=False)["results"]["1.0"]
        return {"env_steps": 0, "curve": [], "eval": result}
    extra = {"workers": args.a3c_workers} if algo == "a3c" else {}
    run_dir = train(algo, task=task, steps=args.steps, seed=args.seed, run_root=args.runs,
                    epoch_steps=epoch_steps(args.steps, args.epoch_steps), test_episodes=args.test_episodes, **extra)
    return {**extra, **run_summary(run_dir), "eval": final_evaluation(task, last_checkpoint(run_dir), args.episodes, args.eval_workers)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(MUJOCO_TASKS), choices=EXPERIMENT_TASKS)
    parser.add_argument("--algos", nargs="+", default=["dqn", "a3c"], choices=ALGOS)
    parser.add_argument("--steps", type=int, default=5_000, help="env frames per training run")
    parser.add_argument("--epoch-steps", type=int, help="frames between test phases (default: see epoch_steps)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes per final policy")
    parser.add_argument("--test-episodes", type=int, default=5)
    parser.add_argument("--a3c-workers", type=int, default=2)
    parser.add_argument("--eval-workers", type=int, default=2)
    parser.add_argument("--runs", default="runs/experiments/mash_rl")
    parser.add_argument("--out", default="experiments/results/mash_rl")
    args = parser.parse_args()

    out = Path(args.out)
    table = results_table(out.with_suffix(".json"))
    for task in args.tasks:
        for algo in args.algos:
            steps = 0 if algo == "random" else args.steps
            if table.find_current(task=task, algo=algo, seed=args.seed, steps=steps, episodes=args.episodes):
                continue
            table.upsert({"task": task, "algo": algo, "seed": args.seed, "steps": steps, "episodes": args.episodes,
                          **timed(measure, task, algo, args)})
            report(table, out, figures=False)
    report(table, out)  # also when every row was stored: the report then names this command
    return 0


def report(table: ResultTable, out: Path, figures: bool = True) -> None:
    """Save the rows and rewrite the Markdown; with ``figures``, redraw the PNG too (once, at the
    end of a run: a plot per row cost seconds each)."""
    record = table.save(paper=PAPER)
    write_markdown(record, out.with_suffix(".md"))
    if figures:
        plot(record, out.with_suffix(".png"))


if __name__ == "__main__":
    raise SystemExit(main())
