"""Discounted returns of recorded rewards: A3C's n-step targets and the value fit's Monte-Carlo
returns are one computation (a whole episode is a segment whose end is terminal)."""
from __future__ import annotations

import numpy as np


def n_step_returns(rewards: np.ndarray, terminated: np.ndarray, truncation_values: np.ndarray,
                   next_values: np.ndarray, gamma: float) -> np.ndarray:
    """Returns of a segment of ``T`` decisions in ``N`` envs (arrays ``(T, N)``), R_t = r_t + γ R_{t+1},
    backwards from R_T = V(s_T) (``next_values``, ``(N,)``), restarting wherever an episode ended.

    A terminated episode has no future, so its return restarts from 0. One cut by the time limit
    still has one, so it restarts from V of its final observation (``truncation_values[t, i]``; NaN
    where env ``i`` was not truncated at ``t``): the time limit is not part of the state, and
    treating it as termination would teach the critic that the same frame is worth 0 near the limit
    and more elsewhere. A segment cut by ``n_steps`` bootstraps from ``next_values`` the same way."""
    future = np.asarray(next_values, dtype=np.float64).copy()
    returns = np.zeros(np.shape(rewards), dtype=np.float64)
    for t in reversed(range(len(rewards))):
        future = np.where(terminated[t], 0.0, np.where(np.isnan(truncation_values[t]), future, truncation_values[t]))
        future = rewards[t] + gamma * future
        returns[t] = future
    return returns
