"""DQN (Mnih et al. 2015) from pixels, and the paper's two ways of helping it with a teacher, plus
DQfD (Hester et al. 2018). One training loop; the variants differ in three places only:

- ``dqn``: the Q-network is the paper's (or the fast) :class:`~navsuite.learn.nets.PolicyNet` with
  a linear output; ε-greedy exploration, uniform replay, a target network, Huber loss.
- ``dqn_init`` (paper §4.2, first method): the Q-network starts from an imitation checkpoint.
- ``dqn_demos`` (paper §4.2, Algorithm 2): before each *episode* a guide is drawn — the teacher with
  probability α, otherwise uniform random — and with probability ε each step takes the guide's
  action instead of the greedy one. ε and α decay, so control shifts to the learned Q. α decays
  over the whole budget (``alpha_steps``), not with ε: tied to ε's short schedule it left only a
  handful of guided episodes, and in 3 of 4 runs the policy matched plain DQN's action for action.
- ``dqfd``: teacher transitions are kept in a permanent demonstration buffer, every batch mixes
  them in, and the loss adds an n-step TD term and a large-margin term on demonstrated actions
  (Hester et al. 2018, Eq. 4). The network is pre-trained on the demonstrations before interaction.
  This is the "cost function that keeps the demonstrated behaviour" the paper's §5.4 asks for.

Read top to bottom: config, schedules and losses (pure functions, tested on hand-made inputs), the
behaviour policy, demonstration collection, then :func:`train_dqn`.

Env steps are counted in the underlying env (one per vector-env sub-step). A test phase every
``epoch_steps`` env steps plays ``test_episodes`` greedy episodes on seeds from the test range
(never training seeds), as the paper does (grid: 2500-step epochs, one test episode; its Fig. 10
plots the cumulative number of successful test episodes, ``test_score`` here).
"""
from __future__ import annotations

import itertools
import logging
import time
from contextlib import closing
from dataclasses import asdict
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from navsuite.learn.configs import DQNConfig
from navsuite.learn.nets import PolicyNet
from navsuite.learn.policy import test_phase
from navsuite.learn.replay import Batch, ReplayBuffer, concatenate
from navsuite.learn.runs import (MetricsLog, PolicyCard, PolicyMismatch, checkpoint_to_resume, load_checkpoint,
                                 new_run_dir, read_config, save_checkpoint, write_config)
from navsuite.rollout import EnvFactory, TeacherPolicy, episode_stream
from navsuite.seeds import TRAIN_SEED_BASE

log = logging.getLogger(__name__)

DEMO_SEED_BASE = TRAIN_SEED_BASE + 600_000
"""Episodes the teacher plays for DQfD's demonstration buffer (training range, apart from the
training envs' seeds and from active learning's 500 000+)."""
METRIC_FIELDS = [
    "step", "epoch", "episode_return", "episode_success", "episode_length", "sps", "td_loss", "margin_loss",
    "epsilon", "alpha", "q_mean", "test_return", "test_success", "test_score", "teacher_episodes", "teacher_actions",
]
"""Shared with A3C's metrics.csv for the columns both have, so experiments plot them together."""




# --- schedules and losses ----------------------------------------------------------------------
def linear_schedule(start: float, end: float, duration: int, step: int) -> float:
    """``start`` at step 0, ``end`` from ``duration`` on, linear between."""
    return end + (start - end) * max(0.0, 1.0 - step / duration)


def td_targets(batch: Batch, target_net: torch.nn.Module, online_net: torch.nn.Module | None = None) -> torch.Tensor:
    """r + γ^n max_a' Q'(s', a'), without the bootstrap where the episode terminated (Eq. 2).

    With ``online_net`` (double DQN, van Hasselt et al. 2016) the online net picks a' and the
    target net values it, which removes the max operator's upward bias."""
    with torch.no_grad():
        next_q = target_net(batch.next_observations)
        if online_net is None:
            next_values = next_q.max(dim=1).values
        else:
            choice = online_net(batch.next_observations).argmax(dim=1, keepdim=True)
            next_values = next_q.gather(1, choice).squeeze(1)
    return batch.rewards + batch.discounts * (1.0 - batch.terminated) * next_values


def margin_loss(q_values: torch.Tensor, actions: torch.Tensor, margin: float) -> torch.Tensor:
    """DQfD's supervised loss per sample: max_a [Q(s,a) + l(a_E,a)] − Q(s,a_E), with l = ``margin``
    for a ≠ a_E and 0 for a_E. Zero when the demonstrated action leads every other by the margin."""
    penalties = torch.full_like(q_values, margin).scatter_(1, actions[:, None], 0.0)
    return (q_values + penalties).max(dim=1).values - q_values.gather(1, actions[:, None]).squeeze(1)


# --- the behaviour policy ----------------------------------------------------------------------
class BehaviourPolicy:
    """ε-greedy, where the exploratory action comes from the episode's *guide*.

    Plain DQN's guide is always uniform random. Algorithm 2 draws each env's guide once per episode
    (:meth:`start_episode`): the teacher with probability α, else random; within the episode the
    guide does not change, however many steps it has."""

    def __init__(self, n_envs: int, n_actions: int, rng: np.random.Generator) -> None:
        self.n_actions = n_actions
        self.rng = rng
        self.teacher_guided = np.zeros(n_envs, dtype=bool)

    def start_episode(self, env: int, alpha: float) -> bool:
        """Draw ``env``'s guide for its new episode; True when it is the teacher."""
        self.teacher_guided[env] = self.rng.random() < alpha
        return bool(self.teacher_guided[env])

    def act(self, q_values: np.ndarray, teacher_actions: np.ndarray, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
        """The actions, and where each came from the teacher (what Algorithm 2 actually injects)."""
        greedy = q_values.argmax(axis=1)
        guide = np.where(self.teacher_guided, teacher_actions, self.rng.integers(self.n_actions, size=len(greedy)))
        explore = self.rng.random(len(greedy)) < epsilon
        return np.where(explore, guide, greedy).astype(np.int64), explore & self.teacher_guided


# --- demonstrations for DQfD --------------------------------------------------------------------
def collect_demo_buffer(config: DQNConfig, frame_shape: tuple[int, int, int]) -> ReplayBuffer:
    """Teacher episodes from ``DEMO_SEED_BASE`` (:func:`navsuite.rollout.episode_stream`) until the
    buffer holds ``demo_transitions``. The buffer is sized to hold them all, so none is ever
    overwritten; the last episode is cut where the buffer is full."""
    # two slots per transition is enough for one-step episodes, so the ring never wraps
    buffer = ReplayBuffer(2 * config.demo_transitions + 2, frame_shape, frame_stack=config.frame_stack,
                          gamma=config.gamma, is_demo=True)
    seeds = itertools.count(DEMO_SEED_BASE + config.seed * 10_000)
    with closing(episode_stream(EnvFactory(config.task, config.env_kwargs), TeacherPolicy, seeds, record=True)) as stream:
        for episode in stream:
            assert episode.observations is not None and episode.actions is not None
            rewards = np.zeros(episode.steps)
            for step, reward in episode.rewards:
                rewards[step - 1] += reward
            buffer.reset(episode.observations[:1])
            for t in range(episode.steps):
                last = t == episode.steps - 1
                buffer.add(episode.observations[t + 1][None], episode.actions[t : t + 1], rewards[t : t + 1],
                           np.array([last and episode.end != "truncated"]), np.array([last and episode.end == "truncated"]))
                if len(buffer) >= config.demo_transitions:
                    return buffer
    raise AssertionError("unreachable: the teacher stream is endless")


# --- training ----------------------------------------------------------------------------------
def _make_vector_env(config: DQNConfig) -> gym.vector.VectorEnv:
    """The training envs; only Algorithm 2 reads the teacher's action, so only its envs compute it."""
    factory = EnvFactory(config.task, config.env_kwargs)
    privileged = config.algo == "dqn_demos"
    factories = [partial(factory.make, privileged=privileged) for _ in range(config.n_envs)]
    if config.async_env:
        return gym.vector.AsyncVectorEnv(factories, context="spawn")
    return gym.vector.SyncVectorEnv(factories)


class _Learner:
    """The Q-network, its target, the optimizer and one gradient update."""

    def __init__(self, config: DQNConfig, obs_shape: tuple[int, int, int], n_actions: int) -> None:
        self.config = config
        self.online = PolicyNet(config.net, obs_shape, n_actions)
        self.target = PolicyNet(config.net, obs_shape, n_actions)
        # fused: one kernel for all parameters instead of a Python loop over tensors
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=config.lr, fused=True,
                                          weight_decay=config.weight_decay if config.algo == "dqfd" else 0.0)
        self.sync_target()

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    def update(self, replay: ReplayBuffer | None, demos: ReplayBuffer | None, rng: np.random.Generator) -> dict[str, float]:
        """One step on a batch: replay only (DQN), or demonstrations mixed in (DQfD; demos only
        while pre-training, when ``replay`` is None).

        DQfD's loss needs Q of the batch (with gradient) and, without gradient, the target net's
        and (double DQN) the online net's values of both the 1-step and the n-step next states:
        those are one forward pass of each net over the two sets stacked, so an update is three
        passes whatever the variant, not five."""
        config = self.config
        if demos is None:
            n_demo = 0
        else:
            n_demo = config.batch_size if replay is None else round(config.batch_size * config.demo_fraction)
        parts = []
        if replay is not None:
            parts.append(self._sample(replay, config.batch_size - n_demo, rng))
        if demos is not None and n_demo > 0:
            parts.append(self._sample(demos, n_demo, rng))
        one_step = parts[0][0] if len(parts) == 1 else concatenate(parts[0][0], parts[1][0])
        n_step = None
        if config.algo == "dqfd":
            n_step = parts[0][1] if len(parts) == 1 else concatenate(parts[0][1], parts[1][1])
        q_values = self.online(one_step.observations)
        taken = q_values.gather(1, one_step.actions[:, None]).squeeze(1)
        targets = self._targets([one_step] if n_step is None else [one_step, n_step])
        loss = td_loss = F.smooth_l1_loss(taken, targets[0])
        stats = {"td_loss": td_loss.item(), "q_mean": taken.mean().item()}
        if n_step is not None:
            loss = loss + config.n_step_weight * F.smooth_l1_loss(taken, targets[1])
            demo_rows = one_step.is_demo.bool()
            if demo_rows.any():
                supervised = margin_loss(q_values[demo_rows], one_step.actions[demo_rows], config.margin).mean()
                loss = loss + config.margin_weight * supervised
                stats["margin_loss"] = supervised.item()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.online.parameters(), 10.0)
        self.optimizer.step()
        return stats

    def _targets(self, batches: list[Batch]) -> list[torch.Tensor]:
        """:func:`td_targets` of each batch, from one pass of each net over all their next states."""
        combined = batches[0] if len(batches) == 1 else concatenate(*batches)
        targets = td_targets(combined, self.target, self.online if self.config.double_q else None)
        return list(targets.split([len(batch.rewards) for batch in batches]))

    def _sample(self, buffer: ReplayBuffer, size: int, rng: np.random.Generator) -> tuple[Batch, Batch | None]:
        envs, slots = buffer.sample_indices(size, rng)
        n_step = buffer.gather(envs, slots, self.config.n_step) if self.config.algo == "dqfd" else None
        return buffer.gather(envs, slots), n_step


def _checkpoint(config: DQNConfig, learner: _Learner, progress: dict[str, Any], action_names: list[str]) -> dict[str, Any]:
    net = learner.online
    card = PolicyCard(task=config.task, algo=config.algo, net=net.name, obs_shape=net.obs_shape, n_actions=net.n_actions,
                      action_names=tuple(action_names), env_kwargs=config.env_kwargs, frame_stack=config.frame_stack)
    return {"card": card, "config": asdict(config), "model": net.state_dict(), "target": learner.target.state_dict(),
            "optimizer": learner.optimizer.state_dict(), **progress}


def train_dqn(config: DQNConfig, *, resume: str | Path | None = None, progress: bool = True) -> Path:
    """Train (or resume) a DQN-family run; returns its directory.

    Resuming restores the networks, the optimizer, the step and episode counters and the test
    score; the replay memory is not saved (100 000 frames are a gigabyte), so it refills under the
    current ε for ``learning_starts`` steps before updates resume."""
    config = config.resolved()
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    if resume is not None:
        run_dir = Path(resume)
        stored = read_config(run_dir)
        if (stored["task"], stored["algo"], stored["net"]) != (config.task, config.algo, config.net):
            raise ValueError(f"{run_dir} is a {stored['algo']} ({stored['net']}) run on {stored['task']}, "
                             f"not {config.algo} ({config.net}) on {config.task}")
    else:
        run_dir = new_run_dir(config.run_root, config.task, config.algo, config.seed)
        write_config(run_dir, config)

    envs = _make_vector_env(config)
    test_env = EnvFactory(config.task, config.env_kwargs).make(frame_stack=config.frame_stack, privileged=False)
    frame_shape = tuple(envs.single_observation_space.shape)
    obs_shape = (*frame_shape[:2], frame_shape[2] * config.frame_stack)
    n_actions = int(envs.single_action_space.n)
    action_names = list(getattr(test_env.unwrapped, "action_names", ()))
    learner = _Learner(config, obs_shape, n_actions)
    counters: dict[str, Any] = {"env_steps": 0, "updates": 0, "epoch": 0, "episodes": 0, "test_score": 0,
                                "pretrained": False, "teacher_episodes": 0, "teacher_actions": 0}
    state = checkpoint_to_resume(run_dir) if resume is not None else None
    if state is not None:
        learner.online.load_state_dict(state["model"])
        learner.target.load_state_dict(state["target"])
        learner.optimizer.load_state_dict(state["optimizer"])
        # checkpoints from before the teacher counts start them at 0
        counters.update({key: state.get(key, value) for key, value in counters.items()})
        rng = np.random.default_rng([config.seed, counters["env_steps"]])
        log.info("resuming %s at env step %d", run_dir, counters["env_steps"])
    elif config.init_checkpoint:
        init = load_checkpoint(config.init_checkpoint)
        card = PolicyCard.from_state(init, config.init_checkpoint)
        if card.net != config.net or card.obs_shape != obs_shape:
            raise PolicyMismatch(f"{config.init_checkpoint} holds a {card.net} net on {list(card.obs_shape)} frames, "
                                 f"not {config.net} on {list(obs_shape)}")
        learner.online.load_state_dict(init["model"])
        learner.sync_target()

    metrics = MetricsLog(run_dir, METRIC_FIELDS, tags={"td_loss": "losses/td_loss", "margin_loss": "losses/margin_loss",
                                                       "q_mean": "losses/q_values"},
                         keep_through=None if resume is None else counters["env_steps"] if state else -1)
    demos = collect_demo_buffer(config, frame_shape) if config.algo == "dqfd" else None
    if demos is not None and not counters["pretrained"]:
        for update in tqdm(range(config.pretrain_updates), desc="dqfd pre-training", disable=not progress):
            stats = learner.update(None, demos, rng)
            if (update + 1) % config.target_every == 0:
                learner.sync_target()
        learner.sync_target()
        counters["pretrained"] = True
        metrics.log(0, **stats)

    replay = ReplayBuffer(config.buffer_size, frame_shape, n_envs=config.n_envs, frame_stack=config.frame_stack,
                          gamma=config.gamma)
    behaviour = BehaviourPolicy(config.n_envs, n_actions, rng)
    seeds = [config.seed * 1_000 + counters["episodes"] + env for env in range(config.n_envs)]
    observations, infos = envs.reset(seed=seeds)
    replay.reset(observations)
    alpha = _alpha(config, counters["env_steps"])
    for env in range(config.n_envs):
        counters["teacher_episodes"] += behaviour.start_episode(env, alpha)
    returns, lengths = np.zeros(config.n_envs), np.zeros(config.n_envs, dtype=np.int64)
    resetting = np.zeros(config.n_envs, dtype=bool)
    refill_until = counters["env_steps"] + config.learning_starts
    stats: dict[str, float] = {}
    bar = tqdm(total=config.steps, initial=counters["env_steps"], desc=f"{config.algo} {config.task}", unit="step",
               disable=not progress)
    clock, clock_steps = time.perf_counter(), counters["env_steps"]
    try:
        while counters["env_steps"] < config.steps:
            step = counters["env_steps"]
            epsilon = linear_schedule(config.epsilon_start, config.epsilon_end, config.exploration_steps, step)
            states = np.stack([replay.stacked_observation(env) for env in range(config.n_envs)])
            with torch.no_grad():
                q_values = learner.online(torch.from_numpy(states)).numpy()
            # the teacher answers -1 where no move is optimal (the grid's target, an episode's end);
            # only Algorithm 2's envs are privileged, the other variants never follow a teacher
            teacher_actions = np.maximum(np.asarray(infos.get("teacher_action", np.zeros(config.n_envs)), dtype=np.int64), 0)
            actions, from_teacher = behaviour.act(q_values, teacher_actions, epsilon)
            if isinstance(envs, gym.vector.AsyncVectorEnv):
                envs.step_async(actions)  # the update below runs while the envs step in their process
            if step >= refill_until and step >= config.learning_starts:
                for _ in range(_due(step, config.n_envs, config.train_every)):
                    stats = learner.update(replay, demos, rng)
                    counters["updates"] += 1
            if isinstance(envs, gym.vector.AsyncVectorEnv):
                observations, rewards, terminated, truncated, infos = envs.step_wait()
            else:
                observations, rewards, terminated, truncated, infos = envs.step(actions)
            replay.add(observations, actions, rewards, terminated, truncated)
            counted = ~resetting
            counters["env_steps"] += int(counted.sum())
            counters["teacher_actions"] += int((counted & from_teacher).sum())
            returns += np.where(counted, rewards, 0.0)
            lengths += counted
            finished = counted & (terminated | truncated)
            for env in np.flatnonzero(finished):
                success = bool(infos["is_success"][env])
                metrics.log(counters["env_steps"], episode_return=float(returns[env]), episode_success=float(success),
                            episode_length=int(lengths[env]))
                counters["episodes"] += 1
                returns[env], lengths[env] = 0.0, 0
                counters["teacher_episodes"] += behaviour.start_episode(env, _alpha(config, counters["env_steps"]))
            resetting = finished
            new_step = counters["env_steps"]
            if new_step // config.target_every > step // config.target_every:
                learner.sync_target()
            bar.update(new_step - step)
            if new_step // config.log_every > step // config.log_every:
                sps = (new_step - clock_steps) / (time.perf_counter() - clock)
                metrics.log(new_step, sps=sps, epsilon=epsilon, alpha=_alpha(config, new_step),
                            teacher_episodes=counters["teacher_episodes"], teacher_actions=counters["teacher_actions"], **stats)
                bar.set_postfix(eps=f"{epsilon:.2f}", sps=f"{sps:.0f}", score=counters["test_score"])
            if new_step // config.epoch_steps > step // config.epoch_steps or new_step >= config.steps:
                counters["epoch"] += 1
                results = test_phase(learner.online, test_env, counters["epoch"], config.test_episodes)
                mean_return = float(np.mean([e.score for e in results]))
                success = float(np.mean([e.success for e in results]))
                counters["test_score"] += sum(e.success for e in results)
                metrics.log(new_step, epoch=counters["epoch"], test_return=mean_return, test_success=success,
                            test_score=counters["test_score"])
                save_checkpoint(run_dir / "checkpoints" / "last.pt", **_checkpoint(config, learner, counters, action_names))
                clock, clock_steps = time.perf_counter(), new_step
    finally:
        bar.close()
        metrics.close()
        envs.close()
        test_env.close()
    return run_dir


def _alpha(config: DQNConfig, step: int) -> float:
    """Algorithm 2's probability of a teacher-guided episode (0 for the other variants)."""
    if config.algo != "dqn_demos":
        return 0.0
    return linear_schedule(config.alpha_start, config.alpha_end, config.alpha_steps, step)


def _due(step: int, n_envs: int, every: int) -> int:
    """Updates owed when ``n_envs`` env steps follow ``step``: one per ``every`` env steps."""
    return (step + n_envs) // every - step // every
