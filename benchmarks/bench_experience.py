"""Experience throughput: every speed figure of the issue as a ratio measured in one run on reach_flag.

    python benchmarks/bench_experience.py                # about 10 minutes on 2 cores
    python benchmarks/bench_experience.py --quick        # a smoke run of the same code paths (~2 min)

Writes ``experiments/results/bench_experience.json`` (command, date and library versions stamped by
``navsuite.results.write_results``) and a Markdown table beside it (figure | measured | target |
met? | the raw rates behind each ratio), with the machine, the seeds and the durations.

Counting: an env *frame* is one physics action (0.1 s simulated); a *decision* under action repeat
k is up to k frames (fewer at the frame that ends an episode). Both are reported where both are
counted; A3C's metrics count frames only.

Figures (targets from the issue):

1. env step with ``privileged=False`` (random actions from a seeded generator: no teacher runs)
   vs a bare ``mujoco.Renderer`` drawing the very same states after each step, with a
   frame-sized offscreen buffer as the env has: >= 0.90.
2. ``action_repeat=5`` env frames/s vs ``action_repeat=1`` frames/s (same random actions): >= 3x.
3. A3C (8 workers, one process per core, repeat 5, fast net, n_steps 5): >= 2000 env frames/s,
   and >= 3x SB3's A2C (CnnPolicy, 2 ``SubprocVecEnv`` envs with the same repeat, n_steps 5, one
   learner thread). Throughput is the run's own ``sps`` over its training rows after a warm-up
   share; ``epoch_steps`` exceeds the budget, so no test phase runs. n_steps 20 is a second row.
4. navsuite's DQN vs SB3's DQN with equal settings (buffer = budget, batch 32, an update every 4
   steps, learning_starts, target copy, lr, gamma, ε schedule, gradient clip 10, Huber loss),
   *not* double Q on either side (SB3's DQN is not double, so ours runs ``double_q=False`` here).
   What differs: the net (our fast net vs SB3's NatureCNN; parameter counts recorded), torch
   threads (ours 1 by default, SB3 torch's default) and our env stepping in a subprocess while the
   network updates. Both timed over the same steps after learning starts: >= 1.5x.
5. DQfD's interaction env steps/s vs that DQN run's, same settings: >= 0.5. Demonstration
   collection and pre-training are left out (few of both; timing starts after learning starts).
6. fast-net evaluation vs the teacher: one worker (``episode_stream``, workers=1, 4 envs, in this
   process) in steady state, decisions/s after its first chunk of episodes: >= 0.90. The net is
   untrained (same speed as a trained one; its episodes run to the time limit). The paper's net
   is a second row.

Rows without a target (grid15 DQN, DQN with 2 threads, A3C n_steps 20, the paper net) are context.
"""
from __future__ import annotations

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import argparse
import functools
import itertools
import os
import tempfile
import time
from collections.abc import Callable
from contextlib import closing
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium
import mujoco
import numpy as np
import torch

from benchlib import bare_renderer, cumulative_rate, interval_rate, machine, metrics_rows, timed_render
from navsuite.learn.a3c import A3CConfig, train_a3c
from navsuite.learn.dqn import DQNConfig, train_dqn
from navsuite.learn.nets import PolicyNet
from navsuite.learn.policy import NetPolicy
from navsuite.learn.runs import PolicyCard, save_checkpoint
from navsuite.results import read_results, write_results
from navsuite.rollout import EnvFactory, PolicyFactory, TeacherPolicy, episode_stream
from navsuite.seeds import EVAL_SEED_BASE

TASK = "reach_flag"
SEED = 0
"""Seeds the random actions and every training run (whose envs take training seeds from it)."""
EPISODE_SEED = EVAL_SEED_BASE
"""First episode seed of the env and evaluation timings (the evaluation range)."""
REPEAT = 5
WARMUP_DECISIONS = 20
"""Steps before an env timing starts: the GL context is created on the first render."""
EVAL_ENVS = 4
A3C_EXPECTED_FPS = 1750
"""Rough A3C frames/s on 2 cores, only to size the budget from seconds; the rate is measured."""
FIGURES = ("env", "repeat", "eval", "dqn", "a3c", "costs")


@dataclass(frozen=True)
class Budget:
    """How much each measurement runs; ``--quick`` shrinks all of it (its numbers are not results)."""

    env_decisions: int
    eval_decisions: int
    a3c_warmup_s: float
    a3c_seconds: float
    a2c_seconds: float
    dqn_steps: int
    dqn_learning_starts: int
    dqn_log_every: int
    demo_transitions: int
    pretrain_updates: int
    context: bool
    """Also measure the rows without a target (grid15 DQN, DQN on 2 threads, A3C n_steps 20, paper net)."""


FULL = Budget(env_decisions=3000, eval_decisions=6000, a3c_warmup_s=10, a3c_seconds=45, a2c_seconds=40,
              dqn_steps=4000, dqn_learning_starts=1000, dqn_log_every=250, demo_transitions=1000, pretrain_updates=100,
              context=True)
QUICK = Budget(env_decisions=300, eval_decisions=400, a3c_warmup_s=3, a3c_seconds=5, a2c_seconds=4,
               dqn_steps=600, dqn_learning_starts=200, dqn_log_every=100, demo_transitions=200, pretrain_updates=10,
               context=False)


def say(text: str) -> None:
    print(text, flush=True)


# -- figures 1 and 2: the env alone ---------------------------------------------------------------


def timed_steps(env: gymnasium.Env, decisions: int, renderer: Any = None) -> dict[str, float]:
    """Decisions/s and frames/s of ``env`` under seeded random actions, resets left out of the
    clock. With ``renderer``, a bare renderer also draws each state the env just rendered, timed
    apart, so both are compared on identical frames."""
    rng = np.random.default_rng(SEED)
    episode = 0
    env.reset(seed=EPISODE_SEED)
    step_s = render_s = 0.0
    frames = 0
    for index in range(WARMUP_DECISIONS + decisions):
        timed = index >= WARMUP_DECISIONS
        start = time.perf_counter()
        _, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        if timed:
            step_s += time.perf_counter() - start
            frames += info["frames"]
        if renderer is not None:
            seconds = timed_render(renderer, env)
            render_s += seconds if timed else 0.0
        if terminated or truncated:
            episode += 1
            env.reset(seed=EPISODE_SEED + episode)
    rates = {"decisions_per_s": decisions / step_s, "frames_per_s": frames / step_s}
    if renderer is not None:
        rates["bare_renderer_fps"] = decisions / render_s
    return rates


def measure_env(budget: Budget) -> dict[str, Any]:
    env = EnvFactory(TASK).make(privileged=False)
    renderer = bare_renderer(env, frame_sized_buffer=True)
    try:
        rates = timed_steps(env, budget.env_decisions, renderer)
    finally:
        renderer.close()
        env.close()
    say(f"env (privileged=False) {rates['frames_per_s']:.0f} steps/s, bare renderer {rates['bare_renderer_fps']:.0f} fps")
    return {**rates, "bare_renderer_buffer": "frame-sized (120x90, as the env's)", "decisions": budget.env_decisions}


def measure_repeat(budget: Budget) -> dict[str, Any]:
    rates = {}
    for repeat in (1, REPEAT):
        env = EnvFactory(TASK, {"action_repeat": repeat}).make(privileged=False)
        try:
            rates[f"repeat_{repeat}"] = timed_steps(env, budget.env_decisions)
        finally:
            env.close()
        say(f"action_repeat={repeat}: {rates[f'repeat_{repeat}']['frames_per_s']:.0f} frames/s "
            f"({rates[f'repeat_{repeat}']['decisions_per_s']:.0f} decisions/s)")
    return {**rates, "decisions": budget.env_decisions}


# -- figure 6: evaluation -------------------------------------------------------------------------


def untrained_checkpoint(net: str, directory: Path) -> Path:
    """An untrained net in the checkpoint format ``train_bc`` writes: it evaluates as fast as a
    trained one."""
    torch.manual_seed(SEED)
    env = EnvFactory(TASK).make(privileged=False)
    shape, actions, names = env.observation_space.shape, int(env.action_space.n), list(env.unwrapped.action_names)
    env.close()
    model = PolicyNet(net, shape, actions)
    path = directory / f"untrained_{net}.pt"
    card = PolicyCard(task=TASK, algo="bc", net=net, obs_shape=shape, n_actions=actions, action_names=names)
    save_checkpoint(path, card, model=model.state_dict())
    return path


def worker_rate(policy_factory: PolicyFactory, decisions: int) -> dict[str, float]:
    """One evaluation worker in steady state: ``episode_stream`` in this process, clocked from the
    end of its first chunk of episodes (env and GL start-up, first forward pass) to the end of the
    first chunk after which ``decisions`` more have been made."""
    counted = frames = episodes = 0
    start = None
    stream = episode_stream(EnvFactory(TASK), policy_factory, itertools.count(EPISODE_SEED), workers=1,
                            envs_per_worker=EVAL_ENVS)
    with closing(stream):
        for index, episode in enumerate(stream, start=1):
            if start is not None:
                counted, frames, episodes = counted + episode.steps, frames + episode.frames, episodes + 1
            if index % EVAL_ENVS == 0:  # a chunk ends: run_batch returns its episodes together
                if start is None:
                    start = time.perf_counter()
                elif counted >= decisions:
                    break
    elapsed = time.perf_counter() - start
    return {"decisions_per_s": counted / elapsed, "frames_per_s": frames / elapsed, "episodes": episodes,
            "decisions": counted}


def measure_eval(budget: Budget) -> dict[str, Any]:
    rates = {"teacher": worker_rate(TeacherPolicy, budget.eval_decisions)}
    say(f"eval worker, teacher: {rates['teacher']['decisions_per_s']:.0f} decisions/s")
    with tempfile.TemporaryDirectory() as directory:
        for net in ("fast", "paper") if budget.context else ("fast",):
            factory = functools.partial(NetPolicy.from_checkpoint, untrained_checkpoint(net, Path(directory)))
            rates[f"{net}_net"] = worker_rate(factory, budget.eval_decisions)
            say(f"eval worker, {net} net: {rates[f'{net}_net']['decisions_per_s']:.0f} decisions/s")
    return {**rates, "envs_per_worker": EVAL_ENVS, "net_weights": "untrained (PolicyNet init, seed 0)",
            "torch_threads": 1}


# -- figures 4 and 5: DQN -------------------------------------------------------------------------


def dqn_settings(budget: Budget) -> dict[str, Any]:
    """The algorithmic settings both DQNs share, in navsuite's names."""
    return {"buffer_size": budget.dqn_steps, "batch_size": 32, "train_every": 4, "learning_starts": budget.dqn_learning_starts,
            "target_every": budget.dqn_learning_starts, "lr": 1e-4, "gamma": 0.99, "epsilon_start": 1.0,
            "epsilon_end": 0.05, "exploration_steps": budget.dqn_steps // 10}


def measure_from(budget: Budget) -> int:
    """Both DQNs are timed from one log interval after learning starts to the end of the budget."""
    return budget.dqn_learning_starts + budget.dqn_log_every


def our_dqn(task: str, budget: Budget, root: str, algo: str = "dqn", threads: int = 1) -> dict[str, Any]:
    extra = {"demo_transitions": budget.demo_transitions, "pretrain_updates": budget.pretrain_updates} if algo == "dqfd" else {}
    config = DQNConfig(task=task, algo=algo, steps=budget.dqn_steps, double_q=False, threads=threads, seed=SEED,
                       epoch_steps=10 * budget.dqn_steps, test_episodes=1, log_every=budget.dqn_log_every,
                       run_root=root, **dqn_settings(budget), **extra)
    run = train_dqn(config, progress=False)
    rate, steps, seconds = cumulative_rate(metrics_rows(run), measure_from(budget))
    env = EnvFactory(task).make(privileged=False)
    parameters = sum(p.numel() for p in PolicyNet(config.net, env.observation_space.shape, int(env.action_space.n)).parameters())
    env.close()
    say(f"{algo} {task} ({threads} thread{'s' if threads > 1 else ''}): {rate:.0f} env steps/s")
    return {"env_steps_per_s": rate, "measured_steps": steps, "measured_s": seconds, "net": config.net,
            "parameters": parameters, "threads": threads, "async_env": config.resolved().async_env, **extra}


def sb3_dqn(task: str, budget: Budget) -> dict[str, Any]:
    """SB3's DQN as a user runs it: one env in-process, torch's default threads."""
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        """The time of the first step at ``measure_from`` and of the last step."""

        def __init__(self) -> None:
            super().__init__()
            self.marks: list[tuple[int, float]] = []

        def _on_step(self) -> bool:
            mark = (self.num_timesteps, time.perf_counter())
            if not self.marks or self.num_timesteps < measure_from(budget):
                self.marks[:] = [mark]
            else:
                self.marks[1:] = [mark]
            return True

    torch.set_num_threads(os.cpu_count() or 1)  # torch's default; our runs set 1
    settings = dqn_settings(budget)
    env = EnvFactory(task).make(privileged=False)
    model = DQN("CnnPolicy", env, buffer_size=settings["buffer_size"], learning_starts=settings["learning_starts"],
                batch_size=settings["batch_size"], train_freq=settings["train_every"], gradient_steps=1,
                target_update_interval=settings["target_every"], learning_rate=settings["lr"], gamma=settings["gamma"],
                exploration_initial_eps=settings["epsilon_start"], exploration_final_eps=settings["epsilon_end"],
                exploration_fraction=settings["exploration_steps"] / budget.dqn_steps, max_grad_norm=10.0,
                verbose=0, seed=SEED, device="cpu")
    clock = Clock()
    model.learn(total_timesteps=budget.dqn_steps, callback=clock)
    env.close()
    (first_step, first_time), (last_step, last_time) = clock.marks
    rate = (last_step - first_step) / (last_time - first_time)
    say(f"SB3 DQN {task}: {rate:.0f} env steps/s")
    return {"env_steps_per_s": rate, "measured_steps": last_step - first_step, "measured_s": last_time - first_time,
            "net": "NatureCNN (CnnPolicy)", "parameters": sum(p.numel() for p in model.q_net.parameters()),
            "threads": torch.get_num_threads(), "double_q": False}


def measure_dqn(budget: Budget) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as root:
        result = {"ours": our_dqn(TASK, budget, root), "dqfd": our_dqn(TASK, budget, root, algo="dqfd"),
                  "sb3": sb3_dqn(TASK, budget)}
        if budget.context:
            result.update(ours_2_threads=our_dqn(TASK, budget, root, threads=2), grid15_ours=our_dqn("grid15", budget, root),
                          grid15_sb3=sb3_dqn("grid15", budget))
    return {**result, "settings": dqn_settings(budget), "steps": budget.dqn_steps, "measured_from_step": measure_from(budget),
            "double_q": False}


# -- figure 3: A3C and SB3's A2C -----------------------------------------------------------------


def our_a3c(n_steps: int, budget: Budget, root: str) -> dict[str, Any]:
    """A real ``train_a3c`` run sized to train about ``a3c_seconds`` after a warm-up of
    ``a3c_warmup_s`` (at the expected rate) that the rate leaves out."""
    warmup = int(A3C_EXPECTED_FPS * budget.a3c_warmup_s)
    steps = warmup + int(A3C_EXPECTED_FPS * budget.a3c_seconds)
    config = A3CConfig(task=TASK, steps=steps, workers=8, action_repeat=REPEAT, net="fast", n_steps=n_steps, seed=SEED,
                       epoch_steps=10 * steps, log_every=max(500, steps // 100), run_root=root)
    started = time.perf_counter()
    run = train_a3c(config, progress=False)
    wall = time.perf_counter() - started
    rate, measured, seconds = interval_rate(metrics_rows(run), warmup)
    say(f"A3C 8 workers / {config.processes} processes, n_steps {n_steps}: {rate:.0f} env frames/s ({wall:.0f} s in all)")
    return {"frames_per_s": rate, "measured_frames": measured, "measured_s": seconds, "warmup_frames": warmup,
            "budget_frames": steps, "wall_s": wall, "workers": config.workers, "processes": config.processes,
            "n_steps": n_steps, "action_repeat": config.action_repeat, "net": config.net, "test_phases": 0}


def sb3_a2c(budget: Budget) -> dict[str, Any]:
    """SB3's A2C on the same env: CnnPolicy, 2 spawned ``SubprocVecEnv`` envs, n_steps 5, one
    learner thread. Timed over a second ``learn`` sized to ``a2c_seconds`` from the first's rate
    (the first one, a warm-up, creates the GL contexts); frames counted from the envs' infos."""
    from stable_baselines3 import A2C
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecTransposeImage

    class Counter(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.decisions = self.frames = 0

        def _on_step(self) -> bool:
            self.decisions += len(self.locals["infos"])
            self.frames += sum(info["frames"] for info in self.locals["infos"])
            return True

    torch.set_num_threads(1)
    make = functools.partial(EnvFactory(TASK, {"action_repeat": REPEAT}).make, privileged=False)
    envs = SubprocVecEnv([make, make], start_method="spawn")
    try:
        model = A2C("CnnPolicy", envs, n_steps=5, seed=SEED, device="cpu", verbose=0)
        started = time.perf_counter()
        model.learn(total_timesteps=400)
        decisions = int(400 / (time.perf_counter() - started) * budget.a2c_seconds)
        counter = Counter()
        started = time.perf_counter()
        model.learn(total_timesteps=decisions, callback=counter, reset_num_timesteps=False)
        elapsed = time.perf_counter() - started
        transposed = isinstance(model.get_env(), VecTransposeImage)
        parameters = sum(p.numel() for p in model.policy.parameters())
    finally:
        envs.close()
    say(f"SB3 A2C, 2 subprocess envs: {counter.frames / elapsed:.0f} env frames/s")
    return {"frames_per_s": counter.frames / elapsed, "decisions_per_s": counter.decisions / elapsed,
            "measured_s": elapsed, "measured_frames": counter.frames, "n_envs": 2, "n_steps": 5,
            "action_repeat": REPEAT, "torch_threads": 1, "hwc_transposed_by_sb3": transposed, "parameters": parameters}


def measure_a3c(budget: Budget) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as root:
        ours = {f"n_steps_{n}": our_a3c(n, budget, root) for n in ((5, 20) if budget.context else (5,))}
    return {**ours, "sb3_a2c": sb3_a2c(budget)}


# -- where the time goes -------------------------------------------------------------------------


def per_call_ms(call: Callable[[], Any], repeats: int) -> float:
    for _ in range(3):
        call()
    start = time.perf_counter()
    for _ in range(repeats):
        call()
    return (time.perf_counter() - start) / repeats * 1e3


def measure_costs(budget: Budget) -> dict[str, Any]:
    """A profile of one A3C process and of one evaluation worker, piece by piece, in this process
    on one thread: the CPU time each piece costs per decision, and what their sum allows per core.
    An A3C process with 4 envs and n_steps 5 makes, per update of 20 decisions, 20 env steps,
    5 acting forward passes of 4 observations, one more for the bootstrap values, 1 forward and
    backward pass of 20, one fused Adam step and one copy of the shared weights; an evaluation worker with 4 envs makes 4 env steps
    and one forward pass of 4 per step of its batch."""
    from navsuite.learn.a3c import ActorCritic, SharedAdam

    torch.set_num_threads(1)
    repeats = 10 if budget is QUICK else 40
    repeated = EnvFactory(TASK, {"action_repeat": REPEAT}).make(privileged=False)
    env_ms = 1e3 / timed_steps(repeated, budget.env_decisions)["decisions_per_s"]
    repeated.close()
    shape = (90, 120, 1)
    model, local = ActorCritic(PolicyNet("fast", shape, 3)), ActorCritic(PolicyNet("fast", shape, 3))
    optimizer = SharedAdam(model.parameters(), lr=1e-4)
    acting = torch.randint(0, 256, (EVAL_ENVS, *shape), dtype=torch.uint8)
    segment = torch.randint(0, 256, (EVAL_ENVS * 5, *shape), dtype=torch.uint8)

    def act() -> None:
        with torch.no_grad():
            local(acting)

    def learn() -> None:
        logits, values = local(segment)
        local.zero_grad(set_to_none=True)
        (logits.logsumexp(dim=1).mean() + values.pow(2).mean()).backward()

    def step() -> None:
        for shared, own in zip(model.parameters(), local.parameters()):
            shared.grad = own.grad
        optimizer.step()

    learn()
    forward_ms = per_call_ms(act, repeats)
    pieces = {
        "env step (repeat 5, render once)": env_ms,
        "acting forward pass (batch 4), per decision": forward_ms / EVAL_ENVS,
        "bootstrap value pass (batch 4), per decision": forward_ms / len(segment),
        "update forward + backward (batch 20), per decision": per_call_ms(learn, repeats) / len(segment),
        "fused shared Adam step, per decision": per_call_ms(step, repeats) / len(segment),
        "copy of the shared weights, per decision": per_call_ms(lambda: local.load_state_dict(model.state_dict()), repeats) / len(segment),
    }
    a3c_ms = sum(pieces.values())
    say("A3C process, ms per decision: " + ", ".join(f"{k} {v:.2f}" for k, v in pieces.items()))
    single = EnvFactory(TASK).make(privileged=False)
    eval_ms = 1e3 / timed_steps(single, budget.env_decisions)["decisions_per_s"]
    env_pieces = env_step_pieces(single, repeats * 5)
    single.close()
    forward_ms = pieces["acting forward pass (batch 4), per decision"]
    return {"a3c_ms_per_decision": {**pieces, "total": a3c_ms},
            "a3c_frames_per_s_per_core": REPEAT * 1e3 / a3c_ms,
            "eval_ms_per_decision": {"env step (repeat 1, privileged=False)": eval_ms, "forward pass (batch 4), per decision": forward_ms,
                                     "total": eval_ms + forward_ms},
            "eval_share_of_the_network": forward_ms / (eval_ms + forward_ms),
            "env_step_ms": {"whole step (repeat 1, privileged=False)": eval_ms, **env_pieces}}


def env_step_pieces(env: gymnasium.Env, repeats: int) -> dict[str, float]:
    """What one env step (one frame) is made of, each piece timed alone on the env's own model and
    renderer: the physics of one control period, the task's reward and termination (wall contacts,
    goal), the render, and the luminance conversion. What the sum misses is Python: the step's own
    code and Gymnasium's wrappers."""
    from navsuite.sim.camera import luminance

    inner = env.unwrapped
    env.reset(seed=EPISODE_SEED)
    frame = inner._ego.render(inner.data, inner.robot.camera_id)
    pieces = {
        "physics, one control period (mj_step x substeps)": per_call_ms(
            lambda: mujoco.mj_step(inner.model, inner.data, nstep=inner.robot.substeps), repeats),
        "task evaluation (wall contacts, goal)": per_call_ms(lambda: inner.task.evaluate(inner.data), repeats),
        "render (the env's renderer, frame-sized buffer)": per_call_ms(
            lambda: inner._ego.render(inner.data, inner.robot.camera_id), repeats),
        "luminance": per_call_ms(lambda: luminance(frame), repeats),
    }
    env.reset(seed=EPISODE_SEED)  # the physics above moved the robot
    return pieces


# -- the record ------------------------------------------------------------------------------------


def figure(name: str, measured: float, target: float | None, unit: str, raw: dict[str, float]) -> dict[str, Any]:
    """One row of the table: ``met`` is ``measured >= target`` (None without a target)."""
    return {"figure": name, "measured": round(measured, 3), "target": target, "unit": unit,
            "met": None if target is None else bool(measured >= target),
            "raw": {key: round(value, 1) for key, value in raw.items()}}


def figures(m: dict[str, Any]) -> list[dict[str, Any]]:
    """The table's rows from the measurements (those present): each ratio with the rates behind it."""
    rows = []
    if "env" in m:
        env = m["env"]
        rows.append(figure("env step (privileged=False) / bare mujoco.Renderer, same frames",
                           env["frames_per_s"] / env["bare_renderer_fps"], 0.90, "ratio",
                           {"env_steps_per_s": env["frames_per_s"], "bare_renderer_fps": env["bare_renderer_fps"]}))
    if "repeat" in m:
        one, five = m["repeat"]["repeat_1"], m["repeat"][f"repeat_{REPEAT}"]
        rows.append(figure(f"action_repeat={REPEAT} frames/s / action_repeat=1 frames/s",
                           five["frames_per_s"] / one["frames_per_s"], 3.0, "ratio",
                           {"repeat_1_frames_per_s": one["frames_per_s"], f"repeat_{REPEAT}_frames_per_s": five["frames_per_s"],
                            f"repeat_{REPEAT}_decisions_per_s": five["decisions_per_s"]}))
    if "a3c" in m:
        a2c = m["a3c"]["sb3_a2c"]
        for label, target, speed_target in (("n_steps_5", 2000.0, 3.0), ("n_steps_20", None, None)):
            if label not in m["a3c"]:
                continue
            ours = m["a3c"][label]
            steps = label.removeprefix("n_steps_")
            rows.append(figure(f"A3C 8 workers, repeat {REPEAT}, fast net, n_steps {steps}: env frames/s",
                               ours["frames_per_s"], target, "frames/s", {"frames_per_s": ours["frames_per_s"]}))
            rows.append(figure(f"A3C (n_steps {steps}) / SB3 A2C (CnnPolicy, 2 subprocess envs) frames/s",
                               ours["frames_per_s"] / a2c["frames_per_s"], speed_target, "ratio",
                               {"a3c_frames_per_s": ours["frames_per_s"], "a2c_frames_per_s": a2c["frames_per_s"],
                                "a2c_decisions_per_s": a2c["decisions_per_s"]}))
    if "dqn" in m:
        dqn = m["dqn"]
        for name, ours, theirs, target in (
            ("DQN (1 thread) / SB3 DQN, reach_flag, equal settings", "ours", "sb3", 1.5),
            ("DQN (2 threads) / SB3 DQN, reach_flag", "ours_2_threads", "sb3", None),
            ("DQN (1 thread) / SB3 DQN, grid15", "grid15_ours", "grid15_sb3", None),
        ):
            if ours not in dqn:
                continue
            ours, theirs = dqn[ours], dqn[theirs]
            rows.append(figure(name, ours["env_steps_per_s"] / theirs["env_steps_per_s"], target, "ratio",
                               {"ours_env_steps_per_s": ours["env_steps_per_s"], "sb3_env_steps_per_s": theirs["env_steps_per_s"]}))
        rows.append(figure("DQfD / DQN interaction env steps/s, reach_flag", dqn["dqfd"]["env_steps_per_s"] / dqn["ours"]["env_steps_per_s"],
                           0.5, "ratio", {"dqfd_env_steps_per_s": dqn["dqfd"]["env_steps_per_s"],
                                          "dqn_env_steps_per_s": dqn["ours"]["env_steps_per_s"]}))
    if "eval" in m:
        teacher = m["eval"]["teacher"]
        for net, target in (("fast", 0.90), ("paper", None)):
            if f"{net}_net" not in m["eval"]:
                continue
            policy = m["eval"][f"{net}_net"]
            rows.append(figure(f"{net}-net evaluation / teacher, one worker, steady state",
                               policy["decisions_per_s"] / teacher["decisions_per_s"], target, "ratio",
                               {f"{net}_net_decisions_per_s": policy["decisions_per_s"],
                                "teacher_decisions_per_s": teacher["decisions_per_s"]}))
    return rows


def markdown(record: dict[str, Any]) -> str:
    """The record as the Markdown page beside its JSON."""
    def value(number: float | None, unit: str) -> str:
        if number is None:
            return "—"
        return f"{number:.0f} frames/s" if unit == "frames/s" else f"{number:.2f}"

    lines = [f"# Experience throughput ({record['task']}){' — QUICK RUN, not results' if record['quick'] else ''}", "",
             f"`{record.get('command', '')}`, {record.get('date', '')}", "",
             "| figure | measured | target | met? | raw rates |", "|---|---|---|---|---|"]
    for row in record["figures"]:
        target = "—" if row["target"] is None else f"≥ {value(row['target'], row['unit'])}"
        met = {True: "yes", False: "no", None: "—"}[row["met"]]
        raw = ", ".join(f"{key} {number:g}" for key, number in row["raw"].items())
        lines.append(f"| {row['figure']} | {value(row['measured'], row['unit'])} | {target} | {met} | {raw} |")
    lines += ["", f"Counting: {record['counting']}", "",
              "Machine: " + ", ".join(f"{key} {item}" for key, item in record["machine"].items()), "",
              f"Seed {record['seed']} (random actions, training runs); episode seeds from {record['episode_seeds_from']}.", "",
              "Durations (s): " + ", ".join(f"{key} {seconds:.0f}" for key, seconds in record["durations_s"].items()), ""]
    costs = record["measurements"].get("costs")
    if costs:
        lines += ["## Where the time goes", "",
                  "CPU time per decision, each piece timed alone in one process on one thread (`measure_costs`):", "",
                  "| A3C process (4 envs, n_steps 5) | ms per decision |", "|---|---|"]
        lines += [f"| {piece} | {ms:.2f} |" for piece, ms in costs["a3c_ms_per_decision"].items()]
        lines += ["", f"At that cost one core makes {costs['a3c_frames_per_s_per_core']:.0f} env frames/s of A3C.", "",
                  "| evaluation worker (4 envs) | ms per decision |", "|---|---|"]
        lines += [f"| {piece} | {ms:.2f} |" for piece, ms in costs["eval_ms_per_decision"].items()]
        lines += ["", f"The network's share of an evaluation decision: {costs['eval_share_of_the_network']:.0%}.", "",
                  "| env step, one frame | ms |", "|---|---|"]
        lines += [f"| {piece} | {ms:.2f} |" for piece, ms in costs["env_step_ms"].items()]
        lines += [""]
    return "\n".join(lines)


MEASURES: dict[str, Callable[[Budget], dict[str, Any]]] = {
    "env": measure_env, "repeat": measure_repeat, "eval": measure_eval, "dqn": measure_dqn, "a3c": measure_a3c,
    "costs": measure_costs,
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/bench_experience.json",
                        help="JSON record; the Markdown table goes beside it (.md)")
    parser.add_argument("--quick", action="store_true", help="a smoke run of every code path in a minute or two")
    parser.add_argument("--figures", nargs="+", choices=FIGURES, default=list(FIGURES), help="measure only these")
    args = parser.parse_args()
    budget = QUICK if args.quick else FULL
    measurements, durations = {}, {}
    started = time.perf_counter()
    for index, name in enumerate(args.figures, start=1):
        say(f"[{index}/{len(args.figures)}] {name} ...")
        start = time.perf_counter()
        measurements[name] = MEASURES[name](budget)
        durations[name] = time.perf_counter() - start
    durations["total"] = time.perf_counter() - started
    record = {"task": TASK, "quick": args.quick, "seed": SEED, "episode_seeds_from": EPISODE_SEED,
              "counting": "an env frame is one physics action (0.1 s simulated); a decision under action_repeat k "
                          "is up to k frames",
              "machine": machine(), "budget": asdict(budget), "figures": figures(measurements),
              "durations_s": {key: round(seconds, 1) for key, seconds in durations.items()}, "measurements": measurements}
    path = write_results(args.out, record, indent=2)
    table = markdown(read_results(path))
    path.with_suffix(".md").write_text(table)
    say(table)
    say(f"wrote {path} and {path.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
