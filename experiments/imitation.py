"""Direct imitation on the four MuJoCo tasks, beside the paper's Tables 3/4 and its Fig. 11.

For each task and network: teacher demonstrations (train + held-out test, disjoint seeds) ->
behavioural cloning -> evaluation over ``--episodes`` rounds on evaluation seeds, with the teacher
on the same seeds as the reference row, and for reach_flag the time-limit sweep of Fig. 11.

    python experiments/imitation.py                     # all tasks, both nets, 1000 rounds
    python experiments/imitation.py --tasks reach_flag --nets fast --episodes 200

Results: experiments/results/imitation.{json,md} and imitation_time_limits.png. Rows already in
the JSON (same task, net, samples, epochs, episodes) are kept, so an interrupted run resumes; the
teacher's reference results are reused from a stored row of the same task and rounds (``--force``
evaluates everything again). A row's network is taken from a stored run of the same configuration
and demonstrations when there is one (:func:`navsuite.learn.imitation.imitation_run`), so a row
with more evaluation rounds evaluates the network of the shorter one; remove the run directory to
train it again.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)
from navsuite.data import collect_demos
from navsuite.envs.registration import MUJOCO_TASKS, task_spec
from navsuite.envs.wrappers import frame_stack_kwargs
from navsuite.eval.evaluate import evaluate
from navsuite.experiment import (
    EXPERIMENT_TASKS,
    IMITATION_DEFAULTS,
    counts_disks,
    driver_variant,
    imitation_table,
    last_checkpoint,
    outcome,
    paper_figures,
    training_seed,
    variant_dataset,
    variant_label,
    pyplot,
)
from navsuite.learn.imitation import BCConfig, imitation_run
from navsuite.learn.nets import NETS
from navsuite.learn.runs import load_checkpoint
from navsuite.results import ResultTable, Row, code_fingerprint, read_results, timed
from navsuite.seeds import EVAL_SEED_BASE, TEST_SEED_BASE, TRAIN_SEED_BASE

SWEEP = (0.5, 1.0, 1.5, 2.0)
SWEEP_TASK = "reach_flag"
"""The task of the time-limit sweep (Fig. 11); the other tasks are evaluated at their registered limit."""


def stored_teacher(task: str, args: argparse.Namespace, scales: tuple[float, ...], table: ResultTable) -> dict | None:
    """The teacher's results from a stored row on the same evaluation episodes, unless ``--force``.

    The teacher reads the privileged state, never the frames, and is deterministic, so its results
    depend on the task's rules (:attr:`~navsuite.envs.registration.TaskSpec.rules`), the evaluation
    seeds and the time limits only: a new network's row need not run it again (on eat_all_disks
    that is 500 000 steps). A row stored under other rules, or before rows recorded them, is not
    reused: the teacher's figure of eat_all_disks_mash changed with its eating rule.
    """
    if args.force:
        return None
    wanted, rules = {str(scale) for scale in scales}, task_spec(task).rules
    rows = table.select(lambda r: set(r["teacher"]) == wanted and r.get("rules") == rules,
                        task=task, episodes=args.episodes, teacher_option=args.teacher, action_repeat=args.action_repeat)
    return rows[0]["teacher"] if rows else None


def teacher_options(args: argparse.Namespace) -> dict:
    """The env options the row's teacher acts under: which teacher, when one is given, and the
    frames per decision, when more than one."""
    return {**({"teacher": args.teacher} if args.teacher else {}),
            **({"action_repeat": args.action_repeat} if args.action_repeat > 1 else {})}


def env_options(args: argparse.Namespace) -> dict:
    """The env options of a row's demonstrations and student: the frame stack, the teacher and the
    action repeat."""
    return {**frame_stack_kwargs(args.frame_stack), **teacher_options(args)}


def variant(args: argparse.Namespace) -> dict:
    """The row's variant fields: the loss and those the drivers share (:func:`driver_variant`)."""
    return {"balanced": args.balance_classes, **driver_variant(args)}


def run_row(task: str, net: str, args: argparse.Namespace, table: ResultTable) -> Row:
    data = variant_dataset(args.data_root, task, driver_variant(args))
    env_kwargs = env_options(args)
    collect_demos(task, data, samples=args.samples, test_samples=args.samples, seed=TRAIN_SEED_BASE,
                  test_seed=TEST_SEED_BASE, env_kwargs=env_kwargs, workers=args.workers, noise=args.demo_noise,
                  stride=args.demo_stride)
    config = BCConfig(task=task, net=net, epochs=args.epochs, seed=args.seed, threads=args.threads, run_root=args.runs,
                      balance_classes=args.balance_classes, mirror=args.mirror)
    run_dir = imitation_run(config, data, env_kwargs)
    checkpoint = last_checkpoint(run_dir)
    scales = SWEEP if task == SWEEP_TASK else (1.0,)
    policy = evaluate(task, str(checkpoint), episodes=args.episodes, seed=EVAL_SEED_BASE, time_limit_scales=scales,
                      workers=args.workers, sample=args.sample)
    teacher = stored_teacher(task, args, scales, table) or evaluate(
        task, "teacher", episodes=args.episodes, seed=EVAL_SEED_BASE, time_limit_scales=scales,
        workers=args.workers, env_kwargs=teacher_options(args) or None)["results"]
    return {
        "task": task, "net": net, "samples": args.samples, "epochs": args.epochs, "episodes": args.episodes,
        "seed": args.seed, **variant(args), "run_dir": str(run_dir),
        "test_error": load_checkpoint(checkpoint)["metrics"]["test_error"], "rules": task_spec(task).rules,
        "policy": policy["results"], "teacher": teacher,
    }


def write_markdown(record: dict, path: Path) -> None:
    lines = [
        "# Direct imitation (paper §5.4, Tables 3/4, Fig. 11)", "",
        f"Regenerate: `python experiments/imitation.py` (each row's own command and date are below). "
        f"Demonstrations from seeds {TRAIN_SEED_BASE}+ (train) and {TEST_SEED_BASE}+ (test); evaluation on seeds "
        f"{EVAL_SEED_BASE}+.", "",
        "| task | net | samples | epochs | test error (paper) | success over rounds, 95 % CI (paper) | teacher success | rounds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in record["rows"]:
        policy, teacher = row["policy"]["1.0"], row["teacher"]["1.0"]
        paper = paper_figures(row["task"])
        if counts_disks(row["task"]):
            ratio = policy["disks_eaten_total"] / max(1, teacher["disks_eaten_total"])
            result = (f"{policy['disks_eaten_total']} disks = {ratio:.1%} of the teacher's "
                      f"(paper: {paper['imitation']}/{paper['teacher']} = {paper['imitation'] / paper['teacher']:.1%})")
            teacher_cell = f"{teacher['disks_eaten_total']} disks"
        else:
            result = f"{outcome(policy, row['task'])} ({paper['imitation']} %)"
            teacher_cell = f"{teacher['success_rate']:.1%}"
        paper_error = f"{paper['test_error']:.2f} %"
        lines.append(f"| {row['task']} | {net_label(row)} | {row['samples']} | {row['epochs']} | "
                     f"{row['test_error']:.2%} ({paper_error}) | {result} | {teacher_cell} | {row['episodes']} |")
    lines += ["", f"Time-limit sweep on {SWEEP_TASK} (Fig. 11): `imitation_time_limits.png`.", "", "Rows:", ""]
    lines += [f"- {row['task']} / {net_label(row)}: `{row['command']}` ({row['date']})" for row in record["rows"]]
    path.write_text("\n".join(lines) + "\n")


def net_label(row: dict) -> str:
    """The row's network and variant, and its training seed where it is not the headline's 0."""
    seed = training_seed(row)
    return variant_label(row) + (f", training seed {seed}" if seed != IMITATION_DEFAULTS["seed"] else "")


def plot_sweep(record: dict, path: Path) -> None:
    rows = [row for row in record["rows"] if row["task"] == SWEEP_TASK]
    if not rows:
        return
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for row in rows:
        scales = sorted(float(s) for s in row["policy"])
        ax.plot([100 * s for s in scales], [100 * row["policy"][str(s)]["success_rate"] for s in scales],
                marker="o", label=f"imitation ({variant_label(row)})")
        ax.plot([100 * s for s in scales], [100 * row["teacher"][str(s)]["success_rate"] for s in scales],
                marker="s", linestyle="--", label="teacher" if "teacher" not in ax.get_legend_handles_labels()[1] else None)
    ax.set_xlabel("time limit (% of the registered limit)")
    ax.set_ylabel("success rate (%)")
    ax.set_title("Reach the flag: success vs time limit")
    lowest = min(line.get_ydata().min() for line in ax.get_lines())
    ax.set_ylim(max(0.0, lowest - 10), 101)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(MUJOCO_TASKS), choices=EXPERIMENT_TASKS)
    parser.add_argument("--nets", nargs="+", default=list(NETS), choices=NETS)
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--epochs", type=int, default=BCConfig.epochs)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads for training (1 when the other core is busy)")
    parser.add_argument("--workers", type=int, default=2, help="evaluation and collection processes (1: in this one)")
    parser.add_argument("--data-root", default="data")
    parser.add_argument("--runs", default="runs/experiments/imitation")
    parser.add_argument("--out", default="experiments/results/imitation")
    parser.add_argument("--balance-classes", action="store_true", help="class-balanced cross-entropy (BCConfig)")
    parser.add_argument("--force", action="store_true", help="recompute the chosen rows even if they are stored")
    parser.add_argument("--frame-stack", type=int, default=1,
                        help="observations of the last K frames (navsuite.envs.wrappers); its own rows and dataset")
    parser.add_argument("--mirror", action="store_true", help="train on mirrored frames too (BCConfig.mirror)")
    parser.add_argument("--demo-noise", type=float, default=0.0, metavar="P",
                        help="drive the training demonstrations with a random action instead of the teacher's with "
                        "probability P, every frame still labelled by the teacher (DART; navsuite.data.collect_demos); "
                        "its own rows and dataset")
    parser.add_argument("--demo-stride", type=int, default=1, metavar="K",
                        help="keep every K-th frame of each training demonstration, so the samples come from K times "
                        "as many episodes (navsuite.data.collect_demos); its own rows and dataset")
    parser.add_argument("--sample", action="store_true",
                        help="evaluate the student drawing each action from its action distribution (seeded by the "
                        "episode) instead of taking the most probable one; the network is the greedy row's "
                        "(navsuite.learn.imitation.imitation_run); its own rows")
    parser.add_argument("--action-repeat", type=int, default=1, metavar="K",
                        help="demonstrations and student decide every K frames (the env's action_repeat; A3C's "
                        "control rate is 5): the teacher labels each decision; its own rows and dataset")
    parser.add_argument("--teacher", help="another of the tasks' teachers (e.g. mash on follow_line_mash, "
                        "docs/tasks.md); its own rows and dataset")
    args = parser.parse_args()
    if args.action_repeat < 1:
        parser.error(f"--action-repeat must be >= 1, got {args.action_repeat}")
    for task in args.tasks if args.teacher else ():
        if args.teacher not in task_spec(task).teachers:
            parser.error(f"--teacher {args.teacher}: {task} has teachers {task_spec(task).teachers or 'none to choose'}")

    out = Path(args.out)
    table = imitation_table(out.with_suffix(".json"))
    for task in args.tasks:
        for net in args.nets:
            # the table holds one row per variant and training seed: one of another budget is replaced
            if not args.force and table.select(lambda r: r.get("code") == code_fingerprint(), task=task, net=net,
                                               samples=args.samples, epochs=args.epochs,
                                               episodes=args.episodes, seed=args.seed, **variant(args)):
                continue
            table.upsert(timed(run_row, task, net, args, table))
            write_markdown(table.save(), out.with_suffix(".md"))
    # the figure once, at the end of the run (a plot per row cost seconds each)
    plot_sweep(read_results(table.path), out.parent / "imitation_time_limits.png")
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
