"""Every learning algorithm by its slug (``navsuite train --algo SLUG``): its family (which trainer
and config run it) and what it needs, as data, so no caller parses a slug's suffix.

The trainers are imported when asked for (:meth:`Algorithm.trainer`): ``--help`` and the registry
itself stay light."""
from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

Family = Literal["imitation", "dqn", "a3c"]
_TRAINERS: dict[str, tuple[str, str, str]] = {
    "imitation": ("navsuite.learn.imitation", "BCConfig", "train_bc"),
    "dqn": ("navsuite.learn.dqn", "DQNConfig", "train_dqn"),
    "a3c": ("navsuite.learn.a3c", "A3CConfig", "train_a3c"),
}


@dataclass(frozen=True)
class Algorithm:
    slug: str
    family: Family
    summary: str
    starts_from_policy: bool = False
    """Adopts an imitation checkpoint's network (``init_checkpoint`` / ``--init``)."""
    uses_dataset: bool = False
    """Reads a demonstration dataset directory (``--data``)."""
    entry: tuple[str, str, str] | None = None
    """(trainer module, config class, train function); default: its family's."""

    def config_class(self) -> type:
        """Its config dataclass, from :mod:`navsuite.learn.configs` (no torch imported)."""
        from navsuite.learn import configs

        return getattr(configs, (self.entry or _TRAINERS[self.family])[1])

    def trainer(self) -> tuple[type, Callable[..., Any]]:
        """(config class, train function); imports the trainer (and torch)."""
        module, _, train = self.entry or _TRAINERS[self.family]
        return self.config_class(), getattr(importlib.import_module(module), train)


ALGORITHMS: dict[str, Algorithm] = {
    algorithm.slug: algorithm
    for algorithm in (
        Algorithm("bc", "imitation", "behavioural cloning on teacher demonstrations (paper §4.1)", uses_dataset=True),
        Algorithm("active", "imitation", "entropy-queried active learning from an imitation policy (Algorithm 1)",
                  starts_from_policy=True, uses_dataset=True,
                  entry=("navsuite.learn.active", "ActiveConfig", "train_active")),
        Algorithm("dqn", "dqn", "DQN from scratch (paper §3.1)"),
        Algorithm("dqn_init", "dqn", "DQN whose Q-network starts from an imitation policy (§4.2)", starts_from_policy=True),
        Algorithm("dqn_demos", "dqn", "DQN with teacher-guided exploration (Algorithm 2)"),
        Algorithm("dqfd", "dqn", "deep Q-learning from demonstrations (Hester et al. 2018)"),
        Algorithm("a3c", "a3c", "A3C from scratch (paper §3.2)"),
        Algorithm("a3c_init", "a3c", "A3C whose actor starts from an imitation policy", starts_from_policy=True),
        Algorithm("a3c_demos", "a3c", "A3C with a decaying cross-entropy term on demonstrations", uses_dataset=True),
    )
}


def algorithm(slug: str) -> Algorithm:
    """The algorithm called ``slug``; the error lists the valid ones."""
    try:
        return ALGORITHMS[slug]
    except KeyError:
        raise ValueError(f"unknown algorithm {slug!r}; valid algorithms: {', '.join(ALGORITHMS)}") from None


def slugs(family: Family) -> tuple[str, ...]:
    """The slugs of one family, in registry order."""
    return tuple(slug for slug, entry in ALGORITHMS.items() if entry.family == family)
