"""The Ray backend on a real two-node cluster on this machine (issue #23), each node one CPU:
evaluation, demonstrations, A3C and a sweep give what the local path gives, and a worker killed
in the middle of an evaluation or a collection loses and doubles nothing.

Run by ``make test-ray`` (which installs the ``[ray]`` extra); skipped where Ray is missing. The
cluster is Ray's ``cluster_utils`` (:func:`navsuite.cluster.local_cluster`), bound to loopback.
"""
from __future__ import annotations

import csv
import json
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from navsuite import cluster

pytestmark = pytest.mark.cluster
os.environ.update(cluster.KEEP_LOOPBACK)  # before ray is imported (navsuite.cluster.KEEP_LOOPBACK)
pytest.importorskip("ray")

from navsuite.data import collect_split, load_split  # noqa: E402
from navsuite.eval.evaluate import evaluate  # noqa: E402
from navsuite.learn.a3c import train_a3c  # noqa: E402
from navsuite.learn.a3c_ray import RayEngine  # noqa: E402
from navsuite.learn.configs import A3CConfig  # noqa: E402
from navsuite.learn.imitation import BCConfig, Split, train_bc  # noqa: E402
from navsuite.learn.runs import load_checkpoint  # noqa: E402
from navsuite.seeds import EVAL_SEED_BASE  # noqa: E402
from navsuite.stages import Stage, run_stages  # noqa: E402

SMALL = {"width": 40, "height": 30}
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def address():
    with cluster.local_cluster(nodes=2, cpus_per_node=1) as address:
        yield address


@pytest.fixture
def on_ray(address, monkeypatch):
    """This test's episode streams, A3C runs and stages go to the cluster."""
    monkeypatch.setenv(cluster.RAY_VARIABLE, address)
    return address


def kill_a_busy_worker(actor: str, stop: threading.Event, killed: list[int]) -> None:
    """SIGKILL the first process of ``actor`` seen running a call (Ray names it ``ray::ACTOR.METHOD``)."""
    while not stop.is_set():
        found = subprocess.run(["pgrep", "-f", f"ray::{actor}\\."], capture_output=True, text=True).stdout.split()
        if found:
            os.kill(int(found[0]), signal.SIGKILL)
            killed.append(int(found[0]))
            return
        time.sleep(0.05)


def killing(actor: str):
    """A started thread that kills one busy ``actor`` process; ``join()`` it, then read ``killed``."""
    stop, killed = threading.Event(), []
    thread = threading.Thread(target=kill_a_busy_worker, args=(actor, stop, killed), daemon=True)
    thread.start()
    return thread, stop, killed


def split_files(directory: Path) -> dict[str, tuple[np.ndarray, ...]]:
    split = {}
    for path in sorted(directory.glob("*.npz")):
        with np.load(path) as stored:
            split[path.name] = tuple(stored[name] for name in sorted(stored.files))
    return split


def assert_same_split(ours: Path, theirs: Path) -> None:
    a, b = split_files(ours), split_files(theirs)
    assert list(a) == list(b) and a, "different episode files"
    for name in a:
        assert all(np.array_equal(x, y) for x, y in zip(a[name], b[name])), name
    manifest = [json.loads((d / "manifest.json").read_text()) for d in (ours, theirs)]
    assert manifest[0]["episodes"] == manifest[1]["episodes"] and manifest[0]["samples"] == manifest[1]["samples"]


@pytest.fixture(scope="module")
def local_demos(tmp_path_factory):
    """200 teacher samples of reach the flag, collected by the local pool."""
    directory = tmp_path_factory.mktemp("local") / "train"
    collect_split("reach_flag", directory, samples=200, seed=0, workers=2, env_kwargs=SMALL, progress=False)
    return directory


@pytest.fixture(scope="module")
def small_checkpoint(local_demos, tmp_path_factory):
    """A network trained for one epoch on those samples."""
    demos = load_split(local_demos)
    split = Split.from_arrays(demos.frames, demos.actions)
    config = BCConfig(task="reach_flag", net="fast", epochs=1, threads=1, run_root=str(tmp_path_factory.mktemp("bc")),
                      env_kwargs=SMALL, action_names=tuple(demos.manifest["action_names"]))
    return train_bc(config, split, split, progress=False)


def test_a_demo_collection_on_the_cluster_equals_the_local_one_file_by_file(local_demos, on_ray, tmp_path):
    directory = tmp_path / "train"
    collect_split("reach_flag", directory, samples=200, seed=0, workers=2, env_kwargs=SMALL, progress=False)
    assert_same_split(directory, local_demos)


def test_a_worker_killed_during_a_demo_collection_loses_and_doubles_nothing(local_demos, on_ray, tmp_path):
    thread, stop, killed = killing("_ActorRunner")
    directory = tmp_path / "train"
    try:
        collect_split("reach_flag", directory, samples=200, seed=0, workers=2, env_kwargs=SMALL, progress=False)
    finally:
        stop.set()
        thread.join()
    assert killed, "no worker was seen running"
    assert_same_split(directory, local_demos)


def evaluation(checkpoint: Path) -> dict:
    return evaluate("reach_flag", str(checkpoint), episodes=6, seed=EVAL_SEED_BASE, time_limit_scales=[0.3],
                    workers=2, envs_per_worker=1, progress=False)


def test_an_evaluation_on_the_cluster_equals_the_local_one_seed_by_seed(small_checkpoint, address, monkeypatch):
    local = evaluation(small_checkpoint)
    monkeypatch.setenv(cluster.RAY_VARIABLE, address)
    assert evaluation(small_checkpoint)["traces"] == local["traces"]


def test_a_worker_killed_during_an_evaluation_loses_and_doubles_nothing(small_checkpoint, address, monkeypatch):
    local = evaluation(small_checkpoint)
    monkeypatch.setenv(cluster.RAY_VARIABLE, address)
    thread, stop, killed = killing("_ActorRunner")
    try:
        on_ray = evaluation(small_checkpoint)
    finally:
        stop.set()
        thread.join()
    assert killed, "no worker was seen running"
    assert [t["seed"] for t in on_ray["traces"]] == list(range(EVAL_SEED_BASE, EVAL_SEED_BASE + 6))
    assert on_ray["traces"] == local["traces"]


def test_the_cli_switch_sends_an_evaluation_to_the_cluster(address):
    command = [sys.executable, "-m", "navsuite", "teacher", "--task", "grid5", "--episodes", "4", "--workers", "2"]
    local = subprocess.run(command, capture_output=True, text=True, check=True, cwd=ROOT)
    env = {k: v for k, v in os.environ.items() if k != cluster.RAY_VARIABLE}
    on_ray = subprocess.run([*command, "--ray", address], capture_output=True, text=True, check=True, cwd=ROOT, env=env)
    assert on_ray.stdout == local.stdout and "success 100.0%" in local.stdout


def test_a3c_learns_grid5_with_actor_learners_on_both_nodes(on_ray, tmp_path, caplog):
    # 15 000 steps: a single greedy test on grid5 still fails now and then after 7500 or 10 000
    # (on Ray and under Hogwild alike), rarely after that
    config = A3CConfig(task="grid5", workers=2, processes=2, gamma=0.9, steps=15_000, epoch_steps=2500,
                       run_root=str(tmp_path))
    with caplog.at_level(logging.INFO, logger="navsuite.learn.a3c_ray"):
        run = train_a3c(config, progress=False)
    assert "2 actor-learners on 2 nodes" in caplog.text
    # the actors' replicas applied the learner's log in its order: its weights and moments exactly
    assert "2 of 2 replicas hold the learner's weights and moments bit for bit" in caplog.text
    updates, kilobytes, snapshots = re.search(r"(\d+) updates, (\d+) kB of gradient per update, (\d+) snapshots",
                                              caplog.text).groups()
    # one snapshot for both actors, at the start; then only gradients, the 5184 x 256 layer's in
    # factored form: 20 rows x (5184 + 256) + 73 k dense values = 729 kB, where dense takes 5.6 MB
    assert int(updates) > 100 and int(snapshots) == 1 and int(kilobytes) == 729
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["env_steps"] >= 15_000 and state["epoch"] == 6
    with (run / "metrics.csv").open() as f:
        tests = [row for row in csv.DictReader(f) if row["epoch"]]
    assert [row["epoch"] for row in tests] == ["1", "2", "3", "4", "5", "6"]
    assert float(tests[-1]["test_success"]) == 1.0, "the final greedy test failed"


def test_an_a3c_actor_killed_mid_run_gets_a_snapshot_and_the_run_goes_on(on_ray, tmp_path, caplog, monkeypatch):
    """After 100 updates, when each replica holds updates beyond its first snapshot, SIGKILL one
    actor process: Ray restarts it and reruns its queued rollouts, which find no replica and ask
    for a snapshot; the run ends with both replicas in step."""
    killed: list[int] = []
    poll = RayEngine.poll

    def poll_then_kill(engine: RayEngine, *args, **kwargs) -> None:
        poll(engine, *args, **kwargs)
        if engine.updates >= 100 and not killed:
            found = subprocess.run(["pgrep", "-f", "ray::_RemoteLearner"], capture_output=True, text=True).stdout.split()
            os.kill(int(found[0]), signal.SIGKILL)
            killed.append(int(found[0]))

    monkeypatch.setattr(RayEngine, "poll", poll_then_kill)
    config = A3CConfig(task="grid5", workers=2, processes=2, steps=4000, epoch_steps=2000, run_root=str(tmp_path))
    with caplog.at_level(logging.INFO, logger="navsuite.learn.a3c_ray"):
        run = train_a3c(config, progress=False)
    assert killed
    assert "lost its replica (restarted); sending it a snapshot" in caplog.text
    assert "2 of 2 replicas hold the learner's weights and moments bit for bit" in caplog.text
    assert load_checkpoint(run / "checkpoints" / "last.pt")["env_steps"] >= 4000


SCRIPT = """
import json, os, sys, time
out = sys.argv[sys.argv.index("--out") + 1]
values = sys.argv[1:sys.argv.index("--out")]
with open(os.path.join(out, "_".join(values) + ".json"), "w") as f:
    json.dump({"start": time.time(), "ray": os.environ.get("NAVSUITE_RAY"), "values": values}, f)
time.sleep(0.5)
with open(os.path.join(out, "_".join(values) + ".done"), "w") as f:
    f.write(str(time.time()))
"""


def test_a_sweep_runs_one_job_per_run_after_the_stages_it_needs(on_ray, tmp_path):
    script = tmp_path / "job.py"
    script.write_text(SCRIPT)
    out = tmp_path / "out"
    out.mkdir()
    stages = [Stage("first", script, ("--tasks", "a", "b", "--out", str(out)), axes=("--tasks",)),
              Stage("then", script, ("--tasks", "c", "--seeds", "0", "1", "--out", str(out)), needs=("first",),
                    axes=("--tasks", "--seeds"))]
    state = run_stages(stages, tmp_path / "state.json", log=lambda line: None)
    assert sorted(state) == ["first[a]", "first[b]", "then[c,0]", "then[c,1]"]
    jobs = {path.stem: json.loads(path.read_text()) for path in out.glob("*.json")}
    assert {name: job["values"] for name, job in jobs.items()} == {
        "--tasks_a": ["--tasks", "a"], "--tasks_b": ["--tasks", "b"],
        "--tasks_c_--seeds_0": ["--tasks", "c", "--seeds", "0"], "--tasks_c_--seeds_1": ["--tasks", "c", "--seeds", "1"]}
    assert all(job["ray"] is None for job in jobs.values()), "a job reached for the cluster again"
    first_done = max(float((out / f"--tasks_{x}.done").read_text()) for x in "ab")
    assert all(jobs[f"--tasks_c_--seeds_{s}"]["start"] >= first_done for s in "01"), "a job started before its needs"
    logged: list[str] = []
    run_stages(stages, tmp_path / "state.json", log=logged.append)
    assert len(logged) == 4 and all(line.endswith("skipped") for line in logged)
