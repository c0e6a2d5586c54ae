"""Supervised imitation (behavioural cloning): the paper's §4.1 — fit the network to the teacher's
(frame, action) pairs with softmax cross-entropy, report the classification error on a held-out
test set.

Read top to bottom: config, data to tensors, one epoch, the run loop with checkpoints and resume.
The whole dataset stays in memory as uint8 (20 000 frames of 120x90 are 216 MB); batches are
gathered by index, so there is no data-loader process competing for the two cores.
"""
from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from navsuite.data import Demos, dataset_digest, dataset_manifests, load_split
from navsuite.envs.registration import task_spec
from navsuite.learn.configs import BCConfig
from navsuite.learn.nets import AuxiliaryHead, PolicyNet
from navsuite.learn.runs import (MetricsLog, PolicyCard, checkpoint_to_resume, earlier_run, load_checkpoint, new_run_dir,
                                 policy_from_checkpoint, read_config, save_checkpoint, write_config)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Split:
    """Frames (N, H, W, C) uint8 and teacher actions (N,) as torch tensors, and the task's
    auxiliary targets (N, K) with each target's class count when the demonstrations hold them."""

    frames: torch.Tensor
    actions: torch.Tensor
    auxiliary: torch.Tensor | None = None
    auxiliary_classes: tuple[int, ...] = ()

    @classmethod
    def from_arrays(cls, frames: np.ndarray, actions: np.ndarray, auxiliary: np.ndarray | None = None,
                    auxiliary_classes: tuple[int, ...] = ()) -> "Split":
        if len(frames) != len(actions) or len(frames) == 0:
            raise ValueError(f"need as many frames as actions (and at least one): {len(frames)} vs {len(actions)}")
        if auxiliary is not None and (auxiliary.shape != (len(frames), len(auxiliary_classes)) or not auxiliary_classes):
            raise ValueError(f"auxiliary targets of shape {auxiliary.shape} for {len(frames)} frames and classes "
                             f"{auxiliary_classes}")
        return cls(torch.from_numpy(np.ascontiguousarray(frames)), torch.from_numpy(np.asarray(actions, np.int64)),
                   None if auxiliary is None else torch.from_numpy(np.asarray(auxiliary, np.int64)),
                   tuple(auxiliary_classes) if auxiliary is not None else ())

    @classmethod
    def from_demos(cls, demos: Demos) -> "Split":
        """A :class:`navsuite.data.Demos`' frames, actions and auxiliary targets."""
        return cls.from_arrays(demos.frames, demos.actions, demos.auxiliary, demos.auxiliary_classes)

    def __len__(self) -> int:
        return len(self.actions)


@torch.no_grad()
def classification_error(net: PolicyNet, split: Split, batch_size: int = 512) -> float:
    """Fraction of frames whose most probable action is not the teacher's."""
    net.eval()
    wrong = 0
    for start in range(0, len(split), batch_size):
        logits = net(split.frames[start : start + batch_size])
        wrong += int((logits.argmax(dim=1) != split.actions[start : start + batch_size]).sum())
    return wrong / len(split)


def class_weights(actions: torch.Tensor, n_actions: int) -> torch.Tensor:
    """N / (K · count_k) per action k (1 for an action with no sample): a balanced loss."""
    counts = torch.bincount(actions, minlength=n_actions).float()
    return torch.where(counts > 0, len(actions) / (n_actions * counts.clamp_min(1)), torch.ones_like(counts))


def frame_weights(config: BCConfig, split: Split) -> torch.Tensor | None:
    """(N,) weights of each frame's action loss, N / (K · count_c) for a frame of class c of the
    auxiliary target ``config.balance_target`` (K classes), or None when it names none."""
    if config.balance_target is None:
        return None
    if split.auxiliary is None:
        raise ValueError(f"balance_target={config.balance_target} needs auxiliary targets, and the demonstrations "
                         f"of {config.task} hold none")
    if config.balance_target >= len(split.auxiliary_classes):
        raise ValueError(f"balance_target {config.balance_target} out of range: {config.task}'s data holds "
                         f"{len(split.auxiliary_classes)} targets")
    classes = split.auxiliary[:, config.balance_target]
    return class_weights(classes, split.auxiliary_classes[config.balance_target])[classes]


@torch.no_grad()
def predict_auxiliary(net: PolicyNet, head: AuxiliaryHead, frames: torch.Tensor, batch_size: int = 512) -> torch.Tensor:
    """(N, K) the head's most probable class of each auxiliary target for each frame."""
    net.eval()
    return torch.cat([torch.stack([logits.argmax(dim=1) for logits in head(net.hidden(frames[start : start + batch_size]))],
                                  dim=1) for start in range(0, len(frames), batch_size)])


def auxiliary_error(net: PolicyNet, head: AuxiliaryHead, split: Split) -> float:
    """Fraction of auxiliary targets (all of them, over all frames) the head gets wrong."""
    assert split.auxiliary is not None
    return float((predict_auxiliary(net, head, split.frames) != split.auxiliary).float().mean())


def auxiliary_head_from_checkpoint(checkpoint: str | Path) -> tuple[PolicyNet, AuxiliaryHead]:
    """The network and the auxiliary head of a checkpoint trained with ``auxiliary_weight > 0``."""
    state = load_checkpoint(checkpoint)
    if "auxiliary_head" not in state:
        raise ValueError(f"{checkpoint} was trained without auxiliary targets")
    net, _ = policy_from_checkpoint(checkpoint)
    head = AuxiliaryHead(net.hidden_size, tuple(state["auxiliary_classes"]))
    head.load_state_dict(state["auxiliary_head"])
    return net, head


def _auxiliary_loss(head: AuxiliaryHead, hidden: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Sum over the targets of each one's cross-entropy."""
    return sum((F.cross_entropy(logits, targets[:, i]) for i, logits in enumerate(head(hidden))),
               start=torch.zeros(()))


def mirrored_actions(action_names: tuple[str, ...]) -> torch.Tensor:
    """For each action index, the index of its left-right mirror: TURN_LEFT and TURN_RIGHT swap,
    the others stay. ``ValueError`` for actions without both turns (the grid's)."""
    names = list(action_names)
    if "TURN_LEFT" not in names or "TURN_RIGHT" not in names:
        raise ValueError(f"mirror=True needs actions named TURN_LEFT and TURN_RIGHT, got {names or 'no names'}")
    swap = {"TURN_LEFT": "TURN_RIGHT", "TURN_RIGHT": "TURN_LEFT"}
    return torch.tensor([names.index(swap.get(name, name)) for name in names])


@dataclass(frozen=True)
class Mirror:
    """What a demonstration's labels become in its left-right mirror image (``BCConfig.mirror``):
    each action's index, and each auxiliary target's class."""

    actions: torch.Tensor
    auxiliary: tuple[torch.Tensor, ...] = ()

    @classmethod
    def of(cls, config: BCConfig) -> "Mirror":
        """From the config's action names and its task's auxiliary targets (those it learns)."""
        spec = task_spec(config.task)
        mirrors = spec.auxiliary_mirrors if config.auxiliary_weight > 0 else ()
        if config.auxiliary_weight > 0 and len(mirrors) != len(spec.auxiliary_classes):
            raise ValueError(f"mirror=True with auxiliary targets: {config.task} does not say what its targets "
                             "become in a mirror image (Task.auxiliary_mirrors)")
        chosen = config.auxiliary_targets or range(len(mirrors))
        return cls(mirrored_actions(config.action_names), tuple(torch.tensor(mirrors[i]) for i in chosen))

    def half(self, frames: torch.Tensor, actions: torch.Tensor, auxiliary: torch.Tensor | None,
             generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """A batch (N, H, W, C) with a random half of its frames flipped left to right, and their
        actions and auxiliary targets (N, K) mirrored with them."""
        flip = torch.rand(len(actions), generator=generator) < 0.5
        frames = torch.where(flip[:, None, None, None], frames.flip(2), frames)
        if auxiliary is not None:
            mirrored = torch.stack([table[auxiliary[:, i]] for i, table in enumerate(self.auxiliary)], dim=1)
            auxiliary = torch.where(flip[:, None], mirrored, auxiliary)
        return frames, torch.where(flip, self.actions[actions], actions), auxiliary


def train_epoch(
    net: PolicyNet, optimizer: torch.optim.Optimizer, split: Split, batch_size: int, generator: torch.Generator,
    weights: torch.Tensor | None = None, auxiliary: AuxiliaryHead | None = None, auxiliary_weight: float = 0.0,
    mirror: Mirror | None = None, frame_weights: torch.Tensor | None = None,
) -> tuple[float, float, float]:
    """One pass in a random order; returns (mean loss, training error, samples/s). With an
    ``auxiliary`` head, the loss adds ``auxiliary_weight`` times its targets' cross-entropy; with
    a ``mirror``, a random half of each batch is mirrored; ``frame_weights`` (N,) weigh each
    frame's action cross-entropy (a weighted mean over the batch, as ``weights`` per action)."""
    net.train()
    order = torch.randperm(len(split), generator=generator)
    total_loss, wrong, start_time = 0.0, 0, time.perf_counter()
    for start in range(0, len(split), batch_size):
        index = order[start : start + batch_size]
        frames, targets = split.frames[index], split.actions[index]
        facts = split.auxiliary[index] if auxiliary is not None and split.auxiliary is not None else None
        if mirror is not None:
            frames, targets, facts = mirror.half(frames, targets, facts, generator)
        hidden = net.hidden(frames)
        logits = net.outputs(hidden)
        if frame_weights is None:
            loss = F.cross_entropy(logits, targets, weight=weights)
        else:
            weight = frame_weights[index] * (weights[targets] if weights is not None else 1.0)
            loss = (F.cross_entropy(logits, targets, reduction="none") * weight).sum() / weight.sum()
        if auxiliary is not None:
            assert facts is not None
            loss = loss + auxiliary_weight * _auxiliary_loss(auxiliary, hidden, facts)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        total_loss += loss.item() * len(index)
        wrong += int((logits.argmax(dim=1) != targets).sum())
    return total_loss / len(split), wrong / len(split), len(split) / (time.perf_counter() - start_time)


def _checkpoint_state(config: BCConfig, net: PolicyNet, optimizer, epoch: int, metrics: dict,
                      auxiliary: AuxiliaryHead | None) -> dict[str, Any]:
    card = PolicyCard(task=config.task, algo=config.algo, net=net.name, obs_shape=net.obs_shape, n_actions=net.n_actions,
                      action_names=config.action_names, env_kwargs=config.env_kwargs)
    state = {"card": card, "config": asdict(config), "epoch": epoch, "model": net.state_dict(),
             "optimizer": optimizer.state_dict(), "metrics": metrics}
    if auxiliary is not None:  # for resuming; the policy is "model" alone
        state["auxiliary_head"], state["auxiliary_classes"] = auxiliary.state_dict(), list(auxiliary.classes)
    return state


def dataset_config(config: BCConfig, data: str | Path, env_kwargs: dict[str, Any] | None = None) -> BCConfig:
    """``config`` as a run on the demonstrations in ``data`` stores it: with the dataset's env
    options and action names (so its checkpoint is evaluated in the env the data came from) and
    its digest. Reads the manifests only (checked to be of ``config.task`` and, when given,
    collected with ``env_kwargs``)."""
    train, test = dataset_manifests(data, config.task, env_kwargs)
    return replace(config, env_kwargs=train["env_kwargs"], action_names=tuple(train["action_names"]),
                   dataset=dataset_digest((train, test)))


def train_bc_on_dataset(config: BCConfig, data: str | Path, env_kwargs: dict[str, Any] | None = None, *,
                        resume: str | Path | None = None) -> Path:
    """:func:`train_bc` on the demonstrations in ``data`` (its ``train/`` and held-out ``test/``
    splits), with the configuration :func:`dataset_config` gives."""
    return _train_on(dataset_config(config, data, env_kwargs), data, resume)


def _train_on(resolved: BCConfig, data: str | Path, resume: str | Path | None) -> Path:
    """:func:`train_bc` on ``data`` with the configuration :func:`dataset_config` resolved (the
    manifests already checked by it)."""
    train, test = load_split(Path(data) / "train"), load_split(Path(data) / "test")
    return train_bc(resolved, Split.from_demos(train), Split.from_demos(test), resume=resume)


def imitation_run(config: BCConfig, data: str | Path, env_kwargs: dict[str, Any] | None = None) -> Path:
    """The run of :func:`train_bc_on_dataset`, taken up from a stored one of the same
    configuration and demonstrations when there is one (:func:`~navsuite.learn.runs.earlier_run`,
    as RL runs are): a finished run is returned as it is, without loading its data; one that was
    stopped resumes. So a driver asked for more evaluation rounds of a row evaluates the network it
    already trained, and a rerun of ``make train`` does not train again."""
    resolved = dataset_config(config, data, env_kwargs)
    earlier, finished = earlier_run(resolved)
    if earlier is not None and finished:
        log.info("reusing %s (same configuration and demonstrations)", earlier)
        return earlier
    return _train_on(resolved, data, resume=earlier)


def _auxiliary_head(config: BCConfig, net: PolicyNet, train: Split, test: Split) -> AuxiliaryHead | None:
    """The head of the auxiliary targets when ``config`` weighs them, checked to be in the data."""
    if config.auxiliary_weight == 0:
        return None
    for name, split in (("training", train), ("test", test)):
        if split.auxiliary is None:
            raise ValueError(f"auxiliary_weight={config.auxiliary_weight} needs auxiliary targets, and the {name} "
                             f"demonstrations of {config.task} hold none: the task defines none, or the data was "
                             "recorded before they were stored (record it again)")
    if train.auxiliary_classes != test.auxiliary_classes:
        raise ValueError(f"auxiliary classes differ: {train.auxiliary_classes} (training), {test.auxiliary_classes} (test)")
    unknown = [index for index in config.auxiliary_targets if not 0 <= index < len(train.auxiliary_classes)]
    if unknown:
        raise ValueError(f"auxiliary_targets {unknown} out of range: {config.task}'s data holds "
                         f"{len(train.auxiliary_classes)} targets")
    return AuxiliaryHead(net.hidden_size, _chosen(config, train).auxiliary_classes)


def _chosen(config: BCConfig, split: Split) -> Split:
    """``split`` with only the auxiliary targets ``config`` learns (all when it names none)."""
    if split.auxiliary is None or not config.auxiliary_targets:
        return split
    index = list(config.auxiliary_targets)
    return replace(split, auxiliary=split.auxiliary[:, index],
                   auxiliary_classes=tuple(split.auxiliary_classes[i] for i in index))


def train_bc(
    config: BCConfig,
    train: Split,
    test: Split,
    *,
    resume: str | Path | None = None,
    run_dir: str | Path | None = None,
    progress: bool = True,
) -> Path:
    """Train (or resume) a run; returns its directory. ``checkpoints/last.pt`` holds the newest
    weights; each epoch's test error is in ``metrics.csv`` and TensorBoard.

    ``run_dir`` places the run in a given directory instead of a new one under ``run_root`` (active
    learning nests its fine-tuning runs); if that directory already holds a run, it is resumed."""
    if run_dir is not None and (Path(run_dir) / "config.json").exists():
        resume = run_dir
    torch.set_num_threads(config.threads)
    obs_shape = tuple(train.frames.shape[1:])
    n_actions = max(len(config.action_names), int(train.actions.max()) + 1)
    weights = class_weights(train.actions, n_actions) if config.balance_classes else None
    balance = frame_weights(config, train)
    mirror = Mirror.of(config) if config.mirror else None
    torch.manual_seed(config.seed)
    net = PolicyNet(config.net, obs_shape, n_actions)
    auxiliary = _auxiliary_head(config, net, train, test)
    train, test = _chosen(config, train), _chosen(config, test)
    parameters = [*net.parameters(), *(auxiliary.parameters() if auxiliary is not None else ())]
    # fused: one kernel for all parameters instead of a Python loop over tensors (as DQN's)
    optimizer = torch.optim.Adam(parameters, lr=config.lr, weight_decay=config.weight_decay, fused=True)
    first_epoch, state = 1, None
    if resume is not None:
        run_dir = Path(resume)
        stored = read_config(run_dir)
        if stored["task"] != config.task or stored["net"] != config.net:
            raise ValueError(f"{run_dir} was a {stored['net']} run on {stored['task']}, not {config.net} on {config.task}")
        if stored.get("env_kwargs", {}) != config.env_kwargs:
            raise ValueError(f"{run_dir} was trained with env options {stored.get('env_kwargs', {})}, "
                             f"this data was recorded with {config.env_kwargs}")
        if stored.get("dataset") and config.dataset and stored["dataset"] != config.dataset:
            raise ValueError(f"{run_dir} was trained on the demonstrations of digest {stored['dataset']}, "
                             f"these are {config.dataset}: resume it on its own data")
        state = checkpoint_to_resume(run_dir)
    if state is not None:
        net.load_state_dict(state["model"])
        if auxiliary is not None:
            auxiliary.load_state_dict(state["auxiliary_head"])
        optimizer.load_state_dict(state["optimizer"])
        first_epoch = state["epoch"] + 1
        log.info("resuming %s at epoch %d", run_dir, first_epoch)
    else:  # a new run, or one stopped before its first checkpoint
        if config.init_checkpoint:
            start = load_checkpoint(config.init_checkpoint)
            net.load_state_dict(start["model"])
            if auxiliary is not None and list(auxiliary.classes) == start.get("auxiliary_classes"):
                auxiliary.load_state_dict(start["auxiliary_head"])  # fine-tuning keeps the head it trained
        if run_dir is None:
            run_dir = new_run_dir(config.run_root, config.task, config.algo, config.seed)
        else:
            run_dir = Path(run_dir)
            (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        write_config(run_dir, config)
    metrics_log = MetricsLog(
        run_dir,
        ["epoch", "step", "train_loss", "train_error", "test_error", *(["test_auxiliary_error"] if auxiliary else []),
         "samples_per_s"],
        tags={"train_loss": "losses/cross_entropy", "samples_per_s": "charts/SPS"},
        keep_through=None if resume is None else (first_epoch - 1) * len(train),
    )
    epochs = range(first_epoch, config.epochs + 1)
    bar = tqdm(epochs, desc=f"{config.algo} {config.task} ({config.net})", unit="epoch", disable=not progress)
    for epoch in bar:
        generator = torch.Generator().manual_seed(config.seed * 100_003 + epoch)
        loss, train_error, speed = train_epoch(net, optimizer, train, config.batch_size, generator, weights,
                                               auxiliary, config.auxiliary_weight, mirror, balance)
        test_error = classification_error(net, test)
        metrics = {"train_loss": loss, "train_error": train_error, "test_error": test_error, "samples_per_s": speed}
        if auxiliary is not None:
            metrics["test_auxiliary_error"] = auxiliary_error(net, auxiliary, test)
        metrics_log.log(epoch * len(train), epoch=epoch, **metrics)
        save_checkpoint(run_dir / "checkpoints" / "last.pt",
                        **_checkpoint_state(config, net, optimizer, epoch, metrics, auxiliary))
        bar.set_postfix(loss=f"{loss:.3f}", test_error=f"{test_error:.2%}", sps=f"{speed:.0f}")
    metrics_log.close()
    return run_dir
