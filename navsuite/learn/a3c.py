"""Asynchronous advantage actor-critic (A3C; Mnih et al. 2016), the paper's second reinforcement
learner (Hussein et al. 2017, §3.2, §5.1, §5.4), and two ways of bringing demonstrations into it
(issue #9): starting from an imitation checkpoint (``a3c_init``) and a decaying cross-entropy term
on teacher actions (``a3c_demos``).

Hogwild, as in the original: one ActorCritic lives in shared memory; ``workers`` actor-learners,
spread over ``processes`` spawned processes, each drive their own env. A process copies the shared
weights, steps its envs ``n_steps`` decisions (one batched forward pass per step for all of them,
each decision ``action_repeat`` frames rendered once), computes n-step returns and applies the
gradient over its envs' segments to the shared weights through one fused Adam whose statistics are
shared too. Processes do not wait for each other. The main process counts env steps, pauses the workers at every epoch boundary to run the
paper's greedy test episodes (§5.1: epochs of 2500 steps on the grid, then a test; Fig. 10 plots the
cumulative number of successful tests), writes metrics and checkpoints, and resumes a run.

On a Ray cluster (``NAVSUITE_RAY``) the same actor-learners run in Ray actors, each with a replica
of the weights and of Adam, and this process orders their gradients, which every replica applies
in that order (:mod:`navsuite.learn.a3c_ray`); with ``processes=1`` they run in this
process between its polls (:class:`InProcess`, the same updates without a process start);
:func:`train_a3c` drives each engine the same way.

Read top to bottom: config, network, shared optimizer, the training env, the two pure pieces (returns and
the demonstration weight), one actor-learner and the Hogwild process around it, the main process
and its engines.
"""
from __future__ import annotations

import json
import logging
import math
import os
import queue
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
import torch.multiprocessing as mp
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from navsuite import cluster
from navsuite.data import check_dataset, load_split
from navsuite.learn.compact_gradient import clip_coefficient
from navsuite.learn.configs import A3CConfig
from navsuite.learn.nets import PolicyNet
from navsuite.learn.policy import test_phase
from navsuite.learn.returns import n_step_returns
from navsuite.learn.runs import (MetricsLog, PolicyCard, PolicyMismatch, checkpoint_to_resume, load_checkpoint,
                                 new_run_dir, read_config, save_checkpoint, write_config)
from navsuite.learn.value_fit import VALUE_FIT_SHARE, fit_value_head
from navsuite.rollout import EnvFactory

log = logging.getLogger(__name__)

FIELDS = [
    "step", "epoch", "episode_return", "episode_success", "episode_length", "sps", "policy_loss", "value_loss",
    "entropy", "demo_loss", "demo_coef", "anchor_kl", "test_return", "test_success", "test_score",
]
"""metrics.csv columns, shared with DQN so experiment scripts plot both. Training rows fill the
``episode_*`` and loss columns; test rows fill ``epoch`` and ``test_*``."""
TAGS = {
    "policy_loss": "losses/policy_loss", "value_loss": "losses/value_loss", "entropy": "losses/entropy",
    "demo_loss": "losses/demo_loss", "anchor_kl": "losses/anchor_kl",
}




# -- network and optimizer ----------------------------------------------------------------------


class ActorCritic(nn.Module):
    """A :class:`PolicyNet` with a value head on its hidden layer: the activation after
    ``head[1]`` feeds both the policy logits (``head[2]``) and ``value``. Keeping the PolicyNet
    intact makes its ``state_dict`` a checkpoint the imitation evaluator loads unchanged, and lets an
    imitation checkpoint start the policy."""

    def __init__(self, policy: PolicyNet) -> None:
        super().__init__()
        self.policy = policy
        self.value = nn.Linear(policy.head[0].out_features, 1)

    def hidden(self, observations: torch.Tensor) -> torch.Tensor:
        """(N, H, W, C) uint8 -> (N, hidden) activations that both heads read."""
        x = observations.permute(0, 3, 1, 2).float().div_(255.0)  # as PolicyNet.forward
        return self.policy.head[1](self.policy.head[0](self.policy.features(x)))

    def forward(self, observations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, H, W, C) uint8 -> (N, n_actions) logits and (N,) values."""
        hidden = self.hidden(observations)
        return self.policy.head[2](hidden), self.value(hidden).squeeze(1)


class SharedAdam(torch.optim.Adam):
    """Adam whose moments and step counts live in shared memory, so every worker's update uses one
    set of statistics (Mnih et al.'s shared-statistics variant). Adam creates its state lazily on
    the first step — in whichever process steps first, privately — so it is created here, eagerly,
    and moved to shared memory. Call :meth:`share_memory` again after ``load_state_dict``, which
    replaces the state tensors. Workers call :meth:`step` one at a time (see :class:`Shared`)."""

    def __init__(self, params, lr: float) -> None:
        super().__init__(params, lr=lr, fused=True)
        for group in self.param_groups:
            for p in group["params"]:
                self.state[p] = {"step": torch.tensor(0.0), "exp_avg": torch.zeros_like(p), "exp_avg_sq": torch.zeros_like(p)}
        self.share_memory()

    def share_memory(self) -> SharedAdam:
        for state in self.state.values():
            for tensor in state.values():
                tensor.share_memory_()
        return self


# -- environment --------------------------------------------------------------------------------


def training_factory(config: A3CConfig) -> EnvFactory:
    """The env the workers learn in and the tests run in: the task with the run's action repeat
    (paper §5.4: frame skip 5 on the 3D tasks). It is part of ``env_kwargs``, so checkpoints store
    it and ``navsuite eval`` evaluates a policy with the repeat it was trained with. The time limit
    stays the task's, in frames: with repeat 5 an episode holds a fifth as many decisions."""
    return EnvFactory(config.task, {**config.env_kwargs, "action_repeat": config.action_repeat})


# -- the pure pieces ----------------------------------------------------------------------------


def demo_weight(step: int, config: A3CConfig) -> float:
    """Weight of the demonstration loss after ``step`` env steps: ``demo_coef`` at 0, falling
    linearly to exactly 0 at ``demo_decay_steps`` and staying there, so the end of a run is pure
    A3C and its result is the reinforcement learner's (an exponential decay never reaches 0).
    0 without ``demo_dir``."""
    if config.demo_dir is None:
        return 0.0
    return config.demo_coef * max(0.0, 1.0 - step / config.demo_decay_steps)


# -- workers ------------------------------------------------------------------------------------


@dataclass
class Shared:
    """Counters every process sees, all guarded by ``lock``. Workers start a rollout only while
    ``steps < limit``; the main process raises ``limit`` after each test phase, so a test sees
    weights no worker is changing (``busy`` counts rollouts in flight).

    ``optimizer_lock`` serialises the optimizer steps (gradients are still computed in parallel,
    on stale weights, as in Hogwild). Lock-free Adam steps diverge here: when one worker has
    written an element's first moment but not yet its second, another worker reads a nonzero
    ``exp_avg`` over an ``exp_avg_sq`` of ~0 and moves that weight by ``lr * m / eps`` — seen as
    weights of 5 after 200 updates at lr 1e-4 on grid5, where ReLU makes many gradients sparse."""

    lock: Any
    optimizer_lock: Any
    steps: Any
    updates: Any
    limit: Any
    busy: Any
    stop: Any


@dataclass
class Gradient:
    """What one actor-learner update sends to the weights: the gradient of the A3C loss over its
    envs' segments (None for a frozen parameter), the env frames the segments used, the episodes
    that ended in them ``(return, success, frames)``, the update's losses ``(policy, value,
    entropy, demonstration, demonstration weight, KL to the initial policy)`` (NaN for a term the
    run does not have) and the factor gradient clipping multiplied
    the gradient by (1 when its norm was within ``max_grad_norm``)."""

    grads: list[torch.Tensor | None]
    frames: int
    episodes: list[tuple[float, bool, int]]
    losses: tuple[float, float, float, float, float, float]
    clip: float = 1.0


class ActorLearner:
    """One actor-learner's envs, its copy of the network and its random state: the part of A3C
    the Hogwild processes (:func:`_learn`) and the Ray actors (:mod:`navsuite.learn.a3c_ray`)
    share. :meth:`gradient` copies given weights, acts ``n_steps`` decisions in each env (one
    batched forward pass per step) and returns the clipped gradient; applying it is the caller's."""

    def __init__(self, config: A3CConfig, process: int, obs_shape: tuple[int, ...], n_actions: int,
                 demos: tuple | None, start_steps: int) -> None:
        torch.set_num_threads(1)
        self.config, self.demos = config, demos
        ranks = worker_ranks(config, process)
        factory = training_factory(config)
        self.envs = [factory.make(privileged=False) for _ in ranks]
        self.local = ActorCritic(PolicyNet(config.net, obs_shape, n_actions))
        self.anchor = initial_policy(config, obs_shape, n_actions).requires_grad_(False) if config.anchor_coef else None
        # A resumed run draws new actions rather than replaying the first run's.
        seed = np.random.SeedSequence([config.seed, process, start_steps]).generate_state(1)[0]
        self.generator = torch.Generator().manual_seed(int(seed))
        self.observations = [env.reset(seed=config.seed * 1000 + worker)[0] for env, worker in zip(self.envs, ranks)]
        self.episode_return = np.zeros(len(self.envs))
        self.episode_frames = np.zeros(len(self.envs), dtype=np.int64)

    def gradient(self, weights: dict[str, torch.Tensor] | None, step: int) -> Gradient:
        """The update of a rollout from ``weights`` (None: the copy from the last call) after
        ``step`` env steps of the run."""
        config, local = self.config, self.local
        if weights is not None:
            local.load_state_dict(weights)
        segment = Segment()
        episodes: list[tuple[float, bool, int]] = []
        while len(segment.actions) < config.n_steps:
            batch = np.stack(self.observations)
            with torch.no_grad():
                logits, _ = local(torch.from_numpy(batch))
            actions = torch.multinomial(F.softmax(logits, dim=1), 1, generator=self.generator).squeeze(1)
            segment.add(batch, actions)
            for i, (env, action) in enumerate(zip(self.envs, actions.tolist())):
                observation, reward, terminated, truncated, info = env.step(action)
                segment.record(reward, terminated, observation if truncated and not terminated else None, info["frames"])
                self.episode_return[i] += reward
                self.episode_frames[i] += info["frames"]
                if terminated or truncated:
                    episodes.append((float(self.episode_return[i]), bool(info["is_success"]), int(self.episode_frames[i])))
                    observation, _ = env.reset()
                    self.episode_return[i], self.episode_frames[i] = 0.0, 0
                self.observations[i] = observation
        returns = segment.returns(local, self.observations, config.gamma)
        frames, actions = segment.stacked()
        # One forward pass over the whole segment: cheaper than keeping the per-step graphs, whose
        # backward would accumulate n_steps small weight gradients instead of one large one.
        logits, values = local(frames)
        log_probs = F.log_softmax(logits, dim=1)
        advantages = returns - values
        policy_loss = -(log_probs.gather(1, actions[:, None]).squeeze(1) * advantages.detach()).mean()
        value_loss = advantages.pow(2).mean()
        entropy = -(log_probs.exp() * log_probs).sum(dim=1).mean()
        weight = demo_weight(step, config)
        demo_loss = torch.tensor(math.nan)
        loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy
        if weight > 0:
            demo_frames, demo_actions = self.demos
            index = torch.randint(len(demo_actions), (config.demo_batch_size,), generator=self.generator)
            demo_loss = F.cross_entropy(local.policy(demo_frames[index]), demo_actions[index])
            loss = loss + weight * demo_loss
        anchor_kl = torch.tensor(math.nan)
        if self.anchor is not None:
            with torch.no_grad():
                anchor_log_probs = F.log_softmax(self.anchor(frames), dim=1)
            anchor_kl = F.kl_div(log_probs, anchor_log_probs, log_target=True, reduction="batchmean")  # KL(π₀‖π)
            loss = loss + config.anchor_coef * anchor_kl
        local.zero_grad(set_to_none=True)
        loss.backward()
        norm = nn.utils.clip_grad_norm_(local.parameters(), config.max_grad_norm)
        return Gradient([param.grad for param in local.parameters()], segment.used, episodes,
                        (policy_loss.item(), value_loss.item(), entropy.item(), demo_loss.item(), weight,
                         anchor_kl.item()),
                        clip_coefficient(norm, config.max_grad_norm).item())

    def close(self) -> None:
        for env in self.envs:
            env.close()


def apply_gradient(model: ActorCritic, optimizer: SharedAdam, grads: list[torch.Tensor | None]) -> None:
    """Step ``optimizer`` along ``grads`` (in ``model``'s parameter order)."""
    for param, grad in zip(model.parameters(), grads):
        param.grad = grad  # None (frozen) parameters are skipped by Adam
    optimizer.step()


def _worker(rank: int, config: A3CConfig, model: ActorCritic, optimizer: SharedAdam, demos: tuple | None,
            shared: Shared, messages: Any, start_steps: int) -> None:
    """Run :func:`_learn`; any exception goes to the main process as text and the worker exits 1."""
    try:
        _learn(rank, config, model, optimizer, demos, shared, messages, start_steps)
    except BaseException:  # noqa: BLE001 — KeyboardInterrupt too: the main process must not wait
        messages.put(("error", rank, traceback.format_exc()))
        raise SystemExit(1)


def _learn(rank: int, config: A3CConfig, model: ActorCritic, optimizer: SharedAdam, demos: tuple | None,
           shared: Shared, messages: Any, start_steps: int) -> None:
    """One Hogwild actor-learner process: from the shared weights, an :class:`ActorLearner`
    update applied to them, again and again until the budget is spent."""
    parent = os.getppid()
    learner = ActorLearner(config, rank, model.policy.obs_shape, model.policy.n_actions, demos, start_steps)
    while True:
        with shared.lock:
            # A killed main process cannot set ``stop``; an orphan notices its new parent.
            if shared.stop.is_set() or shared.steps.value >= config.steps or os.getppid() != parent:
                return
            paused = shared.steps.value >= shared.limit.value
            if not paused:
                shared.busy.value += 1
                step = shared.steps.value
        if paused:
            time.sleep(0.005)
            continue
        gradient = learner.gradient(model.state_dict(), step)
        with shared.optimizer_lock:
            apply_gradient(model, optimizer, gradient.grads)
        with shared.lock:
            shared.steps.value += gradient.frames
            shared.updates.value += 1
            shared.busy.value -= 1
        for episode in gradient.episodes:
            messages.put(("episode", *episode))
        messages.put(("update", *gradient.losses))


def worker_ranks(config: A3CConfig, process: int) -> list[int]:
    """The workers (envs, numbered 0..workers-1) actor-learner process ``process`` drives."""
    return list(range(process, config.workers, config.processes))


class Segment:
    """One update's experience across a process's envs: per decision, the envs' observations, the
    sampled actions and each env's reward, termination and — where the time limit cut the episode —
    the final observation to bootstrap from."""

    def __init__(self) -> None:
        self.observations: list[np.ndarray] = []
        self.actions: list[torch.Tensor] = []
        self.rewards: list[list[float]] = []
        self.terminated: list[list[bool]] = []
        self.truncated: list[list[np.ndarray | None]] = []
        self.used = 0
        """Env frames simulated."""

    def add(self, observations: np.ndarray, actions: torch.Tensor) -> None:
        """A new decision of all envs; :meth:`record` then adds each env's outcome in env order."""
        self.observations.append(observations)
        self.actions.append(actions)
        self.rewards.append([])
        self.terminated.append([])
        self.truncated.append([])

    def record(self, reward: float, terminated: bool, final: np.ndarray | None, frames: int) -> None:
        """One env's outcome of the current decision; ``final`` is the last observation of an
        episode the time limit cut, None otherwise."""
        self.rewards[-1].append(float(reward))
        self.terminated[-1].append(terminated)
        self.truncated[-1].append(final)
        self.used += frames

    @torch.no_grad()
    def returns(self, local: ActorCritic, observations: list[np.ndarray], gamma: float) -> torch.Tensor:
        """:func:`n_step_returns` of the segment, flattened decision-major like :meth:`stacked`,
        bootstrapped from ``local``'s values of the envs' current and truncated observations."""
        cut = [(t, i) for t, row in enumerate(self.truncated) for i, obs in enumerate(row) if obs is not None]
        # one value pass over the envs' current observations and the cut episodes' final ones
        values = local(torch.from_numpy(np.stack([*observations, *(self.truncated[t][i] for t, i in cut)])))[1].numpy()
        next_values = values[: len(observations)]
        truncation_values = np.full((len(self.rewards), len(observations)), np.nan)
        for (t, i), value in zip(cut, values[len(observations):]):
            truncation_values[t, i] = value
        returns = n_step_returns(np.array(self.rewards), np.array(self.terminated), truncation_values, next_values, gamma)
        return torch.from_numpy(returns.astype(np.float32)).flatten()

    def stacked(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Observations (decisions x envs, H, W, C) and actions, decision-major."""
        return torch.from_numpy(np.concatenate(self.observations)), torch.cat(self.actions)


# -- the main process ---------------------------------------------------------------------------


def _checkpoint_state(config: A3CConfig, model: ActorCritic, optimizer: SharedAdam, action_names: tuple[str, ...],
                      progress: dict[str, Any]) -> dict[str, Any]:
    """The policy's card and weights under the keys every reader loads (``policy_from_checkpoint``,
    ``navsuite eval``), the action repeat among its env options, plus what resuming needs."""
    card = PolicyCard(task=config.task, algo=config.algo, net=config.net, obs_shape=model.policy.obs_shape,
                      n_actions=model.policy.n_actions, action_names=action_names,
                      env_kwargs=training_factory(config).env_kwargs)
    return {"card": card, "config": asdict(config), "model": model.policy.state_dict(),
            "actor_critic": model.state_dict(), "optimizer": optimizer.state_dict(), **progress}


def initial_policy(config: A3CConfig, obs_shape: tuple[int, ...], n_actions: int) -> PolicyNet:
    """The imitation checkpoint's PolicyNet (``init_checkpoint``): the actor's start and the
    anchor's target; a run's value head stays fresh."""
    source = load_checkpoint(config.init_checkpoint)
    card = PolicyCard.from_state(source, config.init_checkpoint)
    expected = (config.net, tuple(obs_shape), n_actions)
    found = (card.net, card.obs_shape, card.n_actions)
    if found != expected:
        raise PolicyMismatch(f"{config.init_checkpoint} holds a {found} (net, obs_shape, n_actions) policy; this run needs {expected}")
    policy = PolicyNet(config.net, obs_shape, n_actions)
    policy.load_state_dict(source["model"])
    return policy.eval()


def _load_demos(config: A3CConfig, obs_shape: tuple[int, ...], n_actions: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The demonstration frames and actions, in shared memory so all workers read one copy. They
    must come from the run's env, but for the action repeat: a frame looks the same at any control
    rate, and whether the teacher's labels were decisions of one frame or of the run's repeat is
    the run's choice (``experiments/demos_plus_rl.py --demo-repeat``)."""
    demos = load_split(Path(config.demo_dir) / "train")
    recorded = {key: value for key, value in demos.manifest["env_kwargs"].items() if key != "action_repeat"}
    check_dataset({**demos.manifest, "env_kwargs": recorded}, Path(config.demo_dir) / "train", config.task,
                  config.env_kwargs)
    if tuple(demos.frames.shape[1:]) != tuple(obs_shape) or int(demos.actions.max()) >= n_actions:
        raise ValueError(f"{config.demo_dir}: frames {demos.frames.shape[1:]} with actions up to {demos.actions.max()} "
                         f"do not fit this env's {tuple(obs_shape)} frames and {n_actions} actions")
    return torch.from_numpy(demos.frames).share_memory_(), torch.from_numpy(demos.actions).share_memory_()


def _summary(episodes: list[tuple[float, bool, int]], updates: list[tuple[float, ...]]) -> dict[str, float]:
    """Means of the training episodes and updates since the last row; absent columns stay empty."""
    row: dict[str, float] = {}
    if episodes:
        returns, successes, lengths = np.array(episodes, dtype=float).T
        row.update(episode_return=returns.mean(), episode_success=successes.mean(), episode_length=lengths.mean())
    if updates:
        policy_loss, value_loss, entropy, demo_loss, weight, anchor_kl = np.array(updates, dtype=float).T
        row.update(policy_loss=policy_loss.mean(), value_loss=value_loss.mean(), entropy=entropy.mean())
        if not np.isnan(demo_loss).all():
            row.update(demo_loss=float(np.nanmean(demo_loss)), demo_coef=weight.mean())
        if not np.isnan(anchor_kl).all():
            row.update(anchor_kl=float(np.nanmean(anchor_kl)))
    return {key: float(value) for key, value in row.items()}


def _receive(messages: Any, episodes: list, updates: list, timeout: float) -> None:
    """Move the workers' messages into the lists; a worker's error becomes this process's."""
    try:
        message = messages.get(timeout=timeout)
        while True:
            kind, *payload = message
            if kind == "error":
                rank, text = payload
                raise RuntimeError(f"A3C worker {rank} failed:\n{text}")
            (episodes if kind == "episode" else updates).append(tuple(payload))
            message = messages.get_nowait()
    except queue.Empty:
        pass


def train_a3c(config: A3CConfig, *, resume: str | Path | None = None, progress: bool = True) -> Path:
    """Train (or resume) an A3C run; returns its directory (``metrics.csv``, TensorBoard events,
    ``checkpoints/last.pt``, written at every test phase and at the end).

    ``resume`` continues a run from its last checkpoint: env-step count, epoch, test score, weights
    and optimizer statistics; its task, net and algo must match ``config``, whose other fields
    (e.g. a larger ``steps``) apply from then on. Workers start fresh envs."""
    torch.set_num_threads(1)  # the main process only tests; the cores belong to the workers
    test_env = training_factory(config).make(privileged=False)
    obs_shape, n_actions = test_env.observation_space.shape, int(test_env.action_space.n)
    action_names = tuple(getattr(test_env.unwrapped, "action_names", ()))
    torch.manual_seed(config.seed)
    model = ActorCritic(PolicyNet(config.net, obs_shape, n_actions))
    optimizer = SharedAdam(model.parameters(), lr=config.lr)
    state = {"env_steps": 0, "updates": 0, "epoch": 0, "test_score": 0}
    demos = _load_demos(config, obs_shape, n_actions) if config.demo_dir else None
    checkpoint = None
    if resume is not None:
        run_dir = Path(resume)
        stored = read_config(run_dir)
        for key in ("task", "net", "algo"):
            if stored[key] != getattr(config, key):
                raise ValueError(f"{run_dir} is a {stored[key]!r} run, not {getattr(config, key)!r} ({key})")
        checkpoint = checkpoint_to_resume(run_dir)
    if checkpoint is not None:
        model.load_state_dict(checkpoint["actor_critic"])
        optimizer.load_state_dict(checkpoint["optimizer"])
        optimizer.share_memory()
        for group in optimizer.param_groups:
            group["lr"] = config.lr
        state = {key: checkpoint.get(key, 0) for key in state}
        log.info("resuming %s at %d env steps (epoch %d)", run_dir, state["env_steps"], state["epoch"])
    else:  # a new run, or one stopped before its first checkpoint
        if config.init_checkpoint:
            model.policy.load_state_dict(initial_policy(config, obs_shape, n_actions).state_dict())
        if resume is None:
            run_dir = new_run_dir(config.run_root, config.task, config.algo, config.seed)
        if config.init_checkpoint and config.value_fit_episodes:
            fit = fit_value_head(model, training_factory(config), config.value_fit_episodes,
                                 int(VALUE_FIT_SHARE * config.steps), config.gamma, config.seed * 1000)
            state["env_steps"] = fit.frames  # played in the task: they count in the budget
            (run_dir / "value_fit.json").write_text(json.dumps(fit.as_dict(), indent=1) + "\n")
    write_config(run_dir, config)

    engine = _engine(config, model, optimizer, demos, state)
    metrics = MetricsLog(run_dir, FIELDS, tags=TAGS, keep_through=None if resume is None else state["env_steps"] if checkpoint else -1)
    bar = tqdm(total=config.steps, initial=min(state["env_steps"], config.steps), unit="step",
               desc=f"{config.algo} {config.task} ({config.net}, {config.workers} workers)", disable=not progress)
    episodes: list[tuple[float, bool, int]] = []
    updates: list[tuple[float, ...]] = []
    row_steps, row_time = state["env_steps"], time.perf_counter()

    def log_training_row(steps: int) -> None:
        nonlocal row_steps, row_time
        now = time.perf_counter()
        metrics.log(steps, sps=(steps - row_steps) / max(now - row_time, 1e-9), **_summary(episodes, updates))
        episodes.clear()
        updates.clear()
        row_steps, row_time = steps, now

    def test_and_checkpoint(steps: int, limit: int) -> None:
        """Test at the epoch boundary just crossed, then checkpoint; workers are paused, and the
        time this takes is left out of the SPS column (it measures training throughput)."""
        nonlocal row_time
        started = time.perf_counter()
        epoch = limit // config.epoch_steps
        results = test_phase(model.policy, test_env, epoch, config.test_episodes)
        successes = sum(result.success for result in results)
        state.update(env_steps=steps, **engine.counters(), epoch=epoch, test_score=state["test_score"] + successes)
        test = {"test_return": float(np.mean([r.score for r in results])), "test_success": successes / len(results),
                "test_score": state["test_score"]}
        metrics.log(steps, epoch=epoch, **test)
        bar.set_postfix(epoch=epoch, test_success=f"{test['test_success']:.2f}", score=state["test_score"])
        progress = {**state, "metrics": test}
        save_checkpoint(run_dir / "checkpoints" / "last.pt", **_checkpoint_state(config, model, optimizer, action_names, progress))
        engine.set_limit(next_limit(config, steps))
        row_time += time.perf_counter() - started

    try:
        engine.start()
        while True:
            engine.poll(episodes, updates, timeout=0.05)
            steps, idle, limit = engine.progress()
            bar.update(min(steps, config.steps) - bar.n)
            if steps - row_steps >= config.log_every:
                log_training_row(steps)
            if steps >= limit and idle:
                test_and_checkpoint(steps, limit)
            elif engine.finished():
                break
        engine.poll(episodes, updates, timeout=0.0)
        steps = engine.progress()[0]
        if steps > row_steps:
            log_training_row(steps)
        state.update(env_steps=steps, **engine.counters())
        save_checkpoint(run_dir / "checkpoints" / "last.pt", **_checkpoint_state(config, model, optimizer, action_names, state))
    finally:
        engine.close()
        bar.close()
        metrics.close()
        test_env.close()
    return run_dir


class Engine(Protocol):
    """Where the actor-learners run and how their updates reach the weights: :class:`Hogwild`
    processes on this machine, this process alone (:class:`InProcess`), or Ray actors on a cluster
    (:class:`navsuite.learn.a3c_ray.RayEngine`). :func:`train_a3c` drives each the same way: it polls, and at every epoch boundary, once no
    rollout is in flight, tests the weights and raises the limit."""

    def start(self) -> None: ...

    def poll(self, episodes: list, updates: list, timeout: float) -> None:
        """Wait up to ``timeout`` s for the actor-learners; move what they report into the lists."""

    def progress(self) -> tuple[int, bool, int]:
        """Env steps so far, whether no rollout is in flight, and the step limit now in force."""

    def counters(self) -> dict[str, int]:
        """``updates`` so far."""

    def set_limit(self, limit: int) -> None:
        """Let rollouts start again until ``limit`` env steps."""

    def finished(self) -> bool:
        """Every actor-learner has stopped at the end of the budget."""

    def close(self) -> None: ...


def _engine(config: A3CConfig, model: ActorCritic, optimizer: SharedAdam, demos: tuple | None,
            state: dict[str, Any]) -> Engine:
    """A Ray engine when ``NAVSUITE_RAY`` names a cluster, else the Hogwild processes, or with one
    process this one (:class:`InProcess`)."""
    if cluster.ray_address() is not None:
        from navsuite.learn.a3c_ray import RayEngine

        return RayEngine(config, model, optimizer, demos, state)
    engine = InProcess if config.processes == 1 else Hogwild
    return engine(config, model, optimizer, demos, state)


def next_limit(config: A3CConfig, steps: int) -> int:
    """The epoch boundary after ``steps`` env steps: where the next test phase pauses the run."""
    return (steps // config.epoch_steps + 1) * config.epoch_steps


class Hogwild:
    """``config.processes`` spawned processes updating the shared ``model`` (module docstring)."""

    def __init__(self, config: A3CConfig, model: ActorCritic, optimizer: SharedAdam, demos: tuple | None,
                 state: dict[str, Any]) -> None:
        model.share_memory()
        ctx = mp.get_context("spawn")
        self.shared = Shared(
            lock=ctx.Lock(),
            optimizer_lock=ctx.Lock(),
            steps=ctx.RawValue("q", state["env_steps"]),
            updates=ctx.RawValue("q", state["updates"]),
            limit=ctx.RawValue("q", next_limit(config, state["env_steps"])),
            busy=ctx.RawValue("q", 0),
            stop=ctx.Event(),
        )
        self.messages = ctx.Queue()
        self.processes = [
            ctx.Process(target=_worker, args=(rank, config, model, optimizer, demos, self.shared, self.messages,
                                              state["env_steps"]), daemon=True, name=f"a3c-worker-{rank}")
            for rank in range(config.processes)
        ]

    def start(self) -> None:
        for process in self.processes:
            process.start()

    def poll(self, episodes: list, updates: list, timeout: float) -> None:
        _receive(self.messages, episodes, updates, timeout)
        failed = [p for p in self.processes if p.exitcode not in (None, 0)]
        if failed:
            _receive(self.messages, episodes, updates, timeout=2.0)  # prefer the worker's own traceback
            raise RuntimeError(f"A3C worker {failed[0].name} exited with code {failed[0].exitcode}")

    def progress(self) -> tuple[int, bool, int]:
        with self.shared.lock:
            return self.shared.steps.value, self.shared.busy.value == 0, self.shared.limit.value

    def counters(self) -> dict[str, int]:
        with self.shared.lock:
            return {"updates": self.shared.updates.value}

    def set_limit(self, limit: int) -> None:
        with self.shared.lock:
            self.shared.limit.value = limit

    def finished(self) -> bool:
        return all(p.exitcode == 0 for p in self.processes)

    def close(self) -> None:
        self.shared.stop.set()
        for process in (p for p in self.processes if p.pid is not None):  # a failed start leaves some unstarted
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join()


class InProcess:
    """One process's actor-learners run in this process, between the polls: for a run of
    ``processes=1``, which parallelises nothing, the updates of one Hogwild process without
    starting one (a process start costs seconds of imports). Same :class:`ActorLearner`, same
    seeds, same order of gradient steps, so the same weights."""

    def __init__(self, config: A3CConfig, model: ActorCritic, optimizer: SharedAdam, demos: tuple | None,
                 state: dict[str, Any]) -> None:
        self.config, self.model, self.optimizer, self.demos = config, model, optimizer, demos
        self.start_steps = self.steps = state["env_steps"]
        self.updates = state["updates"]
        self.limit = next_limit(config, self.steps)
        self.learner: ActorLearner | None = None

    def start(self) -> None:
        policy = self.model.policy
        self.learner = ActorLearner(self.config, 0, policy.obs_shape, policy.n_actions, self.demos, self.start_steps)

    def poll(self, episodes: list, updates: list, timeout: float) -> None:
        """Updates until the limit, the budget or ``timeout`` s (at least one, when any is due)."""
        assert self.learner is not None, "start() first"
        deadline = time.perf_counter() + timeout
        while self.steps < min(self.limit, self.config.steps):
            try:
                gradient = self.learner.gradient(self.model.state_dict(), self.steps)
            except Exception as error:  # as a Hogwild worker's error reads
                raise RuntimeError(f"A3C worker 0 failed:\n{traceback.format_exc()}") from error
            apply_gradient(self.model, self.optimizer, gradient.grads)
            self.steps += gradient.frames
            self.updates += 1
            episodes.extend(gradient.episodes)
            updates.append(gradient.losses)
            if time.perf_counter() >= deadline:
                return

    def progress(self) -> tuple[int, bool, int]:
        return self.steps, True, self.limit

    def counters(self) -> dict[str, int]:
        return {"updates": self.updates}

    def set_limit(self, limit: int) -> None:
        self.limit = limit

    def finished(self) -> bool:
        return self.steps >= self.config.steps

    def close(self) -> None:
        if self.learner is not None:
            self.learner.close()
