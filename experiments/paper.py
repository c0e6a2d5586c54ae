"""Every experiment behind the paper's Tables 3 and 4 and Figs. 10-15, in dependency order, and
one report of them beside the paper's numbers (``make paper BUDGET=smoke|standard|full``).

    python experiments/paper.py --budget smoke        # minutes: every row and figure, tiny budgets
    python experiments/paper.py --budget standard     # the budgets of issue #19 (days on 2 cores)
    python experiments/paper.py --budget full         # the paper's budgets (a cluster)
    python experiments/paper.py --budget standard --report-only   # the report from the rows there are

Each stage is one run of a driver in this folder (``navsuite.stages``): teachers, direct imitation
(both agent profiles), active learning (follow the line, several seeds), DQN / A3C / random on the
3D tasks, DQN / A3C on the grids, demonstrations plus RL on reach the flag. A stage finished with
the same code and arguments is skipped; a killed one resumes (its driver keeps the rows it has
for this code). With ``--ray`` (or ``NAVSUITE_RAY``) each (task, method, seed) of a stage is a job of
its own on a Ray cluster, started once the stages it needs are done (docs/cluster.md).
``standard`` writes into ``experiments/results`` (the committed files), the
others into ``runs/paper/<budget>/results``.

The report (``paper.md`` beside the results) takes, for each row of the paper's tables, the row
measured at this budget; where there is none yet it shows the nearest stored one, marked, and
lists it as missing. Each row names its command, seeds, evaluation rounds, budget, wall time and
library versions, and is marked when it was measured by other code than the code now.
"""
from __future__ import annotations

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from navsuite.cluster import RAY_VARIABLE, address_flag, use_ray
from navsuite.envs.registration import GRID_TASKS, MUJOCO_TASKS
from navsuite.experiment import (A3C_OPTIONS, EXPERIMENT_TASKS, IMITATION_DEFAULTS, counts_disks, has_default_options,
                                 is_plain, is_variant, outcome, paper_figures, parse_variant, training_seed,
                                 variant_label)
from navsuite.results import Row, code_fingerprint, command_line, library_versions, read_results, replace_text
from navsuite.stages import Stage, read_state, run_stages

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

COMBO_METHODS = ("dqn", "dqn_init", "dqn_demos", "dqfd", "a3c", "a3c_init", "a3c_demos", "a3c_init_demos")
"""Fig. 15's methods (the paper's first three) and ours (``experiments/demos_plus_rl.py``)."""
PAPER_MASH_TEACHER = 80.2
"""MASH's reach-the-correct-object teacher (§5.4), the comparator of our ``teacher="mash"``."""


@dataclass(frozen=True)
class Budget:
    """What each stage spends. Frames are env frames (physics actions); grid steps are moves."""

    imitation_tasks: tuple[str, ...]
    nets: tuple[str, ...]
    samples: int
    """Demonstration frames per split (train, and the held-out test split)."""
    bc_epochs: int
    episodes: int
    """Evaluation rounds of every final policy (and of the teacher beside it)."""
    teacher_rows: tuple[str, ...]
    teacher_episodes: int
    active_tasks: tuple[str, ...]
    active_variants: str
    active_epochs: int
    active_seeds: tuple[int, ...]
    rl_tasks: tuple[str, ...]
    rl_frames: int
    rl_epoch_frames: int
    rl_test_episodes: int
    a3c_workers: int
    grid_steps: int
    grid_epoch_steps: int
    grid_seeds: tuple[int, ...]
    grid_demonstrations: int
    """Teacher episodes behind imitation on the grids (the paper's 5)."""
    combo_frames: int
    combo_seeds: tuple[int, ...]
    combo_test_phases: int
    dqfd_pretrain_updates: int | None
    """DQfD's updates on demonstrations alone before it acts (None: ``DQNConfig``'s 2000)."""
    workers: int
    """Evaluation processes (one per core)."""
    grid_tasks: tuple[str, ...] = GRID_TASKS
    mash_teacher_tasks: tuple[str, ...] = ("follow_line_mash",)
    """Tasks whose imitation and active learning run again with MASH's own teacher and mirrored
    frames (``--teacher mash --mirror``): the paper's teacher, under which the student of follow
    the line on the mash profile learns (issue #19)."""
    beyond_tasks: tuple[str, ...] = ("follow_line_mash",)
    """Tasks whose direct imitation also runs with :data:`BEYOND`: the recipe that beats the
    paper's follow the line under MASH's motion, where the greedy student loops (issue #19)."""

    def measured(self, tasks: tuple[str, ...], stage: str) -> tuple[str, ...]:
        """Those of ``tasks`` that this budget's ``imitation`` or ``rl`` stage runs."""
        runs = self.imitation_tasks if stage == "imitation" else self.rl_tasks
        return tuple(task for task in tasks if task in runs)


RL_TASKS = MUJOCO_TASKS + ("reach_flag_mash", "follow_line_mash")
MASH_TEACHER_VARIANTS = "entropy:0.1,random:0.1,dagger:0.1"
"""The query rules compared at 10 % with MASH's teacher (the goal: at most 10 % extra labels)."""
MASH_TEACHER_ROWS = ("reach_correct_object/mash", "reach_correct_object_mash/mash")
BEYOND = {"net": "fine", "demo_stride": 4, "acting": "sampled"}
"""Beyond the paper's protocol: the fine network, trained on every 4th frame of the teacher's
episodes (as many samples, four times the episodes), acting by sampling from its action
distribution instead of greedily (``docs/imitation.md``)."""

BUDGETS: dict[str, Budget] = {
    "smoke": Budget(
        imitation_tasks=MUJOCO_TASKS + ("reach_flag_mash",), nets=("fast",), samples=100, bc_epochs=1, episodes=1,
        teacher_rows=MASH_TEACHER_ROWS, teacher_episodes=1,
        active_tasks=("follow_line",), active_variants="entropy:0.1,random:0.1,dagger:0.1", active_epochs=1,
        active_seeds=(0,), rl_tasks=("reach_flag", "eat_all_disks", "reach_flag_mash"), rl_frames=200,
        rl_epoch_frames=200, rl_test_episodes=1, a3c_workers=1, grid_steps=200, grid_epoch_steps=100, grid_seeds=(0,),
        grid_demonstrations=1, combo_frames=100,
        combo_seeds=(0,), combo_test_phases=1, dqfd_pretrain_updates=10, workers=1, grid_tasks=("grid5",)),
    "standard": Budget(
        imitation_tasks=EXPERIMENT_TASKS, nets=("paper", "fast"), samples=20_000, bc_epochs=8, episodes=1000,
        teacher_rows=(), teacher_episodes=200,
        active_tasks=MUJOCO_TASKS + ("follow_line_mash",),
        active_variants="entropy:0.05,entropy:0.1,random:0.1,dagger:0.1", active_epochs=4, active_seeds=(0, 1, 2),
        rl_tasks=RL_TASKS, rl_frames=2_500_000, rl_epoch_frames=250_000, rl_test_episodes=10, a3c_workers=8,
        grid_steps=250_000, grid_epoch_steps=2_500, grid_seeds=(0, 1, 2), grid_demonstrations=5, combo_frames=250_000,
        combo_seeds=(0, 1, 2), combo_test_phases=10, dqfd_pretrain_updates=None, workers=2),
    "full": Budget(
        imitation_tasks=EXPERIMENT_TASKS, nets=("paper", "fast"), samples=20_000, bc_epochs=8, episodes=1000,
        teacher_rows=(), teacher_episodes=1000,
        active_tasks=MUJOCO_TASKS + ("follow_line_mash",),
        active_variants="entropy:0.05,entropy:0.1,random:0.1,dagger:0.1", active_epochs=4, active_seeds=(0, 1, 2),
        rl_tasks=RL_TASKS, rl_frames=25_000_000, rl_epoch_frames=250_000, rl_test_episodes=10, a3c_workers=8,
        grid_steps=2_500_000, grid_epoch_steps=2_500, grid_seeds=(0, 1, 2), grid_demonstrations=5,
        combo_frames=25_000_000,
        combo_seeds=(0, 1, 2), combo_test_phases=100, dqfd_pretrain_updates=None, workers=2),
}
"""``teacher_rows`` empty: every row of ``teachers.py``."""


@dataclass(frozen=True)
class Paths:
    results: Path
    runs: Path
    data: Path

    @classmethod
    def of(cls, budget: str, results: str | None = None) -> Paths:
        """``standard`` regenerates the committed files; the others keep to ``runs/paper/<budget>``."""
        base = ROOT / "runs" / "paper" / budget
        if results is not None:
            return cls(Path(results), Path(results).parent / "runs", Path(results).parent / "data")
        if budget == "standard":
            return cls(HERE / "results", ROOT / "runs" / "experiments", ROOT / "data")
        return cls(base / "results", base / "runs", base / "data")


def stages(budget: Budget, paths: Paths) -> list[Stage]:
    """The drivers of the paper's tables and figures with this budget's arguments."""
    out, runs, data = paths.results, paths.runs, paths.data
    workers = str(budget.workers)
    threads = "1"  # a driver trains beside its own evaluation processes

    def stage(name: str, script: str, *args: Any, needs: tuple[str, ...] = (), axes: tuple[str, ...] = (),
              cpus: int = budget.workers) -> Stage:
        return Stage(name, HERE / f"{script}.py", tuple(shown(a) for a in args), needs, axes, cpus)

    teacher_rows = ("--rows", *budget.teacher_rows) if budget.teacher_rows else ()
    chain = [
        stage("teachers", "teachers", "--episodes", budget.teacher_episodes, "--workers", workers, *teacher_rows,
              "--out", out / "teachers"),
        stage("imitation", "imitation", "--tasks", *budget.imitation_tasks, "--nets", *budget.nets,
              "--samples", budget.samples, "--epochs", budget.bc_epochs, "--episodes", budget.episodes,
              "--threads", threads, "--workers", workers, "--data-root", data, "--runs", runs / "imitation",
              "--out", out / "imitation", axes=("--tasks", "--nets")),
    ]
    chain += [stage(f"active-seed{seed}", "active", "--tasks", *budget.active_tasks, "--variants",
                    budget.active_variants, "--epochs", budget.active_epochs, "--episodes", budget.episodes,
                    "--seed", seed, "--threads", threads, "--workers", workers, "--imitation", out / "imitation.json",
                    "--data-root", data,
                    "--runs", runs / "active", "--out", out / "active", needs=("imitation",), axes=("--tasks",))
              for seed in budget.active_seeds]
    if budget.mash_teacher_tasks:
        mash_teacher = ("--teacher", "mash", "--mirror")
        chain.append(stage("imitation-mash-teacher", "imitation", "--tasks", *budget.mash_teacher_tasks, "--nets", "fast",
                           *mash_teacher, "--samples", budget.samples, "--epochs", budget.bc_epochs,
                           "--episodes", budget.episodes, "--threads", threads, "--workers", workers,
                           "--data-root", data, "--runs", runs / "imitation", "--out", out / "imitation",
                           needs=("imitation",), axes=("--tasks",)))
        chain += [stage(f"active-mash-teacher-seed{seed}", "active", "--tasks", *budget.mash_teacher_tasks,
                        *mash_teacher, "--variants", MASH_TEACHER_VARIANTS, "--epochs", budget.active_epochs,
                        "--episodes", budget.episodes, "--seed", seed, "--threads", threads, "--workers", workers,
                        "--imitation", out / "imitation.json", "--data-root", data, "--runs", runs / "active",
                        "--out", out / "active", needs=("imitation-mash-teacher", f"active-seed{seed}"),
                        axes=("--tasks",))
                  for seed in budget.active_seeds]
    if budget.beyond_tasks:
        chain.append(stage("imitation-beyond", "imitation", "--tasks", *budget.beyond_tasks, "--nets", BEYOND["net"],
                           "--demo-stride", BEYOND["demo_stride"], "--sample", "--samples", budget.samples,
                           "--epochs", budget.bc_epochs, "--episodes", budget.episodes, "--threads", threads,
                           "--workers", workers, "--data-root", data, "--runs", runs / "imitation",
                           "--out", out / "imitation", needs=("imitation",), axes=("--tasks",)))
    chain += [
        stage("rl", "mash_rl", "--tasks", *budget.rl_tasks, "--algos", "dqn", "a3c", "random",
              "--steps", budget.rl_frames, "--epoch-steps", budget.rl_epoch_frames,
              "--test-episodes", budget.rl_test_episodes, "--episodes", budget.episodes,
              "--a3c-workers", budget.a3c_workers, "--eval-workers", workers, "--runs", runs / "mash_rl",
              "--out", out / "mash_rl", axes=("--tasks", "--algos"), cpus=max(budget.workers, budget.a3c_workers)),
        stage("grid", "grid_rl", "--tasks", *budget.grid_tasks, "--steps", budget.grid_steps,
              "--epoch-steps", budget.grid_epoch_steps, "--seeds", *budget.grid_seeds,
              "--demonstrations", budget.grid_demonstrations,
              "--a3c-workers", budget.a3c_workers, "--data-root", data, "--runs", runs / "grid_rl",
              "--out", out / "grid_rl", axes=("--tasks", "--seeds"), cpus=max(budget.workers, budget.a3c_workers)),
        stage("demos_plus_rl", "demos_plus_rl", "--task", "reach_flag", "--methods", *COMBO_METHODS,
              "--steps", budget.combo_frames,
              "--seeds", *budget.combo_seeds, "--episodes", budget.episodes,
              "--test-episodes", budget.rl_test_episodes, "--test-phases", budget.combo_test_phases,
              *(("--pretrain-updates", budget.dqfd_pretrain_updates) if budget.dqfd_pretrain_updates else ()),
              "--a3c-workers", budget.a3c_workers, "--workers", workers, "--imitation", out / "imitation.json", "--data-root", data, "--runs", runs / "demos_plus_rl",
              "--out", out / "demos_plus_rl", needs=("imitation",), axes=("--methods", "--seeds"),
              cpus=max(budget.workers, budget.a3c_workers)),
    ]
    return chain


def shown(arg: Any) -> str:
    """An argument as the stage's command line has it: paths inside the repository relative to its
    root (stages run there), so commands and fingerprints do not depend on where it is cloned."""
    if isinstance(arg, Path):
        path = arg.resolve()
        return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)
    return str(arg)


# -- the report -----------------------------------------------------------------------------------


@dataclass
class Line:
    """One row of a report table: what it is, our figure, the paper's, and the stored row behind it."""

    what: str
    ours: str
    paper: str
    row: dict[str, Any] | None
    at_budget: bool
    budget: str = ""
    seeds: str = ""
    rounds: str = ""


class Report:
    """The report's text and what it could not fill at this budget."""

    def __init__(self, budget_name: str, budget: Budget, paths: Paths) -> None:
        self.name, self.budget, self.paths = budget_name, budget, paths
        self.lines: list[str] = []
        self.missing: list[str] = []
        self._rows: dict[str, list[dict[str, Any]]] = {}

    def rows(self, name: str) -> list[dict[str, Any]]:
        """The rows of results file ``name`` (read once per report), each marked ``current`` when
        it was measured by the code now: the package and the driver of the same name."""
        if name not in self._rows:
            code = code_fingerprint(HERE / f"{name}.py")
            self._rows[name] = [{**row, "current": row.get("code") == code}
                                for row in read_results(self.paths.results / f"{name}.json")["rows"]]
        return self._rows[name]

    def table(self, title: str, lines: list[Line]) -> None:
        if not lines:  # this budget measures none of it
            return
        self.lines += [f"### {title}", "", "| what | ours | paper | evaluation rounds | budget | seeds | wall time | "
                       "command | versions |", "|---|---|---|---|---|---|---|---|---|"]
        for line in lines:
            if not line.at_budget:
                self.missing.append(f"{title}: {line.what}")
            row = line.row or {}
            mark = "" if line.at_budget else " †"
            stale = " ‡" if row and not row["current"] else ""
            wall = f"{row['wall_s'] / 60:.1f} min" if "wall_s" in row else "—"
            versions = ", ".join(f"{k} {v}" for k, v in row.get("versions", {}).items()) or "—"
            command = f"`{row['command']}`" if "command" in row else "—"
            self.lines.append(f"| {line.what} | {line.ours}{mark}{stale} | {line.paper} | {line.rounds} | "
                              f"{line.budget} | {line.seeds} | {wall} | {command} | {versions} |")
        self.lines.append("")

    def figure(self, title: str, png: str) -> None:
        path = self.paths.results / png
        if not path.exists():
            self.missing.append(f"{title}: {png}")
        self.lines += [f"### {title}", "", f"![{title}]({png})" if path.exists() else f"`{png}`: not drawn yet", ""]


def pick(rows: list[dict[str, Any]], at_budget: Callable[[dict], bool], size: Callable[[dict], float],
         **fields: Any) -> tuple[dict[str, Any] | None, bool]:
    """The row with ``fields`` at the budget, else the one with the largest ``size``, and whether
    it is at the budget."""
    candidates = [r for r in rows if all(r.get(k) == v for k, v in fields.items())]
    exact = [r for r in candidates if at_budget(r)]
    if exact:
        return exact[-1], True
    return (max(candidates, key=size), False) if candidates else (None, False)


def cell(result: dict[str, Any] | None, task: str) -> str:
    return outcome(result, task) if result else "—"


def evaluated(what: str, row: dict[str, Any] | None, exact: bool, result: str, task: str, paper: str,
              budget: Callable[[dict], str], seeds: Callable[[dict], str]) -> Line:
    """The line of a final policy's evaluation: ``row[result]`` is its summary; ``budget`` and
    ``seeds`` describe the row."""
    if row is None:
        return Line(what, "—", paper, None, exact)
    return Line(what, cell(row[result], task), paper, row, exact, budget(row), seeds(row), str(row["episodes"]))


def seed_zero(rows: list[Row]) -> list[Row]:
    """The imitation rows trained with seed 0 (rows without a seed were): the report's headline
    rows, which active learning and the RL experiments start from; other seeds are in
    ``imitation.md``."""
    return [row for row in rows if training_seed(row) == IMITATION_DEFAULTS["seed"]]


def imitation_lines(report: Report, tasks: tuple[str, ...]) -> list[Line]:
    b = report.budget
    rows = [r for r in seed_zero(report.rows("imitation")) if is_plain(r)]
    lines = []
    for task in tasks:
        for net in b.nets:
            row, exact = pick(rows, lambda r: (r["samples"], r["epochs"], r["episodes"]) == (b.samples, b.bc_epochs,
                              b.episodes), lambda r: (r["episodes"], r["samples"]), task=task, net=net)
            paper = paper_figures(task)
            policy = row["policy"]["1.0"] if row else None
            teacher = row["teacher"]["1.0"] if row else None
            lines.append(Line(f"{task}: direct imitation ({net} net)", cell(policy, task),
                              f"{paper['imitation']}{' disks' if counts_disks(task) else ' %'}", row, exact,
                              f"{row['samples']} frames, {row['epochs']} epochs" if row else "", "train 0+, test "
                              "1000000+, eval 2000000+", str(row["episodes"]) if row else ""))
            lines.append(Line(f"{task}: test error ({net} net)", f"{row['test_error']:.2%}" if row else "—",
                              f"{paper['test_error']:.2f} %", row, exact, lines[-1].budget, lines[-1].seeds,
                              "held-out split"))
        if row:  # the teacher on the same seeds, once per task
            lines.append(Line(f"{task}: teacher", cell(teacher, task),
                              f"{paper['teacher']} disks" if counts_disks(task) else "—", row, exact,
                              "", "eval 2000000+", str(row["episodes"])))
    return lines


def rl_lines(report: Report, tasks: tuple[str, ...]) -> list[Line]:
    b = report.budget
    rows = report.rows("mash_rl")
    lines = []
    for task in tasks:
        for algo in ("dqn", "a3c", "random"):
            frames = 0 if algo == "random" else b.rl_frames
            row, exact = pick(rows, lambda r: (r["steps"], r["episodes"]) == (frames, b.episodes),  # noqa: B023
                              lambda r: (r["steps"], r["episodes"]), task=task, algo=algo)
            paper = paper_figures(task).get(algo)
            unit = " disks" if counts_disks(task) else " %"
            lines.append(evaluated(f"{task}: {algo}", row, exact, "eval", task,
                                   f"{paper}{unit}" if paper is not None else "—",
                                   lambda r: f"{r['env_steps']:,} frames", lambda r: f"train {r['seed']}, eval 2000000+"))
    return lines


def teacher_lines(report: Report) -> list[Line]:
    rows = report.rows("teachers")
    lines = []
    for label in MASH_TEACHER_ROWS:
        row = next((r for r in rows if r["row"] == label), None)
        exact = row is not None and row["episodes"] >= report.budget.teacher_episodes
        lines.append(Line(label, cell(row, row["task"]) if row else "—", f"{PAPER_MASH_TEACHER} %", row, exact,
                          "", "eval 2000000+", str(row["episodes"]) if row else ""))
    return lines


def mash_teacher_lines(report: Report) -> list[Line]:
    """Direct imitation and each query rule with MASH's teacher and mirrored frames."""
    b = report.budget
    rows = [r for r in seed_zero(report.rows("imitation")) if is_variant(r, teacher_option="mash", mirror=True)]
    lines = []
    for task in b.mash_teacher_tasks:
        row, exact = pick(rows, lambda r: (r["samples"], r["epochs"], r["episodes"]) == (b.samples, b.bc_epochs,
                          b.episodes), lambda r: (r["episodes"], r["samples"]), task=task, net="fast")
        lines.append(Line(f"{task}: direct imitation, MASH teacher, mirrored", cell(row["policy"]["1.0"] if row else None, task),
                          f"{paper_figures(task)['imitation']} %", row, exact,
                          f"{row['samples']} frames, {row['epochs']} epochs" if row else "",
                          "train 0+, test 1000000+, eval 2000000+", str(row["episodes"]) if row else ""))
    return lines + active_lines(report, MASH_TEACHER_VARIANTS, b.mash_teacher_tasks, teacher_option="mash", mirror=True)


def beyond_lines(report: Report) -> list[Line]:
    """Direct imitation with :data:`BEYOND`, beside the paper's figure and the greedy student's."""
    b = report.budget
    fields = {key: value for key, value in BEYOND.items() if key != "net"}
    rows = [r for r in seed_zero(report.rows("imitation")) if is_variant(r, **fields)]
    lines = []
    for task in b.beyond_tasks:
        row, exact = pick(rows, lambda r: (r["samples"], r["epochs"], r["episodes"]) == (b.samples, b.bc_epochs,
                          b.episodes), lambda r: (r["episodes"], r["samples"]), task=task, net=BEYOND["net"])
        lines.append(Line(f"{task}: direct imitation, {variant_label(BEYOND)}", cell(row["policy"]["1.0"] if row else None, task),
                          f"{paper_figures(task)['imitation']} %", row, exact,
                          f"{row['samples']} frames, {row['epochs']} epochs" if row else "",
                          "train 0+, test 1000000+, eval 2000000+", str(row["episodes"]) if row else ""))
    return lines


def active_lines(report: Report, variants: str | None = None, tasks: tuple[str, ...] | None = None,
                 **variant: Any) -> list[Line]:
    """Each query rule's final policy per task and seed; ``variant`` (fields of
    ``navsuite.experiment.VARIANT_DEFAULTS``) picks the rows of exactly that variant instead of
    the plain ones."""
    b = report.budget
    rows = [r for r in report.rows("active") if is_variant(r, **variant)]
    lines = []
    for task in tasks or b.active_tasks:
        for variant_text in (variants or b.active_variants).split(","):
            query, budget, rounds = parse_variant(variant_text)
            of_rounds = [r for r in rows if r.get("active_rounds", 1) == rounds]
            what = f"{budget:.0%} labels" if rounds == 1 else f"{rounds} rounds of {budget:.1%} labels"
            for seed in b.active_seeds:
                row, exact = pick(of_rounds, lambda r: r["episodes"] == b.episodes, lambda r: r["episodes"], task=task,
                                  query=query, budget=budget, seed=seed, net="fast")
                lines.append(evaluated(f"{task}: {query}, {what}, seed {seed}", row, exact,
                                       "result", task, "Fig. 14 (follow the line)",
                                       lambda r: f"{r['budget'] * r.get('active_rounds', 1):.0%} of the training set",
                                       lambda r: f"active {r['seed']}, eval 2000000+"))
    return lines


def grid_lines(report: Report) -> list[Line]:
    b = report.budget
    rows = report.rows("grid_rl")
    lines = []
    for task in b.grid_tasks:
        for algo in ("dqn", "a3c"):
            for seed in b.grid_seeds:
                row, exact = pick(rows, lambda r: r["steps"] == b.grid_steps, lambda r: r["steps"], task=task,
                                  algo=algo, seed=seed, gamma=0.9)
                score = f"{row['curve'][-1]['test_score']:.0f} of {len(row['curve'])} test epochs" if row and row.get(
                    "curve") else "—"
                lines.append(Line(f"{task}: {algo}, seed {seed}", score, "Fig. 10", row, exact,
                                  f"{row['steps']:,} steps" if row else "", f"train {seed}", "1 per epoch"))
    return lines


def combo_lines(report: Report) -> list[Line]:
    b = report.budget
    # the paper's protocol: the A3C methods' default options (rows of others carry theirs)
    rows = [row for row in report.rows("demos_plus_rl") if has_default_options(row, A3C_OPTIONS)]
    lines = []
    for method in COMBO_METHODS:
        for seed in b.combo_seeds:
            row, exact = pick(rows, lambda r: (r["steps"], r["episodes"]) == (b.combo_frames, b.episodes),
                              lambda r: (r["steps"], r["episodes"]), task="reach_flag", method=method, seed=seed)
            paper = f"Fig. 15: DQN-level ({paper_figures('reach_flag')['dqn']} %)" if method.startswith("dqn") else "—"
            lines.append(evaluated(f"reach_flag: {method}, seed {seed}", row, exact, "eval", "reach_flag", paper,
                                   lambda r: f"{r['steps']:,} frames", lambda r: f"train {r['seed']}, eval 2000000+"))
    return lines


def write_report(budget_name: str, paths: Paths) -> Report:
    """``paper.md`` beside the results: the paper's tables and figures at this budget."""
    budget = BUDGETS[budget_name]
    report = Report(budget_name, budget, paths)
    state = read_state(paths.results / "paper_state.json")
    report.lines += [
        f"# Hussein et al. (2017), regenerated: budget `{budget_name}`", "",
        f"`make paper BUDGET={budget_name}` (`python experiments/paper.py --budget {budget_name}`); report written "
        f"{datetime.now(timezone.utc).isoformat(timespec='seconds')} by `{command_line()}` with code "
        f"{code_fingerprint()} and {', '.join(f'{k} {v}' for k, v in library_versions().items())}.", "",
        "† not measured at this budget yet: the nearest stored row is shown. ‡ measured by other code than the "
        "code now (an older commit, or a row from before rows recorded their code). Seeds: demonstrations from 0 "
        "(train) and 1000000 (held-out test), evaluation from 2000000, never used for training.", "",
        "## Stages", "", "| stage | command | wall time | finished |", "|---|---|---|---|"]
    for stage in stages(budget, paths):
        done = state.get(stage.name)
        current = done is not None and done.get("fingerprint") == stage.fingerprint()
        report.lines.append(f"| {stage.name} | `{stage.shown()}` | "
                            f"{done['wall_s'] / 60:.1f} min | {done['finished']}{'' if current else ' (older code)'} |"
                            if done else f"| {stage.name} | `{stage.shown()}` | — | not run |")
    report.lines.append("")
    for profile, suffix in (("default", ""), ("mash", "_mash")):
        three = tuple(t + suffix for t in ("reach_flag", "reach_correct_object", "follow_line"))
        report.lines += [f"## Profile `{profile}`", ""]
        disks = ("eat_all_disks" + suffix,)
        report.table(f"Table 3 ({profile}): direct imitation, DQN, A3C and random",
                     imitation_lines(report, budget.measured(three, "imitation"))
                     + rl_lines(report, budget.measured(three, "rl")))
        report.table(f"Table 4 ({profile}): eat all disks, disks over all rounds",
                     imitation_lines(report, budget.measured(disks, "imitation"))
                     + rl_lines(report, budget.measured(disks, "rl")))
    report.table("MASH's reach-the-correct-object teacher (paper's comparator)", teacher_lines(report))
    report.table(f"Beyond the paper's protocol: {variant_label(BEYOND)}", beyond_lines(report))
    report.lines += ["## Figures", ""]
    report.figure("Fig. 10: DQN and A3C on the grids", "grid_rl.png")
    report.table("Fig. 10: successful test epochs so far, at the end", grid_lines(report))
    report.figure("Fig. 11: reach the flag against the time limit", "imitation_time_limits.png")
    report.figure("Figs. 12 and 13: DQN and A3C test return per epoch", "mash_rl.png")
    for task in budget.active_tasks:
        report.figure(f"Fig. 14: active learning on {task}", f"active_{task}.png")
    report.table("Fig. 14: active learning, final policies", active_lines(report))
    report.table("Fig. 14 with MASH's teacher and mirrored frames (`--teacher mash --mirror`)", mash_teacher_lines(report))
    report.figure("Fig. 15: demonstrations plus experience on reach the flag", "demos_plus_rl_reach_flag.png")
    report.table("Fig. 15: final policies", combo_lines(report))
    report.lines += ["## Not at this budget yet", ""] + ([f"- {item}" for item in report.missing] or ["- nothing"])
    replace_text(paths.results / "paper.md", "\n".join(report.lines) + "\n")
    return report


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", choices=BUDGETS, default="smoke")
    parser.add_argument("--results", help="results folder (default: see Paths.of); runs and data go beside it")
    parser.add_argument("--report-only", action="store_true", help="write paper.md from the stored rows, run nothing")
    parser.add_argument("--list", action="store_true", help="print the stages' commands and exit")
    parser.add_argument("--ray", type=address_flag, metavar="auto|local|HOST:PORT",
                        help="run every (task, method, seed) as a job on a Ray cluster (docs/cluster.md); "
                             f"default: ${RAY_VARIABLE}")
    args = parser.parse_args()
    use_ray(args.ray)

    paths = Paths.of(args.budget, args.results)
    chain = stages(BUDGETS[args.budget], paths)
    if args.list:
        print("\n".join(f"{stage.name}: {stage.shown()}" for stage in chain))
        return 0
    if not args.report_only:
        run_stages(chain, paths.results / "paper_state.json", cwd=ROOT)
    report = write_report(args.budget, paths)
    print(f"[paper] {paths.results / 'paper.md'}: {len(report.missing)} item(s) not at budget {args.budget} yet")
    return 1 if report.missing and not args.report_only else 0


if __name__ == "__main__":
    raise SystemExit(main())
