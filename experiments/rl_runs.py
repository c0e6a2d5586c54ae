"""What the RL experiment scripts share: one entry point for every DQN/A3C variant, the test curve
a run logged, and the rows kept in a results JSON so an interrupted experiment resumes."""
from __future__ import annotations

import csv
import fcntl
import json
from pathlib import Path
from typing import Any

from navsuite.learn.runs import load_checkpoint
from navsuite.results import write_results

GRID_IMITATION_DEMOS = 5
"""Teacher episodes behind imitation on the grid (the paper's Fig. 10 setting)."""


def train(algo: str, **config: Any) -> Path:
    """Train a DQN-family (``dqn*``, ``dqfd``) or A3C-family (``a3c*``) run; returns its directory."""
    if algo.startswith("a3c"):
        from navsuite.learn.a3c import A3CConfig, train_a3c

        return train_a3c(A3CConfig(algo=algo, **config))
    from navsuite.learn.dqn import DQNConfig, train_dqn

    return train_dqn(DQNConfig(algo=algo, **config))


def grid_imitation(task: str, data_dir: Path, seed: int, runs: str,
                   demonstrations: int = GRID_IMITATION_DEMOS) -> tuple[Path, int]:
    """BC (fast net) on ``demonstrations`` teacher episodes of a grid, stored as a dataset in
    ``data_dir`` (``train/`` and a one-episode ``test/``, reused when present) so that methods
    which read demonstrations (``a3c_demos``) see the same ones. The grid is static, so each
    episode is the shortest path from the start. Returns the run directory and the sample count."""
    from navsuite.data import collect_split, load_split
    from navsuite.envs.registration import make_env
    from navsuite.eval.rollout import run_episode, teacher_policy
    from navsuite.learn.imitation import BCConfig, Split, train_bc
    from navsuite.seeds import TEST_SEED_BASE, TRAIN_SEED_BASE

    probe = make_env(task)
    path_length = run_episode(probe, teacher_policy, seed=TRAIN_SEED_BASE).steps  # frames with a label
    probe.close()
    samples = demonstrations * path_length
    data_dir = Path(data_dir)
    collect_split(task, data_dir / "train", samples=samples, seed=TRAIN_SEED_BASE, workers=1, progress=False)
    collect_split(task, data_dir / "test", samples=path_length, seed=TEST_SEED_BASE, workers=1, progress=False)
    train_split, test_split = load_split(data_dir / "train"), load_split(data_dir / "test")
    config = BCConfig(task=task, net="fast", epochs=60, batch_size=16, lr=5e-4, seed=seed, threads=1, run_root=runs,
                      action_names=tuple(train_split.manifest["action_names"]))
    run_dir = train_bc(config, Split.from_arrays(train_split.frames, train_split.actions),
                       Split.from_arrays(test_split.frames, test_split.actions), progress=False)
    return run_dir, samples


def read_test_curve(run_dir: Path) -> list[dict[str, float]]:
    """The test phases of a run, in order: step, epoch, test_return, test_success, test_score."""
    with (Path(run_dir) / "metrics.csv").open() as f:
        rows = [row for row in csv.DictReader(f) if row.get("test_success")]
    fields = ("step", "epoch", "test_return", "test_success", "test_score")
    return [{name: float(row[name]) for name in fields} for row in rows]


def run_summary(run_dir: Path) -> dict[str, Any]:
    """Env steps, the last test phase and, for DQN-family runs, the episode count and how many
    episodes and actions came from the teacher (Algorithm 2's guide)."""
    state = load_checkpoint(run_dir)
    curve = read_test_curve(run_dir)
    teacher = {key: int(state[key]) for key in ("teacher_episodes", "teacher_actions") if key in state}
    if teacher:
        teacher["train_episodes"] = int(state["episodes"])  # finished ones; "episodes" in a row is the evaluation's
    return {"run_dir": str(run_dir), "env_steps": int(state["env_steps"]), "curve": curve,
            "final_test_success": curve[-1]["test_success"] if curve else None, **teacher}


class Rows:
    """Rows of a results JSON keyed by some of their fields; a stored row is not recomputed.

    Several experiment processes may share one file (DQN runs use one core each, so two run side
    by side on 2 cores): :meth:`save` re-reads the file under a lock and applies only the rows this
    process added, so neither process drops the other's rows."""

    def __init__(self, path: Path, key: tuple[str, ...]) -> None:
        self.path = Path(path)
        self.key = key
        self.rows: list[dict[str, Any]] = self._read()
        self._added: list[dict[str, Any]] = []

    def _read(self) -> list[dict[str, Any]]:
        return json.loads(self.path.read_text())["rows"] if self.path.exists() else []

    def _same(self, a: dict[str, Any], b: dict[str, Any]) -> bool:
        return all(a.get(k) == b.get(k) for k in self.key)

    def _merge(self, rows: list[dict[str, Any]], row: dict[str, Any]) -> list[dict[str, Any]]:
        return [r for r in rows if not self._same(r, row)] + [row]

    def find(self, **wanted: Any) -> dict[str, Any] | None:
        return next((row for row in self.rows if self._same(row, wanted)), None)

    def add(self, row: dict[str, Any]) -> None:
        self.rows = self._merge(self.rows, row)
        self._added.append(row)

    def save(self, **fields: Any) -> dict[str, Any]:
        """Write the rows (and ``fields``) with the command and date; returns the record as stored,
        for the Markdown and plot writers."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path.with_name(self.path.name + ".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            rows = self._read()
            for row in self._added:
                rows = self._merge(rows, row)
            self.rows = rows
            return json.loads(write_results(self.path, {**fields, "rows": rows}).read_text())
