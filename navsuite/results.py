"""Results files: what every JSON under ``experiments/results`` is written through.

Each file records how to regenerate it: the command line, the date and the versions of the
libraries that decide the numbers (the seed lives in each record). The versions are there because
pip resolves ``mujoco>=3.2`` to whatever is newest, and physics changes between releases: a robot
turning in place drifts off its spot under MuJoCo 3.14.0 and stays exactly on it under 4.1.0
(which is how a division by zero in the reach-the-correct-object teacher came to light).

An experiment's file holds a list of ``rows``, kept in a :class:`ResultTable`. Experiments run
for hours and several run side by side (DQN runs use one core each, so two share 2 cores, and an
active-learning run with another frame stack shares ``active.json``), so a table never writes a
file from its own copy of it: :meth:`ResultTable.save` re-reads the file under a lock, applies
this process's changes and replaces the file in one step, and no process loses another's rows.
"""
from __future__ import annotations

import ast
import fcntl
import hashlib
import json
import os
import shlex
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime, timezone
from functools import cache, partial
from importlib import metadata
from pathlib import Path
from typing import Any

Row = dict[str, Any]


def command_line() -> str:
    """The command that is running, as a user would type it (a script inside the working directory
    by its relative path: ``make paper`` starts its drivers by their full paths)."""
    script = Path(sys.argv[0]).resolve() if sys.argv[0] else None
    if script is not None and script.is_relative_to(Path.cwd()):
        script = script.relative_to(Path.cwd())
    program = "python -m navsuite" if sys.argv[0].endswith(("navsuite/__main__.py", "navsuite")) else f"python {script}"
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


PACKAGE = Path(__file__).resolve().parent


def _script() -> Path | None:
    """The experiment driver running, when it is one (``python experiments/X.py``)."""
    script = Path(sys.argv[0]).resolve() if sys.argv and sys.argv[0] else None
    return script if script is not None and script.suffix == ".py" and script.parent.name == "experiments" else None


def _is_text(statement: ast.stmt) -> bool:
    return (isinstance(statement, ast.Expr) and isinstance(statement.value, ast.Constant)
            and isinstance(statement.value.value, str))


def code_content(path: Path) -> bytes:
    """What of a file can move a measurement: a Python file's syntax tree without its docstrings
    and other bare string statements (no-ops, as the comments and the layout the tree leaves out);
    any other file (MJCF, fonts) byte for byte. Fixing a docstring or reflowing a line then keeps
    the rows measured before it; every other edit does not."""
    if path.suffix != ".py":
        return path.read_bytes()
    tree = ast.parse(path.read_bytes(), filename=str(path))
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and all(isinstance(item, ast.stmt) for item in body):
            node.body = [item for item in body if not _is_text(item)] or [ast.Pass()]
    return ast.dump(tree).encode()


@cache
def code_fingerprint(script: Path | None = None) -> str:
    """A digest of the code that decides a measurement: every file of the package (sources and
    MJCF assets) and the experiment driver ``script`` (default: the one running, if any), each as
    :func:`code_content` reads it. Two rows with the same key and fingerprint are the same
    measurement; a row of another fingerprint came from other code and is measured again by a
    driver that skips what is done (:meth:`ResultTable.find_current`). Every change to the code
    counts, in any module: telling which modules cannot move a given number is not something a
    digest can do (the drivers reach most of the package through the CLI), and a false "same"
    would keep a stale row. The syntax tree's form is Python's, so a new Python release can
    change every fingerprint once."""
    script = script if script is not None else _script()
    return _digest(_package_files() + ([Path(script)] if script is not None else []))


@cache
def package_fingerprint() -> str:
    """:func:`code_fingerprint` of the package alone, whichever script runs: what a run directory
    records of the code that trained it (``navsuite.learn.runs``), since drivers of every name
    take up each other's runs."""
    return _digest(_package_files())


def _package_files() -> list[Path]:
    return sorted(path for path in PACKAGE.rglob("*") if path.is_file() and "__pycache__" not in path.parts)


def _digest(files: list[Path]) -> str:
    digest = hashlib.sha256()
    for path in files:
        name = path.relative_to(PACKAGE.parent) if path.is_relative_to(PACKAGE.parent) else path.name
        digest.update(f"{name}\0".encode())
        digest.update(code_content(path))
        digest.update(b"\0")
    return digest.hexdigest()[:16]


PROVENANCE = ("command", "date", "versions", "code")
"""The fields of :func:`provenance`."""


def provenance() -> dict[str, Any]:
    """What regenerates a measurement: the command running now, the date, the library versions
    and the fingerprint of the code."""
    return {"command": command_line(), "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "versions": library_versions(), "code": code_fingerprint()}


def timed(measure: Callable[..., Row], *args: Any, **kwargs: Any) -> Row:
    """``measure(*args, **kwargs)``'s row with the seconds it took as ``wall_s``: every row says
    how long it costs to regenerate."""
    start = time.perf_counter()
    row = measure(*args, **kwargs)
    return {**row, "wall_s": round(time.perf_counter() - start, 1)}


def _stamped_text(record: Mapping[str, Any], indent: int) -> str:
    return json.dumps({**provenance(), **record}, indent=indent) + "\n"


def replace_text(target: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``target``, then rename it over ``target``: a
    reader (or a process killed mid-write) sees the old file or the new one, never half of one."""
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f".{target.name}.{os.getpid()}.tmp")  # open() keeps the umask's mode
    temporary.write_text(text)
    os.replace(temporary, target)


def write_results(path: str | Path, record: Mapping[str, Any], indent: int = 1) -> Path:
    """Write ``record`` as JSON, preceded by the command, the date and the library versions."""
    target = Path(path)
    replace_text(target, _stamped_text(record, indent))
    return target


def read_results(path: str | Path) -> dict[str, Any]:
    """A results file as stored; a missing file reads as one without rows."""
    target = Path(path)
    return json.loads(target.read_text()) if target.exists() else {"rows": []}


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``path``'s sidecar ``.lock`` file (the file itself is replaced
    on every write, so it cannot carry the lock)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


Change = Callable[[list[Row]], list[Row]]


class ResultTable:
    """The rows of one results file, each identified by the values of its ``key`` fields.

    A row is a JSON-ready dict; two rows with the same key are the same measurement, so
    :meth:`upsert` replaces rather than appends. ``defaults`` give the value of a field that rows
    written before the field existed lack (``frame_stack`` 1, say), so old rows keep their key.
    ``order`` sorts the rows as written.

    Changes (:meth:`upsert`, :meth:`remove`) apply to :attr:`rows` at once and to the file at
    :meth:`save`, which replays them on the file as it is then, under a lock: rows another process
    saved meanwhile survive, and :attr:`rows` comes back with them."""

    def __init__(self, path: str | Path, key: Sequence[str], *, defaults: Mapping[str, Any] | None = None,
                 order: Callable[[Row], Any] | None = None) -> None:
        self.path = Path(path)
        self.key = tuple(key)
        self.defaults = dict(defaults or {})
        self.order = order
        stored = read_results(self.path)
        self.rows: list[Row] = stored.pop("rows", [])
        self.header: dict[str, Any] = stored
        """The stored file's other fields: command, date, versions and what the experiment added."""
        self._pending: list[Change] = []

    def value(self, row: Mapping[str, Any], field: str) -> Any:
        """``row``'s ``field``, or its default when the row predates the field."""
        return row.get(field, self.defaults.get(field))

    def identity(self, row: Mapping[str, Any]) -> tuple[Any, ...]:
        return tuple(self.value(row, field) for field in self.key)

    def find(self, **key: Any) -> Row | None:
        """The row with this key. Every key field must be given or have a default: a forgotten
        field would otherwise match rows that lack it."""
        unknown = set(key) - set(self.key)
        missing = set(self.key) - set(key) - set(self.defaults)
        if unknown or missing:
            raise TypeError(f"find takes the key {self.key}: unknown {sorted(unknown)}, missing {sorted(missing)}")
        wanted = self.identity(key)
        return next((row for row in self.rows if self.identity(row) == wanted), None)

    def find_current(self, **key: Any) -> Row | None:
        """The row with this key if the code running now measured it (same :func:`code_fingerprint`),
        else None: what a driver that skips finished rows asks, so that rows of older code, or
        rows that predate the fingerprint, are measured again."""
        row = self.find(**key)
        return row if row is not None and row.get("code") == code_fingerprint() else None

    def select(self, where: Callable[[Row], bool] | None = None, **fields: Any) -> list[Row]:
        """The rows whose ``fields`` have these values (defaults filled in) and that ``where`` accepts."""
        return [row for row in self.rows if all(self.value(row, name) == value for name, value in fields.items())
                and (where is None or where(row))]

    def upsert(self, row: Row) -> None:
        """Add ``row``, replacing the row with the same key. The row is stamped with its own
        :func:`provenance` (fields it already has win): a file gathers rows of many commands, and
        its header names only the last."""
        self._change(partial(self._upsert, {**provenance(), **row}))

    def remove(self, unwanted: Callable[[Row], bool]) -> None:
        """Drop the rows ``unwanted`` accepts, also those another process saves before :meth:`save`."""
        self._change(partial(_remove, unwanted))

    def save(self, **fields: Any) -> dict[str, Any]:
        """Merge this process's changes into the file with the command, date, versions and
        ``fields`` as its header; returns the record as stored, for the Markdown and plot writers."""
        with _locked(self.path):
            rows = read_results(self.path).get("rows", [])
            for change in self._pending:
                rows = change(rows)
            if self.order is not None:
                rows.sort(key=self.order)
            text = _stamped_text({**fields, "rows": rows}, indent=1)
            replace_text(self.path, text)
        self._pending.clear()
        record = json.loads(text)
        self.rows = record["rows"]
        self.header = {name: value for name, value in record.items() if name != "rows"}
        return record

    def _change(self, change: Change) -> None:
        self.rows = change(self.rows)
        self._pending.append(change)

    def _upsert(self, row: Row, rows: list[Row]) -> list[Row]:
        identity = self.identity(row)
        return [kept for kept in rows if self.identity(kept) != identity] + [row]


def _remove(unwanted: Callable[[Row], bool], rows: list[Row]) -> list[Row]:
    return [row for row in rows if not unwanted(row)]
