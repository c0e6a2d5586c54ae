"""A3C across the nodes of a Ray cluster (issue #23): the asynchronous updates of Mnih et al., with
the actor-learners in Ray actors and the weights in this process.

Each actor holds an :class:`~navsuite.learn.a3c.ActorLearner` (its envs, built in the actor; its
network copy; its random state) and turns weights into a gradient: a rollout of ``n_steps``
decisions per env and the A3C loss over them. The learner — this process — applies each gradient
as it arrives, one Adam step, and starts that actor's next rollout from the weights it last put
into Ray's object store, which every node reads: after every update by default, after every
``publish_every``-th to spare transfers. No actor waits for another: a gradient is computed on
weights a few updates old, as in Hogwild, and applied in arrival order (the asynchronous A3C of
the paper, not a synchronous A2C that would average the actors' gradients). Budget, pauses for
the test phases, checkpoints and resuming are :func:`~navsuite.learn.a3c.train_a3c`'s, as for the
local engine.
"""
from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from navsuite import cluster
from navsuite.learn.a3c import (ActorCritic, ActorLearner, Gradient, SharedAdam, apply_gradient, next_limit,
                                pretraining_at)
from navsuite.learn.configs import A3CConfig

log = logging.getLogger(__name__)


class _RemoteLearner(ActorLearner):
    """An :class:`ActorLearner` in a Ray actor (its envs and GL contexts the actor process's own),
    in the driver's working directory where the node has it, trading flat weights for a flat
    gradient."""

    def __init__(self, config: A3CConfig, process: int, obs_shape: tuple[int, ...], n_actions: int,
                 demos: tuple | None, start_steps: int) -> None:
        cluster.enter_driver_directory()
        super().__init__(config, process, obs_shape, n_actions, demos, start_steps)
        self.version: int | None = None
        """The learner's update count when the weights in ``local`` were published; None in a
        new actor, and in one Ray restarted after its process died."""

    def node(self) -> str:
        """The id of the cluster node this actor runs on."""
        import ray

        return ray.get_runtime_context().get_node_id()

    def flat_gradient(self, published: tuple[int, list[Any]], step: int, pretraining: bool) -> tuple[Gradient, list[bool], np.ndarray]:
        """:meth:`ActorLearner.gradient` from the latest ``published`` weights: ``(version, [ref])``,
        a flat array (:func:`flatten`) in the object store, fetched only when this actor's
        copy is of another version (the reference comes in a list, which Ray does not resolve
        before the call). The gradient comes back flat too, with which parameters have one."""
        import ray

        version, (reference,) = published
        weights = None
        if version != self.version:
            weights = dict(zip(self.local.state_dict(), unflatten(ray.get(reference), self.local.state_dict().values())))
            self.version = version
        gradient = self.gradient(weights, step, pretraining)
        present = [grad is not None for grad in gradient.grads]
        return replace(gradient, grads=[]), present, flatten(grad for grad in gradient.grads if grad is not None)


def flatten(tensors: Iterable[torch.Tensor]) -> np.ndarray:
    """One float32 array of ``tensors`` end to end: what crosses the object store. Ray reads a numpy
    array in place from a node's store; a list of tensors would be pickled, tensor by tensor."""
    return torch.cat([tensor.detach().reshape(-1) for tensor in tensors]).numpy()


def unflatten(flat: np.ndarray, like: Iterable[torch.Tensor]) -> list[torch.Tensor]:
    """Tensors shaped as ``like`` from :func:`flatten`'s array (copied: the store's is read-only)."""
    flat = torch.from_numpy(np.array(flat))
    tensors, offset = [], 0
    for tensor in like:
        tensors.append(flat[offset:offset + tensor.numel()].view_as(tensor))
        offset += tensor.numel()
    return tensors


QUEUED = 2
"""Rollouts queued on each actor: while this process applies an actor's gradient and sends it
weights, the actor is already computing its next one instead of waiting idle for that round trip.
The queued rollout starts from
the weights as they were when it was queued, one update of that actor older: A3C's gradients are
stale by design, by about one update per actor under Hogwild, here by about two."""


class RayEngine:
    """``config.processes`` Ray actors computing gradients, applied here in arrival order."""

    def __init__(self, config: A3CConfig, model: ActorCritic, optimizer: SharedAdam, demos: tuple | None,
                 state: dict[str, Any]) -> None:
        self.ray = cluster.connect()
        self.config, self.model, self.optimizer = config, model, optimizer
        self.steps, self.updates, self.policy_updates = state["env_steps"], state["updates"], state["policy_updates"]
        self.limit = next_limit(config, self.steps)
        learner = self.ray.remote(**cluster.actor_options(self.ray, config.processes))(_RemoteLearner)
        demos_ref = self.ray.put(demos) if demos is not None else None
        self.actors = [learner.remote(config, rank, model.policy.obs_shape, model.policy.n_actions, demos_ref,
                                      self.steps) for rank in range(config.processes)]
        self.in_flight: dict[Any, tuple[int, bool]] = {}
        """Each outstanding gradient call: its actor and whether it pre-trains the value head."""
        self.published: tuple[int, Any] | None = None
        """The update count of the weights last put into the object store, and their reference."""
        self.publications = 0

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

    def _submit(self, rank: int) -> None:
        """Start actor ``rank``'s next rollout, if the budget and the epoch limit allow one."""
        if self.steps >= min(self.limit, self.config.steps):
            return
        if self.published is None or self.updates - self.published[0] >= self.config.publish_every:
            self.published = (self.updates, self.ray.put(flatten(self.model.state_dict().values())))
            self.publications += 1
        version, weights = self.published
        pretraining = pretraining_at(self.config, self.updates, self.steps)
        reference = self.actors[rank].flat_gradient.remote((version, [weights]), self.steps, pretraining)
        self.in_flight[reference] = (rank, pretraining)

    def poll(self, episodes: list, updates: list, timeout: float) -> None:
        if not self.in_flight:
            return
        ready, _ = self.ray.wait(list(self.in_flight), num_returns=1, timeout=timeout)
        if ready:
            ready, _ = self.ray.wait(list(self.in_flight), num_returns=len(self.in_flight), timeout=0)
        for reference in ready:
            rank, _ = self.in_flight.pop(reference)
            try:
                gradient, present, flat = self.ray.get(reference)
            except self.ray.exceptions.RayError as error:
                raise RuntimeError(f"A3C actor {rank} failed:\n{error}") from None
            grads = iter(unflatten(flat, [param for param, has in zip(self.model.parameters(), present) if has]))
            apply_gradient(self.model, self.optimizer, replace(gradient, grads=[next(grads) if has else None for has in present]))
            self.steps += gradient.frames
            self.updates += 1
            self.policy_updates += not gradient.pretraining
            episodes.extend(gradient.episodes)
            updates.append(gradient.losses)
            self._submit(rank)

    def progress(self) -> tuple[int, bool, int]:
        return self.steps, not self.in_flight, self.limit

    def counters(self) -> dict[str, int]:
        return {"updates": self.updates, "policy_updates": self.policy_updates}

    def set_limit(self, limit: int) -> None:
        self.limit = limit
        self._fill()

    def finished(self) -> bool:
        return not self.in_flight and self.steps >= self.config.steps

    def close(self) -> None:
        log.info("A3C on Ray: %d updates, weights published %d times", self.updates, self.publications)
        for actor in self.actors:
            self.ray.kill(actor, no_restart=True)
