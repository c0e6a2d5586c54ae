"""Active learning (the paper's §4.1, Algorithm 1), with random querying and DAgger as baselines
at the same label budget.

The current policy drives the env. At every step the entropy (bits) of its action distribution is
computed; when it is **above** the threshold β the teacher is queried for the current state, its
action is performed and (frame, teacher action) is recorded; otherwise the policy's most probable
action is performed. (The paper's Algorithm 1 prints ``H(X) < β``; low confidence is *high*
entropy, which is what its text describes and what is implemented here.) Once the budget is
collected the network is fine-tuned from its current weights on the union of the demonstrations
and every active sample so far — fine-tuning on the active samples alone forgets the
demonstrations.

Baselines, with the same number of labels:

- ``random``: query at random steps, with the probability that the entropy rule queries
  held-out demonstration frames, performing the teacher's action when querying;
- ``dagger`` (Ross et al. 2011): label every visited state; the teacher controls each step with
  probability ``0.5 ** round`` (β_i decays over rounds), the policy otherwise.

A run is ``runs/{task}/active/{seed}-{time}/`` with ``config.json``, ``metrics.csv``, per round
``round_{k}/samples`` (the dataset format of ``docs/data.md``) and ``round_{k}/train`` (a
fine-tuning run), and ``checkpoints/last.pt`` (the newest policy). Every stage is skipped when its
output is complete, so ``--resume`` continues an interrupted run.
"""
from __future__ import annotations

import csv
import itertools
import logging
import multiprocessing as mp
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from navsuite.data import SplitWriter, load_split, load_splits
from navsuite.envs.registration import make_env
from navsuite.learn.imitation import BCConfig, Split, classification_error, train_bc
from navsuite.learn.nets import entropy_bits
from navsuite.learn.runs import MetricsLog, load_checkpoint, new_run_dir, policy_from_checkpoint, read_config, write_config
from navsuite.seeds import TRAIN_SEED_BASE

log = logging.getLogger(__name__)

QUERIES = ("entropy", "random", "dagger")
ACTIVE_SEED_BASE = TRAIN_SEED_BASE + 500_000
"""Active rollouts use training-range seeds past any demonstration set; round k starts at
``ACTIVE_SEED_BASE + 10_000 * k``. Evaluation seeds stay untouched."""


@dataclass(frozen=True)
class ActiveConfig:
    task: str
    init_checkpoint: str
    """The direct-imitation policy to refine."""
    data_dir: str
    """Demonstrations: ``train/`` (kept in every fine-tuning set) and ``test/`` (test error, β)."""
    budget: float = 0.10
    """Active samples per round, as a fraction of the training-set size (the paper: 5 % and 10 %)."""
    rounds: int = 1
    query: str = "entropy"
    beta: float | None = None
    """Entropy threshold in bits; default: the ``beta_percentile`` of the initial policy's entropies
    on the held-out demonstrations."""
    beta_percentile: float = 90.0
    epochs: int = 3
    """Fine-tuning epochs per round over demonstrations + active samples."""
    lr: float = 2.5e-4
    seed: int = 0
    workers: int = 2
    threads: int = 2
    """torch threads of the fine-tuning; use 1 when another process is busy on the other core."""
    run_root: str = "runs"
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.query not in QUERIES:
            raise ValueError(f"query must be one of {QUERIES}, got {self.query!r}")
        if not 0 < self.budget <= 1:
            raise ValueError(f"budget must be a fraction in (0, 1], got {self.budget}")
        if self.rounds < 1 or self.epochs < 1:
            raise ValueError("rounds and epochs must be >= 1")


# -- the query rule ---------------------------------------------------------------------------
def should_query(probabilities: np.ndarray, beta: float) -> bool:
    """Algorithm 1, corrected: query when the policy is unsure, i.e. its entropy exceeds β."""
    return float(entropy_bits(torch.as_tensor(probabilities))) > beta


@dataclass(frozen=True)
class Rule:
    """How one round decides, at each step, whether to label and who acts."""

    query: str
    beta: float = 0.0
    rate: float = 0.0
    """random: probability of a query at a step."""
    teacher_control: float = 0.0
    """dagger: probability that the teacher's action is performed."""

    def decide(self, probabilities: np.ndarray, rng: np.random.Generator) -> tuple[bool, bool]:
        """(record a label, perform the teacher's action)."""
        if self.query == "entropy":
            query = should_query(probabilities, self.beta)
            return query, query
        if self.query == "random":
            query = bool(rng.random() < self.rate)
            return query, query
        return True, bool(rng.random() < self.teacher_control)


# -- collection (one env and one policy copy per worker) -----------------------------------------
_worker: dict[str, Any] = {}


def _init_worker(task: str, checkpoint: str, env_kwargs: dict[str, Any], rule: Rule, seed: int) -> None:
    torch.set_num_threads(1)
    net, _ = policy_from_checkpoint(checkpoint)
    _worker.update(env=make_env(task, **env_kwargs), net=net, rule=rule, seed=seed)


@torch.no_grad()
def active_episode(env, net, rule: Rule, seed: int, rng_seed: int) -> tuple[int, np.ndarray, np.ndarray, dict]:
    """One episode driven by ``net`` under ``rule``; returns the labelled frames and statistics."""
    rng = np.random.default_rng([rng_seed, seed])
    observation, info = env.reset(seed=seed)
    frames, actions, entropies, done = [], [], [], False
    while not done:
        probabilities = torch.softmax(net(torch.from_numpy(observation[None])), dim=1)[0].numpy()
        entropies.append(float(entropy_bits(torch.from_numpy(probabilities))))
        label, teacher_acts = rule.decide(probabilities, rng)
        teacher = int(info["teacher_action"])
        if label:
            frames.append(observation.copy())
            actions.append(teacher)
        action = teacher if teacher_acts else int(probabilities.argmax())
        observation, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    stats = {"steps": len(entropies), "queries": len(actions), "entropy_sum": float(np.sum(entropies)),
             "success": bool(info["is_success"])}
    shape = env.observation_space.shape
    stacked = np.stack(frames) if frames else np.zeros((0, *shape), np.uint8)
    return seed, stacked, np.asarray(actions, np.int64), stats


def _worker_episode(seed: int):
    return active_episode(_worker["env"], _worker["net"], _worker["rule"], seed, _worker["seed"])


def active_episodes(task: str, checkpoint: str, env_kwargs: dict, rule: Rule, first_seed: int, workers: int,
                    rng_seed: int) -> Iterator:
    """Episodes with seeds ``first_seed, first_seed+1, …`` in seed order (endless)."""
    seeds = itertools.count(first_seed)
    initargs = (task, checkpoint, env_kwargs, rule, rng_seed)
    if workers == 1:
        _init_worker(*initargs)
        yield from map(_worker_episode, seeds)
        return
    with mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=initargs) as pool:
        yield from pool.imap(_worker_episode, seeds, chunksize=1)


def collect_round(config: ActiveConfig, directory: Path, checkpoint: str, rule: Rule, target: int, first_seed: int,
                  meta: dict) -> dict[str, float]:
    """Fill ``directory`` with ``target`` labelled samples (resumes a partial round)."""
    writer = SplitWriter(directory, task=config.task, split="active", seed_base=first_seed, target_samples=target,
                         env_kwargs=config.env_kwargs, image_shape=meta["obs_shape"], action_names=meta["action_names"])
    writer.update_extra(query=rule.query, beta=rule.beta, rate=rule.rate, teacher_control=rule.teacher_control)
    extra = writer.manifest.get("extra", {})
    stats = extra.get("stats", {"steps": 0, "queries": 0, "entropy_sum": 0.0, "episodes": 0})
    if writer.complete:
        return stats
    episodes = active_episodes(config.task, checkpoint, config.env_kwargs, rule, extra.get("next_seed", first_seed),
                               config.workers, config.seed)
    from tqdm import tqdm

    bar = tqdm(total=target, initial=writer.samples, desc=f"active {config.query} {config.task}", unit="sample")
    try:
        for seed, frames, actions, episode in episodes:
            stats = {**stats, **{key: stats[key] + episode[key] for key in ("steps", "queries", "entropy_sum")},
                     "episodes": stats["episodes"] + 1}
            keep = min(len(actions), target - writer.samples)
            if keep:
                writer.add_episode(seed, frames[:keep], actions[:keep], partial=keep < len(actions))
                bar.update(keep)
            writer.update_extra(stats=stats, next_seed=seed + 1)
            if writer.samples >= target:
                break
    finally:
        episodes.close()
        bar.close()
    writer.finish()
    return stats


def default_beta(checkpoint: str, test_frames: np.ndarray, percentile: float) -> tuple[float, np.ndarray]:
    """β from data: a percentile of the policy's entropies on held-out demonstration frames."""
    net, _ = policy_from_checkpoint(checkpoint)
    with torch.no_grad():
        entropies = torch.cat([
            entropy_bits(torch.softmax(net(torch.from_numpy(test_frames[i : i + 512])), dim=1))
            for i in range(0, len(test_frames), 512)
        ]).numpy()
    return float(np.percentile(entropies, percentile)), entropies


def train_active(config: ActiveConfig, *, resume: str | Path | None = None) -> Path:
    """Run (or resume) active learning; returns the run directory."""
    data = Path(config.data_dir)
    demos, test = load_split(data / "train"), load_split(data / "test")
    meta = load_checkpoint(config.init_checkpoint)
    if meta["task"] != config.task:
        raise ValueError(f"{config.init_checkpoint} was trained on {meta['task']}, not {config.task}")
    meta = {**meta, "action_names": meta.get("action_names") or demos.manifest["action_names"]}
    if resume is not None:
        run_dir = Path(resume)
        read_config(run_dir)
    else:
        run_dir = new_run_dir(config.run_root, config.task, "active", config.seed)
        write_config(run_dir, config)
    percentile_beta, entropies = default_beta(config.init_checkpoint, test.frames, config.beta_percentile)
    beta = percentile_beta if config.beta is None else config.beta
    rate = float(np.mean(entropies > beta))  # what the entropy rule queries on demonstration frames
    metrics = MetricsLog(run_dir, ["round", "step", "query", "beta", "active_samples", "query_rate", "mean_entropy",
                                   "test_error"])
    with metrics.path.open() as rows:  # rounds a resumed run has already logged
        logged = {int(row["round"]) for row in csv.DictReader(rows)}
    target = max(1, round(config.budget * len(demos)))
    checkpoint = config.init_checkpoint
    test_split = Split.from_arrays(test.frames, test.actions)
    for round_index in range(1, config.rounds + 1):
        rule = Rule(config.query, beta=beta, rate=rate, teacher_control=0.5**round_index)
        round_dir = run_dir / f"round_{round_index}"
        stats = collect_round(config, round_dir / "samples", checkpoint, rule, target,
                              ACTIVE_SEED_BASE + 10_000 * round_index, meta)
        union = load_splits([data / "train", *(run_dir / f"round_{k}" / "samples" for k in range(1, round_index + 1))])
        bc = BCConfig(task=config.task, net=meta["net"], epochs=config.epochs, lr=config.lr, seed=config.seed,
                      algo="active", init_checkpoint=checkpoint, env_kwargs=config.env_kwargs, threads=config.threads,
                      balance_classes=meta.get("config", {}).get("balance_classes", False),
                      action_names=tuple(meta["action_names"]))
        train_dir = train_bc(bc, Split.from_arrays(union.frames, union.actions), test_split,
                             run_dir=round_dir / "train", progress=True)
        checkpoint = str(train_dir / "checkpoints" / "last.pt")
        if round_index in logged:
            continue
        net, _ = policy_from_checkpoint(checkpoint)
        metrics.log(round_index, round=round_index, query=config.query, beta=beta, active_samples=target * round_index,
                    query_rate=stats["queries"] / max(1, stats["steps"]),
                    mean_entropy=stats["entropy_sum"] / max(1, stats["steps"]),
                    test_error=classification_error(net, test_split))
    metrics.close()
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    shutil.copyfile(checkpoint, run_dir / "checkpoints" / "last.pt")
    return run_dir
