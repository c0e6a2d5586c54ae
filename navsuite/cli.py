"""Command line: ``python -m navsuite <command> ...`` (also installed as ``navsuite``).

Commands: ``teacher`` (a task's privileged teacher), ``demos`` (teacher demonstrations), ``train``
(imitation, active learning, DQN and A3C with their demonstration variants), ``eval`` (a policy in
the simulator), ``video`` (one episode to mp4), ``pipeline`` (the main job: demos, imitation, active
learning, evaluation, video) and ``serve`` (environments over TCP).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from pathlib import Path
from collections.abc import Callable, Sequence
from typing import Any

from navsuite.cluster import RAY_VARIABLE, address_flag, use_ray
from navsuite.envs.registration import TASKS, task_spec
from navsuite.flags import add_config_flags, config_values, make_config, parse_finite, parse_integer
from navsuite.learn.algorithms import ALGORITHMS, algorithm
from navsuite.learn.configs import NETS, QUERIES, PipelineConfig
from navsuite.results import write_results
from navsuite.seeds import EVAL_SEED_BASE, TEST_SEED_BASE, TRAIN_SEED_BASE


def _task(value: str) -> str:
    try:
        return task_spec(value).slug
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


class UsageError(Exception):
    """A request the command cannot carry out as given; ``main`` prints it as one ``error:`` line."""


def _ranged(parse: Callable[[str], Any], low: float | None, high: float | None, what: str) -> Callable[[str], Any]:
    """A flag type: ``parse`` (an integer or a finite number), then ``low <= value <= high``."""
    def check(value: str) -> Any:
        number = parse(value)
        if (low is not None and number < low) or (high is not None and number > high):
            raise argparse.ArgumentTypeError(f"{what}, got {number}")
        return number

    return check


_positive_int = _ranged(parse_integer, 1, None, "must be >= 1")
_seed = _ranged(parse_integer, 0, None, "seeds are integers >= 0")
_port = _ranged(parse_integer, 0, 65535, "a TCP port is in [0, 65535]")


def _positive_float(value: str) -> float:
    number = parse_finite(value)
    if not number > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {number}")
    return number


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    from navsuite.envs.wrappers import frame_stack_kwargs

    kwargs: dict[str, Any] = {}
    if getattr(args, "teacher", None) is not None:
        teachers = task_spec(args.task).teachers
        if args.teacher not in teachers:
            raise UsageError(f"--teacher {args.teacher}: {args.task} has "
                             + (f"the teachers {', '.join(teachers)}" if teachers else "one teacher and no --teacher"))
        kwargs["teacher"] = args.teacher
    return {**kwargs, **frame_stack_kwargs(getattr(args, "frame_stack", 1))}


def cmd_teacher(args: argparse.Namespace) -> int:
    from navsuite.eval.evaluate import evaluate

    report = evaluate(
        args.task, "teacher", episodes=args.episodes, seed=args.seed, time_limit_scales=[args.time_limit_scale],
        workers=args.workers, env_kwargs=_env_kwargs(args), remote=args.remote,
    )
    summary = report["results"][str(args.time_limit_scale)]
    low, high = summary["success_rate_ci95"]
    print(
        f"{args.task}: success {summary['success_rate']:.1%} (95% CI {low:.1%}-{high:.1%}), "
        f"mean score {summary['mean_score']:.2f}, mean steps {summary['mean_steps']:.1f} "
        f"(max {summary['max_steps']}) over {summary['episodes']} episodes"
    )
    if "disks_eaten_total" in summary:
        print(f"disks eaten: {summary['disks_eaten_total']} in total, {summary['disks_eaten_per_episode']:.2f} per episode")
    if args.json:
        _write_json(args.json, {"task": args.task, "seed": args.seed, "time_limit_scale": args.time_limit_scale,
                                **_env_kwargs(args), **summary})
    return 0


def _write_json(path: str, record: dict[str, Any]) -> None:
    print(f"wrote {write_results(path, record)}")


def cmd_video(args: argparse.Namespace) -> int:
    from navsuite.eval.policies import make_policy
    from navsuite.eval.video import record_video
    from navsuite.rollout import EnvFactory, action_count

    env_kwargs = _env_kwargs(args)
    spec = args.checkpoint or args.policy
    if args.checkpoint:
        env_kwargs = {**_checkpoint_env_kwargs(args.checkpoint, args.task), **env_kwargs}
    factory = EnvFactory(args.task, env_kwargs, remote=args.remote)
    policy = make_policy(spec, action_count(factory), args.seed)
    result = record_video(factory, policy, args.seed, Path(args.out))
    print(f"wrote {args.out}: {result.steps} steps, success {result.success}, score {result.score:.1f}")
    return 0


def _checkpoint_env_kwargs(checkpoint: str, task: str) -> dict[str, Any]:
    """The env options a checkpoint was trained with; refuses a checkpoint of another task."""
    from navsuite.learn.runs import load_card

    card = load_card(checkpoint)
    if card.task != task:
        raise UsageError(f"{checkpoint} was trained on {card.task}, not {task}")
    return dict(card.env_kwargs)


def cmd_demos(args: argparse.Namespace) -> int:
    from navsuite.data import collect_demos

    out = Path(args.out or f"data/{args.task}")
    manifests = collect_demos(
        args.task, out, samples=args.samples, test_samples=args.test_samples,
        seed=args.seed, test_seed=args.test_seed, workers=args.workers, env_kwargs=_env_kwargs(args),
        remote=args.remote,
    )
    for split, manifest in manifests.items():
        print(f"{split}: {manifest['samples']} samples in {len(manifest['episodes'])} episodes")
    if args.export == "minari":
        from navsuite.data.minari_export import export_minari

        for split in manifests:
            directory = out / split
            dataset_id = f"{args.minari_namespace or 'navsuite/' + args.task}/{split}-v0"
            dataset = export_minari(directory, dataset_id, author=args.author)
            ours = sum(path.stat().st_size for path in directory.iterdir()) / 1e6
            print(f"{split}: Minari dataset {dataset_id}, {dataset.storage.get_size():.1f} MB "
                  f"(the .npz split: {ours:.1f} MB)")
    return 0


def train_config(args: argparse.Namespace) -> Any:
    """The config ``navsuite train`` runs, built from ``--algo``'s config fields: what the command
    works out (a resumed run's stored config, the ``--init`` checkpoint's network and env options,
    the dataset directory), then ``--config FILE``, then the flags given. Loads no data and trains
    nothing, so a test can check that every flag reaches its field."""
    chosen = algorithm(args.algo)
    cls = chosen.config_class()
    base: dict[str, Any] = {}
    if args.resume:  # a resumed run keeps what it was started with, unless told otherwise
        stored = read_run_config(args.resume)
        base.update({name: value for name, value in stored.items() if name in _field_names(cls)})
    if "algo" in _field_names(cls):
        base["algo"] = args.algo  # the trainer refuses to resume a run of another algorithm
    values = config_values(cls, args, base)
    task = values.get("task")
    if task is None:
        raise UsageError("--task is required")
    dataset_field = next((name for name in ("data_dir", "demo_dir") if name in _field_names(cls)), None)
    if chosen.uses_dataset and dataset_field:  # (bc reads its data through --data, not a config field)
        values.setdefault(dataset_field, f"data/{task_spec(task).slug}")
    if chosen.starts_from_policy and not values.get("init_checkpoint"):
        raise UsageError(f"--algo {args.algo} needs --init CHECKPOINT (an imitation policy) or --resume")
    if values.get("init_checkpoint"):  # the run adopts the policy's network and env options
        from navsuite.learn.runs import load_card

        card = load_card(values["init_checkpoint"])
        values.setdefault("env_kwargs", dict(card.env_kwargs))
        if "net" in _field_names(cls):
            values.setdefault("net", card.net)
    return make_config(cls, values)


def _field_names(cls: type) -> set[str]:
    return {item.name for item in dataclasses.fields(cls)}


def cmd_train(args: argparse.Namespace) -> int:
    from navsuite.learn.runs import load_checkpoint

    config = train_config(args)
    _, train = algorithm(args.algo).trainer()
    if args.algo == "bc":
        from navsuite.learn.imitation import train_bc_on_dataset

        run_dir = train_bc_on_dataset(config, Path(args.data or f"data/{config.task}"), resume=args.resume)
    else:
        run_dir = train(config, resume=args.resume)
    state = load_checkpoint(run_dir)
    if "metrics" in state and "test_error" in state["metrics"]:
        print(f"{run_dir}: test error {state['metrics']['test_error']:.2%}")
    else:
        print(f"{run_dir}: {state.get('env_steps')} env steps")
    print(f"checkpoint: {run_dir / 'checkpoints' / 'last.pt'}")
    return 0


def read_run_config(run_dir: str) -> dict[str, Any]:
    from navsuite.learn.runs import read_config

    return read_config(Path(run_dir))


def cmd_eval(args: argparse.Namespace) -> int:
    from navsuite.eval.evaluate import evaluate

    env_kwargs = _env_kwargs(args)
    if args.sample and not args.checkpoint:
        raise SystemExit("--sample draws from a trained policy's action distribution: give a --checkpoint")
    if args.checkpoint:
        env_kwargs = {**_checkpoint_env_kwargs(args.checkpoint, args.task), **env_kwargs}
    report = evaluate(
        args.task, args.checkpoint or args.policy, episodes=args.episodes, seed=args.seed,
        time_limit_scales=args.time_limit_scale, workers=args.workers, envs_per_worker=args.envs_per_worker,
        env_kwargs=env_kwargs, remote=args.remote, sample=args.sample,
    )
    for scale, summary in report["results"].items():
        low, high = summary["success_rate_ci95"]
        line = (f"time limit x{scale} ({summary['time_limit']} steps): success {summary['success_rate']:.1%} "
                f"(95% CI {low:.1%}-{high:.1%}), failure {summary['failure_rate']:.1%}, mean score {summary['mean_score']:.2f}, "
                f"mean steps {summary['mean_steps']:.1f}")
        if "disks_eaten_total" in summary:
            line += f", disks {summary['disks_eaten_total']} ({summary['disks_eaten_per_episode']:.2f} per round)"
        print(line)
    if args.json:
        _write_json(args.json, report)
    return 0


def cmd_pipeline(args: argparse.Namespace) -> int:
    from navsuite.pipeline import run_pipeline

    run_pipeline(make_config(PipelineConfig, config_values(PipelineConfig, args)))
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    import logging

    from navsuite.remote.client import TOKEN_VARIABLE
    from navsuite.remote.server import RemoteServer, ServerConfig, run_server

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    config = ServerConfig(host=args.host, port=args.port, tasks=tuple(args.task or ()), max_clients=args.max_clients,
                          max_clients_per_address=args.max_clients_per_address, idle_timeout=args.idle_timeout,
                          handshake_timeout=args.handshake_timeout, token=args.token or os.environ.get(TOKEN_VARIABLE) or None)
    if config.exposed and config.token is None:
        print(f"WARNING: serving {config.host or 'every interface'} without a token: anyone who can reach this port "
              f"can run simulations here. Set --token or {TOKEN_VARIABLE} (clients read {TOKEN_VARIABLE}).",
              file=sys.stderr, flush=True)

    def ready(server: RemoteServer) -> None:
        host, port = server.address
        print(f"serving {', '.join(config.tasks) or 'any task'} on {host}:{port} (Ctrl-C or SIGTERM stops)", flush=True)

    run_server(config, ready)
    print("server stopped")
    return 0


def _scales(value: str) -> list[float]:
    try:
        scales = [float(part) for part in value.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {value!r}") from None
    if not scales or not all(math.isfinite(scale) and scale > 0 for scale in scales):
        raise argparse.ArgumentTypeError(f"time-limit scales must be positive finite numbers, got {value!r}")
    return scales


_NOT_FLAGS = {"imitation": ("algo", "env_kwargs", "action_names"), "dqn": ("algo",), "a3c": ("algo",)}
"""Config fields the command sets itself: the algorithm (``--algo``), and for imitation what the
dataset or the starting checkpoint says (its env options and action names)."""
_CHOICES = {"net": NETS, "query": QUERIES}
_CONVERTERS = {"task": _task, "seed": _seed}
_TASK_HELP = f"One of {', '.join(TASKS)} (or a Gymnasium id)."


def build_parser(algo: str = "bc") -> argparse.ArgumentParser:
    """The command line; ``train``'s flags are the fields of ``algo``'s config."""
    parser = argparse.ArgumentParser(prog="navsuite", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    on_task = argparse.ArgumentParser(add_help=False)
    on_task.add_argument("--task", type=_task, required=True)
    on_task.add_argument("--teacher", help="another of the task's teachers: reach_correct_object avoid|mash|reveal, "
                         "follow_line lookahead|mash (docs/tasks.md)")
    on_task.add_argument("--remote", type=_address, help="run the envs on `navsuite serve` at HOST:PORT")

    on_cluster = argparse.ArgumentParser(add_help=False)
    on_cluster.add_argument("--ray", type=address_flag, metavar="auto|local|HOST:PORT",
                            help=f"spread the work over a Ray cluster (sets ${RAY_VARIABLE}; extra [ray]; docs/cluster.md)")

    teacher = commands.add_parser("teacher", parents=[on_task, on_cluster], help="evaluate a task's privileged teacher")
    teacher.add_argument("--episodes", type=_positive_int, default=200)
    teacher.add_argument(
        "--seed", type=_seed, default=EVAL_SEED_BASE, help="episode i uses reset(seed=SEED+i); default: the eval range"
    )
    teacher.add_argument("--workers", type=_positive_int, default=2)
    teacher.add_argument("--time-limit-scale", type=_positive_float, default=1.0)
    teacher.add_argument("--json", help="write the summary to this JSON file")
    teacher.set_defaults(func=cmd_teacher)

    video = commands.add_parser("video", parents=[on_task], help="record one episode to mp4")
    video.add_argument("--policy", choices=("teacher", "random"), default="teacher")
    video.add_argument("--checkpoint", help="a trained policy (.pt or run directory); overrides --policy")
    video.add_argument("--seed", type=_seed, default=EVAL_SEED_BASE)
    video.add_argument("--out", required=True)
    video.set_defaults(func=cmd_video)

    demos = commands.add_parser("demos", parents=[on_task, on_cluster], help="collect teacher demonstrations (train and held-out test sets)")
    demos.add_argument("--samples", type=_positive_int, default=20000)
    demos.add_argument("--test-samples", type=_positive_int, default=20000)
    demos.add_argument("--seed", type=_seed, default=TRAIN_SEED_BASE, help="first training episode seed")
    demos.add_argument("--test-seed", type=_seed, default=TEST_SEED_BASE, help="first test episode seed")
    demos.add_argument("--workers", type=_positive_int, default=2)
    demos.add_argument("--out", help="dataset directory (default data/TASK)")
    demos.add_argument("--frame-stack", type=_positive_int, default=1,
                       help="observations of the last K frames (docs/imitation.md); training and evaluation follow the dataset")
    demos.add_argument("--export", choices=("minari",),
                       help="also write each split as a local Minari dataset NAMESPACE/SPLIT-v0 (extra [minari]; docs/data.md)")
    demos.add_argument("--minari-namespace", help="Minari namespace of the export (default navsuite/TASK)")
    demos.add_argument("--author", help="author recorded in the Minari dataset")
    demos.set_defaults(func=cmd_demos)

    train = commands.add_parser(
        "train", parents=[on_cluster], help="train a policy",
        description=f"Train with --algo {algo}: every field of its config is a flag below "
                    f"(`navsuite train --algo ALGO --help` shows another algorithm's).")
    train.add_argument("--algo", choices=tuple(ALGORITHMS), default="bc",
                       help="; ".join(f"{slug}: {entry.summary}" for slug, entry in ALGORITHMS.items()))
    train.add_argument("--config", help="a JSON file of field values; flags override it")
    train.add_argument("--resume", help="continue this run directory (its stored config is the default)")
    if algo == "bc":
        train.add_argument("--data", help="dataset directory with train/ and test/ (default data/TASK)")
    add_config_flags(train, algorithm(algo).config_class(), skip=_NOT_FLAGS[algorithm(algo).family],
                     choices=_CHOICES, converters=_CONVERTERS, task_help=_TASK_HELP)
    train.set_defaults(func=cmd_train)

    evaluation = commands.add_parser("eval", parents=[on_task, on_cluster], help="evaluate a policy in the simulator")
    evaluation.add_argument("--checkpoint", help="a trained policy (.pt or run directory)")
    evaluation.add_argument("--policy", choices=("teacher", "random"), default="teacher",
                            help="reference policy when no --checkpoint is given")
    evaluation.add_argument("--episodes", type=_positive_int, default=1000)
    evaluation.add_argument("--seed", type=_seed, default=EVAL_SEED_BASE)
    evaluation.add_argument("--time-limit-scale", type=_scales, default=[1.0], help="e.g. 0.5,1,1.5,2")
    evaluation.add_argument("--workers", type=_positive_int, default=2)
    evaluation.add_argument("--envs-per-worker", type=_positive_int, default=4)
    evaluation.add_argument("--sample", action="store_true",
                            help="the checkpoint draws each action from its action distribution (seeded by the "
                            "episode) instead of taking the most probable one, as the paper's does")
    evaluation.add_argument("--json", help="write the report (summaries and per-episode traces) here")
    evaluation.set_defaults(func=cmd_eval)

    pipeline = commands.add_parser("pipeline", parents=[on_cluster], help="the main job: demos -> imitation -> evaluation -> video")
    pipeline.add_argument("--config", help="a JSON file of field values; flags override it")
    add_config_flags(pipeline, PipelineConfig, choices=_CHOICES, converters=_CONVERTERS, task_help=_TASK_HELP)
    pipeline.set_defaults(func=cmd_pipeline)

    from navsuite.remote.protocol import DEFAULT_PORT

    serve = commands.add_parser("serve", help="serve environments over TCP (protocol: docs/remote.md)")
    serve.add_argument("--task", type=_task, action="append",
                       help="a task clients may ask for (repeatable; the first is the default); default: any, named by the client")
    serve.add_argument("--host", default="127.0.0.1",
                       help="address to bind; loopback unless told (serving others: set a --token)")
    serve.add_argument("--port", type=_port, default=DEFAULT_PORT, help="0 picks a free port (printed)")
    serve.add_argument("--max-clients", type=_positive_int, default=8, help="clients served at once")
    serve.add_argument("--max-clients-per-address", type=_positive_int, help="clients served at once from one IP address")
    serve.add_argument("--idle-timeout", type=_positive_float, default=300.0, help="seconds before an idle client is dropped")
    serve.add_argument("--handshake-timeout", type=_positive_float, default=5.0,
                       help="seconds a new connection has to send its HELLO (until then it holds no client slot)")
    serve.add_argument("--token", help="shared secret clients must send (default: $NAVSUITE_TOKEN; clients read it there)")
    serve.set_defaults(func=cmd_serve)
    return parser


def _address(value: str) -> str:
    from navsuite.remote.client import parse_address

    try:
        parse_address(value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return value


def _algo_of(argv: Sequence[str]) -> str:
    """The ``--algo`` of a ``train`` command line (its flags depend on it); ``bc`` otherwise, or
    when the value is not an algorithm (the parser then says so)."""
    if not argv or argv[0] != "train":
        return "bc"
    peek = argparse.ArgumentParser(add_help=False)
    peek.add_argument("--algo", default="bc")
    algo = peek.parse_known_args(argv[1:])[0].algo
    return algo if algo in ALGORITHMS else "bc"


EXIT_USAGE = 2
"""What every expected failure exits with, as argparse does for a bad flag."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command. Expected failures — a missing file, a dataset or checkpoint that is broken
    or does not fit, a bad value, an unreachable server — print one ``error:`` line and return 2;
    ``NAVSUITE_DEBUG=1`` shows their traceback instead. Anything else is a bug and keeps its
    traceback."""
    from navsuite.remote.client import RemoteError

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_algo_of(argv)).parse_args(argv)
    try:
        use_ray(getattr(args, "ray", None))
        return args.func(args)
    except (UsageError, OSError, ValueError, ImportError, RemoteError) as error:
        if os.environ.get("NAVSUITE_DEBUG"):
            raise
        message = str(error) or type(error).__name__
        if isinstance(error, OSError) and error.filename and str(error.filename) not in message:
            message = f"{error.filename}: {message}"
        print(f"navsuite {args.command}: error: {' '.join(message.splitlines())}", file=sys.stderr)
        return EXIT_USAGE
