"""Validation of the env options every navsuite env takes (MuJoCo and grid alike), so both give
the same error for the same bad value."""
from __future__ import annotations

from typing import Any

import numpy as np


def check_action_repeat(value: Any) -> int:
    """``value`` as a repeat count; ``ValueError`` for anything but an integer >= 1."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"action_repeat must be an integer >= 1, got {value!r}")
    return int(value)


def check_privileged(value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"privileged must be True or False, got {value!r}")
    return bool(value)
