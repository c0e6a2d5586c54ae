"""A3C across the nodes of a Ray cluster (issue #23): the asynchronous updates of Mnih et al., with
the actor-learners in Ray actors and the order of the updates decided by this process.

Each actor holds an :class:`~navsuite.learn.a3c.ActorLearner` (its envs, built in the actor; its
network copy; its random state) and, beside it, a replica of the shared Adam. The learner — this
process — puts each actor's gradient in a log as it arrives. Every rollout call carries the log
entries its actor has not applied yet; the actor applies them, in the log's order, with the same
Adam, and then holds the run's weights and moments bit for bit
(:mod:`navsuite.learn.compact_gradient` says why the arithmetic agrees). So weights never travel,
only gradients, each in factored form (0.45-0.9 MB on the fast net, where weights or a dense
gradient take 8 MB), the way PyTorch's DDP replicas each run the optimizer on the gradients they
all receive — here asynchronously. This process's own copy follows without fetching gradients
during training: it takes a replica's state now and then, and applies the rest of the log itself
when nothing is in flight, before a test phase or a checkpoint reads it.

No actor waits for another: a gradient is computed on weights a few updates old, as in Hogwild,
and applied in arrival order (the asynchronous A3C of the paper, not a synchronous A2C that would
average the actors' gradients). A call rolls out twice (``A3CConfig.rollouts_per_call``), so that
Ray's cost per call is paid once for two updates. The price of replicas: each actor rebuilds a
gradient and runs an Adam step for every update of every actor (``replica_update_ms`` in
``experiments/results/bench_ray.json`` measures it; ``benchmarks/bench_ray.py`` regenerates it). A new
actor, or one Ray restarted after its process died, has no replica yet: it gets a snapshot of
this process's copy (24 MB), once, and the log since. Budget, pauses for the test phases,
checkpoints and resuming are :func:`~navsuite.learn.a3c.train_a3c`'s, as for the local engine.
"""
from __future__ import annotations

import hashlib
import logging
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from navsuite import cluster
from navsuite.learn.a3c import ActorCritic, ActorLearner, Gradient, SharedAdam, apply_gradient, next_limit
from navsuite.learn.compact_gradient import CompactGradient, LinearFactors, compress, expand
from navsuite.learn.configs import A3CConfig

log = logging.getLogger(__name__)

CatchUp = tuple[Any, ...]
"""The arguments that bring a replica up to the learner's updates, passed to an actor's call as
``snapshot_version, snapshot, first, *pending`` (:meth:`_RemoteLearner._catch_up`). They are
top-level arguments, which Ray fetches to the actor's node before the call runs, while the call
before it is still rolling out."""


def state_array(model: ActorCritic, optimizer: SharedAdam) -> np.ndarray:
    """The weights and every parameter's Adam moments and step count, end to end in one float32
    array: what a replica needs to apply the next update as the learner does."""
    params = list(model.parameters())
    pieces = [tensor.detach().reshape(-1) for tensor in model.state_dict().values()]
    pieces += [optimizer.state[param][key].reshape(-1) for key in ("exp_avg", "exp_avg_sq") for param in params]
    pieces.append(torch.stack([optimizer.state[param]["step"].reshape(()) for param in params]).float())
    return torch.cat(pieces).numpy()


def load_state_array(model: ActorCritic, optimizer: SharedAdam, flat: np.ndarray) -> None:
    """Make ``model`` and ``optimizer`` what :func:`state_array` recorded."""
    params = list(model.parameters())
    targets = list(model.state_dict().values())
    targets += [optimizer.state[param][key] for key in ("exp_avg", "exp_avg_sq") for param in params]
    if sum(target.numel() for target in targets) + len(params) != len(flat):
        raise ValueError(f"a state of {len(flat)} values does not fit this model and optimizer")
    values, offset = torch.from_numpy(np.array(flat)), 0
    with torch.no_grad():
        for target in targets:
            target.copy_(values[offset:offset + target.numel()].view_as(target))
            offset += target.numel()
        for param, step in zip(params, values[offset:]):
            optimizer.state[param]["step"].fill_(float(step))


def step_along(model: ActorCritic, optimizer: SharedAdam, gradient: CompactGradient) -> None:
    """One update of a replica (or of the learner's copy): rebuild ``gradient`` into the
    parameters' gradient tensors and step Adam."""
    apply_gradient(model, optimizer, expand(gradient, model.parameters(), reuse=True))


def state_digest(model: ActorCritic, optimizer: SharedAdam) -> str:
    return hashlib.sha256(state_array(model, optimizer).tobytes()).hexdigest()


class _RemoteLearner(ActorLearner):
    """An :class:`ActorLearner` in a Ray actor (its envs and GL contexts the actor process's own),
    in the driver's working directory where the node has it, with a replica of the learner's
    Adam: it applies the learner's log of gradients, then computes one of its own."""

    def __init__(self, config: A3CConfig, process: int, obs_shape: tuple[int, ...], n_actions: int,
                 demos: tuple | None, start_steps: int) -> None:
        cluster.enter_driver_directory()
        super().__init__(config, process, obs_shape, n_actions, demos, start_steps)
        self.optimizer = SharedAdam(self.local.parameters(), lr=config.lr)
        self.version: int | None = None
        """How many of the learner's updates the replica holds; None in a new actor, and in one
        Ray restarted after its process died."""

    def node(self) -> str:
        """The id of the cluster node this actor runs on."""
        import ray

        return ray.get_runtime_context().get_node_id()

    def update(self, step: int, rollouts: int,
               *catch_up: Any) -> tuple[list[tuple[Gradient, int]] | None, tuple[CompactGradient, ...] | None]:
        """Catch up (:meth:`_catch_up`), then roll out ``rollouts`` times from the replica's
        weights and return each update's record (without its gradient) with the size of its
        :class:`CompactGradient`, and the compact gradients (a separate object: the learner
        passes it on without fetching it). ``(None, None)`` when the replica cannot catch up:
        the actor lost it, and asks for a snapshot."""
        if not self._catch_up(*catch_up):
            return None, None
        records, batch = [], []
        for _ in range(rollouts):
            with LinearFactors(self.local) as factors:
                gradient = self.gradient(None, step)
            batch.append(compress(self.local.parameters(), factors, torch.tensor(gradient.clip)))
            records.append((replace(gradient, grads=[]), batch[-1].nbytes))
            step += gradient.frames
        return records, tuple(batch)

    def state(self, *catch_up: Any) -> np.ndarray | None:
        """Catch up, then the replica's :func:`state_array`; None if it cannot catch up."""
        return state_array(self.local, self.optimizer) if self._catch_up(*catch_up) else None

    def digest(self, *catch_up: Any) -> str | None:
        """Catch up, then the digest of the replica's weights and moments (:func:`state_digest`);
        None if it cannot catch up."""
        return state_digest(self.local, self.optimizer) if self._catch_up(*catch_up) else None

    def _catch_up(self, snapshot_version: int | None, snapshot: np.ndarray | None, first: int,
                  *batches: tuple[CompactGradient, ...]) -> bool:
        """Load ``snapshot`` (the learner's state after ``snapshot_version`` updates) if the replica
        is older or missing, then apply the learner's updates ``first, first + 1, ...`` (in
        ``batches``, one per rollout call) that it has not applied. False if the replica is
        missing and no snapshot came."""
        if snapshot is not None and (self.version is None or self.version < snapshot_version):
            load_state_array(self.local, self.optimizer, snapshot)
            self.version = snapshot_version
        if self.version is None or self.version < first:
            return False
        pending = [compact for batch in batches for compact in batch]
        for compact in pending[self.version - first:]:
            step_along(self.local, self.optimizer, compact)
        self.version = first + len(pending)
        return True


QUEUED = 2
"""Calls queued on each actor: while this process handles an actor's updates, the actor is
already computing its next ones instead of waiting idle for that round trip. The queued call
starts from the updates applied when it was queued, one call of that actor older: A3C's
gradients are stale by design, by about one update per actor under Hogwild, here by a few."""

SYNC_EVERY = 64
"""Updates after which this process takes the weights and moments from an actor's replica (24 MB
on the fast net, without waiting for them), so that the log it keeps for a restarted actor, and
for its own catching up, stays this short (a few tens of MB in the object store)."""


class RayEngine:
    """``config.processes`` Ray actors computing gradients, ordered here and applied in that order
    by every actor's replica; this process's own copy follows them (module docstring)."""

    def __init__(self, config: A3CConfig, model: ActorCritic, optimizer: SharedAdam, demos: tuple | None,
                 state: dict[str, Any]) -> None:
        self.ray = cluster.connect()
        self.config, self.model, self.optimizer = config, model, optimizer
        self.steps, self.updates = state["env_steps"], state["updates"]
        self.limit = next_limit(config, self.steps)
        learner = self.ray.remote(**cluster.actor_options(self.ray, config.processes))(_RemoteLearner)
        demos_ref = self.ray.put(demos) if demos is not None else None
        self.actors = [learner.remote(config, rank, model.policy.obs_shape, model.policy.n_actions, demos_ref,
                                      self.steps) for rank in range(config.processes)]
        self.in_flight: dict[Any, tuple[int, Any]] = {}
        """Each outstanding rollout: the reference of its record, mapped to its actor and the
        reference of its compact gradient."""
        self.held = self.updates
        """The updates ``model`` and ``optimizer`` hold. This process does not apply each update
        as it comes (the replicas do): it takes a replica's state every :data:`SYNC_EVERY`
        updates, and applies the rest of the log itself when no rollout is in flight, before a
        test phase, a checkpoint or the end reads the weights."""
        self.log: list[tuple[int, Any]] = []
        """The updates ``log_start``, ``log_start + 1``, ... that some replica, or this process, has
        yet to apply, one entry per rollout call: how many updates it made, and the reference to
        their compact gradients."""
        self.log_start = self.first_update = self.updates
        self.versions: list[int | None] = [None] * config.processes
        """The updates each actor's replica will hold once its queued calls have run; None
        while it has no replica (new, or restarted by Ray) and needs a snapshot."""
        self.snapshot: tuple[int, Any] | None = None
        """The last snapshot put for a replica-less actor: ``model``'s state at ``held``."""
        self.requested: tuple[int, int, Any] | None = None
        """A replica's state asked for and not yet taken: its version, its actor, its reference."""
        self.snapshots = 0
        self.gradient_bytes = 0

    def start(self) -> None:
        nodes = self.ray.get([actor.node.remote() for actor in self.actors])
        log.info("A3C on Ray: %d actor-learners on %d nodes", len(nodes), len(set(nodes)))
        self._fill()

    def _fill(self) -> None:
        """Queue rollouts until every actor has :data:`QUEUED` (as the budget and limit allow)."""
        queued = [rank for rank, _ in self.in_flight.values()]
        for rank in range(len(self.actors)):
            for _ in range(QUEUED - queued.count(rank)):
                self._submit(rank)

    def _catch_up_args(self, rank: int) -> CatchUp:
        """What actor ``rank`` needs to hold every update ordered so far: a snapshot if it has no
        replica, and the log entries from its version on. It will hold ``updates`` afterwards."""
        snapshot, first = None, self.versions[rank]
        if first is None:
            if self.snapshot is None or self.snapshot[0] != self.held:
                self.snapshot = (self.held, self.ray.put(state_array(self.model, self.optimizer)))
                self.snapshots += 1
            snapshot, first = self.snapshot, self.held
        pending = self._log_from(first)
        self.versions[rank] = self.updates
        self._trim()
        return (*(snapshot or (None, None)), first, *pending)

    def _log_from(self, update: int) -> list[Any]:
        """The log's references from update ``update`` on. Every replica, and this process, holds
        the updates of whole calls, so ``update`` starts an entry."""
        start, entry = self.log_start, 0
        while start < update:
            start += self.log[entry][0]
            entry += 1
        assert start == update, f"update {update} is inside a call's batch"
        return [reference for _, reference in self.log[entry:]]

    def _trim(self) -> None:
        """Drop the log entries that this process and every replica have applied."""
        oldest = min([self.held] + [version for version in self.versions if version is not None])
        while self.log and self.log_start + self.log[0][0] <= oldest:
            self.log_start += self.log.pop(0)[0]

    def _submit(self, rank: int) -> None:
        """Start actor ``rank``'s next rollout, if the budget and the epoch limit allow one."""
        if self.steps >= min(self.limit, self.config.steps):
            return
        records, batch = self.actors[rank].update.options(num_returns=2).remote(
            self.steps, self.config.rollouts_per_call, *self._catch_up_args(rank))
        self.in_flight[records] = (rank, batch)

    def poll(self, episodes: list, updates: list, timeout: float) -> None:
        if self.in_flight:
            ready, _ = self.ray.wait(list(self.in_flight), num_returns=1, timeout=timeout)
            if ready:
                ready, _ = self.ray.wait(list(self.in_flight), num_returns=len(self.in_flight), timeout=0)
            for reference in ready:
                rank, batch = self.in_flight.pop(reference)
                records = self._get(reference, rank)
                if records is None:  # restarted by Ray: its replica is gone
                    log.warning("A3C on Ray: actor %d lost its replica (restarted); sending it a snapshot", rank)
                    self.versions[rank] = None
                    self._submit(rank)
                    continue
                self.log.append((len(records), batch))
                for gradient, size in records:
                    self.gradient_bytes += size
                    self.steps += gradient.frames
                    self.updates += 1
                    episodes.extend(gradient.episodes)
                    updates.append(gradient.losses)
                self._submit(rank)
        self._follow()

    def _get(self, reference: Any, rank: int) -> Any:
        try:
            return self.ray.get(reference)
        except self.ray.exceptions.RayError as error:
            raise RuntimeError(f"A3C actor {rank} failed:\n{error}") from None

    def _follow(self) -> None:
        """Bring ``model`` forward: take a requested replica state once it is there, ask for the
        next one every :data:`SYNC_EVERY` updates, and with no rollout in flight apply what is left
        of the log here, so that the caller's test phase or checkpoint reads every update."""
        if self.requested is not None:
            version, rank, reference = self.requested
            if self.ray.wait([reference], timeout=0)[0]:
                self.requested = None
                state = self._get(reference, rank)
                if state is None:
                    self.versions[rank] = None
                elif version > self.held:
                    load_state_array(self.model, self.optimizer, state)
                    self.held = version
                    self._trim()
        if self.requested is None and self.updates - self.held >= SYNC_EVERY:
            rank = next((rank for rank, version in enumerate(self.versions) if version is not None), None)
            if rank is not None:
                version = self.updates
                self.requested = (version, rank, self.actors[rank].state.remote(*self._catch_up_args(rank)))
        if not self.in_flight and self.held < self.updates:
            for batch in self.ray.get(self._log_from(self.held)):
                for compact in batch:
                    step_along(self.model, self.optimizer, compact)
            self.held = self.updates
            self._trim()

    def progress(self) -> tuple[int, bool, int]:
        return self.steps, not self.in_flight, self.limit

    def counters(self) -> dict[str, int]:
        return {"updates": self.updates}

    def set_limit(self, limit: int) -> None:
        self.limit = limit
        self._fill()

    def finished(self) -> bool:
        return not self.in_flight and self.steps >= self.config.steps

    def replicas_in_step(self) -> int:
        """How many actors, once caught up, hold this process's weights and Adam moments bit for
        bit (call with no rollout in flight, when this process holds every update)."""
        digests = self.ray.get([actor.digest.remote(*self._catch_up_args(rank)) for rank, actor in enumerate(self.actors)])
        return digests.count(state_digest(self.model, self.optimizer))

    def close(self) -> None:
        if self.finished() and self.held == self.updates:
            log.info("A3C on Ray: %d of %d replicas hold the learner's weights and moments bit for bit",
                     self.replicas_in_step(), len(self.actors))
        updates = self.updates - self.first_update
        log.info("A3C on Ray: %d updates, %.0f kB of gradient per update, %d snapshots sent", updates,
                 self.gradient_bytes / max(updates, 1) / 1e3, self.snapshots)
        for actor in self.actors:
            self.ray.kill(actor, no_restart=True)
