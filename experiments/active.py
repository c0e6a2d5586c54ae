"""Active learning against direct imitation, random querying and DAgger at the same label budget,
on the four MuJoCo tasks (paper §4.1 and Fig. 14).

It refines the direct-imitation policies of ``experiments/imitation.py`` (run that first; the
network is chosen with ``--net``) and evaluates every variant on the same evaluation seeds.

    python experiments/active.py --net fast --episodes 1000

Results: experiments/results/active.{json,md} and active_<task>.png (success rate and test error
against the active-set size). Finished rows are kept, so an interrupted run resumes.
"""
from __future__ import annotations

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import argparse
import shutil
from pathlib import Path
from typing import Any

from navsuite.envs.registration import MUJOCO_TASKS, task_spec
from navsuite.experiment import (EXPERIMENT_TASKS, counts_disks, driver_variant, final_evaluation, imitation_row,
                                 imitation_table, last_checkpoint, outcome, parse_variant, pyplot, render_score, score,
                                 variant_dataset, variant_label, VARIANT_DEFAULTS)
from navsuite.learn.active import ActiveConfig, train_active
from navsuite.learn.runs import load_card, load_checkpoint, new_run_dir, write_config
from navsuite.results import ResultTable, Row, read_results, timed
from navsuite.seeds import EVAL_SEED_BASE

VARIANTS = (("entropy", 0.05), ("entropy", 0.10), ("random", 0.10), ("dagger", 0.10))
QUERIES = ("none", "entropy", "random", "dagger")
"""Query rules in table order; ``none`` is direct imitation, the row every rule starts from."""
KEY = ("task", "net", "frame_stack", "query", "budget", "active_rounds", "episodes", "seed", "teacher_option", "mirror",
       "demo_noise", "demo_stride", "acting", "action_repeat")
"""A row's variant, its evaluation length and the active-learning seed (0 on direct imitation's
rows); ``teacher_option`` is the task's teacher when another than its default labels the data,
``mirror`` whether the imitation row it refines (and so its fine-tuning) trains on mirrored frames,
``demo_noise`` the share of random actions in that row's demonstrations and ``demo_stride`` the
K of their every K-th frame (its dataset is the one fine-tuning adds the queried labels to),
``acting`` whether the student acts greedily or by sampling, in its rollouts and its evaluation,
``action_repeat`` the frames per decision of the imitation row and of its refinement."""
DEFAULTS = {**VARIANT_DEFAULTS, "active_rounds": 1, "seed": 0, "epochs": ActiveConfig.epochs}
"""What rows written before these fields existed mean."""


def value(row: Row, field: str) -> Any:
    return row.get(field, DEFAULTS.get(field))


def results_table(path: Path) -> ResultTable:
    """The rows by task, frame stack, labels asked for, query rule, evaluation length and seed."""
    return ResultTable(path, KEY, defaults=DEFAULTS, order=lambda r: (
        EXPERIMENT_TASKS.index(r["task"]), value(r, "frame_stack"), r["budget"] * value(r, "active_rounds"),
        QUERIES.index(r["query"]), r["episodes"], value(r, "seed")))


def stored(table: ResultTable, args: argparse.Namespace, task: str, query: str, budget: float, rounds: int,
           base: Row) -> bool:
    """A row counts only if it refined the current imitation run (a new one, e.g. after a teacher
    change, makes every row of its task stale)."""
    row = table.find_current(task=task, net=args.net, query=query, budget=budget, active_rounds=rounds,
                             episodes=args.episodes, seed=args.seed if query != "none" else 0, **driver_variant(args))
    return row is not None and row["init_run_dir"] == base["run_dir"]


def shorter_run(table: ResultTable, task: str, args: argparse.Namespace, query: str, budget: float, rounds: int,
                init_run_dir: str) -> str | None:
    """The run directory of the longest stored run of the same variant with at most ``rounds``
    rounds, if any (evaluated on any number of episodes). Active learning's round k depends only
    on rounds 1..k-1, so that run is a prefix of this one: a copy resumed with ``rounds`` runs only
    the missing rounds, and none when it has them all (a row with more evaluation rounds)."""

    def resumable(row: Row) -> bool:
        return value(row, "active_rounds") <= rounds and Path(row["run_dir"], "config.json").is_file()

    candidates = table.select(resumable, task=task, net=args.net, query=query, budget=budget,
                              init_run_dir=init_run_dir, epochs=args.epochs, seed=args.seed, **driver_variant(args))
    return max(candidates, key=lambda r: value(r, "active_rounds"))["run_dir"] if candidates else None


def imitation_baseline(task: str, base: Row, args: argparse.Namespace) -> Row:
    """Direct imitation's row: the same policy on the same seeds as imitation.py, whose evaluation
    is reused when it has as many rounds."""
    result = base["policy"]["1.0"] if base["episodes"] == args.episodes else final_evaluation(
        task, last_checkpoint(base["run_dir"]), args.episodes, args.workers, args.sample)
    return {"task": task, "net": args.net, **driver_variant(args), "query": "none", "budget": 0.0,
            "episodes": args.episodes, "test_error": base["test_error"], "result": result,
            "run_dir": base["run_dir"], "init_run_dir": base["run_dir"]}


def active_row(table: ResultTable, task: str, base: Row, args: argparse.Namespace, query: str, budget: float,
               rounds: int) -> Row:
    """Refine ``base`` with ``rounds`` rounds of ``query`` at ``budget`` each and evaluate the result."""
    init = last_checkpoint(base["run_dir"])
    config = ActiveConfig(task=task, init_checkpoint=str(init),
                          data_dir=str(variant_dataset(args.data_root, task, driver_variant(args))),
                          budget=budget, rounds=rounds, query=query, epochs=args.epochs, seed=args.seed,
                          threads=args.threads, workers=args.workers, run_root=args.runs, env_kwargs=load_card(init).env_kwargs,
                          sample=args.sample)
    shorter = shorter_run(table, task, args, query, budget, rounds, base["run_dir"])
    if shorter is None:
        run_dir = train_active(config)
    else:  # its rounds are this run's first rounds: copy them, then run the rest (if any)
        run_dir = new_run_dir(args.runs, task, "active", args.seed)
        shutil.copytree(shorter, run_dir, dirs_exist_ok=True, ignore=shutil.ignore_patterns("events.out.tfevents.*"))
        write_config(run_dir, config)
        run_dir = train_active(config, resume=run_dir)
    checkpoint = last_checkpoint(run_dir)
    return {"task": task, "net": args.net, **driver_variant(args), "query": query, "budget": budget,
            "active_rounds": rounds, "episodes": args.episodes, "epochs": args.epochs, "seed": args.seed,
            "test_error": load_checkpoint(checkpoint)["metrics"]["test_error"],
            "result": final_evaluation(task, checkpoint, args.episodes, args.workers, args.sample),
            "run_dir": str(run_dir),
            "init_run_dir": base["run_dir"],
            "active_metrics": (run_dir / "metrics.csv").read_text().splitlines()}


def save(table: ResultTable, row: Row, out: Path) -> None:
    """Add ``row``, replacing the stored row of the same variant and dropping rows of its task,
    net, frame stack and teacher that refined an older imitation run; then rewrite the Markdown
    (the figures are drawn once, at the end of the run: a plot per row cost seconds each)."""
    scope = observation(row)
    table.remove(lambda r: observation(r) == scope and r["init_run_dir"] != row["init_run_dir"])
    table.upsert(row)
    write_markdown(table.save(), out.with_suffix(".md"))


def report(record: dict, out: Path, tasks: list[str]) -> None:
    write_markdown(record, out.with_suffix(".md"))
    for task in tasks:
        plot(record, out.parent, task)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(MUJOCO_TASKS), choices=EXPERIMENT_TASKS)
    parser.add_argument("--net", default="fast")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--epochs", type=int, default=ActiveConfig.epochs)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads for training (1 when the other core is busy)")
    parser.add_argument("--imitation", default="experiments/results/imitation.json")
    parser.add_argument("--workers", type=int, default=2, help="evaluation and collection processes (1: in this one)")
    parser.add_argument("--data-root", default="data")
    parser.add_argument("--frame-stack", type=int, default=1,
                        help="refine the imitation row of this frame stack (experiments/imitation.py --frame-stack)")
    parser.add_argument("--teacher", help="refine the imitation row of this teacher (experiments/imitation.py "
                        "--teacher); it labels the active samples too")
    parser.add_argument("--mirror", action="store_true", help="refine the imitation row trained on mirrored frames "
                        "(experiments/imitation.py --mirror); its fine-tuning mirrors too")
    parser.add_argument("--demo-noise", type=float, default=0.0, metavar="P",
                        help="refine the imitation row whose demonstrations had this share of random actions "
                        "(experiments/imitation.py --demo-noise)")
    parser.add_argument("--demo-stride", type=int, default=1, metavar="K",
                        help="refine the imitation row whose demonstrations kept every K-th frame "
                        "(experiments/imitation.py --demo-stride)")
    parser.add_argument("--action-repeat", type=int, default=1, metavar="K",
                        help="refine the imitation row that decides every K frames (experiments/imitation.py "
                        "--action-repeat); its active samples are decisions at that rate")
    parser.add_argument("--sample", action="store_true",
                        help="refine the imitation row evaluated with sampled actions (experiments/imitation.py "
                        "--sample); the student samples in its rollouts and its evaluation too")
    parser.add_argument("--runs", default="runs/experiments/active")
    parser.add_argument("--out", default="experiments/results/active")
    parser.add_argument("--variants", default=",".join(f"{q}:{b}" for q, b in VARIANTS),
                        help="comma-separated QUERY:BUDGET[:ROUNDS] (default: the four above, one round each); "
                             "ROUNDS rounds of BUDGET each")
    args = parser.parse_args()
    if args.action_repeat < 1:
        parser.error(f"--action-repeat must be >= 1, got {args.action_repeat}")
    return args


def main() -> int:
    args = parse_args()
    variants = [parse_variant(part) for part in args.variants.split(",")]
    imitation = imitation_table(args.imitation)
    out = Path(args.out)
    table = results_table(out.with_suffix(".json"))
    for task in args.tasks:
        base = imitation_row(imitation, task, args.net, **driver_variant(args))
        if not stored(table, args, task, "none", 0.0, 1, base):
            save(table, timed(imitation_baseline, task, base, args), out)
        for query, budget, rounds in variants:
            if not stored(table, args, task, query, budget, rounds, base):
                save(table, timed(active_row, table, task, base, args, query, budget, rounds), out)
    # Redraw from the stored rows, so a run with nothing left to do still refreshes the files.
    report(read_results(table.path), out, args.tasks)
    print(out.with_suffix(".md").read_text())
    return 0


def write_markdown(record: dict, path: Path) -> None:
    lines = ["# Active learning (paper §4.1, Algorithm 1 with the entropy test corrected, Fig. 14)", "",
             f"File last written by `{record['command']}` ({record['date']}); each row's own command is listed below. "
             f"Evaluation seeds {EVAL_SEED_BASE}+; active rollouts use "
             "training-range seeds 500 000+; β = 90th percentile of the initial policy's entropy on held-out "
             "demonstrations; random querying uses the rate at which that β queries those frames.", "",
             "| task | net | method | labels (of training set) | seed | test error | success (95 % CI) or disks | evaluation rounds |",
             "|---|---|---|---|---|---|---|---|"]
    for row in record["rows"]:
        lines.append(f"| {row['task']} | {variant_label(row)} | {method_label(row)} | {labels(row):.0%} | {value(row, 'seed')} | "
                     f"{row['test_error']:.2%} | {outcome(row['result'], row['task'])} | {row['episodes']} |")
    lines += seed_summary(record["rows"])
    lines += ["", "Paper (follow the line): 40.7 % by direct imitation, rising with the active-set size (Fig. 14).", "",
              "Each row's command (older rows did not record theirs):", ""]
    lines += [f"- {provenance_label(row)}: " + (f"`{row['command']}`" if "command" in row else "not recorded")
              for row in record["rows"]]
    path.write_text("\n".join(lines) + "\n")


def provenance_label(row: Row) -> str:
    """Names a row in the list of commands as its table line does (net variant included). Direct
    imitation has no active-learning seed: any seed's run may have evaluated it, on the same seeds."""
    seed = "" if row["query"] == "none" else f", seed {value(row, 'seed')}"
    return (f"{row['task']} ({variant_label(row)}) / {method_label(row)} {labels(row):.0%}{seed}, "
            f"{row['episodes']} rounds")


def observation(row: Row) -> tuple:
    """Task, net, frame stack, teacher, mirror, demonstration noise and stride, and acting: the
    imitation row a row refines, and its plot line."""
    return (row["task"], row["net"], value(row, "frame_stack"), value(row, "teacher_option"), value(row, "mirror"),
            value(row, "demo_noise"), value(row, "demo_stride"), value(row, "acting"))


def method_label(row: Row) -> str:
    rounds = value(row, "active_rounds")
    return "direct imitation" if row["query"] == "none" else row["query"] + (f", {rounds} rounds" if rounds > 1 else "")


def labels(row: Row) -> float:
    """The labels a row asked for, as a share of the training set (all rounds together)."""
    return row["budget"] * value(row, "active_rounds")


def variant_key(row: Row) -> tuple:
    """What makes a row's variant, evaluated on its number of rounds: the key but the seed."""
    return tuple(value(row, field) for field in KEY if field != "seed")


def seed_groups(rows: list[Row]) -> dict[tuple, list[Row]]:
    """Rows that differ only in the active-learning seed (its rollouts and fine-tuning batches)."""
    groups: dict[tuple, list[Row]] = {}
    for row in rows:
        if row["query"] != "none":
            groups.setdefault(variant_key(row), []).append(row)
    return groups


def seed_summary(rows: list[Row]) -> list[str]:
    """Mean and range over seeds for every variant run with more than one: one seed's row can be
    several points off another's, more than a 1000-round interval suggests."""
    groups = {key: group for key, group in seed_groups(rows).items() if len(group) > 1}
    if not groups:
        return []
    lines = ["", "Over active-learning seeds (same direct-imitation policy; seeds change the rollouts and the "
             "fine-tuning batches):", "", "| task | net | method | labels | evaluation rounds | seeds | mean | min – max |",
             "|---|---|---|---|---|---|---|---|"]
    for (task, *_), group in groups.items():
        scores = [score(r["result"], task) for r in group]
        mean, low, high = (render_score(v, task) for v in (sum(scores) / len(scores), min(scores), max(scores)))
        row = group[0]
        lines.append(f"| {task} | {variant_label(row)} | {method_label(row)} | {labels(row):.0%} | {row['episodes']} | "
                     f"{', '.join(str(value(r, 'seed')) for r in group)} | {mean} | {low} – {high} |")
    return lines


def plot(record: dict, directory: Path, task: str) -> None:
    """Fig. 14 for ``task``: success (or disks) and test error against the labels asked for, one
    line per query rule, number of rounds (dashed: several) and observation (each starts at its
    direct-imitation row). It draws the
    rows with the most evaluation rounds; a variant run with several seeds is drawn at its mean,
    with its range as an error bar."""
    rows = [r for r in record["rows"] if r["task"] == task]
    if not rows:
        return
    plt = pyplot()
    rounds = max(r["episodes"] for r in rows)
    rows = [r for r in rows if r["episodes"] == rounds]
    scale = 1 if counts_disks(task) else 100
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    for seen in sorted({observation(r) for r in rows}, key=lambda o: (o[1], o[2], o[3] or "", o[4], o[5], o[6], o[7])):
        base = [[r] for r in rows if r["query"] == "none" and observation(r) == seen]
        lines: dict[tuple[str, int], list[list[Row]]] = {}
        for group in seed_groups(rows).values():
            if observation(group[0]) == seen:
                lines.setdefault((group[0]["query"], value(group[0], "active_rounds")), []).append(group)
        for (query, n_rounds), groups in sorted(lines.items(), key=lambda item: (QUERIES.index(item[0][0]), item[0][1])):
            groups = base + sorted(groups, key=lambda group: labels(group[0]))
            sizes = [100 * labels(group[0]) for group in groups]
            label = method_label(groups[-1][0]) + f", {variant_label(groups[0][0])}"
            style = "-" if n_rounds == 1 else "--"
            for axis, values in ((left, [[score(r["result"], task) * scale for r in group] for group in groups]),
                                 (right, [[100 * r["test_error"] for r in group] for group in groups])):
                means = [sum(v) / len(v) for v in values]
                spread = [[m - min(v) for m, v in zip(means, values)], [max(v) - m for m, v in zip(means, values)]]
                axis.errorbar(sizes, means, yerr=spread, marker="o" if axis is left else "s", capsize=3, label=label,
                              linestyle=style)
    if not left.lines:
        plt.close(fig)
        return
    score_label = task_spec(task).scoring.label + ("" if counts_disks(task) else " (%)")
    for axis, ylabel in ((left, score_label),
                         (right, "test error (%)")):
        axis.set_xlabel("labels asked for (% of the training set)")
        axis.set_ylabel(ylabel)
        axis.grid(alpha=0.3)
    # below both panels, so that no line hides behind it however many variants there are
    fig.legend(*left.get_legend_handles_labels(), fontsize=8, ncol=2, loc="upper center", bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(f"{task}: active learning (evaluation rounds: {rounds}; bars: range over seeds)")
    fig.tight_layout()
    fig.savefig(directory / f"active_{task}.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
