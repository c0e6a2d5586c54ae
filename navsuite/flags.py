"""Command-line flags generated from the config dataclasses (:mod:`navsuite.learn.configs`).

Every field of a config becomes ``--field-name`` with its type, its default and its docstring as
help; a ``--config FILE.json`` gives values for any of them, and flags override the file. A flag
that is accepted is a field that is set: nothing is parsed and then dropped, because the flags
*are* the fields. The commands' own options (``--algo``, ``--data``, ``--resume`` …) are added
beside them by :mod:`navsuite.cli`.

Why not tyro or jsonargparse, which do this too: tyro leaves a ``dict[str, Any]`` field (our
``env_kwargs``) out of the parser without a word, and jsonargparse spells every flag with
underscores, which would rename every flag users, scripts and the Makefile already type. Both
build on argparse, as this module does, in about a hundred lines.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import math
import textwrap
import types
import typing
from pathlib import Path
from typing import Any

_ALIASES = {"run_root": ("--runs",), "init_checkpoint": ("--init",), "data_dir": ("--data",), "demo_dir": ("--data",)}
"""Shorter spellings the CLI had before its flags were generated, kept so commands still work."""


def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal under its annotation), read from the source."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def add_config_flags(parser: argparse.ArgumentParser, cls: type, *, skip: tuple[str, ...] = (),
                     choices: dict[str, tuple[str, ...]] | None = None,
                     converters: dict[str, Any] | None = None, task_help: str = "") -> None:
    """Add one flag per field of the dataclass ``cls`` (but ``skip``). ``choices`` lists a field's
    allowed values, ``converters`` parses a field's value instead of its type (a task name, a
    seed), and ``task_help`` is added to the ``task`` field's help. Flags that are not given leave
    no attribute, so :func:`config_values` can tell a given value from a default."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    choices = choices or {}
    converters = converters or {}
    group = parser.add_argument_group(f"{cls.__name__} fields (also settable in --config FILE.json)")
    for item in dataclasses.fields(cls):
        if item.name in skip:
            continue
        kind, optional = _unwrap_optional(hints[item.name])
        default = _default(item)
        required = default is dataclasses.MISSING
        help_text = docs.get(item.name, "") + (f" {task_help}" if item.name == "task" and task_help else "")
        shown = "required" if required else f"default: {_show(default)}"
        options: dict[str, Any] = {"dest": item.name, "default": argparse.SUPPRESS,
                                   "help": f"{help_text} ({shown})".strip().replace("%", "%%")}
        names = [f"--{item.name.replace('_', '-')}", *_ALIASES.get(item.name, ())]
        if kind is bool:
            options["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(kind) is tuple:
            options.update(nargs="*", type=str, metavar=item.name.upper())
        elif typing.get_origin(kind) is dict or kind is dict:
            options.update(type=_json_object, metavar="JSON")
        else:
            options["type"] = converters.get(item.name) or {int: parse_integer, float: parse_finite}.get(kind, kind)
            if item.name in choices:
                options["choices"] = choices[item.name]
            if optional:
                options["metavar"] = f"{item.name.upper()}|none"
                options["type"] = _or_none(options["type"])
        group.add_argument(*names, **options)


def config_values(cls: type, args: argparse.Namespace, base: dict[str, Any] | None = None) -> dict[str, Any]:
    """The fields of ``cls`` to build it with: ``base`` (what the command worked out), then the
    ``--config`` file, then the flags given. Unknown keys in the file are an error, not ignored."""
    names = {item.name for item in dataclasses.fields(cls)}
    values = dict(base or {})
    if getattr(args, "config", None):
        path = Path(args.config)
        try:
            from_file = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise ValueError(f"{path}: not a readable JSON config ({error})") from None
        if not isinstance(from_file, dict):
            raise ValueError(f"{path}: a config file holds one JSON object of field values")
        unknown = sorted(set(from_file) - names)
        if unknown:
            raise ValueError(f"{path}: {', '.join(unknown)} {'is not a field' if len(unknown) == 1 else 'are not fields'} "
                             f"of {cls.__name__}; fields: {', '.join(sorted(names))}")
        values.update(from_file)
    values.update({name: getattr(args, name) for name in names if hasattr(args, name)})
    for name, kind in typing.get_type_hints(cls).items():
        if name in values and typing.get_origin(_unwrap_optional(kind)[0]) is tuple and isinstance(values[name], list):
            values[name] = tuple(values[name])
    return values


def make_config(cls: type, values: dict[str, Any]) -> Any:
    """``cls(**values)``; a required field without a value is a ``ValueError`` naming its flag
    (the config's own ``__post_init__`` checks the values)."""
    missing = [item.name for item in dataclasses.fields(cls) if item.name not in values
               and item.default is dataclasses.MISSING and item.default_factory is dataclasses.MISSING]
    if missing:
        flags = ", ".join(f"--{name.replace('_', '-')}" for name in missing)
        raise ValueError(f"{flags} {'is' if len(missing) == 1 else 'are'} required")
    return cls(**values)


# -- types ------------------------------------------------------------------------------------------


def _unwrap_optional(kind: Any) -> tuple[Any, bool]:
    """(X, True) for ``X | None``; (kind, False) otherwise."""
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        members = [member for member in typing.get_args(kind) if member is not type(None)]
        if len(members) == 1:
            return members[0], True
    return kind, False


def _default(item: dataclasses.Field) -> Any:
    if item.default is not dataclasses.MISSING:
        return item.default
    if item.default_factory is not dataclasses.MISSING:
        return item.default_factory()
    return dataclasses.MISSING


def _show(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


def parse_integer(value: str) -> int:
    """An integer flag value; argparse's error otherwise."""
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {value!r}") from None


def parse_finite(value: str) -> float:
    """A finite float flag value (``inf`` and ``nan`` are refused); argparse's error otherwise."""
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {value!r}")
    return number


def _json_object(value: str) -> dict[str, Any]:
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {value!r} ({error})") from None
    if not isinstance(parsed, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {value!r}")
    return parsed


def _or_none(convert: Any) -> Any:
    def parse(value: str) -> Any:
        return None if value.lower() == "none" else convert(value)

    parse.__name__ = getattr(convert, "__name__", "value")
    return parse
