"""Loading the MJCF arenas shipped in ``navsuite/assets/xml`` (package data, so an installed
wheel has them; the repository's top-level ``assets/xml`` is a link to the same files)."""
from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

import mujoco

ASSETS_DIR = Path(__file__).resolve().parents[1] / "assets" / "xml"


def arena_path(name: str) -> Path:
    """Path of ``assets/xml/<name>.xml``; a clear error if it is missing."""
    path = ASSETS_DIR / f"{name}.xml"
    if not path.is_file():
        raise FileNotFoundError(f"arena {name!r} not found at {path}")
    return path


def load_model(name: str) -> mujoco.MjModel:
    """Compile the arena ``name`` (it includes the robot and the shared room)."""
    return mujoco.MjModel.from_xml_path(str(arena_path(name)))


@cache
def scene_digest() -> str:
    """A digest of every arena file (MJCF and textures): what the frames of a dataset were
    rendered from. A dataset records it, so that frames of an older scene are never mixed with,
    or mistaken for, frames of the current one."""
    digest = hashlib.sha256()
    for path in sorted(p for p in ASSETS_DIR.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        digest.update(f"{path.relative_to(ASSETS_DIR)}\0".encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]
