"""Combining demonstrations and experience (paper §4.2, Algorithm 2, Fig. 15), DQfD, and the
actor-critic counterparts, every method at the same environment-step budget (rows and plots are
kept apart per budget).

Methods: ``dqn``; ``dqn_init`` (Q-network from the imitation net); ``dqn_demos`` (Algorithm 2:
teacher-guided episodes); ``dqfd`` (permanent demonstration buffer, margin + n-step loss,
pre-training); ``a3c``; ``a3c_init`` (actor from the imitation net, critic fitted to it);
``a3c_demos`` (a decaying demonstration cross-entropy term in every update); ``a3c_init_demos``
(both: the imitation actor, kept near the teacher by the demonstration term). Each runs for
``--steps`` env steps on every seed, logs a test phase every tenth of the budget, and its final
policy is evaluated on the evaluation seeds beside direct imitation (the initialising checkpoint).

The imitation checkpoint and demonstrations come from ``experiments/imitation.py`` (fast net) and
``make demos``. On a grid the script makes its own: 5 teacher episodes stored in
``DATA_ROOT/<grid>`` and BC on them, as ``grid_rl.py``; DQfD's demonstration buffer then holds the
same number of teacher transitions, and the grid runs use ``grid_rl.py``'s discount (0.9) and
exploration schedule (a third of the budget). The grid is static and the policies greedy, so one
evaluation episode is the whole evaluation there.

    python experiments/demos_plus_rl.py --task reach_flag
    python experiments/demos_plus_rl.py --task grid15 --steps 30000

Results: experiments/results/demos_plus_rl.{json,md} and demos_plus_rl_<task>.png (test return and
success against env steps, mean and range over seeds). Finished rows are kept; a new ``--episodes``
evaluates the stored runs whose checkpoints are still on disk instead of training again.
"""
from __future__ import annotations

import navsuite  # noqa: F401

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from navsuite.envs.registration import task_spec
from navsuite.learn.algorithms import algorithm
from navsuite.experiment import (A3C_OPTIONS, GRID_IMITATION_DEMOS, VARIANT_DEFAULTS, final_evaluation, grid_imitation,
                                 imitation_row, imitation_table, last_checkpoint, pyplot, run_summary, train,
                                 variant_dataset)
from navsuite.results import PROVENANCE, ResultTable, Row, code_fingerprint, timed

METHODS = ("dqn", "dqn_init", "dqn_demos", "dqfd", "a3c", "a3c_init", "a3c_demos", "a3c_init_demos")
INITIALISED = ("dqn_init", "a3c_init", "a3c_init_demos")
"""The methods that start from the imitation policy (``init_checkpoint``), the only ones with a
policy to anchor to (``--a3c-anchor``)."""
ALGO = {"a3c_init_demos": "a3c_demos"}
"""Methods that are another method's algo with an extra option: ``a3c_init_demos`` is ``a3c_demos``
started from the imitation checkpoint."""
PAPER = ("Fig. 15 (reach the flag, 100 epochs of 250 000 steps): initialised DQN and DQN with demonstrations "
         "do no better than DQN; DQN's success rate is 6.4 % against direct imitation's 96.2 %")


def results_table(path: Path) -> ResultTable:
    """One row per task, method, seed, step budget, evaluation length (imitation: seed 0, 0 steps)
    and A3C options (:data:`A3C_OPTIONS`)."""
    return ResultTable(path, ("task", "method", "seed", "steps", "episodes", *A3C_OPTIONS),
                       defaults=dict.fromkeys(A3C_OPTIONS))


def method_config(method: str, task: str, init: str, data_root: str, args: argparse.Namespace,
                  grid_demo_samples: int = 0) -> dict[str, Any]:
    """The options each method adds to the common ones (``init``: the imitation checkpoint of the
    method's control rate, :func:`imitation_start`; ``grid_demo_samples``: the grid imitation's
    demonstration count, which DQfD's buffer matches)."""
    epoch_steps = max(1, args.steps // args.test_phases)
    grid = task_spec(task).is_grid
    config: dict[str, Any] = {"epoch_steps": epoch_steps, "test_episodes": 1 if grid else args.test_episodes}
    if grid:
        config["gamma"] = 0.9  # grid_rl.py's: at 0.99 DQN's greedy policy broke down on 5x5
        if algorithm(ALGO.get(method, method)).family == "dqn":
            config["exploration_steps"] = args.steps // 3
        if method == "dqfd":
            config["demo_transitions"] = grid_demo_samples
    if method == "dqfd" and args.pretrain_updates is not None:
        config["pretrain_updates"] = args.pretrain_updates
    if method == "dqn_demos":
        config["alpha_steps"] = args.steps  # the default, written into the row
    options = a3c_options(args, method)
    if method in INITIALISED:
        config["init_checkpoint"] = init
    if method in ("a3c_demos", "a3c_init_demos"):  # a dataset directory with train/
        variant = {**VARIANT_DEFAULTS, "action_repeat": options["demo_repeat"] or 1}
        config["demo_dir"] = str(variant_dataset(data_root, task, variant))
        config["demo_decay_steps"] = args.steps
    if algorithm(ALGO.get(method, method)).family == "a3c":
        config["workers"] = args.a3c_workers
    config.update({name: value for name, value in options.items() if value is not None and A3C_OPTIONS[name].in_config})
    return config


def a3c_options(args: argparse.Namespace, method: str) -> dict[str, Any]:
    """The :data:`~navsuite.experiment.A3C_OPTIONS` the flags set for an A3C method (keys of its
    rows); None each for the other methods, and for a flag not given."""
    a3c = algorithm(ALGO.get(method, method)).family == "a3c"
    return {name: getattr(args, option.flag) if a3c else None for name, option in A3C_OPTIONS.items()}


def trained_row(table: ResultTable, task: str, method: str, seed: int, steps: int, options: dict[str, Any]) -> Row | None:
    """A stored row of the same training (any evaluation length; ``options``: its
    :data:`A3C_OPTIONS`), by the code running now, whose checkpoint is still on disk: evaluating
    over more episodes then needs no new run."""
    rows = table.select(lambda r: r.get("code") == code_fingerprint() and last_checkpoint(r["run_dir"]).exists(),
                        task=task, method=method, seed=seed, steps=steps, **options)
    return rows[0] if rows else None


def write_markdown(record: dict, path: Path) -> None:
    lines = ["# Demonstrations plus experience (paper §4.2, Fig. 15)", "",
             f"Command: `{record['command']}` ({record['date']}). Every method trains for the same env-step budget; "
             "success is measured afterwards on evaluation seeds with the greedy policy. "
             f"Paper: {PAPER}.", "",
             "| task | method | env steps | seeds | eval episodes | success (mean, per seed) | mean score | last test return |",
             "|---|---|---|---|---|---|---|---|"]
    for (task, _, method, _, _), group in _groups(record["rows"]).items():
        method = method_label(method, group[0])
        rates = [r["eval"]["success_rate"] for r in group]
        scores = [r["eval"]["mean_score"] for r in group]
        last = [r["curve"][-1]["test_return"] for r in group if r.get("curve")]
        lines.append(
            f"| {task} | {method} | {group[0]['env_steps']} | {len(group)} | {group[0]['eval']['episodes']} | "
            f"{100 * np.mean(rates):.1f} % ({', '.join(f'{100 * r:.1f}' for r in rates)}) | {np.mean(scores):.2f} | "
            f"{np.mean(last):.2f} |" if last else
            f"| {task} | {method} | – | {len(group)} | {group[0]['eval']['episodes']} | "
            f"{100 * np.mean(rates):.1f} % | {np.mean(scores):.2f} | – |")
    # one line per run: a longer evaluation of the same run adds a row but no teacher actions
    guided = list({r["run_dir"]: r for r in record["rows"] if r["method"] == "dqn_demos" and "alpha_steps" in r}.values())
    if guided:
        lines += ["", "What Algorithm 2's guide injected (the teacher acts only on the ε-share of steps of the "
                  "episodes it guides):", "",
                  "| task | env steps | seed | α decay (env steps) | teacher-guided episodes | teacher actions |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {r['task']} | {r['env_steps']} | {r['seed']} | {r['alpha_steps']} | "
                  f"{r['teacher_episodes']} of {r['train_episodes'] + 1} | {r['teacher_actions']} "
                  f"({100 * r['teacher_actions'] / r['env_steps']:.1f} %) |" for r in guided]
    lines += ["", "Plots: `demos_plus_rl_<task>.png`.", "", "Commands that made the rows (the header names the latest):", ""]
    commands = {(row["task"], row["command"]): None for row in record["rows"] if "command" in row}
    lines += [f"- {task}: `{command}`" for task, command in commands]
    lines.append("")
    path.write_text("\n".join(lines) + "\n")


def method_label(method: str, row: dict) -> str:
    """The method's name, with the A3C options a row sets away from the defaults."""
    set_here = [f"{option.label} {row[name]:g}" for name, option in A3C_OPTIONS.items() if row.get(name) is not None]
    return f"{method} ({', '.join(set_here)})" if set_here else method


Group = tuple[str, int, str, int, tuple[float, ...]]
"""Task, step budget, method, evaluation episodes and the A3C options (0 for a default)."""


def _groups(rows: list[dict]) -> dict[Group, list[dict]]:
    """Rows by :data:`Group`: runs at different budgets or options are different experiments, and
    a longer evaluation of the same runs is a measurement of its own. Sorted by task, budget
    (imitation's 0 first), method in ``METHODS`` order, options (the defaults first), then
    episodes."""
    groups: dict[Group, list[dict]] = {}
    for row in rows:
        options = tuple(row.get(field) or 0 for field in A3C_OPTIONS)
        groups.setdefault((row["task"], row["steps"], row["method"], row["episodes"], options), []).append(row)
    order = ("imitation", *METHODS)
    return dict(sorted(groups.items(), key=lambda item: (item[0][0], item[0][1], order.index(item[0][2]), item[0][4],
                                                         item[0][3])))


def plot(record: dict, task: str, path: Path) -> None:
    """One row of panels (test return, test success against env steps) per step budget."""
    groups = {key: group for key, group in _groups(record["rows"]).items() if key[0] == task}
    budgets = sorted({steps for (_, steps, method, _, _) in groups if method != "imitation"})
    if not budgets:  # direct imitation's row alone: nothing trained yet
        return
    plt = pyplot()
    imitation = next((group[0] for (_, _, method, _, _), group in groups.items() if method == "imitation"), None)
    fig, axes = plt.subplots(len(budgets), 2, figsize=(10, 3.6 * len(budgets)), squeeze=False)
    for panels, budget in zip(axes, budgets):
        drawn = set()  # a longer evaluation of the same runs has the same training curves
        for (_, steps, method, _, _), group in groups.items():
            curves = [r["curve"] for r in group if r.get("curve")]
            name = method_label(method, group[0])
            if steps != budget or not curves or name in drawn:
                continue
            drawn.add(name)
            length = min(len(c) for c in curves)
            x = [p["step"] for p in curves[0][:length]]
            for ax, field in zip(panels, ("test_return", "test_success")):
                values = np.array([[p[field] for p in c[:length]] for c in curves])
                line, = ax.plot(x, values.mean(axis=0), label=f"{name} ({len(curves)} seeds)",
                                linestyle="-" if algorithm(ALGO.get(method, method)).family == "dqn" else "--")
                ax.fill_between(x, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.15)
        if imitation:
            panels[1].axhline(imitation["eval"]["success_rate"], color="black", linestyle=":", label="direct imitation (eval)")
        for ax, label in zip(panels, ("test return (mean over test episodes)", "test success rate")):
            ax.set_xlabel("env steps")
            ax.set_ylabel(label)
            ax.set_title(f"budget {budget} env steps", fontsize=9)
            ax.grid(alpha=0.3)
        panels[1].legend(fontsize=7)
    fig.suptitle(f"{task}: demonstrations plus experience (mean and range over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="reach_flag")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--steps", type=int, default=5_000, help="env steps of interaction per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--episodes", type=int, help="evaluation episodes per final policy (default 100; 1 on a grid)")
    parser.add_argument("--test-episodes", type=int, default=5, help="greedy episodes per test phase")
    parser.add_argument("--test-phases", type=int, default=10, help="test phases per run (epochs of steps / N)")
    parser.add_argument("--pretrain-updates", type=int, help="DQfD's demonstration-only updates (default: DQNConfig's)")
    parser.add_argument("--a3c-workers", type=int, default=2)
    parser.add_argument("--action-repeat", type=int, help="the A3C methods' frames per decision (default: A3CConfig's, "
                        "5 on MuJoCo as in the paper); a row key, so rows of other repeats stay")
    parser.add_argument("--a3c-lr", type=float, help="the A3C methods' Adam learning rate (default: A3CConfig's, 1e-4); "
                        "a row key, as --action-repeat")
    parser.add_argument("--a3c-anchor", type=float, metavar="COEF",
                        help="the initialised A3C methods' weight of KL(initial policy || policy) on their own "
                        "frames, without decay (A3CConfig.anchor_coef; default 0: none); a row key, as --action-repeat")
    parser.add_argument("--demo-repeat", type=int, metavar="K",
                        help="the A3C methods start from and learn from the imitation row of K frames per decision "
                        "(experiments/imitation.py --action-repeat K, its checkpoint and dataset) instead of the one "
                        "of one frame per decision; a row key, as --action-repeat")
    parser.add_argument("--imitation", default="experiments/results/imitation.json")
    parser.add_argument("--workers", type=int, default=2, help="evaluation processes (1: in this one)")
    parser.add_argument("--data-root", default="data")
    parser.add_argument("--runs", default="runs/experiments/demos_plus_rl")
    parser.add_argument("--out", default="experiments/results/demos_plus_rl")
    parser.add_argument("--force", action="store_true", help="rerun the methods' stored rows and replace them")
    args = parser.parse_args()
    args.episodes = args.episodes or (1 if task_spec(args.task).is_grid else 100)
    uninitialised_a3c = [m for m in args.methods if algorithm(ALGO.get(m, m)).family == "a3c" and m not in INITIALISED]
    if args.a3c_anchor is not None and uninitialised_a3c:
        parser.error("--a3c-anchor anchors to the initial policy: only a3c_init and a3c_init_demos have one")
    return args


def imitation_start(args: argparse.Namespace, table: ResultTable) -> tuple[dict[int | None, Path], int, Row | None]:
    """The imitation checkpoints the initialised methods start from, by their ``demo_repeat``
    option (None: the one-frame imitation, which direct imitation's row evaluates; ``--demo-repeat
    K``: the imitation of K frames per decision, for the A3C methods), the grid imitation's sample
    count (0 off the grid), and direct imitation's row when it is not stored yet. On a grid the
    imitation run is made here, unless a stored row's checkpoint is still on disk."""
    grid = task_spec(args.task).is_grid
    imitations = imitation_table(args.imitation) if not grid or args.demo_repeat is not None else None
    inits = {}
    if args.demo_repeat is not None:
        inits[args.demo_repeat] = last_checkpoint(imitation_row(imitations, args.task, "fast",
                                                                action_repeat=args.demo_repeat)["run_dir"])
    stored = table.find_current(task=args.task, method="imitation", seed=0, steps=0, episodes=args.episodes)
    if grid and stored and last_checkpoint(stored["run_dir"]).exists():
        run_dir, samples, row = Path(stored["run_dir"]), stored["samples"], None
    elif grid:
        run_dir, samples = grid_imitation(args.task, Path(args.data_root) / args.task, 0, args.runs)
        row = imitation_method_row(args, run_dir, demonstrations=GRID_IMITATION_DEMOS, samples=samples)
    else:
        run_dir, samples = Path(imitation_row(imitations, args.task, "fast")["run_dir"]), 0
        row = None if stored else imitation_method_row(args, run_dir)
    return {**inits, None: last_checkpoint(run_dir)}, samples, row


def imitation_method_row(args: argparse.Namespace, run_dir: Path, **extra: Any) -> Row:
    """Direct imitation's row: ``run_dir``'s final policy evaluated (``extra``: the grid's
    demonstration counts)."""
    return timed(lambda: {"task": args.task, "method": "imitation", "seed": 0, "steps": 0, "episodes": args.episodes,
                          **extra, "run_dir": str(run_dir),
                          "eval": final_evaluation(args.task, last_checkpoint(run_dir), args.episodes, args.workers)})


def method_row(args: argparse.Namespace, table: ResultTable, method: str, seed: int, inits: dict[int | None, Path],
               grid_demo_samples: int) -> Row:
    """``method``'s run on ``seed`` (a stored one whose checkpoint is on disk, unless ``--force``,
    else a new one) with its final policy evaluated; ``inits``: :func:`imitation_start`'s."""
    trained = None if args.force else trained_row(table, args.task, method, seed, args.steps, a3c_options(args, method))
    if trained:
        # the training's fields; the evaluation, its provenance and its wall time are this row's own
        run_dir = Path(trained["run_dir"])
        fields = {k: v for k, v in trained.items() if k not in ("eval", "wall_s", *PROVENANCE)}
    else:
        init = inits[a3c_options(args, method)["demo_repeat"]]
        extra = method_config(method, args.task, str(init), args.data_root, args, grid_demo_samples)
        run_dir = train(ALGO.get(method, method), task=args.task, steps=args.steps, seed=seed, run_root=args.runs,
                        **extra)
        fields = {**a3c_options(args, method), **{k: v for k, v in extra.items() if k != "init_checkpoint"},
                  **run_summary(run_dir)}
    return {**fields, "task": args.task, "method": method, "seed": seed, "steps": args.steps, "episodes": args.episodes,
            "eval": final_evaluation(args.task, last_checkpoint(run_dir), args.episodes, args.workers)}


def report(table: ResultTable, out: Path, figures: bool = True) -> None:
    """Save the rows and rewrite the Markdown; with ``figures``, redraw the PNGs too (drivers do
    that once, at the end of a run: a plot per row cost seconds each)."""
    record = table.save(paper=PAPER)
    write_markdown(record, out.with_suffix(".md"))
    for task in {r["task"] for r in record["rows"]} if figures else ():
        plot(record, task, out.parent / f"{out.name}_{task}.png")


def main() -> int:
    args = parse_args()
    out = Path(args.out)
    table = results_table(out.with_suffix(".json"))
    inits, grid_demo_samples, imitation = imitation_start(args, table)
    if imitation is not None:
        table.upsert(imitation)
        report(table, out, figures=False)
    for method in args.methods:
        for seed in args.seeds:
            if args.force or not table.find_current(task=args.task, method=method, seed=seed, steps=args.steps,
                                                    episodes=args.episodes, **a3c_options(args, method)):
                table.upsert(timed(method_row, args, table, method, seed, inits, grid_demo_samples))
                report(table, out, figures=False)
    report(table, out)  # also when every row was stored: the report then names this command
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
