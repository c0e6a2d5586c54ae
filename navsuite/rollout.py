"""The rollout layer: how every part of navsuite builds envs and plays episodes in them.

Demonstrations, active-learning rounds, evaluation, videos, the RL test phases and the failure
analyses all run episodes the same way, through three pieces:

- :class:`EnvFactory` — *which* env: a task, its options and, optionally, the ``navsuite serve``
  server that runs it (``remote="HOST:PORT"``). Frozen and picklable, so worker processes build
  their own envs (a GL context does not survive a fork or a pickle) from the same description.
- :class:`Policy` — *who acts*: ``act(observations, infos, slots)`` on a batch of envs at once,
  so a network chooses all their actions in one forward pass. A policy that reads the teacher's
  action says so (``privileged``), and only then do its envs compute it.
- :func:`run_batch` / :func:`run_episode` / :func:`episode_stream` — *how*: episodes side by
  side in one process, spread over worker processes, or over Ray actors on a cluster
  (``NAVSUITE_RAY``, :mod:`navsuite.cluster`), returned in seed order whatever the number of
  workers or the backend, so a result depends only on the seeds (and a stopped stream resumes by
  starting at the next seed).

No torch here: policies that hold a network live in ``navsuite.learn``; this module only calls
them. Layers: sim ← tasks ← envs ← rollout ← learn / eval / data ← cli / experiments.
"""
from __future__ import annotations

import itertools
import logging
import multiprocessing as mp
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium
import numpy as np

from navsuite import cluster
from navsuite.envs.registration import make_env, task_spec
from navsuite.envs.wrappers import stack_frames

logger = logging.getLogger(__name__)

# -- which env ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class EnvFactory:
    """A task, its env options and where it runs; :meth:`make` builds one env.

    ``env_kwargs`` are :func:`~navsuite.envs.registration.make_env`'s options (``frame_stack``,
    ``action_repeat``, ``max_episode_steps``, ``teacher`` …). With ``remote="HOST:PORT"`` the env is
    a client of ``python -m navsuite serve`` there; frames are stacked on this side, because the
    server sends single frames."""

    task: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    remote: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "task", task_spec(self.task).slug)
        if not isinstance(self.env_kwargs, Mapping):
            raise ValueError(f"env_kwargs must be a mapping, got {type(self.env_kwargs).__name__}")
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))
        if self.remote is not None:
            from navsuite.remote.client import parse_address

            parse_address(self.remote)

    def make(self, **overrides: Any) -> gymnasium.Env:
        """A new env with ``overrides`` merged over ``env_kwargs`` (``render_mode``,
        ``privileged`` and the time limit are typical overrides)."""
        kwargs = {**self.env_kwargs, **overrides}
        if self.remote is None:
            return make_env(self.task, **kwargs)
        from navsuite.remote.client import make_remote_env

        frames = kwargs.pop("frame_stack", 1)
        return stack_frames(make_remote_env(self.remote, self.task, **kwargs), frames)


def action_count(factory: EnvFactory) -> int:
    """How many actions the factory's envs have (builds one env, renders nothing)."""
    env = factory.make()
    try:
        return int(env.action_space.n)
    finally:
        env.close()


# -- who acts -----------------------------------------------------------------------------------


class Policy(Protocol):
    """Chooses the actions of a batch of envs.

    ``act`` gets the batch's observations ``(B, H, W, C)``, their infos and ``slots`` (which env of
    the runner each row comes from, so per-episode state stays with its env) and returns ``(B,)``
    integer actions. ``begin_episode(slot, seed)`` is called before an env's episode and
    ``end_episode(slot)`` after it; what the latter returns lands in :attr:`Episode.extras`.
    ``privileged`` is True when ``act`` reads ``info["teacher_action"]``."""

    privileged: bool

    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray: ...

    def begin_episode(self, slot: int, seed: int) -> None: ...

    def end_episode(self, slot: int) -> dict[str, Any]: ...


class PolicyBase:
    """Defaults for the episode hooks of :class:`Policy`: nothing to prepare, nothing to report."""

    privileged: bool = False

    def begin_episode(self, slot: int, seed: int) -> None:
        return None

    def end_episode(self, slot: int) -> dict[str, Any]:
        return {}


class TeacherPolicy(PolicyBase):
    """The task's privileged teacher: the action the env puts in ``info["teacher_action"]``."""

    privileged = True

    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray:
        return np.array([info["teacher_action"] for info in infos], dtype=np.int64)


class SeededPolicy(PolicyBase):
    """A policy that draws from a generator per episode, seeded by (``seed``, episode seed): an
    episode's draws do not depend on which worker or batch it ran in."""

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)
        self._rngs: dict[int, np.random.Generator] = {}

    def begin_episode(self, slot: int, seed: int) -> None:
        self._rngs[slot] = np.random.default_rng([self.seed, seed])


class RandomPolicy(SeededPolicy):
    """Uniform random actions, from the episode's generator (:class:`SeededPolicy`)."""

    def __init__(self, n_actions: int, seed: int = 0) -> None:
        super().__init__(seed)
        self.n_actions = int(n_actions)

    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray:
        return np.array([self._rngs[slot].integers(self.n_actions) for slot in slots], dtype=np.int64)


class NoisyTeacherPolicy(RandomPolicy):
    """The teacher, but with probability ``noise`` at each step a uniformly random action instead
    (DART, Laskey et al. 2017): demonstrations that also visit the states a student drifts into,
    each still labelled with the teacher's action for it (the env's ``info["teacher_action"]``, which
    :class:`Episode` records apart from the action taken). The draws come from
    :class:`RandomPolicy`'s generator of the episode, so an episode does not depend on the worker
    or batch it ran in."""

    privileged = True

    def __init__(self, n_actions: int, noise: float, seed: int = 0) -> None:
        if not 0.0 <= noise <= 1.0:
            raise ValueError(f"noise must be a probability in [0, 1], got {noise!r}")
        super().__init__(n_actions, seed)
        self.noise = float(noise)

    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray:
        actions = []
        for info, slot in zip(infos, slots):
            rng = self._rngs[slot]
            random_action = int(rng.integers(self.n_actions))  # drawn every step: the stream is fixed
            actions.append(random_action if rng.random() < self.noise else int(info["teacher_action"]))
        return np.array(actions, dtype=np.int64)


PolicyFactory = Callable[[], Policy]
"""A picklable callable that builds a policy in the process that will use it (a class, or a
``functools.partial`` of one)."""


# -- what happened ------------------------------------------------------------------------------


@dataclass
class Episode:
    """One episode: its outcome, the step (1-based) of every event and, when recorded, what was seen.

    ``steps`` counts decisions (env steps); ``frames`` counts physics actions, which differ under
    ``action_repeat``."""

    seed: int
    steps: int = 0
    frames: int = 0
    end: str = "truncated"
    """``success``, ``failure`` (terminated without success) or ``truncated`` (time limit)."""
    rewards: list[tuple[int, float]] = field(default_factory=list)
    """(step, reward) for every non-zero reward."""
    eaten: list[int] = field(default_factory=list)
    """Steps at which a disk was eaten (eat_all_disks)."""
    observations: np.ndarray | None = None
    """With ``record=True``: ``(steps + 1, H, W, C)``, every observation, the last one included."""
    actions: np.ndarray | None = None
    """With ``record=True``: ``(steps,)`` the actions taken."""
    teacher_actions: np.ndarray | None = None
    """With ``record=True`` in a privileged env: ``(steps + 1,)`` the teacher's action for each
    observation (``-1`` where none is optimal, e.g. on the grid's target)."""
    auxiliary_targets: np.ndarray | None = None
    """With ``record=True`` in a privileged env of a task that defines them: ``(steps + 1, K)``
    the task's auxiliary targets for each observation (``info["auxiliary_targets"]``)."""
    extras: dict[str, Any] = field(default_factory=dict)
    """What the policy's ``end_episode`` reported."""
    final_info: dict[str, Any] = field(default_factory=dict)
    """The ``info`` of the episode's last step (Gymnasium's vector envs call it the same): what
    the env said of the state the episode ended in, which no policy call sees."""

    @property
    def success(self) -> bool:
        return self.end == "success"

    @property
    def score(self) -> float:
        """Sum of rewards (MASH's score)."""
        return float(sum(reward for _, reward in self.rewards))

    @property
    def disks_eaten(self) -> int:
        return len(self.eaten)

    def trace(self) -> dict[str, Any]:
        """The JSON-friendly summary evaluation reports store per episode."""
        return {"seed": self.seed, "steps": self.steps, "end": self.end, "rewards": [list(r) for r in self.rewards],
                "eaten": list(self.eaten)}


class _Recorder:
    """Observations, actions and teacher labels of one episode, kept only when asked for."""

    def __init__(self) -> None:
        self.observations: list[np.ndarray] = []
        self.actions: list[int] = []
        self.teacher: list[int] = []
        self.auxiliary: list[tuple[int, ...]] = []

    def see(self, observation: np.ndarray, info: dict[str, Any]) -> None:
        self.observations.append(np.array(observation, copy=True))
        if "teacher_action" in info:
            self.teacher.append(int(info["teacher_action"]))
        if "auxiliary_targets" in info:
            self.auxiliary.append(tuple(info["auxiliary_targets"]))

    def fill(self, episode: Episode) -> None:
        episode.observations = np.stack(self.observations)
        episode.actions = np.asarray(self.actions, dtype=np.int64)
        if len(self.teacher) == len(self.observations):
            episode.teacher_actions = np.asarray(self.teacher, dtype=np.int64)
        if self.auxiliary and len(self.auxiliary) == len(self.observations):
            episode.auxiliary_targets = np.asarray(self.auxiliary, dtype=np.int64)


# -- how: in this process -----------------------------------------------------------------------


def run_batch(envs: Sequence[gymnasium.Env], policy: Policy, seeds: Sequence[int], *, record: bool = False) -> list[Episode]:
    """One episode per seed, ``envs[i]`` playing ``seeds[i]``, side by side: each step, the policy
    acts for every env still running in one call. Needs ``len(seeds) <= len(envs)``."""
    if len(seeds) > len(envs):
        raise ValueError(f"{len(seeds)} seeds for {len(envs)} envs")
    episodes = [Episode(int(seed)) for seed in seeds]
    recorders = [_Recorder() if record else None for _ in seeds]
    observations: list[Any] = [None] * len(seeds)
    infos: list[Any] = [None] * len(seeds)
    for slot, seed in enumerate(seeds):
        policy.begin_episode(slot, int(seed))
        observations[slot], infos[slot] = envs[slot].reset(seed=int(seed))
        if recorders[slot]:
            recorders[slot].see(observations[slot], infos[slot])
    live = list(range(len(seeds)))
    while live:
        actions = policy.act(np.stack([observations[i] for i in live]), [infos[i] for i in live], live)
        still_live = []
        for slot, action in zip(live, np.asarray(actions).tolist()):
            observation, reward, terminated, truncated, info = envs[slot].step(action)
            episode = episodes[slot]
            episode.steps += 1
            episode.frames += int(info.get("frames", 1))
            if reward:
                episode.rewards.append((episode.steps, float(reward)))
            if info.get("disks_eaten", 0) > len(episode.eaten):
                episode.eaten.extend([episode.steps] * (info["disks_eaten"] - len(episode.eaten)))
            if recorders[slot]:
                recorders[slot].actions.append(int(action))
                recorders[slot].see(observation, info)
            if terminated:
                episode.end = "success" if info["is_success"] else "failure"
            if terminated or truncated:
                episode.final_info = info
                continue
            observations[slot], infos[slot] = observation, info
            still_live.append(slot)
        live = still_live
    for slot, episode in enumerate(episodes):
        episode.extras = policy.end_episode(slot)
        if recorders[slot]:
            recorders[slot].fill(episode)
    return episodes


def run_episode(env: gymnasium.Env, policy: Policy, seed: int, *, record: bool = False) -> Episode:
    """One episode of ``policy`` in ``env`` from ``reset(seed=seed)``."""
    return run_batch([env], policy, [seed], record=record)[0]


# -- how: over worker processes -----------------------------------------------------------------

_LOOKAHEAD_PER_WORKER = 2
"""Chunks queued per worker: enough to keep every worker busy, few enough to waste little work
when the consumer stops early and the pool is terminated."""


class _Runner:
    """A process's envs and policy, built where they are used (GL contexts are per process)."""

    def __init__(self, factory: EnvFactory, policy_factory: PolicyFactory, envs: int, record: bool) -> None:
        self.policy = policy_factory()
        self.envs = [factory.make(privileged=bool(self.policy.privileged)) for _ in range(envs)]
        self.record = record

    def run(self, seeds: Sequence[int]) -> list[Episode]:
        return run_batch(self.envs, self.policy, seeds, record=self.record)

    def close(self) -> None:
        for env in self.envs:
            env.close()


_worker_setup: tuple[EnvFactory, PolicyFactory, int, bool] | None = None
_runner: _Runner | None = None


def _init_worker(factory: EnvFactory, policy_factory: PolicyFactory, envs: int, record: bool) -> None:
    """Keeps the worker's setup; the runner is built by its first chunk, so an error building it
    (a bad task, a checkpoint that will not load) reaches the consumer as that chunk's exception
    instead of breaking the pool."""
    global _worker_setup
    _worker_setup = (factory, policy_factory, envs, record)


def _run_chunk(seeds: list[int]) -> list[Episode]:
    global _runner
    if _runner is None:
        assert _worker_setup is not None, "worker not initialised"
        _runner = _Runner(*_worker_setup)
    return _runner.run(seeds)


def _chunks(seeds: Iterable[int], size: int) -> Iterator[list[int]]:
    iterator = iter(seeds)
    while chunk := list(itertools.islice(iterator, size)):
        yield chunk


def episode_stream(
    factory: EnvFactory,
    policy_factory: PolicyFactory,
    seeds: Iterable[int],
    *,
    workers: int = 1,
    envs_per_worker: int = 1,
    record: bool = False,
) -> Iterator[Episode]:
    """Episodes of the policy on ``seeds`` (finite or endless, e.g. ``itertools.count(s)``), in
    seed order.

    ``workers`` > 1 spreads chunks of ``envs_per_worker`` consecutive seeds over independent spawn
    processes, each with its own envs and policy, keeping a bounded window of chunks queued (an
    endless stream is never queued at once). Closing the iterator early shuts the pool down once
    the chunks already running end, dropping their episodes; because an episode depends only on
    its seed, a consumer that stopped resumes by passing the seeds it has not consumed. A worker's
    exception is raised here; a worker process that dies has its chunks played again
    (:func:`_pool_stream`).

    With ``NAVSUITE_RAY`` set the chunks go to ``workers`` Ray actors instead, chunked and ordered
    the same way, so the episodes are the same ones (:func:`_ray_stream`)."""
    for name, value in (("workers", workers), ("envs_per_worker", envs_per_worker)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    chunks = _chunks(seeds, envs_per_worker)
    if cluster.ray_address() is not None:
        yield from _ray_stream(factory, policy_factory, chunks, workers, envs_per_worker, record)
        return
    if workers == 1:
        runner = _Runner(factory, policy_factory, envs_per_worker, record)
        try:
            for chunk in chunks:
                yield from runner.run(chunk)
        finally:
            runner.close()
        return
    yield from _pool_stream(factory, policy_factory, chunks, workers, envs_per_worker, record)


_POOL_RESTARTS = 2
"""Times a stream replaces its pool after a worker process died (killed, out of memory, a crash in
native code) before it gives up: the chunks in flight are played again on fresh workers."""


def _pool_stream(factory: EnvFactory, policy_factory: PolicyFactory, chunks: Iterator[list[int]], workers: int,
                 envs_per_worker: int, record: bool) -> Iterator[Episode]:
    """:func:`episode_stream` on ``workers`` spawn processes: a bounded window of chunks in
    flight, results taken in chunk order.

    A :class:`~concurrent.futures.ProcessPoolExecutor` rather than :class:`multiprocessing.pool.Pool`:
    a pool whose worker dies loses that worker's task and waits for it forever, and terminating a
    pool early (as every stream closed before its seeds run out does) can deadlock on the queue's
    lock (CPython issues 66587, 73945 and 78178); a CI run hung 600 s that way. The executor
    reports a dead worker as :class:`~concurrent.futures.process.BrokenProcessPool`; the stream
    then plays the unfinished chunks again on a fresh pool, so, as on Ray, an episode depends only
    on its seed and none is lost or doubled."""
    context = mp.get_context("spawn")
    initargs = (factory, policy_factory, envs_per_worker, record)
    pending: deque[list[int]] = deque(itertools.islice(chunks, _LOOKAHEAD_PER_WORKER * workers))
    restarts = 0
    while pending:
        executor = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker, initargs=initargs)
        try:
            window = deque(executor.submit(_run_chunk, chunk) for chunk in pending)
            while window:
                episodes = window[0].result()
                window.popleft()
                pending.popleft()
                for chunk in itertools.islice(chunks, 1):
                    pending.append(chunk)
                    window.append(executor.submit(_run_chunk, chunk))
                yield from episodes
        except BrokenProcessPool:
            restarts += 1
            if restarts > _POOL_RESTARTS:
                raise
            logger.warning("a rollout worker died; playing seeds %s again on a fresh pool (restart %d of %d)",
                           pending[0][0], restarts, _POOL_RESTARTS)
        finally:
            executor.shutdown(wait=True, cancel_futures=True)


# -- how: over Ray actors -----------------------------------------------------------------------


class _ActorRunner(_Runner):
    """A :class:`_Runner` in a Ray actor: its envs, GL contexts included, are built in the actor's
    process, in the driver's working directory where the node has it. Ray restarts a killed actor
    and runs its interrupted chunks again (:func:`navsuite.cluster.actor_options`): the rebuilt
    envs play those seeds as the first ones would have, so no episode is lost and, as each chunk's
    result is taken once, none doubled."""

    def __init__(self, factory: EnvFactory, policy_factory: PolicyFactory, envs: int, record: bool) -> None:
        cluster.enter_driver_directory()
        super().__init__(factory, policy_factory, envs, record)


def _ray_stream(factory: EnvFactory, policy_factory: PolicyFactory, chunks: Iterator[list[int]], workers: int,
                envs_per_worker: int, record: bool) -> Iterator[Episode]:
    """:func:`episode_stream` on ``workers`` actors of the ``NAVSUITE_RAY`` cluster: the same
    bounded window of chunks, each sent to the actor with the fewest chunks outstanding, results
    taken in chunk order. Closing the stream kills the actors."""
    ray = cluster.connect()
    runner = ray.remote(**cluster.actor_options(ray, workers))(_ActorRunner)
    actors = [runner.remote(factory, policy_factory, envs_per_worker, record) for _ in range(workers)]
    outstanding = [0] * workers
    window: deque[tuple[Any, int]] = deque()

    def submit(chunk: list[int]) -> None:
        actor = min(range(workers), key=outstanding.__getitem__)
        outstanding[actor] += 1
        window.append((actors[actor].run.remote(chunk), actor))

    try:
        for chunk in itertools.islice(chunks, _LOOKAHEAD_PER_WORKER * workers):
            submit(chunk)
        while window:
            reference, actor = window.popleft()
            episodes = ray.get(reference)
            outstanding[actor] -= 1
            for chunk in itertools.islice(chunks, 1):
                submit(chunk)
            yield from episodes
    finally:
        for actor in actors:
            ray.kill(actor, no_restart=True)
