"""Loading the MJCF arenas shipped in ``navsuite/assets/xml`` (package data, so an installed
wheel has them; the repository's top-level ``assets/xml`` is a link to the same files)."""
from __future__ import annotations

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
