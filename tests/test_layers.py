"""The package's layers, read off its imports: sim ← tasks ← envs ← rollout ← data ← learn ← eval ←
pipeline / cli. A module may import its own layer and the layers below it, never above, so there is
no import circle between layers; the env side never imports torch, so a user of the envs alone
needs none of the learning stack."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import navsuite

PACKAGE = Path(navsuite.__file__).parent
LAYERS: tuple[tuple[str, ...], ...] = (
    ("navsuite.seeds", "navsuite.results"),
    ("navsuite.sim",),
    ("navsuite.tasks",),
    ("navsuite.envs", "navsuite.remote", "navsuite.dm"),
    ("navsuite.rollout", "navsuite.cluster"),
    ("navsuite.data",),
    ("navsuite.learn",),
    ("navsuite.eval",),
    ("navsuite.pipeline", "navsuite.experiment", "navsuite.stages"),
    ("navsuite.cli", "navsuite.flags", "navsuite.__main__"),
)
"""Bottom to top; ``navsuite`` itself (its ``__init__``) only registers the envs."""
ENV_SIDE = ("navsuite.sim", "navsuite.tasks", "navsuite.envs", "navsuite.remote", "navsuite.rollout", "navsuite.cluster")


def layer_of(module: str) -> int:
    for rank, prefixes in enumerate(LAYERS):
        if any(module == prefix or module.startswith(prefix + ".") for prefix in prefixes):
            return rank
    if module == "navsuite":
        return next(rank for rank, prefixes in enumerate(LAYERS) if "navsuite.envs" in prefixes)
    raise AssertionError(f"{module} belongs to no layer; add it to LAYERS")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def navsuite_imports(path: Path) -> set[str]:
    """Every ``navsuite`` module ``path`` imports, at the top or inside a function."""
    imported = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            imported |= {alias.name for alias in node.names if alias.name.split(".")[0] == "navsuite"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "navsuite":
            imported.add(node.module)
    return imported


def test_every_import_looks_down():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = module_name(path)
        for target in navsuite_imports(path):
            if layer_of(target) > layer_of(module):
                upward.append(f"{module} imports {target}")
    assert not upward, "imports that look up a layer:\n" + "\n".join(upward)


def test_the_layer_test_sees_upward_imports(tmp_path):
    """The reader above is not blind: an upward import written to a file is found."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from navsuite.learn.nets import PolicyNet\n")
    assert "navsuite.learn.nets" in navsuite_imports(bad)
    assert layer_of("navsuite.learn.nets") > layer_of("navsuite.envs.nav_env")


def test_the_env_side_never_imports_torch():
    modules = sorted(module_name(p) for prefix in ENV_SIDE
                     for p in PACKAGE.rglob("*.py") if module_name(p).startswith(prefix))
    code = "import sys\n" + "".join(f"import {m}\n" for m in modules) + "print('torch' in sys.modules)\n"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False", f"importing {modules} pulled in torch"


def test_commands_that_neither_train_nor_evaluate_a_network_never_import_torch(tmp_path):
    """``--help``, ``teacher``, ``video`` of the teacher, ``demos`` and the server run on the core
    install (no torch); the configs the CLI builds its flags from are torch-free too."""
    code = f"""
import sys
from navsuite.cli import build_parser, main
import navsuite.learn.configs, navsuite.remote.server
build_parser().format_help()
assert main(["teacher", "--task", "grid5", "--episodes", "1", "--workers", "1"]) == 0
assert main(["video", "--task", "grid5", "--out", {str(tmp_path / "v.mp4")!r}]) == 0
assert main(["demos", "--task", "grid5", "--samples", "8", "--test-samples", "8", "--workers", "1",
             "--out", {str(tmp_path / "data")!r}]) == 0
print("torch" in sys.modules)
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip().splitlines()[-1] == "False", result.stdout
