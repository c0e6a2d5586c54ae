"""Loading the MJCF arenas shipped in ``navsuite/assets/xml`` (package data, so an installed
wheel has them; the repository's top-level ``assets/xml`` is a link to the same files)."""
from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path
from xml.etree import ElementTree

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


def arena_files(name: str) -> list[Path]:
    """Every file the arena ``name`` is built from: its MJCF, the files it includes (recursively)
    and the textures they load, each once, in a fixed order."""
    files: list[Path] = []
    pending = [arena_path(name)]
    while pending:
        path = pending.pop(0)
        if path in files:
            continue
        files.append(path)
        if path.suffix != ".xml":
            continue
        for element in ElementTree.parse(path).iter():
            if element.tag in ("include", "texture") and element.get("file"):
                pending.append(ASSETS_DIR / element.get("file"))
    return files


@cache
def scene_digest(name: str) -> str:
    """A digest of the files the arena ``name`` is built from (:func:`arena_files`): what the
    frames of a dataset were rendered from. A dataset records it, so that frames of an older scene
    are never mixed with, or mistaken for, frames of the current one; a change to one task's arena
    leaves the other tasks' datasets valid."""
    digest = hashlib.sha256()
    for path in arena_files(name):
        digest.update(f"{path.relative_to(ASSETS_DIR)}\0".encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]
