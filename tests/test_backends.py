"""Headless GL: ``import navsuite`` defaults MUJOCO_GL to egl, respects a user's choice, and both
EGL and OSMesa render (each in a fresh interpreter, since the backend is fixed at import)."""
from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, os, navsuite
from navsuite.envs.registration import make_env
env = make_env("reach_flag")
observation, _ = env.reset(seed=3)
print(json.dumps({"gl": os.environ["MUJOCO_GL"], "lp": os.environ["LP_NUM_THREADS"],
                  "shape": list(observation.shape), "mean": float(observation.mean()),
                  "std": float(observation.std())}))
"""


def probe(**env_vars: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "LP_NUM_THREADS")}
    env.update(env_vars)
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the default applies on Linux")
def test_defaults_to_egl_and_single_threaded_llvmpipe():
    result = probe()
    assert result["gl"] == "egl" and result["lp"] == "0"
    assert result["shape"] == [90, 120, 1] and result["std"] > 5


def test_respects_the_users_settings():
    assert probe(LP_NUM_THREADS="1")["lp"] == "1"


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is None, reason="libOSMesa is not installed")
def test_osmesa_renders_the_same_scene():
    egl, osmesa = probe(MUJOCO_GL="egl"), probe(MUJOCO_GL="osmesa")
    assert osmesa["gl"] == "osmesa" and osmesa["shape"] == [90, 120, 1]
    assert abs(osmesa["mean"] - egl["mean"]) < 2.0  # both are Mesa's llvmpipe
