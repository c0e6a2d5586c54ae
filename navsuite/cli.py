"""Command line: ``python -m navsuite <command> ...`` (also installed as ``navsuite``).

Commands: ``teacher`` (a task's privileged teacher), ``demos`` (teacher demonstrations), ``train``
(imitation, active learning, DQN and A3C with their demonstration variants), ``eval`` (a policy in
the simulator), ``video`` (one episode to mp4), ``pipeline`` (the main job: demos, imitation, active
learning, evaluation, video) and ``serve`` (environments over TCP).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from navsuite.envs.registration import task_spec
from navsuite.learn.algorithms import ALGORITHMS, algorithm
from navsuite.learn.imitation import BCConfig
from navsuite.learn.nets import NETS
from navsuite.pipeline import PipelineConfig
from navsuite.results import write_results
from navsuite.seeds import EVAL_SEED_BASE, TEST_SEED_BASE, TRAIN_SEED_BASE


def _task(value: str) -> str:
    try:
        return task_spec(value).slug
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


class UsageError(Exception):
    """A request the command cannot carry out as given; ``main`` prints it as one ``error:`` line."""


def _integer(value: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {value!r}") from None


def _positive_int(value: str) -> int:
    number = _integer(value)
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {number}")
    return number


def _seed(value: str) -> int:
    number = _integer(value)
    if number < 0:
        raise argparse.ArgumentTypeError(f"seeds are integers >= 0, got {number}")
    return number


def _port(value: str) -> int:
    number = _integer(value)
    if not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"a TCP port is in [0, 65535], got {number}")
    return number


def _finite_float(value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {value!r}")
    return number


def _positive_float(value: str) -> float:
    number = _finite_float(value)
    if not number > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {number}")
    return number


def _fraction(value: str) -> float:
    number = _finite_float(value)
    if not 0 <= number <= 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {number}")
    return number


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    from navsuite.envs.wrappers import frame_stack_kwargs

    kwargs: dict[str, Any] = {}
    if getattr(args, "teacher", None) is not None:
        if args.task != "reach_correct_object":
            raise UsageError("--teacher applies to reach_correct_object only")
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

    manifests = collect_demos(
        args.task, Path(args.out or f"data/{args.task}"), samples=args.samples, test_samples=args.test_samples,
        seed=args.seed, test_seed=args.test_seed, workers=args.workers, env_kwargs=_env_kwargs(args),
        remote=args.remote,
    )
    for split, manifest in manifests.items():
        print(f"{split}: {manifest['samples']} samples in {len(manifest['episodes'])} episodes")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from navsuite.data import load_dataset
    from navsuite.learn.imitation import Split, train_bc
    from navsuite.learn.runs import load_card, load_checkpoint

    if algorithm(args.algo).family != "imitation":
        return _train_rl(args)
    data = Path(args.data or f"data/{args.task}")
    if args.algo == "active":
        from navsuite.learn.active import ActiveConfig, train_active

        if not (args.init or args.resume):
            raise UsageError("--algo active needs --init CHECKPOINT (a direct-imitation policy) or --resume")
        init = args.init or read_run_config(args.resume)["init_checkpoint"]
        config = ActiveConfig(
            task=args.task, init_checkpoint=init, data_dir=str(data), budget=args.budget, rounds=args.rounds,
            query=args.query, beta=args.beta, epochs=args.epochs or ActiveConfig.epochs, seed=args.seed,
            threads=args.threads or ActiveConfig.threads, run_root=args.runs,
            env_kwargs=load_card(init).env_kwargs, remote=args.remote,
        )
        run_dir = train_active(config, resume=args.resume)
        print(f"{run_dir}: test error {load_checkpoint(run_dir)['metrics']['test_error']:.2%}")
        print(f"checkpoint: {run_dir / 'checkpoints' / 'last.pt'}")
        return 0
    train, test = load_dataset(data, args.task)
    config = BCConfig(
        task=args.task, net=args.net or "paper", balance_classes=args.balance_classes, epochs=args.epochs or BCConfig.epochs, batch_size=args.batch_size, lr=args.lr,
        seed=args.seed, threads=args.threads or 2, run_root=args.runs, env_kwargs=train.manifest.get("env_kwargs", {}),
        action_names=tuple(train.manifest["action_names"]),
    )
    run_dir = train_bc(config, Split.from_arrays(train.frames, train.actions), Split.from_arrays(test.frames, test.actions),
                       resume=args.resume)
    metrics = load_checkpoint(run_dir)["metrics"]
    print(f"{run_dir}: training loss {metrics['train_loss']:.4f}, test error {metrics['test_error']:.2%}")
    print(f"checkpoint: {run_dir / 'checkpoints' / 'last.pt'}")
    return 0


def _train_rl(args: argparse.Namespace) -> int:
    """DQN and A3C runs. ``--init`` (algorithms that start from a policy) names an imitation
    checkpoint whose network the run adopts; ``--data`` (``a3c_demos``) the demonstrations of the
    loss term."""
    from navsuite.learn.runs import load_card, load_checkpoint

    chosen = algorithm(args.algo)
    if chosen.starts_from_policy and not (args.init or args.resume):
        raise UsageError(f"--algo {args.algo} needs --init CHECKPOINT (an imitation policy)")
    init = args.init
    if init is None and args.resume:  # a resumed run keeps the checkpoint it started from
        init = read_run_config(args.resume).get("init_checkpoint")
    if not chosen.starts_from_policy:
        init = None
    card = load_card(init) if init else None
    net = args.net or (card.net if card else "fast")
    common = dict(task=args.task, algo=args.algo, steps=args.steps, net=net, seed=args.seed, run_root=args.runs,
                  init_checkpoint=init, env_kwargs=card.env_kwargs if card else {})
    config_class, train = chosen.trainer()
    if chosen.family == "dqn":
        config = config_class(**common, threads=args.threads or 1)
    else:
        demo_dir = (args.data or f"data/{args.task}") if chosen.uses_dataset else None  # a directory with train/
        config = config_class(**common, workers=args.workers, processes=args.processes, demo_dir=demo_dir)
    run_dir = train(config, resume=args.resume)
    state = load_checkpoint(run_dir)
    print(f"{run_dir}: {state.get('env_steps', args.steps)} env steps")
    print(f"checkpoint: {run_dir / 'checkpoints' / 'last.pt'}")
    return 0


def read_run_config(run_dir: str) -> dict[str, Any]:
    from navsuite.learn.runs import read_config

    return read_config(Path(run_dir))


def cmd_eval(args: argparse.Namespace) -> int:
    from navsuite.eval.evaluate import evaluate

    env_kwargs = _env_kwargs(args)
    if args.checkpoint:
        env_kwargs = {**_checkpoint_env_kwargs(args.checkpoint, args.task), **env_kwargs}
    report = evaluate(
        args.task, args.checkpoint or args.policy, episodes=args.episodes, seed=args.seed,
        time_limit_scales=args.time_limit_scale, workers=args.workers, envs_per_worker=args.envs_per_worker,
        env_kwargs=env_kwargs, remote=args.remote,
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
    from navsuite.pipeline import PipelineConfig, run_pipeline

    config = PipelineConfig(
        task=args.task, samples=args.samples, test_samples=args.test_samples, net=args.net, epochs=args.epochs,
        episodes=args.episodes, seed=args.seed, data_root=args.data_root, run_root=args.runs,
        active_budget=args.active_budget, active_epochs=args.active_epochs, frame_stack=args.frame_stack,
        active_query=args.active_query, active_rounds=args.active_rounds, remote=args.remote,
    )
    run_pipeline(config)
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="navsuite", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    on_task = argparse.ArgumentParser(add_help=False)
    on_task.add_argument("--task", type=_task, required=True)
    on_task.add_argument("--teacher", choices=("avoid", "mash"), help="reach_correct_object's teacher")
    on_task.add_argument("--remote", type=_address, help="run the envs on `navsuite serve` at HOST:PORT")

    teacher = commands.add_parser("teacher", parents=[on_task], help="evaluate a task's privileged teacher")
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

    demos = commands.add_parser("demos", parents=[on_task], help="collect teacher demonstrations (train and held-out test sets)")
    demos.add_argument("--samples", type=_positive_int, default=20000)
    demos.add_argument("--test-samples", type=_positive_int, default=20000)
    demos.add_argument("--seed", type=_seed, default=TRAIN_SEED_BASE, help="first training episode seed")
    demos.add_argument("--test-seed", type=_seed, default=TEST_SEED_BASE, help="first test episode seed")
    demos.add_argument("--workers", type=_positive_int, default=2)
    demos.add_argument("--out", help="dataset directory (default data/TASK)")
    demos.add_argument("--frame-stack", type=_positive_int, default=1,
                       help="observations of the last K frames (docs/imitation.md); training and evaluation follow the dataset")
    demos.set_defaults(func=cmd_demos)

    train = commands.add_parser("train", help="train a policy")
    train.add_argument("--task", type=_task, required=True)
    train.add_argument("--remote", type=_address, help="active: roll out on `navsuite serve` at HOST:PORT")
    train.add_argument("--algo", choices=tuple(ALGORITHMS), default="bc",
                       help="; ".join(f"{slug}: {entry.summary}" for slug, entry in ALGORITHMS.items()))
    train.add_argument("--data", help="dataset directory with train/ and test/ (default data/TASK)")
    train.add_argument("--net", choices=NETS,
                       help="default: paper (bc), fast (dqn, a3c), the --init checkpoint's (*_init)")
    train.add_argument("--epochs", type=_positive_int, help=f"default: {BCConfig.epochs} (bc), 3 (active fine-tuning)")
    train.add_argument("--batch-size", type=_positive_int, default=BCConfig.batch_size)
    train.add_argument("--balance-classes", action="store_true",
                       help="bc: weight the loss by inverse action frequency (follow_line is 90 %% GO_FORWARD)")
    train.add_argument("--lr", type=_positive_float, default=BCConfig.lr)
    train.add_argument("--seed", type=_seed, default=0)
    train.add_argument("--threads", type=_positive_int,
                       help="torch threads (default 2 for bc and active fine-tuning, 1 for dqn)")
    train.add_argument("--runs", default="runs", help="root of run directories")
    train.add_argument("--resume", help="continue this run directory")
    train.add_argument("--init", help="active: the direct-imitation checkpoint to refine")
    train.add_argument("--budget", type=_positive_float, default=0.10, help="active samples per round / training set")
    train.add_argument("--rounds", type=_positive_int, default=1)
    train.add_argument("--query", choices=("entropy", "random", "dagger"), default="entropy")
    train.add_argument("--beta", type=_finite_float, help="entropy threshold in bits (default: from held-out demos)")
    train.add_argument("--steps", type=_positive_int, default=100_000, help="dqn/a3c: env steps of interaction")
    train.add_argument("--workers", type=_positive_int, default=8, help="a3c: actor-learners, one env each (the paper's 8)")
    train.add_argument("--processes", type=_positive_int,
                       help="a3c: processes the workers are spread over (default: one per worker on the grid, one per core on MuJoCo)")
    train.set_defaults(func=cmd_train)

    evaluation = commands.add_parser("eval", parents=[on_task], help="evaluate a policy in the simulator")
    evaluation.add_argument("--checkpoint", help="a trained policy (.pt or run directory)")
    evaluation.add_argument("--policy", choices=("teacher", "random"), default="teacher",
                            help="reference policy when no --checkpoint is given")
    evaluation.add_argument("--episodes", type=_positive_int, default=1000)
    evaluation.add_argument("--seed", type=_seed, default=EVAL_SEED_BASE)
    evaluation.add_argument("--time-limit-scale", type=_scales, default=[1.0], help="e.g. 0.5,1,1.5,2")
    evaluation.add_argument("--workers", type=_positive_int, default=2)
    evaluation.add_argument("--envs-per-worker", type=_positive_int, default=4)
    evaluation.add_argument("--json", help="write the report (summaries and per-episode traces) here")
    evaluation.set_defaults(func=cmd_eval)

    pipeline = commands.add_parser("pipeline", help="the main job: demos -> imitation -> evaluation -> video")
    pipeline.add_argument("--task", type=_task, required=True)
    pipeline.add_argument("--remote", type=_address, help="run the envs on `navsuite serve` at HOST:PORT")
    pipeline.add_argument("--samples", type=_positive_int, default=PipelineConfig.samples)
    pipeline.add_argument("--test-samples", type=_positive_int, default=PipelineConfig.test_samples)
    pipeline.add_argument("--net", choices=NETS, default=PipelineConfig.net)
    pipeline.add_argument("--epochs", type=_positive_int, default=PipelineConfig.epochs)
    pipeline.add_argument("--episodes", type=_positive_int, default=PipelineConfig.episodes)
    pipeline.add_argument("--active-budget", type=_fraction, default=PipelineConfig.active_budget,
                          help="active samples / training set; 0 skips active learning")
    pipeline.add_argument("--active-query", choices=("entropy", "random", "dagger"), default=PipelineConfig.active_query)
    pipeline.add_argument("--active-rounds", type=_positive_int, default=PipelineConfig.active_rounds)
    pipeline.add_argument("--active-epochs", type=_positive_int, default=PipelineConfig.active_epochs)
    pipeline.add_argument("--seed", type=_seed, default=0)
    pipeline.add_argument("--frame-stack", type=_positive_int, default=PipelineConfig.frame_stack,
                          help="observations of the last K frames (data in DATA_ROOT/TASK-stackK)")
    pipeline.add_argument("--data-root", default="data")
    pipeline.add_argument("--runs", default="runs")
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


EXIT_USAGE = 2
"""What every expected failure exits with, as argparse does for a bad flag."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command. Expected failures — a missing file, a dataset or checkpoint that is broken
    or does not fit, a bad value, an unreachable server — print one ``error:`` line and return 2;
    ``NAVSUITE_DEBUG=1`` shows their traceback instead. Anything else is a bug and keeps its
    traceback."""
    from navsuite.remote.client import RemoteError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, OSError, ValueError, RemoteError) as error:
        if os.environ.get("NAVSUITE_DEBUG"):
            raise
        message = str(error) or type(error).__name__
        if isinstance(error, OSError) and error.filename and str(error.filename) not in message:
            message = f"{error.filename}: {message}"
        print(f"navsuite {args.command}: error: {' '.join(message.splitlines())}", file=sys.stderr)
        return EXIT_USAGE
