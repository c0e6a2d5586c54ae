"""Command line: ``python -m navsuite <command> ...`` (also installed as ``navsuite``).

Commands: ``teacher`` (evaluate a task's privileged teacher), ``video`` (one episode to mp4).
"""
from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from tqdm import tqdm

from navsuite.envs.registration import task_spec
from navsuite.eval.rollout import random_policy, summarise, teacher_policy, teacher_rollouts
from navsuite.seeds import EVAL_SEED_BASE


def _task(value: str) -> str:
    try:
        return task_spec(value).slug
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _positive_int(value: str) -> int:
    number = int(value)
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {number}")
    return number


def _positive_float(value: str) -> float:
    number = float(value)
    if not number > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {number}")
    return number


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    if getattr(args, "teacher", None) is not None:
        if args.task != "reach_correct_object":
            raise SystemExit("error: --teacher applies to reach_correct_object only")
        kwargs["teacher"] = args.teacher
    return kwargs


def cmd_teacher(args: argparse.Namespace) -> int:
    results = []
    rollouts = teacher_rollouts(
        args.task,
        args.episodes,
        args.seed,
        workers=args.workers,
        time_limit_scale=args.time_limit_scale,
        env_kwargs=_env_kwargs(args),
    )
    for result in tqdm(rollouts, total=args.episodes, desc=f"teacher {args.task}", unit="ep"):
        results.append(result)
    summary = summarise(results)
    low, high = summary["success_rate_ci95"]
    print(
        f"{args.task}: success {summary['success_rate']:.1%} (95% CI {low:.1%}-{high:.1%}), "
        f"mean score {summary['mean_score']:.2f}, mean steps {summary['mean_steps']:.1f} "
        f"(max {summary['max_steps']}) over {summary['episodes']} episodes"
    )
    if "disks_eaten_total" in summary:
        print(f"disks eaten: {summary['disks_eaten_total']} in total, {summary['disks_eaten_per_episode']:.2f} per episode")
    if args.json:
        record = {
            "command": " ".join(["python -m navsuite", *sys.argv[1:]]),
            "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "task": args.task,
            "seed": args.seed,
            "time_limit_scale": args.time_limit_scale,
            **_env_kwargs(args),
            **summary,
        }
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    from navsuite.eval.video import record_episode

    def policy_for(env):
        return teacher_policy if args.policy == "teacher" else random_policy(env.action_space, args.seed)

    result = record_episode(args.task, policy_for, args.seed, Path(args.out), **_env_kwargs(args))
    print(f"wrote {args.out}: {result.steps} steps, success {result.success}, score {result.score:.1f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="navsuite", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    teacher = commands.add_parser("teacher", help="evaluate a task's privileged teacher")
    teacher.add_argument("--task", type=_task, required=True)
    teacher.add_argument("--episodes", type=_positive_int, default=200)
    teacher.add_argument(
        "--seed", type=int, default=EVAL_SEED_BASE, help="episode i uses reset(seed=SEED+i); default: the eval range"
    )
    teacher.add_argument("--workers", type=_positive_int, default=2)
    teacher.add_argument("--time-limit-scale", type=_positive_float, default=1.0)
    teacher.add_argument("--teacher", choices=("avoid", "mash"), help="reach_correct_object's teacher")
    teacher.add_argument("--json", help="write the summary to this JSON file")
    teacher.set_defaults(func=cmd_teacher)

    video = commands.add_parser("video", help="record one episode to mp4")
    video.add_argument("--task", type=_task, required=True)
    video.add_argument("--policy", choices=("teacher", "random"), default="teacher")
    video.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    video.add_argument("--teacher", choices=("avoid", "mash"), help="reach_correct_object's teacher")
    video.add_argument("--out", required=True)
    video.set_defaults(func=cmd_video)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)
