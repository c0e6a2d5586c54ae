"""Reach the correct object: students of each teacher and scene variant, with their failures (#20).

For each variant (env options: the teacher, the camera ...): teacher demonstrations (train and
held-out test, the usual disjoint seeds) -> behavioural cloning (the fast net) -> evaluation over
``--episodes`` rounds on evaluation seeds, the variant's teacher on the same seeds, and every
episode's end broken down by the distractor it was paired with.

    python experiments/correct_object.py --variants reveal --episodes 300
    python experiments/correct_object.py --variants avoid reveal --net fine --episodes 300

Results: ``experiments/results/correct_object.json`` (one row per variant and budget), summarised
with the probe's rows (``correct_object_probe.py``) in ``correct_object.md``.
"""
from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)
from navsuite.data import collect_demos
from navsuite.envs.registration import make_env
from navsuite.eval.evaluate import evaluate
from navsuite.experiment import last_checkpoint
from navsuite.learn.imitation import BCConfig, train_bc_on_dataset
from navsuite.learn.nets import NETS
from navsuite.learn.runs import load_checkpoint
from navsuite.results import ResultTable, Row, read_results
from navsuite.seeds import EVAL_SEED_BASE, TEST_SEED_BASE, TRAIN_SEED_BASE

TASK = "reach_correct_object"
VARIANTS: dict[str, dict] = {
    "avoid": {},
    "reveal": {"teacher": "reveal"},
    "mash_camera": {"profile": "mash", "step_length": 0.15, "turn_angle": 10.0},
}
"""Variant name -> env options of its demonstrations, student and evaluation. ``mash_camera``: MASH's
camera (1.75 m high, level) on the default profile's motion (0.15 m, 10°), which separates what
the mash profile's camera and its motion each do for the student."""
PAPER_SUCCESS = 53.1
RESULTS = Path(__file__).resolve().parent / "results" / "correct_object.json"
PROBE = RESULTS.with_name("correct_object_probe.json")
IMITATION = RESULTS.with_name("imitation.json")
ACTIVE = RESULTS.with_name("active.json")
GOAL_ROUNDS = 1000
"""The issue's goals are judged over 1000 evaluation rounds."""


def levers() -> list[tuple[str, str, dict]]:
    """Every stored 1000-round result of this task, wherever its driver keeps it, as (lever, what
    changed, evaluation result): direct imitation per profile and net (``imitation.py``), each
    query rule of active learning (``active.py``) and this driver's variants."""
    out = []
    for row in read_results(IMITATION)["rows"]:
        if row["task"].startswith(TASK) and row["episodes"] == GOAL_ROUNDS:
            profile = row["task"].removeprefix(TASK).lstrip("_") or "default"
            out.append(("direct imitation", f"{profile} profile, {row['net']} net", row["policy"]["1.0"]))
    for row in read_results(ACTIVE)["rows"]:
        if row["task"] == TASK and row["episodes"] == GOAL_ROUNDS and row["query"] != "none":
            out.append(("active learning", f"{row['query']}, {row['budget']:.0%} extra labels, {row['net']} net",
                        row["result"]))
    for row in read_results(RESULTS)["rows"]:
        if row["episodes"] == GOAL_ROUNDS:
            out.append((f"variant {row['variant']}", f"`{row['env_kwargs']}`, {row['net']} net", row["student"]))
    return out


def distractor_kinds(seeds: range, env_kwargs: dict) -> dict[int, str]:
    """The distractor of each episode seed (a reset draws the layout; nothing is stepped)."""
    env = make_env(TASK, **env_kwargs)
    try:
        kinds = {}
        for seed in seeds:
            env.reset(seed=seed)
            kinds[seed] = env.unwrapped.task.distractor_kind
        return kinds
    finally:
        env.close()


def by_distractor(traces: list[dict], kinds: dict[int, str]) -> dict[str, dict[str, int]]:
    counts: dict[str, Counter] = {}
    for trace in traces:
        counts.setdefault(kinds[trace["seed"]], Counter())[trace["end"]] += 1
    return {kind: dict(sorted(counter.items())) for kind, counter in sorted(counts.items())}


def run_variant(name: str, args: argparse.Namespace) -> Row:
    start = time.perf_counter()
    env_kwargs = VARIANTS[name]
    data = Path(args.data_root) / (TASK if name == "avoid" else f"{TASK}-{name}")
    collect_demos(TASK, data, samples=args.samples, test_samples=args.samples, seed=TRAIN_SEED_BASE,
                  test_seed=TEST_SEED_BASE, env_kwargs=env_kwargs, workers=args.workers)
    config = BCConfig(task=TASK, net=args.net, epochs=args.epochs, seed=args.seed, threads=args.threads,
                      run_root=args.runs)
    run_dir = train_bc_on_dataset(config, data, env_kwargs)
    checkpoint = last_checkpoint(run_dir)
    seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + args.episodes)
    kinds = distractor_kinds(seeds, env_kwargs)
    student = evaluate(TASK, str(checkpoint), episodes=args.episodes, seed=EVAL_SEED_BASE, workers=args.workers)
    teacher = evaluate(TASK, "teacher", episodes=args.episodes, seed=EVAL_SEED_BASE, env_kwargs=env_kwargs,
                       workers=args.workers)
    return {
        "variant": name, "env_kwargs": env_kwargs, "net": args.net,
        "samples": args.samples, "epochs": args.epochs, "episodes": args.episodes, "seed": args.seed,
        "demo_seeds": {"train": TRAIN_SEED_BASE, "test": TEST_SEED_BASE}, "eval_seeds": [seeds.start, seeds.stop],
        "run_dir": str(run_dir), "test_error": load_checkpoint(checkpoint)["metrics"]["test_error"],
        "student": student["results"]["1.0"], "teacher": teacher["results"]["1.0"],
        "student_by_distractor": by_distractor(student["traces"], kinds),
        "teacher_by_distractor": by_distractor(teacher["traces"], kinds),
        "wall_time_s": round(time.perf_counter() - start, 1),
    }


def results_table(path: Path = RESULTS) -> ResultTable:
    return ResultTable(path, key=("variant", "net", "samples", "epochs", "episodes", "seed"))


def write_markdown(record: dict, path: Path) -> None:
    """The report of ``record`` (this driver's rows) and of the probe's rows beside it."""
    rows, probe_rows = record["rows"], read_results(PROBE)["rows"]
    lines = ["# Reach the correct object: what the frame holds, and students that use it (issue #20)", ""]
    if probe_rows:
        distances = sorted({float(d) for row in probe_rows for d in row["accuracy_by_distance"]})
        lines += [
            "## Probe: can one frame tell the trophy from the distractor?", "",
            "`python experiments/correct_object_probe.py` (each row's command below): the robot posed facing one "
            "pedestal (±8°) at each distance; a classifier of \"trophy or distractor\" trained on frames of probe "
            "layouts from seed 500 000 and scored on held-out layouts from 1 500 000 (50 % is chance). Probe "
            "`full/NET`: the whole 120x90 frame, a student network (`navsuite.learn.nets`). Probe `crop`: the 24x24 "
            "window of the same frame where the object projects, a small CNN.", "",
            "| scene | probe | env options | " + " | ".join(f"{d:g} m" for d in distances) + " | frames (train/test) | epochs |",
            "|---|---|---|" + "---|" * len(distances) + "---|---|",
        ]
        for row in probe_rows:
            cells = [f"{row['accuracy_by_distance'][f'{d:g}']['accuracy']:.0%}"
                     if f"{d:g}" in row["accuracy_by_distance"] else "—" for d in distances]
            lines.append(f"| {row['name']} | {row['probe']} | `{row['env_kwargs']}` | " + " | ".join(cells)
                         + f" | {row['train_frames']}/{row['test_frames']} | {row['epochs']} |")
        lines += [""] + [f"- {row['name']} / {row['probe']}: `{row['command']}` ({row['date']}, "
                         f"{row['wall_time_s']} s)" for row in probe_rows] + [""]
    lines += ["## Against the goals", "",
              f"Every stored {GOAL_ROUNDS}-round result of this task (from `imitation.json`, `active.json` and this "
              f"file's rows). Goals: direct imitation ≥ 80 % and active learning ≥ 95 % on the default profile; "
              f"≥ {PAPER_SUCCESS + 20:.1f} % on the mash profile (the paper's {PAPER_SUCCESS} % + 20).", "",
              "| lever | what changed | success (95 % CI) | failure (at the distractor) |", "|---|---|---|---|"]
    for lever, change, result in levers():
        failure = f"{result['failure_rate']:.1%}" if "failure_rate" in result else "—"
        lines.append(f"| {lever} | {change} | {result['success_rate']:.1%} ({result['success_rate_ci95'][0]:.1%}–"
                     f"{result['success_rate_ci95'][1]:.1%}) | {failure} |")
    lines.append("")
    if rows:
        lines += [
            "## Students", "",
            "Behavioural cloning on the variant's teacher demonstrations (train seeds from "
            f"{TRAIN_SEED_BASE}, test from {TEST_SEED_BASE}); evaluation on seeds from {EVAL_SEED_BASE}. "
            f"Paper (direct imitation): {PAPER_SUCCESS} %.", "",
            "| variant | env options | net | samples | epochs | test error | student success (95 % CI) | student failure (at the distractor) | teacher success | rounds | wall time |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for row in rows:
            student, teacher = row["student"], row["teacher"]
            lines.append(
                f"| {row['variant']} | `{row['env_kwargs']}` | {row['net']} | {row['samples']} | {row['epochs']} | "
                f"{row['test_error']:.2%} | {student['success_rate']:.1%} ({student['success_rate_ci95'][0]:.1%}–"
                f"{student['success_rate_ci95'][1]:.1%}) | {student['failure_rate']:.1%} | "
                f"{teacher['success_rate']:.1%} | {row['episodes']} | {row['wall_time_s'] / 60:.0f} min |")
        lines += ["", "Student episodes by distractor (success / failure / truncated):", ""]
        for row in rows:
            cells = ", ".join(f"{kind} {ends.get('success', 0)}/{ends.get('failure', 0)}/{ends.get('truncated', 0)}"
                              for kind, ends in row["student_by_distractor"].items())
            lines.append(f"- {row['variant']} / {row['net']}: {cells}")
        lines += [""] + [f"- {row['variant']} / {row['net']}: `{row['command']}` ({row['date']}; {row['versions']})"
                         for row in rows]
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--net", choices=NETS, default="fast")
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--epochs", type=int, default=BCConfig.epochs)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for training (1 when the other core is busy)")
    parser.add_argument("--data-root", default="data")
    parser.add_argument("--runs", default="runs/experiments/correct_object")
    parser.add_argument("--markdown-only", action="store_true", help="rewrite correct_object.md from the stored rows")
    args = parser.parse_args()
    table = results_table()
    record = read_results(RESULTS)
    if not args.markdown_only:
        for name in args.variants:
            table.upsert(run_variant(name, args))
            record = table.save()
    write_markdown(record, RESULTS.with_suffix(".md"))
    print(RESULTS.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
