"""The rollout layer: factories that travel to worker processes, episodes in seed order whatever
the number of workers or envs per worker, resumption by seed, recording, and the teacher computed
only for policies that read it."""
from __future__ import annotations

import itertools
import os
import pickle
from concurrent.futures.process import BrokenProcessPool
from functools import partial

import numpy as np
import pytest

from navsuite.rollout import (
    EnvFactory,
    NoisyTeacherPolicy,
    PolicyBase,
    RandomPolicy,
    TeacherPolicy,
    episode_stream,
    run_batch,
    run_episode,
)
from tests.conftest import SMALL

SEEDS = range(2_000_000, 2_000_005)
SHORT = {**SMALL, "max_episode_steps": 40}
"""Random policies rarely finish an episode: a short limit keeps these runs small."""


def outcome(episode):
    return episode.seed, episode.steps, episode.end, episode.rewards, episode.eaten


def test_factory_is_frozen_picklable_and_builds_the_task():
    factory = EnvFactory("navsuite/ReachFlag-v0", {**SMALL, "action_repeat": 2})
    assert factory.task == "reach_flag"
    assert pickle.loads(pickle.dumps(factory)) == factory
    env = factory.make(privileged=False)
    assert env.observation_space.shape == (30, 40, 1) and env.unwrapped.action_repeat == 2
    assert not env.unwrapped.privileged
    with pytest.raises(AttributeError):
        factory.task = "grid5"


def test_bad_factory_arguments_are_refused():
    with pytest.raises(ValueError, match="unknown task"):
        EnvFactory("reach_the_moon")
    with pytest.raises(ValueError, match="HOST:PORT"):
        EnvFactory("grid5", remote="nowhere")
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        next(episode_stream(EnvFactory("grid5"), TeacherPolicy, [0], workers=0))


@pytest.mark.parametrize("workers, envs_per_worker", [(1, 3), (2, 1), (2, 4)])
def test_stream_is_in_seed_order_and_independent_of_parallelism(workers, envs_per_worker):
    factory = EnvFactory("reach_flag", SHORT)
    random = partial(RandomPolicy, 3, 7)
    reference = [outcome(e) for e in episode_stream(factory, random, SEEDS)]
    assert [seed for seed, *_ in reference] == list(SEEDS)
    parallel = episode_stream(factory, random, SEEDS, workers=workers, envs_per_worker=envs_per_worker)
    assert [outcome(e) for e in parallel] == reference


def test_an_endless_stream_stops_and_resumes_at_the_next_seed():
    factory = EnvFactory("grid5", {"random_start": True})
    whole = [outcome(e) for e in itertools.islice(episode_stream(factory, TeacherPolicy, itertools.count(0), workers=2), 6)]
    stream = episode_stream(factory, TeacherPolicy, itertools.count(0), workers=2)
    first = [outcome(next(stream)) for _ in range(4)]
    stream.close()  # terminates the pool with chunks in flight
    rest = [outcome(e) for e in itertools.islice(episode_stream(factory, TeacherPolicy, itertools.count(4)), 2)]
    assert first + rest == whole


def test_recorded_episode_holds_every_observation_action_and_label():
    env = EnvFactory("reach_flag", SMALL).make()
    episode = run_episode(env, TeacherPolicy(), SEEDS[0], record=True)
    assert episode.success and episode.steps > 1
    assert episode.observations.shape == (episode.steps + 1, 30, 40, 1)
    assert episode.actions.shape == (episode.steps,)
    assert episode.teacher_actions.shape == (episode.steps + 1,)
    np.testing.assert_array_equal(episode.actions, episode.teacher_actions[:-1])  # the teacher drove
    assert episode.frames == episode.steps  # no action repeat
    assert episode.score == pytest.approx(sum(r for _, r in episode.rewards))


class _NeedsNoTeacher(PolicyBase):
    """Fails if the env computed the teacher's action for it."""

    def act(self, observations, infos, slots):
        assert all("teacher_action" not in info for info in infos)
        return np.zeros(len(observations), dtype=np.int64)


def test_stream_asks_for_the_teacher_only_when_the_policy_reads_it():
    factory = EnvFactory("grid5")
    assert [e.steps for e in episode_stream(factory, _NeedsNoTeacher, [0, 1], workers=2)] == [100, 100]
    assert all(e.success for e in episode_stream(factory, TeacherPolicy, [0, 1]))


class _Counting(PolicyBase):
    """Reports how many decisions it made in each episode, through the episode hooks."""

    def __init__(self):
        self.counts = {}

    def begin_episode(self, slot, seed):
        self.counts[slot] = 0

    def act(self, observations, infos, slots):
        for slot in slots:
            self.counts[slot] += 1
        return np.full(len(observations), 2, dtype=np.int64)  # FORWARD on the grid

    def end_episode(self, slot):
        return {"decisions": self.counts.pop(slot)}


def test_batch_runs_envs_side_by_side_with_per_env_hooks():
    factory = EnvFactory("grid5")
    envs = [factory.make() for _ in range(3)]
    starts = {0: 1, 1: 16, 2: 21}  # FORWARD from these reaches the top row after 4, 1, 0 moves
    for slot, env in enumerate(envs):
        env.unwrapped.default_start = starts[slot]
    episodes = run_batch(envs, _Counting(), [10, 11, 12])
    assert [e.extras["decisions"] for e in episodes] == [e.steps for e in episodes]
    with pytest.raises(ValueError, match="3 seeds for 2 envs"):
        run_batch(envs[:2], _Counting(), [1, 2, 3])


def test_an_episode_keeps_the_info_of_its_last_step():
    """``final_info`` says what the env said of the state the episode ended in, which no policy
    call sees: the teacher's follow-the-line episode ends on the flag, at the line's end."""
    factory = EnvFactory("follow_line", SMALL)
    [played] = run_batch([factory.make()], TeacherPolicy(), [3])
    env = factory.make()
    env.reset(seed=3)
    length = float(np.linalg.norm(np.diff(np.array(env.unwrapped.task.path), axis=0), axis=1).sum())
    assert played.success and played.final_info["is_success"]
    assert length - 1.0 < played.final_info["progress"] <= length


class _Broken(PolicyBase):
    def act(self, observations, infos, slots):
        raise RuntimeError("policy exploded")


def test_a_worker_error_reaches_the_consumer():
    with pytest.raises(RuntimeError, match="policy exploded"):
        list(episode_stream(EnvFactory("grid5"), _Broken, range(4), workers=2))


class _DiesOnce(TeacherPolicy):
    """Kills its own worker process at the start of seed 3, the first time any worker plays it
    (a marker file, shared by the workers, remembers that it happened)."""

    def __init__(self, marker):
        self.marker = marker

    def begin_episode(self, slot, seed):
        if seed == 3 and not os.path.exists(self.marker):
            open(self.marker, "w").close()
            os._exit(1)


class _AlwaysDies(PolicyBase):
    def begin_episode(self, slot, seed):
        os._exit(1)

    def act(self, observations, infos, slots):
        raise AssertionError("unreachable")


def test_a_dead_worker_has_its_episodes_played_again_none_lost_none_doubled(tmp_path):
    factory = EnvFactory("grid5")
    expected = [outcome(e) for e in episode_stream(factory, TeacherPolicy, range(8))]
    marker = tmp_path / "died"
    played = [outcome(e) for e in episode_stream(factory, partial(_DiesOnce, str(marker)), range(8), workers=2)]
    assert marker.exists() and played == expected


def test_a_worker_that_always_dies_ends_the_stream_with_an_error_not_a_hang():
    with pytest.raises(BrokenProcessPool):
        list(episode_stream(EnvFactory("grid5"), _AlwaysDies, range(4), workers=2))


def test_a_noisy_teacher_takes_a_share_of_random_actions_and_records_the_teachers_labels():
    """DART-style demonstrations: about ``noise`` of the steps take a uniformly random action (two
    thirds of those differ from the teacher's), every frame keeps the teacher's label, and the
    episode depends on its seed only."""
    env = EnvFactory("follow_line", SMALL).make()
    noisy = partial(NoisyTeacherPolicy, 3, 0.3)
    episode = run_episode(env, noisy(), SEEDS[0], record=True)
    again = run_episode(env, noisy(), SEEDS[0], record=True)
    np.testing.assert_array_equal(episode.actions, again.actions)
    clean = run_episode(env, TeacherPolicy(), SEEDS[0], record=True)
    assert (clean.actions == clean.teacher_actions[:-1]).all()
    off = (episode.actions != episode.teacher_actions[:-1]).mean()
    assert 0.1 < off < 0.3, off  # 0.3 x 2/3 = 0.2 expected
    with pytest.raises(ValueError, match="noise must be a probability"):
        NoisyTeacherPolicy(3, 1.5)
