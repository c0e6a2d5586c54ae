"""What the drivers in ``experiments/`` share, so that each stays arguments → variants → result
table → Markdown and plot: one entry point for every DQN/A3C variant and the summary of a run,
imitation on a grid from a few demonstrations, the imitation rows other experiments start from,
and a final policy's evaluation and score.

It sits above every other layer (learn, eval, data) and nothing in navsuite imports it; it lives
in the package, not beside the scripts, so that a driver imports it like any other module instead
of finding a sibling through the script's folder on ``sys.path``."""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from navsuite.envs.registration import DISKS_EATEN, MUJOCO_TASKS, PROFILE_TASKS, task_spec
from navsuite.learn.algorithms import algorithm
from navsuite.learn.runs import earlier_run, load_checkpoint
from navsuite.results import ResultTable, Row
from navsuite.seeds import EVAL_SEED_BASE

EXPERIMENT_TASKS: tuple[str, ...] = MUJOCO_TASKS + tuple(PROFILE_TASKS)
"""The 3D tasks the drivers take: the four under the default profile, then under MASH's."""


def paper_task(task: str) -> str:
    """The paper's task that a (possibly profiled) task stands for: ``reach_flag_mash`` -> ``reach_flag``."""
    spec = task_spec(task)
    profile = spec.kwargs.get("profile")
    return spec.slug.removesuffix(f"_{profile}") if profile else spec.slug


PAPER = {
    "reach_flag": {"imitation": 96.2, "dqn": 6.4, "a3c": 7.6, "test_error": 2.48},
    "reach_correct_object": {"imitation": 53.1, "dqn": 6.0, "a3c": 8.9, "test_error": 4.06},
    "follow_line": {"imitation": 40.7, "dqn": 0.0, "a3c": 0.0, "test_error": 0.86},
    "eat_all_disks": {"imitation": 1051, "teacher": 1073, "dqn": 51, "a3c": 45, "test_error": 1.70},
}
"""Hussein et al. (2017): success rates in % and direct imitation's test error in % (Table 3);
on eat all disks, disks eaten over 1000 rounds and the test error (Table 4)."""


def paper_figures(task: str) -> dict[str, float]:
    """The paper's Table 3 or 4 entries for ``task`` (a profiled task: those of its paper task)."""
    return PAPER[paper_task(task)]


GRID_IMITATION_DEMOS = 5
"""Teacher episodes behind imitation on the grid (the paper's Fig. 10 setting)."""


def last_checkpoint(run_dir: str | Path) -> Path:
    """The checkpoint a run ended with: the policy its rows are evaluated on."""
    return Path(run_dir) / "checkpoints" / "last.pt"


# -- learning from experience --------------------------------------------------------------------


def train(algo: str, **config: Any) -> Path:
    """Train a run of the registered algorithm ``algo`` (:data:`navsuite.learn.algorithms.ALGORITHMS`);
    returns its directory. A run of the same configuration already under ``run_root`` is taken
    up instead of started anew (:func:`earlier_run`): a finished one is returned as it is, one that
    was killed resumes from its last checkpoint — so a driver, or a sweep job Ray runs again
    after losing its node, loses at most an epoch of training."""
    config_class, trainer = algorithm(algo).trainer()
    built = config_class(algo=algo, **config)
    earlier, finished = earlier_run(built)
    if earlier is not None and finished:
        return earlier
    return trainer(built, resume=earlier) if earlier is not None else trainer(built)


def read_test_curve(run_dir: Path) -> list[dict[str, float]]:
    """The test phases of a run, in order: step, epoch, test_return, test_success, test_score."""
    with (Path(run_dir) / "metrics.csv").open() as f:
        rows = [row for row in csv.DictReader(f) if row.get("test_success")]
    fields = ("step", "epoch", "test_return", "test_success", "test_score")
    return [{name: float(row[name]) for name in fields} for row in rows]


def run_summary(run_dir: Path) -> dict[str, Any]:
    """Env steps, the test curve and its last success, the updates, for an initialised A3C run its
    value head's fit (:mod:`navsuite.learn.value_fit`), and, for DQN-family runs, the episode count
    and how many episodes and actions came from the teacher (Algorithm 2's guide)."""
    state = load_checkpoint(run_dir)
    curve = read_test_curve(run_dir)
    teacher = {key: int(state[key]) for key in ("teacher_episodes", "teacher_actions") if key in state}
    updates = {"updates": int(state["updates"])} if "updates" in state else {}
    fit = Path(run_dir, "value_fit.json")
    value_fit = {"value_fit": json.loads(fit.read_text())} if fit.is_file() else {}
    if teacher:
        teacher["train_episodes"] = int(state["episodes"])  # finished ones; "episodes" in a row is the evaluation's
    return {"run_dir": str(run_dir), "env_steps": int(state["env_steps"]), "curve": curve,
            "final_test_success": curve[-1]["test_success"] if curve else None, **updates, **value_fit, **teacher}


# -- imitation ------------------------------------------------------------------------------------


def grid_imitation(task: str, data_dir: Path, seed: int, runs: str,
                   demonstrations: int = GRID_IMITATION_DEMOS) -> tuple[Path, int]:
    """BC (fast net) on ``demonstrations`` teacher episodes of a grid, stored as a dataset in
    ``data_dir`` (``train/`` and a one-episode ``test/``, reused when present) so that methods
    which read demonstrations (``a3c_demos``) see the same ones. The grid is static, so each
    episode is the shortest path from the start. Returns the run directory and the sample count."""
    from navsuite.data import collect_split, load_dataset
    from navsuite.learn.imitation import BCConfig, Split, train_bc
    from navsuite.rollout import EnvFactory, TeacherPolicy, run_episode
    from navsuite.seeds import TEST_SEED_BASE, TRAIN_SEED_BASE

    probe = EnvFactory(task).make()
    path_length = run_episode(probe, TeacherPolicy(), seed=TRAIN_SEED_BASE).steps  # frames with a label
    probe.close()
    samples = demonstrations * path_length
    data_dir = Path(data_dir)
    collect_split(task, data_dir / "train", samples=samples, seed=TRAIN_SEED_BASE, workers=1, progress=False)
    collect_split(task, data_dir / "test", samples=path_length, seed=TEST_SEED_BASE, workers=1, progress=False)
    train_split, test_split = load_dataset(data_dir, task)
    config = BCConfig(task=task, net="fast", epochs=60, batch_size=16, lr=5e-4, seed=seed, threads=1, run_root=runs,
                      action_names=tuple(train_split.manifest["action_names"]))
    run_dir = train_bc(config, Split.from_arrays(train_split.frames, train_split.actions),
                       Split.from_arrays(test_split.frames, test_split.actions), progress=False)
    return run_dir, samples


VARIANT_DEFAULTS: dict[str, Any] = {"balanced": False, "frame_stack": 1, "teacher_option": None, "mirror": False,
                                    "demo_noise": 0.0, "demo_stride": 1, "acting": "greedy", "action_repeat": 1}
"""The fields that make an imitation row (and the active-learning rows refining it) a variant,
with the values of the plain rows the paper's tables compare (rows that predate a field mean its
default)."""

IMITATION_DEFAULTS: dict[str, Any] = {**VARIANT_DEFAULTS, "seed": 0}
"""The imitation table's key fields beyond task and network, with the values a row that lacks one
means: the variant fields, and the training seed (rows from before it was a key were trained with
seed 0, the headline seed that active learning and the RL experiments start from)."""


def training_seed(row: Row) -> int:
    """The seed an imitation row was trained with (:data:`IMITATION_DEFAULTS`)."""
    return row.get("seed", IMITATION_DEFAULTS["seed"])


@dataclass(frozen=True)
class RowOption:
    """A setting that a driver's flag moves away from its config's default and that keys the
    driver's rows: None in a row means the default, also in rows from before the option."""

    flag: str
    """The flag's argparse destination."""
    label: str
    """Its name in the reports."""
    in_config: bool = True
    """Whether it is a field of the run's config (by the option's name); False for an option that
    picks the run's inputs instead."""


A3C_OPTIONS: dict[str, RowOption] = {
    "action_repeat": RowOption("action_repeat", "action repeat"),
    "lr": RowOption("a3c_lr", "lr"),
    "demo_repeat": RowOption("demo_repeat", "imitation at action repeat", in_config=False),
    "anchor_coef": RowOption("a3c_anchor", "KL anchor"),
}
"""The A3C methods' options in ``experiments/demos_plus_rl.py`` (``--action-repeat``, ``--a3c-lr``,
``--demo-repeat``, ``--a3c-anchor``). Left None they are the paper's protocol that Fig. 15
reports: A3CConfig's defaults (5 frames per decision on MuJoCo, lr 1e-4, no anchor), started from
and learning from the imitation of one frame per decision."""


def has_default_options(row: Row, options: dict[str, RowOption]) -> bool:
    """Whether ``row`` leaves every one of ``options`` at its default."""
    return all(row.get(name) is None for name in options)


def parse_variant(text: str) -> tuple[str, float, int]:
    """An active-learning variant ``QUERY:BUDGET[:ROUNDS]`` -> (query, budget per round, rounds)."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise SystemExit(f"variant {text!r}: expected QUERY:BUDGET or QUERY:BUDGET:ROUNDS")
    return parts[0], float(parts[1]), int(parts[2]) if len(parts) == 3 else 1


def row_command(row: Row) -> str:
    """A results row's own command, for a Markdown cell; rows written before commands were
    recorded say so rather than borrowing the file's last command."""
    return f"`{row['command']}`" if "command" in row else "not recorded (the row predates recorded commands)"


def named_checkpoints(items: list[str]) -> list[tuple[str, str]]:
    """``NAME=PATH`` arguments of the drivers that measure given checkpoints, as (name, path);
    stops the driver on one without ``=PATH``."""
    pairs = []
    for item in items:
        name, _, checkpoint = item.partition("=")
        if not checkpoint:
            raise SystemExit(f"expected NAME=PATH, got {item!r}")
        pairs.append((name, checkpoint))
    return pairs


def checkpoint_row_sources(rows: list[Row]) -> list[str]:
    """The Markdown list under a table of named checkpoints: each row's command, date and checkpoint."""
    return ["", "Rows:", ""] + [f"- {row['name']}: `{row['command']}` ({row['date']}), `{row['checkpoint']}`"
                                for row in rows]


def is_variant(row: Row, **fields: Any) -> bool:
    """Whether ``row`` is exactly the variant ``fields`` (e.g. ``teacher_option="mash",
    mirror=True``), every other variant field at its default."""
    wanted = {**VARIANT_DEFAULTS, **fields}
    return all(row.get(name, VARIANT_DEFAULTS[name]) == value for name, value in wanted.items())


def is_plain(row: Row) -> bool:
    """A row of the task's own teacher on single frames, plain loss, no mirroring, noiseless demonstrations."""
    return is_variant(row)


def ordinal(number: int) -> str:
    """``2nd``, ``3rd``, ``4th``, ``11th``, ``21st``."""
    suffix = "th" if 10 <= number % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(number % 10, "th")
    return f"{number}{suffix}"


def variant_label(row: Row) -> str:
    """``row``'s network and what makes it a variant, e.g. ``fast, teacher mash, mirrored``."""
    frames, teacher = row.get("frame_stack", 1), row.get("teacher_option")
    return (row["net"] + (f", {frames} frames" if frames > 1 else "") + (f", teacher {teacher}" if teacher else "")
            + (", mirrored" if row.get("mirror") else "") + (", balanced loss" if row.get("balanced") else "")
            + (f", demos with {row['demo_noise']:.0%} random actions" if row.get("demo_noise") else "")
            + (f", every {ordinal(row['demo_stride'])} demo frame" if row.get("demo_stride", 1) > 1 else "")
            + (", sampled actions" if row.get("acting", "greedy") == "sampled" else "")
            + (f", action repeat {row['action_repeat']}" if row.get("action_repeat", 1) > 1 else ""))


def imitation_table(path: str | Path) -> ResultTable:
    """``experiments/imitation.py``'s rows, one per task, network, variant and training seed (the
    first rows predate the variant fields; rows without a seed were trained with seed 0). Active
    learning refines the seed-0 rows and the RL experiments start from them, so those read them
    through here too (:func:`imitation_row`)."""
    from navsuite.learn.nets import NETS

    def order(row: Row) -> tuple:
        variant = (row.get(name, default) for name, default in IMITATION_DEFAULTS.items())
        return (EXPERIMENT_TASKS.index(row["task"]), NETS.index(row["net"]),
                *("" if value is None else value for value in variant))  # None: the default teacher, first

    return ResultTable(path, ("task", "net", *IMITATION_DEFAULTS), defaults=IMITATION_DEFAULTS, order=order)


def imitation_row(table: ResultTable, task: str, net: str, **variant: Any) -> Row:
    """The unbalanced imitation row of ``task``, ``net`` and ``variant`` (fields of
    :data:`VARIANT_DEFAULTS`, the others at their defaults: :func:`driver_variant` gives them),
    trained with seed 0; stops the driver with what to run when there is none."""
    row = table.find(task=task, net=net, **{**VARIANT_DEFAULTS, **variant, "balanced": False})
    if row is None:
        raise SystemExit(f"no imitation row for {task} ({variant_label({'net': net, **variant})}) in {table.path}; "
                         "run experiments/imitation.py")
    return row


def driver_variant(args: Any) -> dict[str, Any]:
    """The variant fields (:data:`VARIANT_DEFAULTS` but the loss) that the flags imitation.py and
    active.py share pick: ``--frame-stack``, ``--teacher``, ``--mirror``, ``--demo-noise``,
    ``--demo-stride``, ``--sample`` and ``--action-repeat``. Every row of a run carries them."""
    return {"frame_stack": args.frame_stack, "teacher_option": args.teacher, "mirror": args.mirror,
            "demo_noise": args.demo_noise, "demo_stride": args.demo_stride,
            "acting": "sampled" if args.sample else "greedy", "action_repeat": args.action_repeat}


def variant_dataset(root: str | Path, task: str, variant: dict[str, Any]) -> Path:
    """The demonstrations of an imitation row's variant (:func:`navsuite.data.dataset_dir`)."""
    from navsuite.data import dataset_dir

    return dataset_dir(root, task, variant["frame_stack"], variant["teacher_option"], variant["demo_noise"],
                       variant["demo_stride"], variant["action_repeat"])


# -- evaluation -----------------------------------------------------------------------------------


def final_evaluation(task: str, checkpoint: str | Path, episodes: int, workers: int = 2,
                     sample: bool = False) -> dict[str, Any]:
    """The summary of a final policy over ``episodes`` evaluation seeds at the registered time
    limit, on ``workers`` processes (1: in this process), acting greedily or with ``sample`` by
    drawing from its action distribution."""
    from navsuite.eval.evaluate import evaluate

    return evaluate(task, str(checkpoint), episodes=episodes, seed=EVAL_SEED_BASE, workers=workers,
                    sample=sample)["results"]["1.0"]


def counts_disks(task: str) -> bool:
    """Whether ``task`` is scored by disks eaten rather than by its success rate."""
    return task_spec(task).scoring == DISKS_EATEN


def score(result: dict[str, Any], task: str) -> float:
    """An evaluation summary's value in the task's metric: the success rate, or the disks eaten
    over all its rounds (the paper's Table 4 counts disks over 1000 rounds)."""
    return result["disks_eaten_total"] if counts_disks(task) else result["success_rate"]


def render_score(value: float, task: str) -> str:
    """A value of the task's metric as tables show it: ``97.3%``, or ``4604 disks``."""
    scoring = task_spec(task).scoring
    return f"{scoring.render(value)} disks" if scoring == DISKS_EATEN else scoring.render(value)


def outcome(result: dict[str, Any], task: str) -> str:
    """A table cell for an evaluation summary: the disks eaten, or the success rate with its 95 %
    interval."""
    if counts_disks(task):
        return render_score(score(result, task), task)
    low, high = result["success_rate_ci95"]
    return f"{render_score(score(result, task), task)} ({render_score(low, task)}–{render_score(high, task)})"


def pyplot() -> Any:
    """matplotlib's pyplot on the file-only backend: drivers run headless, and matplotlib is
    imported only by the driver that plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
