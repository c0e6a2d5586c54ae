"""The configuration of every run navsuite trains, as frozen dataclasses: behavioural cloning,
active learning, DQN and its variants, A3C and its variants, and the main pipeline.

They live apart from their trainers and import no torch, so the command line can build its
flags, defaults and help from them (``navsuite --help``) without loading the learning stack, and
a config can be made, validated and stored before anything is trained. Each field's docstring is
its ``--help`` text.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from typing import Any

from navsuite.envs.registration import task_spec
from navsuite.learn.algorithms import algorithm, slugs
from navsuite.seeds import SEED_RANGE

NETS = ("paper", "fast", "fine")
"""The networks (:mod:`navsuite.learn.nets`): the paper's Table 2, a cheaper strided one, and one of
small kernels that also reports where in the image each feature is strongest."""
QUERIES = ("entropy", "random", "dagger")
"""Active learning's query rules (:mod:`navsuite.learn.active`)."""
DQN_ALGOS = slugs("dqn")
A3C_ALGOS = slugs("a3c")
# A3C's task-dependent defaults (grid, MuJoCo); see docs/a3c.md for the reasons.
_GRID_DEFAULTS = {"action_repeat": 1, "n_steps": 20, "epoch_steps": 2_500, "test_episodes": 1}
_MUJOCO_DEFAULTS = {"action_repeat": 5, "n_steps": 5, "epoch_steps": 25_000, "test_episodes": 10}


@dataclass(frozen=True)
class BCConfig:
    """Behavioural cloning. Defaults are the paper's network and a budget that fits 2 cores."""

    task: str
    """Task slug; it names the run directory and is stored in checkpoints."""
    net: str = "paper"
    """``paper`` (Table 2) or ``fast`` (strided convolutions)."""
    epochs: int = 8
    """Passes over the training set."""
    batch_size: int = 64
    lr: float = 5e-4
    """Adam learning rate."""
    weight_decay: float = 0.0
    balance_classes: bool = False
    """Weight each action's cross-entropy by the inverse of its frequency in the training set. On
    follow the line 9 frames in 10 say GO_FORWARD, and an unweighted net can reach 91 % accuracy by
    never turning; weighting makes the rare corner frames count as much as the straights."""
    seed: int = 0
    """Seeds weight initialisation and the batch order."""
    threads: int = 2
    """torch threads; use 1 when another process is busy on the other core."""
    run_root: str = "runs"
    algo: str = "bc"
    """Run directory component; active learning reuses this trainer under its own name."""
    init_checkpoint: str | None = None
    """Start from these weights (fine-tuning, as active learning does) instead of random ones; its
    auxiliary head too, when it has one for the same targets."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Env options the data was collected with, stored so evaluation rebuilds the same env."""
    action_names: tuple[str, ...] = ()
    auxiliary_weight: float = 0.0
    """Weight of the auxiliary loss: cross-entropy of the task's privileged auxiliary targets
    (``Task.auxiliary_classes``, stored with the demonstrations), predicted from the hidden layer
    by a head used only in training. 0 (default) trains on the teacher's actions alone."""
    auxiliary_targets: tuple[int, ...] = ()
    """Which of the task's auxiliary targets the head learns, by index (empty: all of them)."""
    balance_target: int | None = None
    """Weight each frame's action cross-entropy by the inverse frequency of its class of this
    auxiliary target (by index; the demonstrations must hold targets), so every class's frames
    carry the same share of the loss. On reach the correct object target 2 says which object is
    in view within recognition distance: the frames where the teacher turns away from a nearby
    distractor are 2.6 % of the held-out demonstrations (``experiments/results/correct_object.md``),
    and the students drive on there (#20). None
    (default): every frame weighs the same."""
    mirror: bool = False
    """Train on a random half of every batch mirrored left to right, with TURN_LEFT and
    TURN_RIGHT swapped (and auxiliary targets mirrored, ``Task.auxiliary_mirrors``): the physics
    and the teachers are mirror-symmetric (tested), so the mirror of a demonstration is one too,
    and 20 000 frames of follow the line under MASH's motion are only 15 episodes. It helps with
    some teachers and hurts with others (``experiments/results/imitation.md``, rows ``mirrored``).
    Needs actions named TURN_LEFT and TURN_RIGHT (not the grid's, whose digits do not mirror)."""
    dataset: str = ""
    """Digest of the demonstrations the run learns from (:func:`navsuite.data.dataset_digest`),
    filled in by :func:`~navsuite.learn.imitation.train_bc_on_dataset`; empty for a run on arrays
    given directly. Part of the stored configuration, so a stored run is reused, or resumed, only
    on the same data."""

    def __post_init__(self) -> None:
        if self.net not in NETS:
            raise ValueError(f"unknown network {self.net!r}; choose from {NETS}")
        for name in ("epochs", "batch_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not self.auxiliary_weight >= 0:
            raise ValueError(f"auxiliary_weight must be >= 0, got {self.auxiliary_weight}")
        if self.balance_target is not None and self.balance_target < 0:
            raise ValueError(f"balance_target must be an auxiliary target's index (>= 0), got {self.balance_target}")
        # From the command line or a JSON config the indices come as strings or a list.
        object.__setattr__(self, "auxiliary_targets", tuple(int(index) for index in self.auxiliary_targets))


@dataclass(frozen=True)
class ActiveConfig:
    task: str
    init_checkpoint: str
    """The direct-imitation policy to refine."""
    data_dir: str
    """Demonstrations: ``train/`` (kept in every fine-tuning set) and ``test/`` (test error, β)."""
    budget: float = 0.10
    """Active samples per round, as a fraction of the training-set size (the paper: 5 % and 10 %)."""
    rounds: int = 1
    query: str = "entropy"
    beta: float | None = None
    """Entropy threshold in bits; default: the ``beta_percentile`` of the initial policy's entropies
    on the held-out demonstrations."""
    beta_percentile: float = 90.0
    epochs: int = 3
    """Fine-tuning epochs per round over demonstrations + active samples."""
    lr: float = 2.5e-4
    seed: int = 0
    workers: int = 2
    threads: int = 2
    """torch threads of the fine-tuning; use 1 when another process is busy on the other core."""
    run_root: str = "runs"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    remote: str | None = None
    """Roll out on ``navsuite serve`` at ``HOST:PORT`` instead of in this machine's processes."""
    sample: bool = False
    """The policy acts in the rollouts by drawing from its action distribution (where the rule
    does not hand the step to the teacher), as a student evaluated with sampled actions acts: the
    states it is asked about are then those it visits (``docs/imitation.md``)."""

    def __post_init__(self) -> None:
        if self.query not in QUERIES:
            raise ValueError(f"query must be one of {QUERIES}, got {self.query!r}")
        if not 0 < self.budget <= 1:
            raise ValueError(f"budget must be a fraction in (0, 1], got {self.budget}")
        if self.rounds < 1 or self.epochs < 1:
            raise ValueError("rounds and epochs must be >= 1")


@dataclass(frozen=True)
class DQNConfig:
    """Defaults follow Mnih et al. 2015 scaled to 2 cores; ``algo`` picks the variant."""

    task: str
    steps: int = 100_000
    """Env steps of interaction (pre-training updates are not counted)."""
    algo: str = "dqn"
    net: str = "fast"
    """``fast`` (strided, DQN-like) or ``paper`` (Table 2, ~10x the compute per frame)."""
    n_envs: int = 1
    buffer_size: int = 50_000
    batch_size: int = 32
    lr: float = 1e-4
    gamma: float = 0.99
    learning_starts: int = 1_000
    """Env steps of ε-greedy acting before the first update."""
    train_every: int = 4
    """Env steps per gradient update."""
    target_every: int = 1_000
    """Env steps between target-network copies."""
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    exploration_steps: int | None = None
    """Env steps over which ε decays linearly; default a tenth of ``steps``."""
    double_q: bool = True
    """Double DQN targets (van Hasselt et al. 2016) instead of Mnih et al.'s max. On by default:
    in our debugging runs on the 5x5 grid, Mnih et al.'s targets drove Q-values above the largest
    possible return (1.0) everywhere, and the greedy policy failed its tests from the moment ε
    reached its floor (see docs/dqn.md)."""
    frame_stack: int = 1
    """Frames per state; the paper uses one (its MDP argument, §4.2)."""
    epoch_steps: int | None = None
    """Env steps between test phases; default 2500 on the grid (the paper's epoch), 10 000 otherwise."""
    test_episodes: int | None = None
    """Greedy episodes per test phase; default 1 on the grid (the paper's), 10 otherwise."""
    log_every: int = 1_000
    seed: int = 0
    threads: int = 1
    """torch threads. One: with a subprocess env the other core renders, and with two threads a
    batch-1 forward pass was measured 22x slower whenever another process was busy."""
    async_env: bool | None = None
    """Step the envs in a subprocess while the network updates (default: on for MuJoCo tasks)."""
    run_root: str = "runs"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    # --- dqn_init ---
    init_checkpoint: str | None = None
    """An imitation checkpoint (same ``net``) to start the Q-network from."""
    # --- dqn_demos (Algorithm 2) ---
    alpha_start: float = 0.5
    """Probability that an episode's guide is the teacher (else random), decaying to ``alpha_end``."""
    alpha_end: float = 0.0
    alpha_steps: int | None = None
    """Env steps over which α decays linearly; default all of ``steps``. The paper gives no
    schedule, only that control "gradually shifts" to the learned policy."""
    # --- dqfd ---
    demo_transitions: int = 5_000
    """Teacher transitions in the permanent demonstration buffer."""
    demo_fraction: float = 0.25
    """Share of each batch drawn from the demonstration buffer."""
    pretrain_updates: int = 2_000
    """Updates on demonstrations alone before interaction."""
    margin: float = 0.8
    """Large-margin l(a_E, a) for a != a_E (Hester et al. 2018)."""
    margin_weight: float = 1.0
    n_step: int = 10
    n_step_weight: float = 1.0
    weight_decay: float = 1e-5

    def __post_init__(self) -> None:
        task_spec(self.task)
        if algorithm(self.algo).family != "dqn":
            raise ValueError(f"{self.algo!r} is not a DQN-family algorithm; choose from {DQN_ALGOS}")
        if self.net not in NETS:
            raise ValueError(f"unknown network {self.net!r}; choose from {NETS}")
        for name in ("steps", "threads", "n_envs", "buffer_size", "batch_size", "train_every", "target_every", "frame_stack",
                     "log_every", "n_step"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.alpha_steps is not None and self.alpha_steps < 1:
            raise ValueError(f"alpha_steps must be >= 1, got {self.alpha_steps}")
        for name in ("epsilon_start", "epsilon_end", "alpha_start", "alpha_end", "demo_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 < self.gamma <= 1.0 or not self.lr > 0:
            raise ValueError(f"need 0 < gamma <= 1 and lr > 0, got gamma={self.gamma}, lr={self.lr}")
        if self.algo == "dqn_init" and not self.init_checkpoint:
            raise ValueError("dqn_init needs init_checkpoint (an imitation checkpoint)")
        if self.init_checkpoint and self.frame_stack != 1:
            raise ValueError("an imitation checkpoint sees single frames: use frame_stack=1 with init_checkpoint")
        if self.algo == "dqfd" and self.demo_transitions < 1:
            raise ValueError("dqfd needs demo_transitions >= 1")

    @property
    def on_grid(self) -> bool:
        return task_spec(self.task).is_grid

    def resolved(self) -> "DQNConfig":
        """The config with every ``None`` default filled in for this task."""
        async_env = (not self.on_grid) if self.async_env is None else self.async_env
        return replace(
            self,
            task=task_spec(self.task).slug,
            exploration_steps=self.exploration_steps or max(1, self.steps // 10),
            alpha_steps=self.alpha_steps or self.steps,
            epoch_steps=self.epoch_steps or (2_500 if self.on_grid else 10_000),
            test_episodes=self.test_episodes or (1 if self.on_grid else 10),
            async_env=async_env,
        )


@dataclass(frozen=True)
class A3CConfig:
    """A3C run. Fields left ``None`` take the task's default at construction (grid / MuJoCo), so
    ``config.json`` always records the values a run used."""

    task: str
    """Task slug (or Gymnasium id, stored as the slug)."""
    steps: int = 1_000_000
    """Budget in env steps: frames of the unwrapped env, summed over workers."""
    workers: int = 8
    """Actor-learners, each with its own env (the paper: 8)."""
    processes: int | None = None
    """Processes the workers are spread over. Each process steps its workers' envs together,
    chooses their actions in one batched forward pass and applies one update for all of their
    segments; processes update the shared weights asynchronously (Hogwild). With one worker per
    process this is Mnih et al.'s layout. Default: one per worker on the grid (Mnih et al.'s layout;
    its env costs nothing, so batching has little to save there); one per core on MuJoCo, where
    rendering and the network dominate and batching them pays. k workers per process make k times
    fewer, larger updates (docs/a3c.md)."""
    net: str = "fast"
    """``fast`` (strided convolutions; fits 2 cores) or ``paper`` (Table 2)."""
    lr: float = 1e-4
    """Shared Adam learning rate."""
    gamma: float = 0.99
    """Discount per decision (a frame-skipped action is one decision)."""
    n_steps: int | None = None
    """Decisions per update (t_max): 20 on the grid, 5 on MuJoCo."""
    entropy_coef: float = 0.01
    value_coef: float = 0.5
    """Weight of the mean squared advantage in the loss."""
    max_grad_norm: float = 40.0
    """Each worker's gradient is clipped to this norm before it is applied."""
    action_repeat: int | None = None
    """Frames per decision, rewards summed (the env's ``action_repeat``, rendered once): 1 on the
    grid, 5 on MuJoCo (paper §5.4's frame skip)."""
    epoch_steps: int | None = None
    """Env steps between test phases: 2500 on the grid (paper §5.1), 25 000 on MuJoCo."""
    test_episodes: int | None = None
    """Greedy test episodes per phase: 1 on the grid (paper §5.1), 10 on MuJoCo."""
    log_every: int = 1_000
    """Env steps between training rows of metrics.csv (means over what happened in between)."""
    seed: int = 0
    """Seeds the initial weights, each worker's action sampling and its first env reset."""
    run_root: str = "runs"
    algo: str = "a3c"
    """``a3c``, ``a3c_init`` (needs ``init_checkpoint``) or ``a3c_demos`` (needs ``demo_dir``)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Passed to ``make_env``; stored in checkpoints so evaluation rebuilds the same env."""
    init_checkpoint: str | None = None
    """An imitation checkpoint (same ``net``) whose weights start the policy."""
    demo_dir: str | None = None
    """A dataset directory whose ``train/`` split feeds the demonstration loss."""
    demo_coef: float = 1.0
    """Weight of the demonstration cross-entropy at step 0 (``a3c_demos``)."""
    demo_decay_steps: int = 250_000
    """Env steps over which that weight falls linearly to 0 (one epoch of the paper's 3D runs)."""
    demo_batch_size: int = 32
    """Demonstration frames per worker update."""
    anchor_coef: float = 0.0
    """With ``init_checkpoint``: weight of KL(π_init ‖ π), the initial policy's action distribution
    against the current one on each rollout's own frames, in every update and without decay (the
    demonstration term decays to 0 by design). It holds the actor near the imitation where the
    agent goes: at lr 1e-4 without it, 4 of 6 initialised runs on reach the flag lost the
    imitation policy (README, issue #19). The advantage term can still move the actor where the
    advantages agree. 0: no anchor."""
    value_fit_episodes: int = 64
    """With ``init_checkpoint``: before the first update, the value head is fitted by least squares
    to the discounted returns of this many episodes of the initial policy, the trunk and the policy
    untouched (:mod:`navsuite.learn.value_fit`; 0: the head stays as initialised). Their frames
    count in the budget, at most 10 % of it."""
    rollouts_per_call: int = 2
    """Ray engine only (:mod:`navsuite.learn.a3c_ray`): rollouts, and so updates, in one call of an
    actor, all from the weights it held when the call began (the second one update staler than
    under Hogwild). Each is applied on its own, in order, as every other update; the call's Ray
    costs (a task, its arguments' transfer between nodes, the owner's bookkeeping: together more
    CPU than the rollout itself at one env per actor) are paid once for all. The local engine
    ignores it. ``benchmarks/bench_ray.py`` measures 1 against the default."""

    def __post_init__(self) -> None:
        spec = task_spec(self.task)
        object.__setattr__(self, "task", spec.slug)
        defaults = _GRID_DEFAULTS if spec.is_grid else _MUJOCO_DEFAULTS
        for name, value in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        if self.net not in NETS:
            raise ValueError(f"unknown network {self.net!r}; choose from {NETS}")
        for name in ("steps", "workers", "n_steps", "action_repeat", "epoch_steps", "test_episodes", "log_every",
                     "demo_decay_steps", "demo_batch_size", "rollouts_per_call"):
            if isinstance(getattr(self, name), bool) or not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if isinstance(self.value_fit_episodes, bool) or not isinstance(self.value_fit_episodes, int) \
                or self.value_fit_episodes < 0:
            raise ValueError(f"value_fit_episodes must be an integer >= 0, got {self.value_fit_episodes!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if self.anchor_coef > 0 and not self.init_checkpoint:
            raise ValueError("anchor_coef > 0 anchors to the initial policy: it needs init_checkpoint")
        for name in ("entropy_coef", "demo_coef", "anchor_coef"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("value_coef", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.processes is None:
            object.__setattr__(self, "processes", self.workers if spec.is_grid else min(self.workers, os.cpu_count() or 1))
        if isinstance(self.processes, bool) or not isinstance(self.processes, int) or not 1 <= self.processes <= self.workers:
            raise ValueError(f"processes must be an integer in [1, workers={self.workers}], got {self.processes!r}")
        # Worker w's first reset uses seed*1000 + w: keep every training seed in the train range.
        if self.workers > 1000:
            raise ValueError(f"workers must be <= 1000, got {self.workers}")
        if not 0 <= self.seed < SEED_RANGE // 1000:
            raise ValueError(f"seed must be in [0, {SEED_RANGE // 1000}) so training seeds stay below the test range")
        if algorithm(self.algo).family != "a3c":
            raise ValueError(f"{self.algo!r} is not an A3C-family algorithm; choose from {A3C_ALGOS}")
        if self.algo == "a3c" and (self.init_checkpoint or self.demo_dir):
            raise ValueError("algo 'a3c' learns from scratch: use 'a3c_init' for init_checkpoint, 'a3c_demos' for demo_dir")
        if self.algo == "a3c_init" and (not self.init_checkpoint or self.demo_dir):
            raise ValueError("algo 'a3c_init' needs init_checkpoint and no demo_dir (use 'a3c_demos' to add demos)")
        if self.algo == "a3c_demos" and not self.demo_dir:
            raise ValueError("algo 'a3c_demos' needs demo_dir (a dataset directory with train/)")
        if not isinstance(self.env_kwargs, dict):
            raise ValueError(f"env_kwargs must be a dict, got {type(self.env_kwargs).__name__}")
        if "action_repeat" in self.env_kwargs:
            raise ValueError("set A3CConfig.action_repeat, not env_kwargs['action_repeat']")


@dataclass(frozen=True)
class PipelineConfig:
    task: str
    samples: int = 20000
    """Training demonstrations (the paper: 20 000)."""
    test_samples: int = 20000
    """Held-out demonstrations for the classification error (the paper: 20 000)."""
    net: str = "fast"
    """``fast`` keeps the default job short on 2 cores; ``paper`` is the paper's Table 2 network."""
    epochs: int = BCConfig.epochs
    active_budget: float = 0.10
    """Active samples as a fraction of the training set (the paper: 5 % and 10 %); 0 skips it."""
    active_query: str = "entropy"
    """``entropy`` (Algorithm 1), ``random`` or ``dagger``."""
    active_rounds: int = 1
    active_epochs: int = ActiveConfig.epochs
    episodes: int = 200
    """Evaluation rounds (the paper: 1000)."""
    frame_stack: int = 1
    """Observations of the last k frames (``navsuite.envs.wrappers``); its data lives in
    ``DATA_ROOT/TASK-stackK``, beside the single-frame dataset."""
    seed: int = 0
    workers: int = 2
    """Processes that play episodes (demonstrations, active-learning rollouts, evaluation); 1 plays
    them in this process. The results do not depend on it."""
    data_root: str = "data"
    run_root: str = "runs"
    remote: str | None = None
    """Run every env on ``navsuite serve`` at ``HOST:PORT`` (demonstrations, rollouts, evaluation)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "task", task_spec(self.task).slug)
        for name in ("samples", "test_samples", "epochs", "active_rounds", "active_epochs", "episodes", "frame_stack"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.net not in NETS:
            raise ValueError(f"unknown network {self.net!r}; choose from {NETS}")
        if self.active_query not in QUERIES:
            raise ValueError(f"active_query must be one of {QUERIES}, got {self.active_query!r}")
        if not 0 <= self.active_budget <= 1:
            raise ValueError(f"active_budget must be a fraction in [0, 1] (0 skips active learning), got {self.active_budget}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
