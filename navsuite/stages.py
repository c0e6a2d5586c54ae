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
"""
from __future__ import annotations

import hashlib
import json
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from navsuite.results import code_fingerprint, replace_text


@dataclass(frozen=True)
class Stage:
    """One driver invocation: ``python SCRIPT ARGS``, after the stages it ``needs``."""

    name: str
    script: Path
    args: tuple[str, ...]
    needs: tuple[str, ...] = ()

    def command(self) -> list[str]:
        return [sys.executable, str(self.script), *self.args]

    def shown(self) -> str:
        """The command as a user would type it, from the repository root."""
        return shlex.join(["python", f"{self.script.parent.name}/{self.script.name}", *self.args])

    def fingerprint(self) -> str:
        """The code and settings that decide the stage's results."""
        digest = hashlib.sha256(code_fingerprint(self.script).encode())
        digest.update(json.dumps(self.args).encode())
        return digest.hexdigest()[:16]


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
    runner = runner or (lambda command: subprocess.run(command, cwd=cwd, check=False).returncode)
    state = read_state(state_path)
    for stage in in_order(stages):
        fingerprint = stage.fingerprint()
        done = state.get(stage.name, {})
        if done.get("fingerprint") == fingerprint and done.get("finished"):
            log(f"[paper] {stage.name}: done ({done['finished']}, {done['wall_s']:.0f} s), skipped")
            continue
        log(f"[paper] {stage.name}: {stage.shown()}")
        start = time.perf_counter()
        status = runner(stage.command())
        if status != 0:
            raise SystemExit(f"[paper] stage {stage.name} failed (exit {status}): {stage.shown()}\n"
                             "rerun the same command to resume: finished stages are skipped")
        state[stage.name] = {"command": stage.shown(), "fingerprint": fingerprint,
                             "wall_s": round(time.perf_counter() - start, 1),
                             "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        replace_text(state_path, json.dumps(state, indent=1) + "\n")
    return state
