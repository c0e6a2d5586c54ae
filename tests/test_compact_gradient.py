"""The Ray A3C engine's gradient path without Ray: factored gradients rebuild autograd's, and
replicas that apply the same compact gradients hold the learner's weights and Adam moments bit
for bit (:mod:`navsuite.learn.compact_gradient`, :mod:`navsuite.learn.a3c_ray`)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from navsuite.envs.registration import make_env
from navsuite.learn.a3c import A3CConfig, ActorCritic, ActorLearner, SharedAdam, apply_gradient
from navsuite.learn.a3c_ray import load_state_array, state_array, state_digest, step_along
from navsuite.learn.compact_gradient import (ABSENT, DENSE, CompactGradient, LinearFactors, clip_coefficient, compress,
                                             expand)
from navsuite.learn.nets import PolicyNet

SHAPE = (90, 120, 1)


def a3c_like_loss(model: ActorCritic, frames: torch.Tensor, demo_frames: torch.Tensor | None = None,
                  detach_trunk: bool = False) -> torch.Tensor:
    """A policy, value and entropy loss over ``frames``, plus a cross-entropy over a second forward
    pass (as the demonstration loss makes one), to backward through; ``detach_trunk`` leaves the
    layers below the heads out of the loss."""
    hidden = model.hidden(frames)
    hidden = hidden.detach() if detach_trunk else hidden
    logits, values = model.policy.head[2](hidden), model.value(hidden).squeeze(1)
    log_probs = F.log_softmax(logits, dim=1)
    loss = -log_probs[:, 0].mean() + values.pow(2).mean() + (log_probs.exp() * log_probs).sum(1).mean()
    if demo_frames is not None:
        loss = loss + F.cross_entropy(model.policy(demo_frames), torch.zeros(len(demo_frames), dtype=torch.long))
    return loss


def frames(count: int, seed: int) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).integers(0, 256, (count, *SHAPE), dtype=np.uint8))


@pytest.mark.parametrize("max_norm", [1e6, 1e-3])
def test_factored_gradient_rebuilds_autograds_clipped_gradient_in_fewer_bytes(max_norm):
    torch.manual_seed(0)
    model = ActorCritic(PolicyNet("fast", SHAPE, 5))
    with LinearFactors(model) as factors:
        with torch.no_grad():
            model(frames(3, 9))  # a rollout pass: no graph, nothing recorded
        a3c_like_loss(model, frames(20, 1), frames(8, 2)).backward()
    norm = nn.utils.clip_grad_norm_(model.parameters(), max_norm)
    coefficient = clip_coefficient(norm, max_norm)
    assert (coefficient < 1) == (max_norm < 1)
    compact = compress(model.parameters(), factors, coefficient)
    params = list(model.parameters())
    fc = [id(p) for p in params].index(id(model.policy.head[0].weight))
    assert compact.layout[fc] == 28  # the 20 segment rows and the 8 demonstration rows
    assert [code for i, code in enumerate(compact.layout) if i != fc] == [DENSE] * (len(params) - 1)
    others = sum(p.numel() for i, p in enumerate(params) if i != fc)
    assert compact.nbytes == 4 * (28 * (7488 + 256) + others) < 0.15 * 4 * sum(p.numel() for p in params)
    rebuilt = expand(compact, params)
    for param, grad in zip(params, rebuilt):
        torch.testing.assert_close(grad, param.grad, rtol=1e-5, atol=1e-9)
    for param, grad in zip(params, expand(compact, params, reuse=True)):  # into .grad, the same bits
        assert grad is param.grad
    assert all(torch.equal(fresh, param.grad) for fresh, param in zip(rebuilt, params))


def test_parameters_out_of_the_loss_send_no_gradient():
    model = ActorCritic(PolicyNet("fast", SHAPE, 5))
    with LinearFactors(model) as factors:
        a3c_like_loss(model, frames(5, 3), detach_trunk=True).backward()
    compact = compress(model.parameters(), factors, torch.tensor(1.0))
    trainable = {id(p) for p in model.value.parameters()} | {id(p) for p in model.policy.head[2].parameters()}
    assert [code != ABSENT for code in compact.layout] == [id(p) in trainable for p in model.parameters()]
    assert [grad is not None for grad in expand(compact, model.parameters())] == [code != ABSENT for code in compact.layout]


def test_a_compact_gradient_of_another_network_is_refused():
    model = ActorCritic(PolicyNet("fast", SHAPE, 5))
    wrong = CompactGradient(tuple([DENSE] * len(list(model.parameters()))), np.zeros(10, np.float32))
    with pytest.raises(ValueError, match="does not fit"):
        expand(wrong, model.parameters())
    with pytest.raises(ValueError, match="does not fit"):
        load_state_array(model, SharedAdam(model.parameters(), lr=1e-4), np.zeros(10, np.float32))


def test_replicas_fed_the_learners_log_hold_its_weights_and_moments_bit_for_bit():
    """Grid5 actor-learners compute gradients as Ray actors do (each from the weights as they are);
    the learner applies them in arrival order, and a replica started from a snapshot taken in the
    middle applies the rest of the log and ends in the learner's state, bit for bit."""
    config = A3CConfig(task="grid5", workers=2, processes=2, n_steps=10, max_grad_norm=0.5)
    env = make_env("grid5")
    shape, actions = env.observation_space.shape, int(env.action_space.n)
    env.close()
    actors = [ActorLearner(config, rank, shape, actions, None, 0) for rank in range(2)]
    learner, replica = (ActorCritic(PolicyNet(config.net, shape, actions)) for _ in range(2))
    learner_adam, replica_adam = SharedAdam(learner.parameters(), lr=1e-3), SharedAdam(replica.parameters(), lr=1e-3)
    log, snapshot, clipped = [], None, 0
    for update in range(12):
        actor = actors[update % 2]
        with LinearFactors(actor.local) as factors:
            gradient = actor.gradient(learner.state_dict(), 0)
        clipped += gradient.clip < 1
        log.append(compress(actor.local.parameters(), factors, torch.tensor(gradient.clip)))
        step_along(learner, learner_adam, log[-1])
        if update == 5:
            snapshot = state_array(learner, learner_adam)
    assert state_digest(replica, replica_adam) != state_digest(learner, learner_adam)
    load_state_array(replica, replica_adam, snapshot)
    for compact in log[6:]:
        step_along(replica, replica_adam, compact)
    assert clipped > 0, "no update was clipped: the test does not cover the clipping coefficient"
    assert state_digest(replica, replica_adam) == state_digest(learner, learner_adam)
    for actor in actors:
        actor.close()
