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
import json
import shutil
from pathlib import Path

from navsuite.data import dataset_dir
from navsuite.envs.registration import MUJOCO_TASKS
from navsuite.eval.evaluate import evaluate
from navsuite.learn.active import ActiveConfig, train_active
from navsuite.learn.runs import load_checkpoint, new_run_dir, write_config
from navsuite.results import command_line, write_results
from navsuite.seeds import EVAL_SEED_BASE

VARIANTS = (("entropy", 0.05), ("entropy", 0.10), ("random", 0.10), ("dagger", 0.10))


def parse_variant(text: str) -> tuple[str, float, int]:
    """``QUERY:BUDGET[:ROUNDS]`` -> (query, budget per round, rounds)."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise SystemExit(f"variant {text!r}: expected QUERY:BUDGET or QUERY:BUDGET:ROUNDS")
    return parts[0], float(parts[1]), int(parts[2]) if len(parts) == 3 else 1


def shorter_run(rows: list[dict], task: str, args: argparse.Namespace, query: str, budget: float, rounds: int,
                 init_run_dir: str) -> str | None:
    """The run directory of the longest stored run of the same variant with at most ``rounds``
    rounds, if any (evaluated on any number of episodes). Active learning's round k depends only
    on rounds 1..k-1, so that run is a prefix of this one: a copy resumed with ``rounds`` runs only
    the missing rounds, and none when it has them all (a row with more evaluation rounds)."""
    candidates = [r for r in rows if (r["task"], r["net"], r.get("frame_stack", 1), r["query"], r["budget"],
                                      r["init_run_dir"]) == (task, args.net, args.frame_stack, query, budget, init_run_dir)
                  and r.get("active_rounds", 1) <= rounds and r.get("epochs", ActiveConfig.epochs) == args.epochs and r.get("seed", 0) == args.seed
                  and Path(r["run_dir"], "config.json").is_file()]
    return max(candidates, key=lambda r: r.get("active_rounds", 1))["run_dir"] if candidates else None


def score(summary: dict, task: str) -> float:
    return summary["disks_eaten_total"] if task == "eat_all_disks" else summary["success_rate"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(MUJOCO_TASKS), choices=MUJOCO_TASKS)
    parser.add_argument("--net", default="fast")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--epochs", type=int, default=ActiveConfig.epochs)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads for training (1 when the other core is busy)")
    parser.add_argument("--imitation", default="experiments/results/imitation.json")
    parser.add_argument("--data-root", default="data")
    parser.add_argument("--frame-stack", type=int, default=1,
                        help="refine the imitation row of this frame stack (experiments/imitation.py --frame-stack)")
    parser.add_argument("--runs", default="runs/experiments/active")
    parser.add_argument("--out", default="experiments/results/active")
    parser.add_argument("--variants", default=",".join(f"{q}:{b}" for q, b in VARIANTS),
                        help="comma-separated QUERY:BUDGET[:ROUNDS] (default: the four above, one round each); "
                             "ROUNDS rounds of BUDGET each")
    args = parser.parse_args()
    variants = [parse_variant(part) for part in args.variants.split(",")]

    imitation = {(r["task"], r["net"]): r for r in json.loads(Path(args.imitation).read_text())["rows"]
                 if not r.get("balanced") and r.get("frame_stack", 1) == args.frame_stack}
    out = Path(args.out)
    json_path = out.with_suffix(".json")

    def stored_rows() -> list[dict]:
        """Read at every use: another run of this script (another frame stack, say) may have added rows."""
        return json.loads(json_path.read_text())["rows"] if json_path.exists() else []

    def identity(row: dict) -> tuple:
        return variant_key(row) + (row.get("seed", 0) if row["query"] != "none" else 0,)

    def stored(task: str, query: str, budget: float, rounds: int = 1) -> bool:
        """A row counts only if it refined the current imitation run (a new one, e.g. after a
        teacher change, makes every row of its task stale)."""
        wanted = (task, args.net, args.frame_stack, query, budget, rounds, args.episodes, args.seed if query != "none" else 0)
        current = imitation[(task, args.net)]["run_dir"]
        return any(identity(r) == wanted and r["init_run_dir"] == current for r in stored_rows())

    def save(row: dict) -> None:
        """Add ``row``, replacing the stored row of the same variant and dropping rows of its task,
        net and frame stack that refined an older imitation run."""
        scope = (row["task"], row["net"], row["frame_stack"])
        kept = [r for r in stored_rows() if identity(r) != identity(row) and not (
            (r["task"], r["net"], r.get("frame_stack", 1)) == scope and r["init_run_dir"] != row["init_run_dir"])]
        order = {"none": 0, "entropy": 1, "random": 2, "dagger": 3}
        rows = sorted(kept + [row], key=lambda r: (MUJOCO_TASKS.index(r["task"]), r.get("frame_stack", 1),
                                                   r["budget"] * r.get("active_rounds", 1), order[r["query"]],
                                                   r["episodes"], r.get("seed", 0)))
        write_results(json_path, {"rows": rows})
        record = json.loads(json_path.read_text())
        write_markdown(record, out.with_suffix(".md"))
        plot(record, out.parent, row["task"])

    for task in args.tasks:
        base = imitation.get((task, args.net))
        if base is None:
            raise SystemExit(f"no {args.net} imitation row for {task} in {args.imitation}; run experiments/imitation.py")
        init = str(Path(base["run_dir"]) / "checkpoints" / "last.pt")
        if not stored(task, "none", 0.0):
            # The same policy on the same seeds as imitation.py: reuse its evaluation when it has as many rounds.
            result = base["policy"]["1.0"] if base["episodes"] == args.episodes else evaluate(
                task, init, episodes=args.episodes, seed=EVAL_SEED_BASE)["results"]["1.0"]
            save({"task": task, "net": args.net, "frame_stack": args.frame_stack, "query": "none", "budget": 0.0,
                  "episodes": args.episodes, "test_error": base["test_error"], "result": result,
                  "run_dir": base["run_dir"], "init_run_dir": base["run_dir"], "command": command_line()})
        for query, budget, rounds in variants:
            if stored(task, query, budget, rounds):
                continue
            config = ActiveConfig(task=task, init_checkpoint=init, data_dir=str(dataset_dir(args.data_root, task, args.frame_stack)),
                                  budget=budget, rounds=rounds, query=query, epochs=args.epochs, seed=args.seed,
                                  threads=args.threads, run_root=args.runs,
                                  env_kwargs=load_checkpoint(init).get("env_kwargs", {}))
            shorter = shorter_run(stored_rows(), task, args, query, budget, rounds, base["run_dir"])
            if shorter is None:
                run_dir = train_active(config)
            else:  # its rounds are this run's first rounds: copy them, then run the rest (if any)
                run_dir = new_run_dir(args.runs, task, "active", args.seed)
                shutil.copytree(shorter, run_dir, dirs_exist_ok=True, ignore=shutil.ignore_patterns("events.out.tfevents.*"))
                write_config(run_dir, config)
                run_dir = train_active(config, resume=run_dir)
            checkpoint = run_dir / "checkpoints" / "last.pt"
            policy = evaluate(task, str(checkpoint), episodes=args.episodes, seed=EVAL_SEED_BASE)
            metrics = (run_dir / "metrics.csv").read_text().splitlines()
            save({"task": task, "net": args.net, "frame_stack": args.frame_stack, "query": query, "budget": budget,
                  "active_rounds": rounds, "episodes": args.episodes, "epochs": args.epochs, "seed": args.seed,
                  "test_error": load_checkpoint(checkpoint)["metrics"]["test_error"],
                  "result": policy["results"]["1.0"], "run_dir": str(run_dir), "init_run_dir": base["run_dir"],
                  "command": command_line(), "active_metrics": metrics})
    # Redraw from the stored rows, so a run with nothing left to do still refreshes the files.
    record = json.loads(json_path.read_text())
    write_markdown(record, out.with_suffix(".md"))
    for task in args.tasks:
        plot(record, out.parent, task)
    print(out.with_suffix(".md").read_text())
    return 0


def write_markdown(record: dict, path: Path) -> None:
    lines = ["# Active learning (paper §4.1, Algorithm 1 with the entropy test corrected, Fig. 14)", "",
             f"`{record['command']}` — {record['date']}. Evaluation seeds {EVAL_SEED_BASE}+; active rollouts use "
             "training-range seeds 500 000+; β = 90th percentile of the initial policy's entropy on held-out "
             "demonstrations; random querying uses the rate at which that β queries those frames.", "",
             "| task | net | method | labels (of training set) | seed | test error | success (95 % CI) or disks | evaluation rounds |",
             "|---|---|---|---|---|---|---|---|"]
    for row in record["rows"]:
        result = row["result"]
        if row["task"] == "eat_all_disks":
            outcome = f"{result['disks_eaten_total']} disks"
        else:
            low, high = result["success_rate_ci95"]
            outcome = f"{result['success_rate']:.1%} ({low:.1%}–{high:.1%})"
        rounds = row.get("active_rounds", 1)
        method = method_label(row)
        net = row["net"] + (f", {row['frame_stack']} frames" if row.get("frame_stack", 1) > 1 else "")
        lines.append(f"| {row['task']} | {net} | {method} | {rounds * row['budget']:.0%} | {row.get('seed', 0)} | "
                     f"{row['test_error']:.2%} | {outcome} | {row['episodes']} |")
    lines += seed_summary(record["rows"])
    lines += ["", "Paper (follow the line): 40.7 % by direct imitation, rising with the active-set size (Fig. 14).", "",
              "Each row's command (rows without one were made by the command above):", ""]
    lines += [f"- {row['task']} / {method_label(row)} {row['budget'] * row.get('active_rounds', 1):.0%}, seed "
              f"{row.get('seed', 0)}, {row['episodes']} rounds: `{row['command']}`"
              for row in record["rows"] if "command" in row]
    path.write_text("\n".join(lines) + "\n")


def method_label(row: dict) -> str:
    rounds = row.get("active_rounds", 1)
    return "direct imitation" if row["query"] == "none" else row["query"] + (f", {rounds} rounds" if rounds > 1 else "")


def variant_key(row: dict) -> tuple:
    """What makes a row's variant, evaluated on its number of rounds: everything but the seed."""
    return (row["task"], row["net"], row.get("frame_stack", 1), row["query"], row["budget"],
            row.get("active_rounds", 1), row["episodes"])


def seed_groups(rows: list[dict]) -> dict[tuple, list[dict]]:
    """Rows that differ only in the active-learning seed (its rollouts and fine-tuning batches)."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        if row["query"] != "none":
            groups.setdefault(variant_key(row), []).append(row)
    return groups


def seed_summary(rows: list[dict]) -> list[str]:
    """Mean and range over seeds for every variant run with more than one: one seed's row can be
    several points off another's, more than a 1000-round interval suggests."""
    groups = {key: group for key, group in seed_groups(rows).items() if len(group) > 1}
    if not groups:
        return []
    lines = ["", "Over active-learning seeds (same direct-imitation policy; seeds change the rollouts and the "
             "fine-tuning batches):", "", "| task | method | labels | evaluation rounds | seeds | mean | min – max |",
             "|---|---|---|---|---|---|---|"]
    for (task, *_), group in groups.items():
        scores = [score(r["result"], task) for r in group]
        fmt = (lambda v: f"{v:.0f} disks") if task == "eat_all_disks" else (lambda v: f"{v:.1%}")
        row = group[0]
        lines.append(f"| {task} | {method_label(row)} | {row.get('active_rounds', 1) * row['budget']:.0%} | "
                     f"{row['episodes']} | {', '.join(str(r.get('seed', 0)) for r in group)} | "
                     f"{fmt(sum(scores) / len(scores))} | {fmt(min(scores))} – {fmt(max(scores))} |")
    return lines


def plot(record: dict, directory: Path, task: str) -> None:
    """Fig. 14 for ``task``: success (or disks) and test error against the labels asked for, one
    line per query rule and observation (each starts at its direct-imitation row). It draws the
    rows with the most evaluation rounds; a variant run with several seeds is drawn at its mean,
    with its range as an error bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in record["rows"] if r["task"] == task]
    if not rows:
        return
    rounds = max(r["episodes"] for r in rows)
    rows = [r for r in rows if r["episodes"] == rounds]
    scale = 1 if task == "eat_all_disks" else 100
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    for frames in sorted({r.get("frame_stack", 1) for r in rows}):
        base = [[r] for r in rows if r["query"] == "none" and r.get("frame_stack", 1) == frames]
        for query in ("entropy", "random", "dagger"):
            groups = sorted((group for (_, _, stack, rule, *_), group in seed_groups(rows).items()
                             if rule == query and stack == frames),
                            key=lambda group: group[0]["budget"] * group[0].get("active_rounds", 1))
            if not groups:
                continue
            groups = base + groups
            sizes = [100 * group[0]["budget"] * group[0].get("active_rounds", 1) for group in groups]
            label = f"{query}, {frames} frame{'s' if frames > 1 else ''}"
            for axis, values in ((left, [[score(r["result"], task) * scale for r in group] for group in groups]),
                                 (right, [[100 * r["test_error"] for r in group] for group in groups])):
                means = [sum(v) / len(v) for v in values]
                spread = [[m - min(v) for m, v in zip(means, values)], [max(v) - m for m, v in zip(means, values)]]
                axis.errorbar(sizes, means, yerr=spread, marker="o" if axis is left else "s", capsize=3, label=label)
    if not left.lines:
        plt.close(fig)
        return
    for axis, ylabel in ((left, "disks eaten" if task == "eat_all_disks" else "success rate (%)"),
                         (right, "test error (%)")):
        axis.set_xlabel("labels asked for (% of the training set)")
        axis.set_ylabel(ylabel)
        axis.grid(alpha=0.3)
    left.legend(fontsize=8)
    fig.suptitle(f"{task}: active learning (evaluation rounds: {rounds}; bars: range over seeds)")
    fig.tight_layout()
    fig.savefig(directory / f"active_{task}.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
