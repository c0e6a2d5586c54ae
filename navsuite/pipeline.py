"""The main job (``make train TASK=...``): teacher demonstrations if missing -> imitation -> active
learning -> evaluation in the simulator (both policies, and the teacher on the same seeds) -> a
video of the final policy -> a summary table.

The default budget (the fast network, 200 evaluation rounds) is sized for 2 cores; the paper's
budget is ``--net paper --episodes 1000``. Measured times are in the README.
"""
from __future__ import annotations

import json
import logging
from dataclasses import asdict

from navsuite.data import collect_demos, dataset_dir
from navsuite.envs.wrappers import frame_stack_kwargs
from navsuite.eval.evaluate import evaluate
from navsuite.eval.video import record_video
from navsuite.learn.active import train_active
from navsuite.learn.configs import ActiveConfig, BCConfig, PipelineConfig
from navsuite.learn.imitation import imitation_run
from navsuite.learn.policy import NetPolicy
from navsuite.learn.runs import load_checkpoint
from navsuite.rollout import EnvFactory
from navsuite.seeds import EVAL_SEED_BASE, TEST_SEED_BASE, TRAIN_SEED_BASE

log = logging.getLogger(__name__)




def run_pipeline(config: PipelineConfig) -> dict:
    data = dataset_dir(config.data_root, config.task, config.frame_stack)
    collect_demos(
        config.task, data, samples=config.samples, test_samples=config.test_samples,
        seed=TRAIN_SEED_BASE, test_seed=TEST_SEED_BASE, env_kwargs=frame_stack_kwargs(config.frame_stack),
        workers=config.workers, remote=config.remote,
    )
    bc = BCConfig(task=config.task, net=config.net, epochs=config.epochs, seed=config.seed, run_root=config.run_root)
    run_dir = imitation_run(bc, data, frame_stack_kwargs(config.frame_stack))
    agents = {"imitation": run_dir / "checkpoints" / "last.pt"}
    if config.active_budget > 0:
        active_dir = train_active(ActiveConfig(
            task=config.task, init_checkpoint=str(agents["imitation"]), data_dir=str(data), budget=config.active_budget,
            query=config.active_query, rounds=config.active_rounds, epochs=config.active_epochs, seed=config.seed, workers=config.workers, run_root=config.run_root, env_kwargs=frame_stack_kwargs(config.frame_stack), remote=config.remote,
        ))
        rounds = f" x{config.active_rounds}" if config.active_rounds > 1 else ""
        agents[f"{config.active_query} {config.active_budget:.0%}{rounds}"] = active_dir / "checkpoints" / "last.pt"
    reports = {name: evaluate(config.task, str(path), episodes=config.episodes, seed=EVAL_SEED_BASE,
                              workers=config.workers, remote=config.remote)
               for name, path in agents.items()}
    reports["teacher"] = evaluate(config.task, "teacher", episodes=config.episodes, seed=EVAL_SEED_BASE,
                                  workers=config.workers, remote=config.remote)
    final = list(agents.values())[-1]
    (final.parent.parent / "eval.json").write_text(json.dumps(reports) + "\n")
    video_path = final.parent.parent / "video.mp4"
    video = record_video(EnvFactory(config.task, frame_stack_kwargs(config.frame_stack), remote=config.remote), NetPolicy.from_checkpoint(final),
                         EVAL_SEED_BASE, video_path)
    summary = {
        "config": asdict(config),
        "runs": {name: str(path.parent.parent) for name, path in agents.items()},
        "test_error": {name: load_checkpoint(path)["metrics"]["test_error"] for name, path in agents.items()},
        "results": {name: report["results"]["1.0"] for name, report in reports.items()},
        "video": str(video_path),
        "video_episode_success": video.success,
    }
    (final.parent.parent / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(format_summary(summary))
    return summary


def format_summary(summary: dict) -> str:
    config, results = summary["config"], summary["results"]
    disks = "disks_eaten_total" in results["teacher"]
    lines = [
        f"\n{config['task']}: {config['samples']} demonstrations, {config['net']} network, {config['epochs']} epochs",
        "",
        "| agent | test error | success (95% CI) | mean score | mean steps |" + (" disks |" if disks else ""),
        "|---|---|---|---|---|" + ("---|" if disks else ""),
    ]
    for name, row in results.items():
        low, high = row["success_rate_ci95"]
        error = summary["test_error"].get(name)
        line = (f"| {name} | {'—' if error is None else f'{error:.2%}'} | {row['success_rate']:.1%} ({low:.1%}-{high:.1%}) "
                f"| {row['mean_score']:.2f} | {row['mean_steps']:.1f} |")
        if disks:
            line += f" {row['disks_eaten_total']} |"
        lines.append(line)
    lines += ["", f"over {results['teacher']['episodes']} evaluation episodes (seeds from {EVAL_SEED_BASE}); "
              f"runs: {', '.join(summary['runs'].values())}; video: {summary['video']}"]
    return "\n".join(lines)
