"""Experiments that depend on each other, run in order, once per code and settings.

``make paper`` is a chain of driver invocations (imitation before the active learning that refines
it, before the RL that starts from it ...). Each :class:`Stage` is one invocation of a script in
``experiments/`` with its arguments. :func:`run_stages` runs them in dependency order, each in a
process of its own (a driver is a script, and a crash in one must not take the chain's record
with it), and writes down in a state file which stages finished with which fingerprint: the
digest of the package, the stage's script and its arguments. A stage whose fingerprint is
recorded as finished is skipped; a stage that was killed, or whose code or arguments changed,
runs again, and its driver then skips the rows it already holds for this code
(:meth:`navsuite.results.ResultTable.find_current`), so a resumed chain redoes only what is
missing or stale.

With ``NAVSUITE_RAY`` set (:mod:`navsuite.cluster`) the chain becomes a sweep: every stage is split
into one job per value of its :attr:`Stage.axes` (one per task, method and seed), and each job is
a Ray task on whichever node has the CPUs it asks for, started as soon as the stages it needs have
finished. Jobs write into the same result tables (their rows merge under a file lock), the state
file is written here as they finish, and a job whose node was lost runs again, its trainer taking
up the run's last checkpoint (:func:`navsuite.experiment.train`).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from navsuite import cluster
from navsuite.results import code_fingerprint, replace_text


@dataclass(frozen=True)
class Stage:
    """One driver invocation: ``python SCRIPT ARGS``, after the stages it ``needs``."""

    name: str
    script: Path
    args: tuple[str, ...]
    needs: tuple[str, ...] = ()
    axes: tuple[str, ...] = ()
    """Flags of ``args`` taking several values (``--tasks``, ``--seeds`` ...) whose values are
    independent runs: a sweep runs one job per combination (:meth:`jobs`)."""
    cpus: int = 1
    """CPUs a job of this stage keeps busy (its driver's workers): what it reserves on a cluster."""
    group: str = ""
    """For a job, the stage it was split from; stages that need that stage need all its jobs."""

    def command(self) -> list[str]:
        return [sys.executable, str(self.script), *self.args]

    def shown(self) -> str:
        """The command as a user would type it, from the repository root."""
        return shlex.join(["python", f"{self.script.parent.name}/{self.script.name}", *self.args])

    def jobs(self) -> list[Stage]:
        """One stage per combination of the values of :attr:`axes`, named after them, e.g.
        ``rl[reach_flag,a3c]``; the stage itself when it has no axes."""
        if not self.axes:
            return [replace(self, group=self.name)]
        values = {flag: _values(self.args, flag) for flag in self.axes}
        jobs = []
        for combination in itertools.product(*values.values()):
            chosen = dict(zip(values, combination))
            jobs.append(replace(self, name=f"{self.name}[{','.join(combination)}]", args=_with_values(self.args, chosen),
                                axes=(), group=self.name))
        return jobs

    def fingerprint(self) -> str:
        """The code and settings that decide the stage's results."""
        digest = hashlib.sha256(code_fingerprint(self.script).encode())
        digest.update(json.dumps(self.args).encode())
        return digest.hexdigest()[:16]


def _values(args: tuple[str, ...], flag: str) -> list[str]:
    """The values that follow ``flag`` in ``args``, up to the next flag."""
    if flag not in args:
        raise ValueError(f"axis {flag} is not among the stage's arguments {args}")
    start = args.index(flag) + 1
    end = next((i for i in range(start, len(args)) if args[i].startswith("--")), len(args))
    return list(args[start:end])


def _with_values(args: tuple[str, ...], chosen: dict[str, str]) -> tuple[str, ...]:
    """``args`` with each flag of ``chosen`` followed by its one chosen value only."""
    out: list[str] = []
    skipping = False
    for arg in args:
        if arg.startswith("--"):
            skipping = arg in chosen
            out.append(arg)
            if skipping:
                out.append(chosen[arg])
        elif not skipping:
            out.append(arg)
    return tuple(out)


def in_order(stages: Sequence[Stage]) -> list[Stage]:
    """``stages`` with every stage after those it needs (stable otherwise); an unknown or
    circular need is an error."""
    by_name = {stage.name: stage for stage in stages}
    if len(by_name) != len(stages):
        raise ValueError("stage names must be unique")
    ordered: list[Stage] = []
    visiting: set[str] = set()

    def visit(stage: Stage) -> None:
        if stage in ordered:
            return
        if stage.name in visiting:
            raise ValueError(f"stage {stage.name!r} needs itself through {sorted(visiting)}")
        visiting.add(stage.name)
        for need in stage.needs:
            if need not in by_name:
                raise ValueError(f"stage {stage.name!r} needs {need!r}, which is not a stage")
            visit(by_name[need])
        visiting.discard(stage.name)
        ordered.append(stage)

    for stage in stages:
        visit(stage)
    return ordered


def read_state(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text()) if path.exists() else {}


def run_stages(stages: Sequence[Stage], state_path: Path, *, cwd: Path | None = None,
               log: Callable[[str], None] = print, runner: Callable[[list[str]], int] | None = None) -> dict[str, Any]:
    """Run ``stages`` in dependency order (in ``cwd``), skipping those finished with the same
    fingerprint; stops at the first that fails (SystemExit naming it). Returns the state: per
    stage its command, fingerprint, wall time and finish date. ``runner`` runs a command and
    returns its exit status (a subprocess by default)."""
    state = read_state(state_path)
    if runner is None and cluster.ray_address() is not None:
        return _sweep(stages, state, state_path, cwd, log)
    runner = runner or (lambda command: subprocess.run(command, cwd=cwd, check=False).returncode)
    for stage in in_order(stages):
        if _skipped(stage, state, log):
            continue
        log(f"[paper] {stage.name}: {stage.shown()}")
        start = time.perf_counter()
        status = runner(stage.command())
        if status != 0:
            raise SystemExit(_failure(stage, status))
        _record(state, state_path, stage, time.perf_counter() - start)
    return state


def _skipped(stage: Stage, state: dict[str, Any], log: Callable[[str], None]) -> bool:
    """Whether ``state`` records ``stage`` as finished with its current fingerprint (logged)."""
    done = state.get(stage.name, {})
    if done.get("fingerprint") == stage.fingerprint() and done.get("finished"):
        log(f"[paper] {stage.name}: done ({done['finished']}, {done['wall_s']:.0f} s), skipped")
        return True
    return False


def _failure(stage: Stage, status: int) -> str:
    return (f"[paper] stage {stage.name} failed (exit {status}): {stage.shown()}\n"
            "rerun the same command to resume: finished stages are skipped")


def _record(state: dict[str, Any], state_path: Path, stage: Stage, wall_s: float) -> None:
    state[stage.name] = {"command": stage.shown(), "fingerprint": stage.fingerprint(), "wall_s": round(wall_s, 1),
                         "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    replace_text(state_path, json.dumps(state, indent=1) + "\n")


def _run_job(command: list[str], cwd: str | None) -> tuple[int, float]:
    """A sweep job on a cluster node: the stage's driver as a process of its own, with local
    process pools (the job's CPUs are reserved for it, so it does not reach for the cluster's
    again); returns its exit status and wall time."""
    cluster.enter_driver_directory()
    environment = {name: value for name, value in os.environ.items() if name != cluster.RAY_VARIABLE}
    start = time.perf_counter()
    status = subprocess.run(command, cwd=cwd, env=environment, check=False).returncode
    return status, time.perf_counter() - start


def _sweep(stages: Sequence[Stage], state: dict[str, Any], state_path: Path, cwd: Path | None,
           log: Callable[[str], None]) -> dict[str, Any]:
    """:func:`run_stages` as Ray tasks: every job of every stage, each once the groups it needs
    are finished, at most as many CPUs as the largest node has per job; stops at the first failure
    (cancelling the jobs still running)."""
    ray = cluster.connect()
    largest = max((node["Resources"].get("CPU", 0) for node in ray.nodes() if node["Alive"]), default=1)
    job = ray.remote(max_retries=cluster.RETRIES)(_run_job)
    jobs = [run for stage in in_order(stages) for run in stage.jobs()]
    waiting = [run for run in jobs if not _skipped(run, state, log)]
    groups = {run.group for run in jobs}
    unfinished = {group: {run.name for run in waiting if run.group == group} for group in groups}
    running: dict[Any, Stage] = {}
    while waiting or running:
        for run in [run for run in waiting if not any(unfinished[need] for need in run.needs)]:
            waiting.remove(run)
            log(f"[paper] {run.name}: {run.shown()} (on the cluster)")
            cpus = min(run.cpus, largest)
            running[job.options(num_cpus=cpus).remote(run.command(), None if cwd is None else str(cwd))] = run
        if not running:
            raise SystemExit(f"[paper] jobs {[run.name for run in waiting]} wait for stages that cannot finish")
        ready, _ = ray.wait(list(running), num_returns=1)
        run = running.pop(ready[0])
        status, wall_s = ray.get(ready[0])
        if status != 0:
            for reference in running:
                ray.cancel(reference, force=True)
            raise SystemExit(_failure(run, status))
        unfinished[run.group].discard(run.name)
        _record(state, state_path, run, wall_s)
        log(f"[paper] {run.name}: finished in {wall_s:.0f} s")
    return state
