"""Stable-Baselines3 on navsuite envs, as the README's "Use with Stable-Baselines3" shows: SB3's
own env checker passes, and PPO with its CNN policy trains on vectorised envs and is evaluated
(``[bench]`` extra; skipped without it)."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import navsuite  # noqa: F401  (registers the ids)

sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402


@pytest.mark.parametrize("env_id,kwargs", [("navsuite/Grid5-v0", {}), ("navsuite/ReachFlag-v0", {"width": 40, "height": 30})])
def test_sb3_check_env_passes(env_id, kwargs):
    env = gymnasium.make(env_id, **kwargs)
    check_env(env.unwrapped, warn=False)
    env.close()


def test_ppo_trains_and_is_evaluated_on_a_grid():
    envs = make_vec_env("navsuite/Grid5-v0", n_envs=2, seed=0)
    model = sb3.PPO("CnnPolicy", envs, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256
    rewards, lengths = evaluate_policy(model, Monitor(gymnasium.make("navsuite/Grid5-v0")), n_eval_episodes=2,
                                       deterministic=True, return_episode_rewards=True)
    assert len(rewards) == 2 and all(1 <= n <= 100 for n in lengths)  # Grid5's time limit is 100 moves
    assert all(np.isfinite(rewards))
    envs.close()
