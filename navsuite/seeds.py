"""Disjoint seed ranges, so that evaluation never replays an episode a learner trained on.

Episode ``i`` of a run drawn from a range uses ``reset(seed=base + i)``; each range holds a
million episodes.
"""
from __future__ import annotations

SEED_RANGE = 1_000_000
TRAIN_SEED_BASE = 0
"""Demonstrations and training episodes."""
TEST_SEED_BASE = 1_000_000
"""Held-out demonstration test sets (classification error)."""
EVAL_SEED_BASE = 2_000_000
"""Policy evaluation in the simulator (success rates), teachers included."""


def seed_range_of(seed: int) -> str:
    """Which range a seed falls in (``train``, ``test``, ``eval`` or ``other``)."""
    for name, base in (("train", TRAIN_SEED_BASE), ("test", TEST_SEED_BASE), ("eval", EVAL_SEED_BASE)):
        if base <= seed < base + SEED_RANGE:
            return name
    return "other"
