"""What a client may ask the server for: the env options a HELLO may carry, each with its bounds.

A HELLO is about 100 bytes, and without bounds those bytes could ask for gigabytes (a stack of
20 000 frames) or for steps that take seconds of simulation each and go on after the client has
left (a control period of 2000 s). Every option is allow-listed here with the range a user of the
in-process envs could plausibly want; anything else is refused before an env is built, with a
fatal BAD_REQUEST that names the option and its range (``docs/security.md``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from navsuite.sim.profiles import PROFILES


@dataclass(frozen=True)
class Bound:
    """One allowed option: a number in ``[low, high]`` (an integer when ``integer``), or one of ``choices``."""

    low: float = -math.inf
    high: float = math.inf
    integer: bool = False
    choices: tuple[Any, ...] = ()

    def check(self, name: str, value: Any) -> str | None:
        """Why ``value`` is not allowed for ``name``, or None when it is."""
        if self.choices:
            if isinstance(value, bool) != isinstance(self.choices[0], bool) or value not in self.choices:
                return f"{name} must be one of {list(self.choices)}, got {value!r}"
            return None
        kinds = (int,) if self.integer else (int, float)
        if isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value):
            return f"{name} must be {'an integer' if self.integer else 'a finite number'}, got {value!r}"
        if not self.low <= value <= self.high:
            return f"{name} must be in [{self.low:g}, {self.high:g}], got {value!r}"
        return None


_FLAG = Bound(choices=(False, True))
_CELL = Bound(1, 30 * 30, integer=True)

HELLO_OPTIONS: dict[str, Bound] = {
    # every task
    "frame_stack": Bound(1, 16, integer=True),
    "action_repeat": Bound(1, 32, integer=True),
    "max_episode_steps": Bound(1, 100_000, integer=True),
    "max_episode_frames": Bound(1, 100_000, integer=True),
    "time_limit_scale": Bound(0.01, 10.0),
    "privileged": _FLAG,
    "render_mode": Bound(choices=(None, "rgb_array")),
    # MuJoCo tasks
    "observation": Bound(choices=("luminance", "rgb")),
    "width": Bound(16, 480, integer=True),
    "height": Bound(16, 480, integer=True),
    "backward": _FLAG,
    "profile": Bound(choices=tuple(PROFILES)),
    "step_length": Bound(0.001, 1.0),
    "turn_angle": Bound(0.1, 180.0),
    "control_period": Bound(0.01, 1.0),
    "teacher": Bound(choices=("avoid", "mash", "reveal")),
    # grid tasks
    "start": _CELL,
    "target": _CELL,
    "random_start": _FLAG,
}
"""Option -> its bound. Worst cases stay small: a 16-frame stack of 480x480 RGB is 11 MB, and a
step of 32 repeats of a 1 s control period is 32 simulated seconds."""


def env_kwargs_problem(env_kwargs: dict[str, Any]) -> str | None:
    """Why ``env_kwargs`` may not be served, or None when every option is allowed and in range."""
    unknown = sorted(set(env_kwargs) - set(HELLO_OPTIONS))
    if unknown:
        return f"options not served: {', '.join(map(repr, unknown))}; allowed: {', '.join(sorted(HELLO_OPTIONS))}"
    for name, value in env_kwargs.items():
        problem = HELLO_OPTIONS[name].check(name, value)
        if problem:
            return problem
    return None
