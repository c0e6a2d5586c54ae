"""The package as a user installs it: build the wheel, install it into a fresh venv with the core
dependencies only (no torch), and from outside the repository make every registered env, step
it, run one teacher episode of each task and the ``navsuite teacher`` command; then add the
``[train]`` extra to the same venv and collect, train and evaluate from the command line.

One test, not several: under ``pytest -n 2`` tests of a module may run on different workers, and
each would build its own venv."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from navsuite.envs.registration import TASKS

REPO = Path(__file__).resolve().parents[1]
PIP_INSTALL = ("-q", "--no-compile", "-c", str(REPO / "constraints.txt"))
"""At the pinned versions. ``--no-compile``: byte-compiling torch's thousands of modules was most
of the time pip took to install it; Python compiles what it imports either way."""

USER_SCRIPT = """
    import importlib.util
    import gymnasium
    import navsuite
    from navsuite.envs.registration import DISKS_EATEN, TASKS, make_env
    from navsuite.rollout import TeacherPolicy, run_episode

    assert importlib.util.find_spec("torch") is None, "the core install must not bring torch"
    assert "site-packages" in navsuite.__file__, navsuite.__file__
    for spec in TASKS.values():
        env = gymnasium.make(spec.env_id)
        observation, _ = env.reset(seed=0)
        assert observation.shape == env.observation_space.shape
        env.step(env.action_space.sample())
        env.close()
        # teachers read the simulator, not the pixels: small frames keep the long mash episodes quick
        small = {} if spec.is_grid else {"width": 40, "height": 30}
        episode = run_episode(make_env(spec.slug, **small), TeacherPolicy(), seed=1)
        assert episode.disks_eaten > 0 if spec.scoring == DISKS_EATEN else episode.success, spec.slug
        print(spec.slug, "ok", episode.steps)
"""


def _fresh_venv(root: Path) -> tuple[Path, Path]:
    """A venv holding the built wheel and the core dependencies, at the pinned versions; and the wheel."""
    run = lambda *cmd: subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=900)  # noqa: E731
    run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(root / "dist"), str(REPO))
    (wheel,) = (root / "dist").glob("navsuite-*.whl")
    run(sys.executable, "-m", "venv", str(root / "venv"))
    run(str(root / "venv" / "bin" / "pip"), "install", *PIP_INSTALL, str(wheel))
    return root / "venv", wheel


@pytest.mark.long
def test_the_wheel_runs_every_env_and_teacher_without_torch_and_trains_with_the_extra(tmp_path_factory, tmp_path):
    fresh_venv, wheel = _fresh_venv(tmp_path_factory.mktemp("wheel"))
    python = fresh_venv / "bin" / "python"
    result = subprocess.run([str(python), "-c", textwrap.dedent(USER_SCRIPT)], cwd=tmp_path, capture_output=True,
                            text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count(" ok ") == len(TASKS), result.stdout
    teacher = subprocess.run([str(fresh_venv / "bin" / "navsuite"), "teacher", "--task", "follow_line", "--episodes", "1",
                              "--workers", "1"], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert teacher.returncode == 0 and "follow_line: success 100.0%" in teacher.stdout, teacher.stderr

    install = subprocess.run([str(fresh_venv / "bin" / "pip"), "install", *PIP_INSTALL, f"{wheel}[train]"],
                             capture_output=True, text=True, timeout=900)
    assert install.returncode == 0, install.stderr
    navsuite = lambda *args: subprocess.run([str(fresh_venv / "bin" / "navsuite"), *args], cwd=tmp_path,  # noqa: E731
                                            capture_output=True, text=True, timeout=900)
    demos = navsuite("demos", "--task", "grid5", "--samples", "60", "--test-samples", "30", "--workers", "1")
    assert demos.returncode == 0 and "train: 60 samples" in demos.stdout, demos.stderr
    train = navsuite("train", "--task", "grid5", "--epochs", "2", "--runs", "runs", "--seed", "3")
    assert train.returncode == 0, train.stderr
    checkpoint = train.stdout.split("checkpoint: ")[1].split()[0]
    assert checkpoint.startswith("runs/") and (tmp_path / checkpoint).is_file(), train.stdout
    evaluation = navsuite("eval", "--task", "grid5", "--checkpoint", checkpoint, "--episodes", "5", "--workers", "1")
    assert evaluation.returncode == 0 and "time limit x1.0 (100 steps): success" in evaluation.stdout, evaluation.stderr
