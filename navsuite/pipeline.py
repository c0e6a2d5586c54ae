"""The main job (``make train TASK=...``): teacher demonstrations if missing -> imitation ->
evaluation in the simulator (the policy, and the teacher on the same seeds) -> a video -> a summary.

The default budget finishes within about 30 minutes on 2 cores for follow_line with the paper's
network. The paper's full budget is ``--episodes 1000`` (and more epochs); see the README.
"""
from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

from navsuite.data import collect_demos, load_split
from navsuite.eval.evaluate import evaluate
from navsuite.eval.policies import NetPolicy
from navsuite.eval.video import record_episode
from navsuite.learn.imitation import BCConfig, Split, train_bc
from navsuite.learn.runs import load_checkpoint
from navsuite.seeds import EVAL_SEED_BASE, TEST_SEED_BASE, TRAIN_SEED_BASE

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PipelineConfig:
    task: str
    samples: int = 20000
    """Training demonstrations (the paper: 20 000)."""
    test_samples: int = 20000
    """Held-out demonstrations for the classification error (the paper: 20 000)."""
    net: str = "paper"
    epochs: int = BCConfig.epochs
    episodes: int = 200
    """Evaluation rounds (the paper: 1000)."""
    seed: int = 0
    data_root: str = "data"
    run_root: str = "runs"


def run_pipeline(config: PipelineConfig) -> dict:
    data = Path(config.data_root) / config.task
    collect_demos(
        config.task, data, samples=config.samples, test_samples=config.test_samples,
        seed=TRAIN_SEED_BASE, test_seed=TEST_SEED_BASE,
    )
    train, test = load_split(data / "train"), load_split(data / "test")
    bc = BCConfig(
        task=config.task, net=config.net, epochs=config.epochs, seed=config.seed, run_root=config.run_root,
        env_kwargs=train.manifest.get("env_kwargs", {}), action_names=tuple(train.manifest["action_names"]),
    )
    run_dir = train_bc(bc, Split.from_arrays(train.frames, train.actions), Split.from_arrays(test.frames, test.actions))
    checkpoint = run_dir / "checkpoints" / "last.pt"
    policy_report = evaluate(config.task, str(checkpoint), episodes=config.episodes, seed=EVAL_SEED_BASE)
    teacher_report = evaluate(config.task, "teacher", episodes=config.episodes, seed=EVAL_SEED_BASE)
    (run_dir / "eval.json").write_text(json.dumps({"policy": policy_report, "teacher": teacher_report}) + "\n")
    video = record_episode(config.task, NetPolicy(checkpoint), EVAL_SEED_BASE, run_dir / "video.mp4")
    summary = {
        "config": asdict(config),
        "run_dir": str(run_dir),
        "test_error": load_checkpoint(checkpoint)["metrics"]["test_error"],
        "policy": policy_report["results"]["1.0"],
        "teacher": teacher_report["results"]["1.0"],
        "video": str(run_dir / "video.mp4"),
        "video_episode_success": video.success,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(format_summary(summary))
    return summary


def format_summary(summary: dict) -> str:
    config, policy, teacher = summary["config"], summary["policy"], summary["teacher"]
    rows = [("policy", policy), ("teacher", teacher)]
    disks = "disks_eaten_total" in policy
    lines = [
        f"\n{config['task']}: {config['samples']} demonstrations, {config['net']} network, {config['epochs']} epochs",
        f"test error on {config['test_samples']} held-out samples: {summary['test_error']:.2%}",
        "",
        "| agent | success (95% CI) | mean score | mean steps |" + (" disks |" if disks else ""),
        "|---|---|---|---|" + ("---|" if disks else ""),
    ]
    for name, row in rows:
        low, high = row["success_rate_ci95"]
        line = f"| {name} | {row['success_rate']:.1%} ({low:.1%}-{high:.1%}) | {row['mean_score']:.2f} | {row['mean_steps']:.1f} |"
        if disks:
            line += f" {row['disks_eaten_total']} |"
        lines.append(line)
    lines += ["", f"over {policy['episodes']} evaluation episodes; run: {summary['run_dir']}; video: {summary['video']}"]
    return "\n".join(lines)
