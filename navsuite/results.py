"""Results files record how to regenerate them: the command line, the date and the versions of the
libraries that decide the numbers (the seed lives in each record). Every JSON under
``experiments/results`` is written through here.

The versions are there because pip resolves ``mujoco>=3.2`` to whatever is newest, and physics
changes between releases: a robot turning in place drifts off its spot under MuJoCo 3.14.0 and
stays exactly on it under 4.1.0 (which is how a division by zero in the reach-the-correct-object
teacher came to light)."""
from __future__ import annotations

import json
import shlex
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any


def command_line() -> str:
    """The command that is running, as a user would type it."""
    program = "python -m navsuite" if sys.argv[0].endswith(("navsuite/__main__.py", "navsuite")) else f"python {sys.argv[0]}"
    return " ".join([program, shlex.join(sys.argv[1:])]) if sys.argv[1:] else program


VERSIONED = ("mujoco", "torch", "gymnasium", "numpy")


def library_versions() -> dict[str, str]:
    """Installed versions of the libraries in ``VERSIONED`` (absent ones are left out)."""
    versions = {}
    for name in VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def write_results(path: str | Path, record: dict[str, Any], indent: int = 1) -> Path:
    """Write ``record`` as JSON, preceded by the command, the date and the library versions."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    stamped = {"command": command_line(), "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
               "versions": library_versions(), **record}
    target.write_text(json.dumps(stamped, indent=indent) + "\n")
    return target
