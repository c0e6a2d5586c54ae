"""The critic of an initialised A3C run, fitted to its initial policy before the first update
(issue #19).

``a3c_init`` copies an imitation policy into the actor; its value head is new. A critic that
starts far from the policy's values turns the first advantages into one sign: every sampled
action looks good (or bad), and the large value error is back-propagated into the trunk the
critic shares with the actor. The value head is linear on that trunk's hidden layer, so with the
trunk held fixed the best head for the initial policy is a least-squares problem with a closed
form: the discounted Monte-Carlo returns of the policy's own episodes, regressed on their hidden
activations.

This replaced value pre-training by gradient steps on the value head (trunk frozen), which did
not move it: at lr 1e-4 an Adam step moves a weight by about 1e-4, 10 % of a 250 000-frame budget
allowed about 30 of them on reach the flag, and the returns reach 10. The fit brings the mean
squared advantage of the initial policy's decisions from about 60 to 10-19 there. It did not stop
initialised runs from losing the policy now and then (README, Fig. 15): that is the actor's
updates, not the critic's start.
"""
from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F

from navsuite.learn.returns import n_step_returns
from navsuite.rollout import EnvFactory

if TYPE_CHECKING:
    from navsuite.learn.a3c import ActorCritic

log = logging.getLogger(__name__)

VALUE_FIT_SHARE = 0.1
"""The fit starts no episode once this share of the run's budget is spent: its frames count in the
budget, and the actor must keep most of it (gradient pre-training once took whole budgets)."""

RIDGE = 1e-3
"""Ridge penalty on the head's weights (not its bias), per sample and relative to the mean squared
activation: a hidden unit that is constant over the fit's few hundred decisions gets no weight
instead of an arbitrary one."""


@dataclass(frozen=True)
class ValueFit:
    """What a fit used and how well the head explains the returns (on the fit's own decisions)."""

    episodes: int
    decisions: int
    frames: int
    mean_return: float
    mse_before: float
    """Mean squared advantage of the fresh head: what the first updates would have seen."""
    mse_after: float
    r2: float
    """Share of the returns' variance the fitted head explains."""

    def as_dict(self) -> dict[str, float]:
        return {key: round(value, 4) if isinstance(value, float) else value for key, value in asdict(self).items()}


def episode_returns(rewards: list[float], gamma: float) -> np.ndarray:
    """Discounted return from each decision of one episode to its end: the episode is one
    segment that ends terminal, also when the time limit cut it (the fit is of what the policy
    gets within the limit)."""
    column = np.asarray(rewards, dtype=np.float64)[:, None]
    ended = np.zeros_like(column, dtype=bool)
    ended[-1] = True
    return n_step_returns(column, ended, np.full_like(column, np.nan), np.zeros(1), gamma)[:, 0]


def play(model: ActorCritic, factory: EnvFactory, episodes: int, max_frames: int, gamma: float,
         seed: int) -> tuple[torch.Tensor, torch.Tensor, int, int]:
    """Episodes of ``model``'s policy, actions sampled as the actor-learners sample them: the
    hidden activations of every decision, its discounted return to the episode's end (0 after a
    time-out: what the policy gets within the limit), the episodes and the env frames played.
    Stops after ``episodes`` episodes, or before starting one once ``max_frames`` are spent.
    ``seed`` seeds the first reset and the action sampling; later resets continue the env's
    random state, as a worker's do."""
    env = factory.make(privileged=False)
    generator = torch.Generator().manual_seed(seed)
    hidden, returns, frames, played = [], [], 0, 0
    observation, _ = env.reset(seed=seed)
    try:
        while played < episodes and frames < max_frames:
            rewards, done = [], False
            while not done:
                with torch.no_grad():
                    features = model.hidden(torch.from_numpy(observation[None]))
                    probs = F.softmax(model.policy.head[2](features), dim=1)
                action = int(torch.multinomial(probs, 1, generator=generator))
                observation, reward, terminated, truncated, info = env.step(action)
                hidden.append(features[0])
                rewards.append(float(reward))
                frames += int(info["frames"])
                done = terminated or truncated
            returns.extend(episode_returns(rewards, gamma))
            played += 1
            observation, _ = env.reset()
    finally:
        env.close()
    return torch.stack(hidden), torch.tensor(returns, dtype=torch.float64), played, frames


def fit_value_head(model: ActorCritic, factory: EnvFactory, episodes: int, max_frames: int, gamma: float,
                   seed: int) -> ValueFit:
    """Set ``model.value`` to the ridge least-squares fit of :func:`play`'s returns on its hidden
    activations; the trunk and the policy are untouched."""
    hidden, returns, played, frames = play(model, factory, episodes, max_frames, gamma, seed)
    x = hidden.double()
    with torch.no_grad():
        before = model.value(hidden).squeeze(1).double()
    design = torch.cat([x, torch.ones(len(x), 1, dtype=torch.float64)], dim=1)
    penalty = RIDGE * len(x) * max(float(x.pow(2).mean()), 1e-12) * torch.eye(design.shape[1], dtype=torch.float64)
    penalty[-1, -1] = 0.0  # the bias is not shrunk
    solution = torch.linalg.solve(design.T @ design + penalty, design.T @ returns)
    with torch.no_grad():
        model.value.weight.copy_(solution[:-1].float()[None])
        model.value.bias.copy_(solution[-1:].float())
    after = design @ solution
    variance = float(returns.var(unbiased=False))
    fit = ValueFit(episodes=played, decisions=len(returns), frames=frames, mean_return=float(returns.mean()),
                   mse_before=float((returns - before).pow(2).mean()), mse_after=float((returns - after).pow(2).mean()),
                   r2=1.0 - float((returns - after).pow(2).mean()) / variance if variance > 0 else 0.0)
    log.info("value head fitted on %d episodes (%d decisions, %d frames): mean squared advantage %.3f -> %.3f, R^2 %.3f",
             fit.episodes, fit.decisions, fit.frames, fit.mse_before, fit.mse_after, fit.r2)
    return fit
