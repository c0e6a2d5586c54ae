"""Reliability: checkpoints that cannot lie, datasets that cannot lie, runs that resume with
consistent logs after SIGKILL, and a command line whose expected failures are one ``error:`` line
(the server's limits are in ``tests/test_remote.py``). See ``docs/security.md``."""
from __future__ import annotations

import csv
import io
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from navsuite.cli import main
from navsuite.data import DatasetError, collect_demos, collect_split, load_split
from navsuite.eval.evaluate import evaluate
from navsuite.learn.nets import PolicyNet
from navsuite.learn.runs import (
    CheckpointError,
    PolicyCard,
    load_checkpoint,
    policy_from_checkpoint,
    save_checkpoint,
)
from navsuite.seeds import EVAL_SEED_BASE

SMALL = {"width": 40, "height": 30}
CARD = PolicyCard("reach_flag", "bc", "fast", (30, 40, 1), 3, ("GO_FORWARD", "TURN_LEFT", "TURN_RIGHT"), SMALL)


# -- checkpoints ------------------------------------------------------------------------------------


@pytest.fixture
def checkpoint(tmp_path: Path) -> tuple[Path, dict[str, torch.Tensor]]:
    torch.manual_seed(0)
    weights = PolicyNet(CARD.net, CARD.obs_shape, CARD.n_actions).state_dict()
    path = tmp_path / "policy.pt"
    save_checkpoint(path, CARD, model=weights, epoch=3)
    return path, weights


def test_a_flipped_byte_in_the_weights_is_refused_naming_the_file(checkpoint):
    path, weights = checkpoint
    content = bytearray(path.read_bytes())
    largest = max(weights.values(), key=lambda tensor: tensor.numel())
    offset = bytes(content).find(largest.numpy().tobytes()[:64])
    assert offset > 0, "the tensor's bytes are stored as they are"
    content[offset + 17] ^= 0x01  # one bit of one weight
    path.write_bytes(bytes(content))
    with pytest.raises(CheckpointError, match=rf"{path}: corrupt"):
        policy_from_checkpoint(path)


@pytest.mark.parametrize("cut", ["half", "empty"])
def test_a_truncated_or_empty_checkpoint_is_refused_naming_the_file(checkpoint, cut):
    path, _ = checkpoint
    content = path.read_bytes()
    path.write_bytes(content[: len(content) // 2] if cut == "half" else b"")
    with pytest.raises(CheckpointError, match=str(path)):
        load_checkpoint(path)


def test_a_missing_checkpoint_is_the_same_error(tmp_path):
    with pytest.raises(CheckpointError, match=str(tmp_path / "nowhere.pt")):
        load_checkpoint(tmp_path / "nowhere.pt")


def test_a_checkpoint_from_before_digests_loads_and_evaluates_unchanged(checkpoint, tmp_path, caplog):
    """Checkpoints written before the digest (a plain ``torch.save`` of card and weights) still
    load, with a warning, and act exactly as the same weights saved now."""
    path, weights = checkpoint
    legacy = tmp_path / "legacy.pt"
    torch.save({"card": CARD.to_state(), "model": weights, "epoch": 3}, legacy)
    with caplog.at_level(logging.WARNING, logger="navsuite.learn.runs"):
        assert torch.equal(policy_from_checkpoint(legacy)[0].head[0].weight, policy_from_checkpoint(path)[0].head[0].weight)
    assert "no digest" in caplog.text
    reports = [evaluate("reach_flag", str(p), episodes=3, workers=1, seed=EVAL_SEED_BASE, progress=False)
               for p in (legacy, path)]
    assert reports[0]["traces"] == reports[1]["traces"] and reports[0]["results"] == reports[1]["results"]


# -- datasets ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("reference") / "train"
    collect_split("reach_flag", directory, samples=200, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    return directory


def _episode_file(split: Path, index: int) -> Path:
    return split / json.loads((split / "manifest.json").read_text())["episodes"][index]["file"]


def test_every_episode_file_has_its_checksum(reference):
    entries = json.loads((reference / "manifest.json").read_text())["episodes"]
    assert entries and all(len(entry["sha256"]) == 64 for entry in entries)


def test_a_swapped_valid_episode_file_is_a_checksum_error(reference, tmp_path):
    split = Path(shutil.copytree(reference, tmp_path / "train"))
    path = _episode_file(split, 1)
    with np.load(path) as archive:  # a valid file for the same seed and length, other frames
        frames, actions, seed = 255 - archive["frames"], archive["actions"], archive["seed"]
    buffer = io.BytesIO()
    np.savez_compressed(buffer, frames=frames, actions=actions, seed=seed)
    path.write_bytes(buffer.getvalue())
    with pytest.raises(DatasetError, match=rf"{path}: checksum mismatch"):
        load_split(split)


def test_demos_rerecord_a_truncated_file_of_a_complete_split(reference, tmp_path, caplog):
    split = Path(shutil.copytree(reference, tmp_path / "train"))
    path = _episode_file(split, 1)
    path.write_bytes(path.read_bytes()[:100])
    with caplog.at_level(logging.WARNING, logger="navsuite.data.demos"):
        collect_split("reach_flag", split, samples=200, seed=0, workers=1, env_kwargs=SMALL, progress=False)
    assert "re-recording" in caplog.text
    got, expected = load_split(split), load_split(reference)
    np.testing.assert_array_equal(got.frames, expected.frames)
    np.testing.assert_array_equal(got.actions, expected.actions)
    assert got.manifest["episodes"] == expected.manifest["episodes"]


def test_training_refuses_another_tasks_data(tmp_path, capsys):
    data = tmp_path / "flag"
    collect_demos("reach_flag", data, samples=40, test_samples=20, workers=1, env_kwargs=SMALL, progress=False)
    assert main(["train", "--task", "grid5", "--data", str(data), "--runs", str(tmp_path / "runs")]) == 2
    error = capsys.readouterr().err
    assert "holds reach_flag demonstrations, but the run is on grid5" in error
    assert not (tmp_path / "runs").exists(), "nothing was trained"


# -- resume after SIGKILL ---------------------------------------------------------------------------


def _kill_when(process: subprocess.Popen, exists: Path, pattern: str) -> Path:
    """SIGKILL ``process`` as soon as a path matching ``pattern`` exists under ``exists``."""
    while True:
        found = sorted(exists.glob(pattern)) if exists.exists() else []
        if found:
            process.send_signal(signal.SIGKILL)
            process.wait()
            return found[0]
        assert process.poll() is None, process.stderr.read()
        time.sleep(0.01)


def _child(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


DQN_RUN = """
    from navsuite.learn.dqn import DQNConfig, train_dqn
    config = DQNConfig(task="grid5", steps=1000, epoch_steps=100, batch_size=8, buffer_size=500, learning_starts=50,
                       log_every=50, threads=1, run_root={root!r})
    train_dqn(config, resume={resume!r}, progress=False)
"""


def test_dqn_killed_after_its_first_checkpoint_resumes_with_consistent_logs(tmp_path):
    root = tmp_path / "runs"
    checkpoint = _kill_when(_child(DQN_RUN.format(root=str(root), resume=None)), root, "grid5/dqn/*/checkpoints/last.pt")
    run_dir = checkpoint.parent.parent
    resumed = _child(DQN_RUN.format(root=str(root), resume=str(run_dir)))
    assert resumed.wait() == 0, resumed.stderr.read()
    rows, state = _rows(run_dir), load_checkpoint(run_dir)
    steps = [int(row["step"]) for row in rows]
    assert steps == sorted(steps), "the step column never goes back"
    assert sum(1 for row in rows if row["episode_return"]) == state["episodes"], "one row per counted episode"
    assert [int(row["epoch"]) for row in rows if row["test_success"]] == list(range(1, 11))


def test_dqn_resume_drops_the_rows_logged_after_its_checkpoint(tmp_path):
    """The same, with the kill made exact: a run whose checkpoint is older than its last rows."""
    from navsuite.learn.dqn import DQNConfig, train_dqn

    config = dict(task="grid5", epoch_steps=100, batch_size=8, buffer_size=500, learning_starts=50, log_every=50,
                  threads=1, run_root=str(tmp_path))
    run_dir = train_dqn(DQNConfig(**config, steps=100), progress=False)
    stale = run_dir / "checkpoints" / "epoch1.pt"
    shutil.copy(run_dir / "checkpoints" / "last.pt", stale)
    first_epoch = _rows(run_dir)
    train_dqn(DQNConfig(**config, steps=300), resume=run_dir, progress=False)
    os.replace(stale, run_dir / "checkpoints" / "last.pt")  # killed after epoch 3's rows, before its checkpoint
    train_dqn(DQNConfig(**config, steps=300), resume=run_dir, progress=False)
    rows = _rows(run_dir)
    steps = [int(row["step"]) for row in rows]
    assert steps == sorted(steps) and [int(row["epoch"]) for row in rows if row["test_success"]] == [1, 2, 3]
    assert sum(1 for row in rows if row["episode_return"]) == load_checkpoint(run_dir)["episodes"]
    assert rows[: len(first_epoch)] == first_epoch, "what the checkpoint covers is kept as it was"


BC_RUN = """
    import numpy as np
    from navsuite.learn.imitation import BCConfig, Split, train_bc
    rng = np.random.default_rng(0)
    actions = rng.integers(3, size=1200)
    frames = rng.integers(0, 255, size=(1200, 90, 120, 1), dtype=np.uint8)
    config = BCConfig(task="reach_flag", net="fast", epochs=2, threads=1, run_root={root!r})
    train_bc(config, Split.from_arrays(frames, actions), Split.from_arrays(frames[:200], actions[:200]),
             resume={resume!r}, progress=False)
"""


def test_bc_killed_in_its_first_epoch_resumes_to_the_uninterrupted_run(tmp_path):
    killed_root, clean_root = tmp_path / "killed", tmp_path / "clean"
    config = _kill_when(_child(BC_RUN.format(root=str(killed_root), resume=None)), killed_root, "reach_flag/bc/*/config.json")
    run_dir = config.parent
    for child in (_child(BC_RUN.format(root=str(killed_root), resume=str(run_dir))),
                  _child(BC_RUN.format(root=str(clean_root), resume=None))):
        assert child.wait() == 0, child.stderr.read()
    clean_dir = next((clean_root / "reach_flag" / "bc").iterdir())
    resumed, clean = load_checkpoint(run_dir), load_checkpoint(clean_dir)
    assert resumed["epoch"] == clean["epoch"] == 2
    for key, tensor in clean["model"].items():
        assert torch.equal(resumed["model"][key], tensor), key
    columns = ("epoch", "step", "train_loss", "test_error")
    assert [[row[c] for c in columns] for row in _rows(run_dir)] == [[row[c] for c in columns] for row in _rows(clean_dir)]


def test_a_metrics_file_left_empty_by_a_kill_gets_its_header_on_resume(tmp_path):
    """A run killed as it created metrics.csv left an empty file, and its resumed run wrote rows
    without a header (seen once in CI: the killed-BC test above read no ``epoch`` column)."""
    from navsuite.learn.runs import MetricsLog

    (tmp_path / "metrics.csv").write_text("")
    metrics = MetricsLog(tmp_path, ["step", "epoch", "loss"], keep_through=-1)
    metrics.log(5, epoch=1, loss=0.5)
    metrics.close()
    assert _rows(tmp_path) == [{"step": "5", "epoch": "1", "loss": "0.5"}]


# -- the command line -------------------------------------------------------------------------------


def _exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exit_:  # argparse's errors
        return int(exit_.code)


BAD_INVOCATIONS = {
    "train: missing data": ["train", "--task", "reach_flag", "--data", "{missing}"],
    "train: missing run to resume": ["train", "--task", "grid5", "--algo", "dqn", "--resume", "{missing}"],
    "train: missing init checkpoint": ["train", "--task", "grid5", "--algo", "dqn_init", "--init", "{missing}.pt"],
    "train: active without init": ["train", "--task", "reach_flag", "--algo", "active"],
    "train: negative seed": ["train", "--task", "grid5", "--algo", "dqn", "--seed", "-1"],
    "train: infinite lr": ["train", "--task", "grid5", "--lr", "inf"],
    "eval: missing checkpoint": ["eval", "--task", "reach_flag", "--checkpoint", "{missing}.pt"],
    "eval: infinite time limit": ["eval", "--task", "reach_flag", "--time-limit-scale", "inf"],
    "eval: nan time limit": ["eval", "--task", "reach_flag", "--time-limit-scale", "nan"],
    "video: missing checkpoint": ["video", "--task", "reach_flag", "--checkpoint", "{missing}", "--out", "{tmp}/v.mp4"],
    "demos: negative seed": ["demos", "--task", "grid5", "--seed", "-1"],
    "demos: zero samples": ["demos", "--task", "grid5", "--samples", "0"],
    "teacher: infinite time limit": ["teacher", "--task", "grid5", "--time-limit-scale", "inf"],
    "teacher: not a number": ["teacher", "--task", "grid5", "--episodes", "many"],
    "teacher: unknown task": ["teacher", "--task", "reach_the_moon"],
    "pipeline: budget above 1": ["pipeline", "--task", "grid5", "--active-budget", "2"],
    "serve: port out of range": ["serve", "--port", "70000"],
    "serve: infinite idle timeout": ["serve", "--idle-timeout", "inf"],
}


@pytest.mark.parametrize("argv", BAD_INVOCATIONS.values(), ids=BAD_INVOCATIONS)
def test_expected_failures_are_one_error_line_and_exit_2(argv, tmp_path, capsys):
    argv = [arg.format(missing=tmp_path / "missing", tmp=tmp_path) for arg in argv]
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert sum("error:" in line for line in err.splitlines()) == 1, err


def test_a_missing_dataset_says_how_to_record_it(tmp_path, capsys):
    assert _exit_code(["train", "--task", "reach_flag", "--data", str(tmp_path / "none")]) == 2
    assert "navsuite demos --task reach_flag" in capsys.readouterr().err


def test_the_installed_entry_point_exits_2_too(tmp_path):
    result = subprocess.run([sys.executable, "-m", "navsuite", "eval", "--task", "grid5", "--checkpoint",
                             str(tmp_path / "none.pt")], capture_output=True, text=True, timeout=600)
    assert result.returncode == 2 and result.stderr.strip().endswith("no checkpoint there"), result.stderr
