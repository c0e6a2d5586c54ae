"""navsuite: learning to navigate 3D rooms from pixels, by imitation and by trial and error.

Importing the package registers the Gymnasium environments (``navsuite/ReachFlag-v0`` …).

Rendering defaults are set here, *before* anything imports ``mujoco``, because MuJoCo reads
``MUJOCO_GL`` once at import and Mesa's llvmpipe reads ``LP_NUM_THREADS`` when the GL context is
created. A value the user has already set is always respected.
"""
from __future__ import annotations

import os
import sys
import warnings

if "mujoco" in sys.modules and "MUJOCO_GL" not in os.environ:
    warnings.warn(
        "mujoco was imported before navsuite without MUJOCO_GL set, so it picked its default GL "
        "backend (GLFW, which needs a display). Import navsuite first or set MUJOCO_GL=egl.",
        stacklevel=2,
    )
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif os.environ["MUJOCO_GL"] == "egl":
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
# llvmpipe renders a 120x90 frame faster on the calling thread than with worker threads (1.4x here).
os.environ.setdefault("LP_NUM_THREADS", "0")

from navsuite.envs.registration import register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()

__all__ = ["__version__"]
