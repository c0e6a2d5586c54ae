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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)
from navsuite.data import Demos, collect_demos, load_split
from navsuite.envs.registration import make_env
from navsuite.eval.evaluate import evaluate
from navsuite.experiment import last_checkpoint
from navsuite.learn.active import ActiveConfig, train_active
from navsuite.learn.imitation import BCConfig, auxiliary_head_from_checkpoint, imitation_run
from navsuite.learn.nets import NETS
from navsuite.learn.runs import load_checkpoint, policy_from_checkpoint
from navsuite.results import ResultTable, Row, read_results
from navsuite.seeds import EVAL_SEED_BASE, TEST_SEED_BASE, TRAIN_SEED_BASE
from navsuite.sim.robot import Action
from navsuite.tasks.reach_correct_object import AUXILIARY_NAMES

TASK = "reach_correct_object"


@dataclass(frozen=True)
class Variant:
    """What a variant changes: the env options of its demonstrations, student and evaluation, and
    the weight of the auxiliary loss in training (:attr:`BCConfig.auxiliary_weight`)."""

    env_kwargs: dict = field(default_factory=dict)
    auxiliary_weight: float = 0.0
    task: str = TASK
    """The registered id it runs on: ``reach_correct_object_mash`` for the mash profile, whose
    motion and time limit come with the id."""
    auxiliary_targets: tuple[int, ...] = ()
    """Which of the task's auxiliary targets (:data:`AUXILIARY_NAMES`) it learns; empty: all."""
    balance_target: int | None = None
    """The auxiliary target whose classes share the action loss equally
    (:attr:`BCConfig.balance_target`); None: every frame weighs the same."""
    mirror: bool = False
    """Train on mirrored frames too (:attr:`BCConfig.mirror`)."""
    active_rounds: int = 0
    """Active-learning rounds after behavioural cloning (``navsuite.learn.active``), each labelling
    :data:`ACTIVE_BUDGET` of the training set on the student's own states by rule :attr:`query`."""
    query: str = "dagger"
    """The rounds' query rule (``navsuite.learn.configs.QUERIES``): ``dagger`` labels every state
    the student drives into, ``entropy`` the paper's uncertain ones."""


CLOSE_TARGET = 2
"""The third auxiliary target: which object is in view within ``REVEAL_DISTANCE`` (classes
:data:`CLOSE`)."""
BEARINGS = (0, 1)
"""The two bearing targets: all there were before the third was added, so rows without
``auxiliary_targets`` learnt these."""
ACTIVE_BUDGET = 0.10
"""Extra labels per active round, as a fraction of the demonstrations (the issue's ≤ 10 %)."""


VARIANTS: dict[str, Variant] = {
    "avoid": Variant(),
    "reveal": Variant({"teacher": "reveal"}),
    "mash_camera": Variant({"profile": "mash", "step_length": 0.15, "turn_angle": 10.0}),
    "avoid_aux": Variant(auxiliary_weight=1.0, auxiliary_targets=BEARINGS),
    "reveal_aux": Variant({"teacher": "reveal"}, auxiliary_weight=1.0, auxiliary_targets=BEARINGS),
    "reveal_aux_close": Variant({"teacher": "reveal"}, auxiliary_weight=1.0),
    "reveal_dagger": Variant({"teacher": "reveal"}, active_rounds=1),
    "mash_reveal_aux_close": Variant({"teacher": "reveal"}, auxiliary_weight=1.0, task=f"{TASK}_mash"),
    "reveal_aux_close_balanced": Variant({"teacher": "reveal"}, auxiliary_weight=1.0, balance_target=CLOSE_TARGET),
    "reveal_aux_close_balanced_dagger": Variant({"teacher": "reveal"}, auxiliary_weight=1.0,
                                                balance_target=CLOSE_TARGET, active_rounds=1),
    "reveal_aux_close_balanced_entropy": Variant({"teacher": "reveal"}, auxiliary_weight=1.0,
                                                 balance_target=CLOSE_TARGET, active_rounds=1, query="entropy"),
    "reveal_aux_close_balanced_mirror": Variant({"teacher": "reveal"}, auxiliary_weight=1.0,
                                                balance_target=CLOSE_TARGET, mirror=True),
    "mash_reveal_aux_close_balanced": Variant({"teacher": "reveal"}, auxiliary_weight=1.0, task=f"{TASK}_mash",
                                              balance_target=CLOSE_TARGET),
}
"""``mash_camera``: MASH's camera (1.75 m high, level) on the default profile's motion (0.15 m,
10°), which separates what the mash profile's camera and its motion each do for the student.
``*_aux``: the student also predicts where the trophy and where the distractor stand in the frame
(two of the task's privileged auxiliary targets), so its features must tell them apart; the
deployed policy is the same network without that head. ``reveal_aux_close``: and which of them is
in view within 2.5 m, where the revealing teacher decides. ``reveal_dagger``: the
``reveal`` student, then one DAgger round: the revealing teacher labels the states the student
drives into, where it heads for the distractor, which its demonstrations rarely show.
``mash_reveal_aux_close``: ``reveal_aux_close`` on the mash profile (camera, motion, time limit),
against that profile's goal. ``reveal_aux_close_balanced``: ``reveal_aux_close`` with the frames of
each answer to "which is within 2.5 m" (neither, the trophy, the distractor) carrying an equal share
of the action loss: the teacher's turns away from a nearby distractor, 2.6 % of the held-out frames
(521 of 20 000, in correct_object.md), are where the students drive on. ``reveal_aux_close_balanced_dagger``: and one DAgger round, fine-tuned with
the same loss (``navsuite.learn.active.INHERITED_LOSS``); ``..._entropy``: a round of the paper's
entropy rule instead. ``mash_reveal_aux_close_balanced``:
``reveal_aux_close_balanced`` on the mash profile. ``reveal_aux_close_balanced_mirror``: and half
of each batch mirrored, which doubles the rare turns away from a distractor."""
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
            out.append((f"variant {row['variant']}", ", ".join([options(row), f"{row['net']} net",
                                                                 *additions(row)]), row["student"]))
    return out


def options(row: Row) -> str:
    """A variant row's env options, and its id when that is not the default profile's."""
    task = row.get("task", TASK)
    return f"`{row['env_kwargs']}`" + (f" on {task}" if task != TASK else "")


SITUATIONS = {"trophy only": (True, False), "distractor only": (False, True), "both": (True, True),
              "neither": (False, False)}
"""Which objects stand in the frame (the auxiliary targets' bins: 0 is out of view)."""


def held_out_predictions(checkpoint: Path, demos: Demos) -> tuple[np.ndarray, np.ndarray | None]:
    """The student's greedy action on every held-out demonstration frame, and its auxiliary
    head's most probable class of each target it learnt (None without a head), in one pass."""
    import torch

    torch.set_num_threads(1)
    state = load_checkpoint(checkpoint)
    if "auxiliary_head" in state:
        net, head = auxiliary_head_from_checkpoint(checkpoint)
    else:
        net, head = policy_from_checkpoint(checkpoint)[0], None
    actions, auxiliary = [], []
    with torch.no_grad():
        for start in range(0, len(demos), 512):
            hidden = net.hidden(torch.from_numpy(demos.frames[start : start + 512]))
            actions.append(net.outputs(hidden).argmax(dim=1))
            if head is not None:
                auxiliary.append(torch.stack([logits.argmax(dim=1) for logits in head(hidden)], dim=1))
    return torch.cat(actions).numpy(), torch.cat(auxiliary).numpy() if head is not None else None


def what_the_head_sees(predicted: np.ndarray, demos: Demos, targets: tuple[int, ...]) -> dict[str, dict[str, float]]:
    """On the held-out demonstration frames, by which objects are really in view: how often the
    auxiliary head (``predicted``: its classes of ``targets``, in that order; both bearings must be
    among them) says the trophy is in view, and the distractor. A head that tells them apart
    says "trophy" on trophy-only frames and "distractor" on distractor-only ones; one that has
    learnt only "a pedestal" gives both the same answer."""
    seen = predicted[:, [targets.index(i) for i in BEARINGS]] > 0
    truth = demos.auxiliary[:, list(BEARINGS)] > 0
    out = {}
    for name, (trophy, distractor) in SITUATIONS.items():
        frames = (truth[:, 0] == trophy) & (truth[:, 1] == distractor)
        if frames.any():
            out[name] = {"frames": int(frames.sum()), "trophy_seen": round(float(seen[frames, 0].mean()), 4),
                         "distractor_seen": round(float(seen[frames, 1].mean()), 4)}
    return out


CLOSE = {"trophy": 1, "distractor": 2}
"""The classes of :data:`CLOSE_TARGET` (0: neither)."""


def what_the_student_does(chosen: np.ndarray, demos: Demos) -> dict[str, dict[str, float]]:
    """On the held-out demonstration frames where the trophy, or the distractor, is in view
    within ``REVEAL_DISTANCE`` (where the ``reveal`` teacher recognises it): how often the
    student's greedy action (``chosen``) is the teacher's, and how often each of them drives
    forward. Near the distractor the teacher turns away; a student that cannot tell it from the
    trophy drives on."""
    out = {}
    for name, code in CLOSE.items():
        frames = demos.auxiliary[:, CLOSE_TARGET] == code
        if frames.any():
            out[name] = {"frames": int(frames.sum()),
                         "agreement": round(float((chosen[frames] == demos.actions[frames]).mean()), 4),
                         "teacher_forward": round(float((demos.actions[frames] == Action.GO_FORWARD).mean()), 4),
                         "student_forward": round(float((chosen[frames] == Action.GO_FORWARD).mean()), 4)}
    return out


def additions(row: Row, *, errors: bool = False) -> list[str]:
    """What the row's learner adds to behavioural cloning (with the auxiliary head's test error)."""
    weight, active, parts = row.get("auxiliary_weight", 0.0), row.get("active"), []
    if weight:
        targets = ", ".join(AUXILIARY_NAMES[i] for i in row.get("auxiliary_targets", BEARINGS))
        parts.append(f"auxiliary loss × {weight:g} ({targets}"
                     + (f"; test error {row['test_auxiliary_error']:.1%})" if errors else ")"))
    if row.get("balance_target") is not None:
        parts.append(f"action loss balanced over \"{AUXILIARY_NAMES[row['balance_target']]}\"")
    if row.get("mirror"):
        parts.append("mirrored frames")
    if active:
        rule = "DAgger" if active["query"] == "dagger" else f"{active['query']}-rule"
        parts.append(f"{active['rounds']} {rule} round(s) of {active['budget']:.0%} extra labels")
    return parts


def distractor_kinds(task: str, seeds: range, env_kwargs: dict) -> dict[int, str]:
    """The distractor of each episode seed (a reset draws the layout; nothing is stepped)."""
    env = make_env(task, **env_kwargs)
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


def data_dir(root: Path, task: str, env_kwargs: dict) -> Path:
    """The demonstrations of ``task`` under these env options: ``ROOT/TASK`` without any, else
    ``ROOT/TASK-KEY=VALUE-...``; variants with the same task and options share them."""
    return root / "-".join([task, *(f"{key}={value}" for key, value in sorted(env_kwargs.items()))])


def run_variant(name: str, args: argparse.Namespace) -> Row:
    start = time.perf_counter()
    variant = VARIANTS[name]
    task, env_kwargs = variant.task, variant.env_kwargs
    data = data_dir(Path(args.data_root), task, env_kwargs)
    collect_demos(task, data, samples=args.samples, test_samples=args.samples, seed=TRAIN_SEED_BASE,
                  test_seed=TEST_SEED_BASE, env_kwargs=env_kwargs, workers=args.workers)
    config = BCConfig(task=task, net=args.net, epochs=args.epochs, seed=args.seed, threads=args.threads,
                      run_root=args.runs, auxiliary_weight=variant.auxiliary_weight,
                      auxiliary_targets=variant.auxiliary_targets, balance_target=variant.balance_target, mirror=variant.mirror)
    run_dir = imitation_run(config, data, env_kwargs)
    if variant.active_rounds:
        active = ActiveConfig(task=task, init_checkpoint=str(last_checkpoint(run_dir)), data_dir=str(data),
                              budget=ACTIVE_BUDGET, rounds=variant.active_rounds, query=variant.query, seed=args.seed,
                              workers=args.workers, threads=args.threads, run_root=args.runs, env_kwargs=env_kwargs)
        run_dir = train_active(active)
    checkpoint = last_checkpoint(run_dir)
    metrics = load_checkpoint(checkpoint)["metrics"]
    learnt = variant.auxiliary_targets or tuple(range(len(AUXILIARY_NAMES)))
    held_out = load_split(data / "test")
    chosen, predicted = held_out_predictions(checkpoint, held_out)
    seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + args.episodes)
    kinds = distractor_kinds(task, seeds, env_kwargs)
    student = evaluate(task, str(checkpoint), episodes=args.episodes, seed=EVAL_SEED_BASE, workers=args.workers)
    teacher = evaluate(task, "teacher", episodes=args.episodes, seed=EVAL_SEED_BASE, env_kwargs=env_kwargs,
                       workers=args.workers)
    return {
        "variant": name, "task": task, "env_kwargs": env_kwargs, "auxiliary_weight": variant.auxiliary_weight,
        "auxiliary_targets": list(learnt), "balance_target": variant.balance_target, "mirror": variant.mirror,
        "net": args.net,
        "active": {"query": variant.query, "rounds": variant.active_rounds, "budget": ACTIVE_BUDGET}
        if variant.active_rounds else None,
        "samples": args.samples, "epochs": args.epochs, "episodes": args.episodes, "seed": args.seed,
        "demo_seeds": {"train": TRAIN_SEED_BASE, "test": TEST_SEED_BASE}, "eval_seeds": [seeds.start, seeds.stop],
        "run_dir": str(run_dir), "test_error": metrics["test_error"],
        "test_auxiliary_error": metrics.get("test_auxiliary_error"),
        "auxiliary_seen": what_the_head_sees(predicted, held_out, learnt)
        if predicted is not None and set(BEARINGS) <= set(learnt) else None,
        "student_near": what_the_student_does(chosen, held_out),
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
            "| variant | env options | net | added to cloning | samples | epochs | test error | student success (95 % CI) | student failure (at the distractor) | student timed out | teacher success | rounds | wall time |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for row in rows:
            student, teacher = row["student"], row["teacher"]
            lines.append(
                f"| {row['variant']} | {options(row)} | {row['net']} | {', '.join(additions(row, errors=True)) or '—'} | {row['samples']} | "
                f"{row['epochs']} | "
                f"{row['test_error']:.2%} | {student['success_rate']:.1%} ({student['success_rate_ci95'][0]:.1%}–"
                f"{student['success_rate_ci95'][1]:.1%}) | {student['failure_rate']:.1%} | "
                f"{1 - student['success_rate'] - student['failure_rate']:.1%} | "  # neither end: the time limit
                f"{teacher['success_rate']:.1%} | {row['episodes']} | {row['wall_time_s'] / 60:.0f} min |")
        seeing = [row for row in rows if row.get("auxiliary_seen")]
        if seeing:
            lines += ["", "What the auxiliary head says is in view, on the held-out demonstration frames, by what is "
                      "(share of frames where it says trophy / distractor; frames):", ""]
            for row in seeing:
                cells = ", ".join(f"{name}: {seen['trophy_seen']:.0%} / {seen['distractor_seen']:.0%} ({seen['frames']})"
                                  for name, seen in row["auxiliary_seen"].items())
                lines.append(f"- {row['variant']} / {row['net']}: {cells}")
        agreeing = [row for row in rows if row.get("student_near")]
        if agreeing:
            lines += ["", "On the held-out demonstration frames with the trophy, or the distractor, in view within "
                      "2.5 m (where the revealing teacher recognises it): how often the student acts as the teacher, "
                      "and how often teacher / student drive forward (frames):", ""]
            for row in agreeing:
                cells = ", ".join(f"{name}: agrees {near['agreement']:.0%}, forward {near['teacher_forward']:.0%} / "
                                  f"{near['student_forward']:.0%} ({near['frames']})"
                                  for name, near in row["student_near"].items())
                lines.append(f"- {row['variant']} / {row['net']}: {cells}")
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
