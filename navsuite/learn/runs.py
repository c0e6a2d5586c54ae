"""Run directories, metrics and checkpoints shared by every learner.

A run lives in ``runs/{task}/{algo}/{seed}-{timestamp}/`` with ``config.json``, ``metrics.csv``,
TensorBoard event files, ``checkpoints/last.pt`` and ``code``: the fingerprint of the package that
started it (:func:`navsuite.results.package_fingerprint`), so drivers take up only runs that the
code running now trained (:func:`earlier_run`). Checkpoints are written atomically (temp file
then rename), so an interrupted run always leaves a loadable one, and ``--resume`` continues it.

Every checkpoint carries a :class:`PolicyCard` under ``"card"``: what the policy is (task,
algorithm, network, observation shape, actions) and the env options it acts in. Every reader asks
the card, never loose keys, and :meth:`PolicyCard.check_env` refuses an env that does not match.
Checkpoints load with ``weights_only=True``: they hold tensors and plain Python values only, so
loading one cannot run code. Each also stores a sha256 of everything else it holds (weights,
optimizer state, counters, card), verified on load, so a flipped bit or a file cut short is a
:class:`CheckpointError` naming the file instead of a policy that silently acts differently. The
digest guards against corruption, not against someone who rewrites the file and its digest.
"""
from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

import gymnasium
import torch
from torch.utils.tensorboard import SummaryWriter

from navsuite.envs.registration import task_spec
from navsuite.learn.nets import PolicyNet
from navsuite.results import package_fingerprint

log = logging.getLogger(__name__)


def new_run_dir(root: str | Path, task: str, algo: str, seed: int) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path(root) / task / algo / f"{seed}-{stamp}"
    suffix = 1
    while path.exists():
        suffix += 1
        path = Path(root) / task / algo / f"{seed}-{stamp}-{suffix}"
    (path / "checkpoints").mkdir(parents=True)
    (path / CODE_FILE).write_text(package_fingerprint() + "\n")
    return path


CODE_FILE = "code"
"""The file of a run directory that holds the fingerprint of the package that started the run."""


def trained_by_current_code(run_dir: Path) -> bool:
    """Whether the package running now is the one that started ``run_dir`` (runs that predate
    the record are not)."""
    path = Path(run_dir) / CODE_FILE
    return path.is_file() and path.read_text().strip() == package_fingerprint()


def write_config(run_dir: Path, config: Any) -> None:
    """``config.json``, written atomically: a run killed while writing it still resumes."""
    data = asdict(config) if is_dataclass(config) else dict(config)
    temporary = run_dir / "config.json.tmp"
    temporary.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(temporary, run_dir / "config.json")


def read_config(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no config.json)")
    return json.loads(path.read_text())


def earlier_run(config: Any) -> tuple[Path | None, bool]:
    """The newest run under ``config.run_root`` whose stored configuration is ``config``'s and
    that the code running now started (:func:`trained_by_current_code`), and whether its last
    checkpoint reached ``config``'s budget (:func:`reached_budget`); ``(None, False)`` when there
    is none. Drivers take such a run up instead of starting anew. The code matters as much as the
    configuration: a change that adds no config field (a fixed loss, another default inside a
    trainer) must train again, or a row would stamp the new code's fingerprint on an old
    training."""
    resolved = config.resolved() if hasattr(config, "resolved") else config  # what the trainer stores
    stored = json.loads(json.dumps(asdict(resolved), default=str))
    folder = Path(config.run_root) / config.task / config.algo
    for run in sorted(folder.glob(f"{config.seed}-*"), key=lambda path: path.stat().st_mtime, reverse=True):
        try:
            if read_config(run) != stored or not trained_by_current_code(run):
                continue
        except (FileNotFoundError, json.JSONDecodeError):
            continue
        checkpoint = run / "checkpoints" / "last.pt"
        return run, checkpoint.exists() and reached_budget(config, load_checkpoint(checkpoint))
    return None, False


def reached_budget(config: Any, state: dict[str, Any]) -> bool:
    """Whether a run's checkpoint ``state`` is the end of ``config``'s run: its env steps for
    learning from experience (``steps``), its epochs for behavioural cloning (``epochs``)."""
    if hasattr(config, "steps"):
        return state.get("env_steps", 0) >= config.steps
    return state.get("epoch", 0) >= config.epochs


CLEANRL_TAGS = {"episode_return": "charts/episodic_return", "episode_length": "charts/episodic_length",
                "sps": "charts/SPS"}
"""The TensorBoard tags every learner shares, CleanRL's, so DQN's and A3C's curves overlay."""


class MetricsLog:
    """One row per call to :meth:`log`, to ``metrics.csv`` and TensorBoard. TensorBoard tags follow
    CleanRL (``losses/...``, ``charts/...``): :data:`CLEANRL_TAGS`, then ``tags`` (a learner's
    losses), map a field to its tag; other fields go to ``charts/FIELD``.

    ``keep_through`` is for a resumed run: the step of the checkpoint it resumes from (-1 when it
    starts over). Rows logged after that step, by the run that was stopped, are dropped from the
    CSV and purged from TensorBoard, since the resumed run logs those steps again; without it a
    killed run's tail would stay, and the step column would go backwards."""

    def __init__(self, run_dir: Path, fields: list[str], tags: dict[str, str] | None = None,
                 keep_through: int | None = None) -> None:
        self.path = run_dir / "metrics.csv"
        self.fields = fields
        self.tags = {**CLEANRL_TAGS, **(tags or {})}
        if keep_through is not None and self.path.exists():
            self._drop_rows_after(keep_through)
        if not self._has_header():
            # written whole, then renamed into place: a run killed here leaves no file, not an
            # empty one that a resumed run would append header-less rows to
            temporary = self.path.with_suffix(".tmp")
            with temporary.open("w", newline="") as f:
                csv.writer(f).writerow(fields)
            os.replace(temporary, self.path)
        purge = None if keep_through is None else keep_through + 1
        self.tensorboard = SummaryWriter(str(run_dir), purge_step=purge)

    def _has_header(self) -> bool:
        if not self.path.exists():
            return False
        with self.path.open(newline="") as f:
            return "step" in next(csv.reader(f), [])

    def _drop_rows_after(self, step: int) -> None:
        with self.path.open(newline="") as f:
            rows = list(csv.reader(f))
        if not rows or "step" not in rows[0]:
            return
        column = rows[0].index("step")
        kept = [rows[0]] + [row for row in rows[1:] if len(row) > column and row[column] and float(row[column]) <= step]
        if len(kept) < len(rows):
            log.info("%s: dropping %d rows logged after step %d", self.path, len(rows) - len(kept), step)
        temporary = self.path.with_suffix(".tmp")
        with temporary.open("w", newline="") as f:
            csv.writer(f).writerows(kept)
        os.replace(temporary, self.path)

    def log(self, step: int, **values: float) -> None:
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([values.get(field, step if field == "step" else "") for field in self.fields])
        for key, value in values.items():
            if isinstance(value, (int, float)):
                self.tensorboard.add_scalar(self.tags.get(key, f"charts/{key}"), value, step)
        self.tensorboard.flush()

    def close(self) -> None:
        self.tensorboard.close()


@dataclass(frozen=True)
class PolicyCard:
    """What a checkpoint's policy is and the env it acts in."""

    task: str
    algo: str
    net: str
    obs_shape: tuple[int, ...]
    """What the network sees, (H, W, C); with ``frame_stack`` > 1, C holds the stacked frames."""
    n_actions: int
    action_names: tuple[str, ...] = ()
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Options of the env it was trained in (frame stack, action repeat …); evaluation rebuilds it."""
    frame_stack: int = 1
    """Frames a DQN run stacks in its replay memory (not an env option: the env gives one frame)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "obs_shape", tuple(int(n) for n in self.obs_shape))
        object.__setattr__(self, "action_names", tuple(str(name) for name in self.action_names))
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))

    def to_state(self) -> dict[str, Any]:
        """The card as plain values, for a checkpoint."""
        state = asdict(self)
        return {**state, "obs_shape": list(self.obs_shape), "action_names": list(self.action_names)}

    @classmethod
    def from_state(cls, state: dict[str, Any], source: str | Path = "checkpoint") -> PolicyCard:
        """The card of a loaded checkpoint; checkpoints written before cards kept the same fields at
        the top level, and are read from there."""
        fields = state.get("card", state)
        try:
            return cls(task=fields["task"], algo=fields.get("algo", "bc"), net=fields["net"],
                       obs_shape=fields["obs_shape"], n_actions=int(fields["n_actions"]),
                       action_names=fields.get("action_names") or (), env_kwargs=fields.get("env_kwargs") or {},
                       frame_stack=int(fields.get("frame_stack", 1)))
        except (KeyError, TypeError, ValueError) as error:
            raise CheckpointError(f"{source}: no usable policy card ({error!r})") from None

    def check_env(self, task: str, env: gymnasium.Env, source: str | Path = "checkpoint") -> None:
        """Raise :class:`PolicyMismatch` naming every difference between this policy and ``env``."""
        problems = []
        if task_spec(task).slug != self.task:
            problems.append(f"task: the policy's is {self.task}, the env's {task_spec(task).slug}")
        shape = tuple(env.observation_space.shape)
        expected = (*self.obs_shape[:2], self.obs_shape[2] // self.frame_stack)
        if shape != expected:
            problems.append(f"observation shape: the policy sees {expected} per frame, the env gives {shape}")
        n_actions = int(env.action_space.n)
        names = tuple(getattr(env.unwrapped, "action_names", ()) or ())
        if n_actions != self.n_actions or (self.action_names and names and names != self.action_names):
            problems.append(f"actions: the policy's are {self.action_names or self.n_actions}, the env's {names or n_actions}")
        if problems:
            raise PolicyMismatch(f"{source} does not fit this env: " + "; ".join(problems))


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable, corrupt or not a navsuite checkpoint; names the path."""


class PolicyMismatch(ValueError):
    """A policy evaluated in an env it was not trained for (task, observations or actions differ)."""


DIGEST_KEY = "sha256"


def state_digest(state: dict[str, Any]) -> str:
    """sha256 over a checkpoint's contents (without its digest): every tensor's dtype, shape and
    bytes and every other value's type and repr, walked in sorted key order so the digest depends
    on the contents alone."""
    digest = hashlib.sha256()

    def feed(key: str, value: Any) -> None:
        digest.update(key.encode())
        if isinstance(value, torch.Tensor):
            tensor = value.detach().cpu().contiguous()
            digest.update(f"tensor {tensor.dtype} {tuple(tensor.shape)}".encode())
            digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
        elif isinstance(value, dict):
            for name in sorted(value, key=str):
                feed(f"{key}/{name}", value[name])
        elif isinstance(value, (list, tuple)):
            digest.update(f"{type(value).__name__} {len(value)}".encode())
            for index, item in enumerate(value):
                feed(f"{key}[{index}]", item)
        else:
            digest.update(f"{type(value).__name__} {value!r}".encode())

    feed("", {key: value for key, value in state.items() if key != DIGEST_KEY})
    return digest.hexdigest()


def save_checkpoint(path: Path, card: PolicyCard, **state: Any) -> None:
    """Write ``card``, ``state`` and their digest to ``path`` atomically (temp file, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    contents = {"card": card.to_state(), **state}
    contents[DIGEST_KEY] = state_digest(contents)
    temporary = path.with_suffix(".tmp")
    torch.save(contents, temporary)
    os.replace(temporary, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint's contents (``path`` may be a run directory: its last checkpoint), its digest
    verified; checkpoints written before digests load with a warning."""
    path = Path(path)
    if path.is_dir():  # a run directory
        path = path / "checkpoints" / "last.pt"
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint there")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several types for a truncated, foreign or unsafe file
        raise CheckpointError(f"{path}: not a loadable navsuite checkpoint ({type(error).__name__}: {error})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: not a navsuite checkpoint (holds a {type(state).__name__})")
    stored = state.pop(DIGEST_KEY, None)
    if stored is None:
        log.warning("%s has no digest (written before navsuite stored one); its integrity is not checked", path)
    elif stored != state_digest(state):
        raise CheckpointError(f"{path}: corrupt: its contents do not match the sha256 stored with them")
    return state


def checkpoint_to_resume(run_dir: str | Path) -> dict[str, Any] | None:
    """The last checkpoint of a run being resumed, or None when the run was stopped before it
    wrote one: it then starts over in the same directory."""
    path = Path(run_dir) / "checkpoints" / "last.pt"
    if not path.exists():
        log.warning("%s has no checkpoint yet (stopped before its first): starting it over", run_dir)
        return None
    return load_checkpoint(path)


def load_card(path: str | Path) -> PolicyCard:
    """The :class:`PolicyCard` of the checkpoint at ``path`` (or a run directory's last one)."""
    return PolicyCard.from_state(load_checkpoint(path), path)


def policy_from_checkpoint(path: str | Path) -> tuple[PolicyNet, PolicyCard]:
    """The network stored in a checkpoint (or a run directory's last one) and its card."""
    state = load_checkpoint(path)
    card = PolicyCard.from_state(state, path)
    net = PolicyNet(card.net, card.obs_shape, card.n_actions)
    net.load_state_dict(state["model"])
    net.eval()
    return net, card
