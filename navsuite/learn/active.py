"""Active learning (the paper's §4.1, Algorithm 1), with random querying and DAgger as baselines
at the same label budget.

The current policy drives the env. At every step the entropy (bits) of its action distribution is
computed; when it is **above** the threshold β the teacher is queried for the current state, its
action is performed and (frame, teacher action) is recorded; otherwise the policy's most probable
action is performed (with ``ActiveConfig.sample``, an action drawn from its distribution). (The paper's Algorithm 1 prints ``H(X) < β``; low confidence is *high*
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
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from navsuite.data import SplitWriter, load_dataset, load_splits
from navsuite.envs.registration import task_spec
from navsuite.learn.configs import ActiveConfig, BCConfig
from navsuite.learn.imitation import Split, classification_error, train_bc
from navsuite.learn.nets import entropy_bits
from navsuite.learn.policy import NetPolicy, drawn_actions
from navsuite.learn.runs import (MetricsLog, PolicyCard, PolicyMismatch, load_checkpoint, new_run_dir,
                                 policy_from_checkpoint, read_config, write_config)
from navsuite.rollout import EnvFactory, Episode, SeededPolicy, episode_stream
from navsuite.seeds import TRAIN_SEED_BASE

log = logging.getLogger(__name__)

ACTIVE_SEED_BASE = TRAIN_SEED_BASE + 500_000
"""Active rollouts use training-range seeds past any demonstration set; round k starts at
``ACTIVE_SEED_BASE + 10_000 * k``. Evaluation seeds stay untouched."""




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


# -- collection: the current policy drives, the rule decides when to ask -------------------------
class ActivePolicy(SeededPolicy):
    """The current network driving under a :class:`Rule`. It reads the teacher's action (performed
    when the rule says so, recorded when it queries), so its envs are privileged. Each episode
    draws the rule's coin flips (and, with ``sample``, the student's actions) from its own
    generator, seeded by (``rng_seed``, episode seed) (:class:`~navsuite.rollout.SeededPolicy`),
    so a round's samples do not depend on the number of workers; ``end_episode`` reports which
    steps were labelled and the entropy at every step."""

    privileged = True

    def __init__(self, checkpoint: str, rule: Rule, rng_seed: int, sample: bool = False) -> None:
        super().__init__(rng_seed)
        self.policy = NetPolicy.from_checkpoint(checkpoint)
        self.sample = sample
        self.rule = rule
        self._episodes: dict[int, dict[str, list]] = {}

    def begin_episode(self, slot: int, seed: int) -> None:
        super().begin_episode(slot, seed)
        self._episodes[slot] = {"labelled": [], "entropies": []}

    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray:
        probabilities = self.policy.probabilities(observations)
        entropies = self.policy.entropy(probabilities)
        actions = probabilities.argmax(axis=1)
        for row, slot in enumerate(slots):
            episode, rng = self._episodes[slot], self._rngs[slot]
            label, teacher_acts = self.rule.decide(probabilities[row], rng)
            if self.sample:  # drawn every step, after the rule's coin: the episode's stream is fixed
                actions[row] = drawn_actions(probabilities[row:row + 1], np.array([rng.random()]))[0]
            episode["labelled"].append(label)
            episode["entropies"].append(float(entropies[row]))
            if teacher_acts:
                actions[row] = int(infos[row]["teacher_action"])
        return actions

    def end_episode(self, slot: int) -> dict[str, Any]:
        episode = self._episodes.pop(slot)
        return {"labelled": np.asarray(episode["labelled"], bool), "entropies": np.asarray(episode["entropies"])}


def active_samples(episode: Episode) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The frames an active episode labelled, their teacher actions, and their auxiliary targets
    (None on a task without any)."""
    assert episode.observations is not None and episode.teacher_actions is not None, "record a privileged episode"
    labelled = episode.extras["labelled"]
    auxiliary = episode.auxiliary_targets[:-1][labelled] if episode.auxiliary_targets is not None else None
    return episode.observations[:-1][labelled], episode.teacher_actions[:-1][labelled], auxiliary


def collect_round(config: ActiveConfig, directory: Path, checkpoint: str, rule: Rule, target: int, first_seed: int,
                  card: PolicyCard) -> dict[str, float]:
    """Fill ``directory`` with ``target`` labelled samples (resumes a partial round)."""
    writer = SplitWriter(directory, task=config.task, split="active", seed_base=first_seed, target_samples=target,
                         env_kwargs=config.env_kwargs, image_shape=card.obs_shape, action_names=card.action_names,
                         auxiliary_classes=task_spec(config.task).auxiliary_classes)
    writer.update_extra(query=rule.query, beta=rule.beta, rate=rule.rate, teacher_control=rule.teacher_control)
    extra = writer.manifest.get("extra", {})
    stats = extra.get("stats", {"steps": 0, "queries": 0, "entropy_sum": 0.0, "episodes": 0})
    if writer.complete:
        return stats
    policy = partial(ActivePolicy, checkpoint, rule, config.seed, config.sample)
    episodes = episode_stream(EnvFactory(config.task, config.env_kwargs, remote=config.remote), policy,
                              itertools.count(extra.get("next_seed", first_seed)), workers=config.workers, record=True)
    from tqdm import tqdm

    bar = tqdm(total=target, initial=writer.samples, desc=f"active {config.query} {config.task}", unit="sample")
    try:
        for episode in episodes:
            frames, actions, auxiliary = active_samples(episode)
            stats = {**stats, "steps": stats["steps"] + episode.steps, "queries": stats["queries"] + len(actions),
                     "entropy_sum": stats["entropy_sum"] + float(episode.extras["entropies"].sum()),
                     "episodes": stats["episodes"] + 1}
            seed = episode.seed
            keep = min(len(actions), target - writer.samples)
            if keep:
                writer.add_episode(seed, frames[:keep], actions[:keep], partial=keep < len(actions),
                                   auxiliary=None if auxiliary is None else auxiliary[:keep])
                bar.update(keep)
            writer.update_extra(stats=stats, next_seed=seed + 1)
            if writer.samples >= target:
                break
    finally:
        episodes.close()
        bar.close()
    writer.finish()
    return stats


INHERITED_LOSS = ("balance_classes", "mirror", "auxiliary_weight", "auxiliary_targets", "balance_target")
"""The :class:`BCConfig` fields of the initial policy's training that each round's fine-tuning
keeps: it goes on minimising the loss the policy was trained with (the auxiliary head and its
targets included; the rounds record the queried frames' targets), not a plainer one."""


def inherited_loss(trained: dict[str, Any]) -> dict[str, Any]:
    """The :data:`INHERITED_LOSS` fields of a checkpoint's stored training config (defaults for
    those it lacks, as checkpoints of other learners do)."""
    defaults = {item.name: item.default for item in fields(BCConfig) if item.name in INHERITED_LOSS}
    return {name: trained.get(name, defaults[name]) for name in INHERITED_LOSS}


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
    state = load_checkpoint(config.init_checkpoint)
    card = PolicyCard.from_state(state, config.init_checkpoint)
    if card.task != config.task:
        raise PolicyMismatch(f"{config.init_checkpoint} was trained on {card.task}, not {config.task}")
    demos, test = load_dataset(data, config.task, config.env_kwargs)
    if not card.action_names:
        card = replace(card, action_names=tuple(demos.manifest["action_names"]))
    loss = inherited_loss(state.get("config", {}))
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
    with_targets = loss.get("auxiliary_weight", 0.0) > 0 or loss.get("balance_target") is not None
    test_split = Split.from_demos(test) if with_targets else Split.from_arrays(test.frames, test.actions)
    for round_index in range(1, config.rounds + 1):
        rule = Rule(config.query, beta=beta, rate=rate, teacher_control=0.5**round_index)
        round_dir = run_dir / f"round_{round_index}"
        stats = collect_round(config, round_dir / "samples", checkpoint, rule, target,
                              ACTIVE_SEED_BASE + 10_000 * round_index, card)
        union = load_splits([data / "train", *(run_dir / f"round_{k}" / "samples" for k in range(1, round_index + 1))])
        bc = BCConfig(task=config.task, net=card.net, epochs=config.epochs, lr=config.lr, seed=config.seed,
                      algo="active", init_checkpoint=checkpoint, env_kwargs=config.env_kwargs, threads=config.threads,
                      action_names=card.action_names, **loss)
        train_split = Split.from_demos(union) if with_targets else Split.from_arrays(union.frames, union.actions)
        train_dir = train_bc(bc, train_split, test_split,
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
