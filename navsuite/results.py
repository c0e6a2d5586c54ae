"""Results files record how to regenerate them: the command line and the date (the seed lives in
each record). Every JSON under ``experiments/results`` is written through here."""
from __future__ import annotations

import json
import shlex
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any


def command_line() -> str:
    """The command that is running, as a user would type it."""
    program = "python -m navsuite" if sys.argv[0].endswith(("navsuite/__main__.py", "navsuite")) else f"python {sys.argv[0]}"
    return " ".join([program, shlex.join(sys.argv[1:])]) if sys.argv[1:] else program


def write_results(path: str | Path, record: dict[str, Any], indent: int = 1) -> Path:
    """Write ``record`` as JSON, preceded by the command and the date."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    stamped = {"command": command_line(), "date": datetime.now(timezone.utc).isoformat(timespec="seconds"), **record}
    target.write_text(json.dumps(stamped, indent=indent) + "\n")
    return target
