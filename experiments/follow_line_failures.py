"""Where and how follow-the-line policies fail: for each checkpoint, every evaluation episode's
outcome (success, off the band, time limit), the stretch of the line where it ended (a leg,
within ``CORNER`` metres of a corner, or within ``FLAG_END`` metres of the flag) and how often the
policy reversed a turn in place (a TURN_LEFT right after a TURN_RIGHT, or the other way round: the
dithering of a memoryless policy that cannot tell a pivot from a heading correction), with success
split by the sense of the first corner (layouts along the room's x axis turn left first, the
others right). A time limit also says what the policy was doing over its last ``TAIL`` actions:
``cycling`` (turning in place, left and right in alternation: a deterministic memoryless policy
that says "left" in one view and "right" in the view one turn further left loops for ever),
``turning`` (in place, one way) or ``driving``. Checkpoints of ``follow_line`` and
``follow_line_mash`` (MASH's 3° turns, where the loop shows) are both read; each is played in the
env of its card, teacher option included, with the teacher's action asked (never obeyed) so that
the row also says how often the policy agreed with it.

    python experiments/follow_line_failures.py --checkpoints NAME=PATH [NAME=PATH ...] --episodes 50

Results: experiments/results/follow_line_failures.{json,md}; rows of other names are kept.
"""
from __future__ import annotations

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import argparse
import json
from collections import Counter
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from navsuite.experiment import checkpoint_row_sources, named_checkpoints
from navsuite.learn.policy import NetPolicy
from navsuite.results import ResultTable, Row, timed
from navsuite.rollout import EnvFactory, Episode, Policy, PolicyBase, episode_stream
from navsuite.seeds import EVAL_SEED_BASE
from navsuite.sim.robot import Action

CORNER = 3.0
"""Metres of centre line on either side of a corner that count as "at the corner"."""
FLAG_END = 3.0
"""Metres of centre line before the flag that count as "at the flag" (a student that drives past
the flag leaves the band there)."""
TAIL = 200
"""The last actions of a timed-out episode that say what the policy was doing."""
TASKS = ("follow_line", "follow_line_mash")
TURNS = {Action.TURN_LEFT.value, Action.TURN_RIGHT.value}
OUTCOMES = {"success": "success", "failure": "off the band", "truncated": "time limit"}
"""An episode's end in this task's words: the only failure event of follow the line is leaving the band."""


def stretch(arc: float, corners: list[float], length: float) -> str:
    first, second = corners
    if arc >= length - FLAG_END:
        return "the flag"
    if arc < first - CORNER:
        return "leg 1"
    if arc < first + CORNER:
        return "corner 1"
    if arc < second - CORNER:
        return "leg 2"
    return "corner 2" if arc < second + CORNER else "leg 3"


def first_turn(path: np.ndarray) -> str:
    """``left`` or ``right``: the sense of the first corner (the second turns the other way)."""
    (ax, ay), (bx, by) = path[1] - path[0], path[2] - path[1]
    return "left" if ax * by - ay * bx > 0 else "right"


def turn_reversals(actions: np.ndarray) -> int:
    return int(sum(a != b and a in TURNS and b in TURNS for a, b in zip(actions.tolist(), actions[1:].tolist())))


def activity(tail: np.ndarray) -> str:
    """``driving`` (some forward action), ``turning`` (in place, one way) or ``cycling`` (in place,
    both ways)."""
    if (tail == Action.GO_FORWARD.value).any():
        return "driving"
    return "turning" if len(set(tail.tolist())) == 1 else "cycling"


class Probe(PolicyBase):
    """A policy acting as usual, recording its actions and the teacher's label of every state it
    acted in (asked, never obeyed), which :func:`episode` reads off."""

    privileged = True

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self.actions: dict[int, list[int]] = {}
        self.labels: dict[int, list[int]] = {}

    def begin_episode(self, slot: int, seed: int) -> None:
        self.actions[slot], self.labels[slot] = [], []

    def act(self, observations: np.ndarray, infos: Sequence[dict[str, Any]], slots: Sequence[int]) -> np.ndarray:
        actions = self.policy.act(observations, infos, slots)
        for slot, action, info in zip(slots, actions.tolist(), infos):
            self.actions[slot].append(action)
            self.labels[slot].append(info["teacher_action"])
        return actions

    def end_episode(self, slot: int) -> dict[str, Any]:
        return {"actions": np.array(self.actions.pop(slot), np.int64),
                "teacher": np.array(self.labels.pop(slot), np.int64)}


def probe(checkpoint: str) -> Probe:
    """The probed policy of a checkpoint (built in each worker process)."""
    return Probe(NetPolicy.from_checkpoint(checkpoint))


def episode(played: Episode, path: np.ndarray) -> dict:
    """One episode's summary, read off its actions and where on the line it ended (the final
    step's ``progress``); ``path`` is its layout's centre line."""
    legs = np.linalg.norm(np.diff(path, axis=0), axis=1)
    corners = np.cumsum(legs)[:2].tolist()
    actions, teacher = played.extras["actions"], played.extras["teacher"]
    return {"seed": played.seed, "first_turn": first_turn(path), "outcome": OUTCOMES[played.end],
            "where": stretch(played.final_info["progress"], corners, float(legs.sum())), "steps": played.steps,
            "turn_reversals": turn_reversals(actions), "doing": activity(actions[-TAIL:]),
            "agreement": float((actions == teacher).mean()) if len(actions) else 1.0}


def play_all(checkpoint: str, seeds: range, workers: int, env_kwargs: dict | None = None) -> list[dict]:
    """:func:`episode` for every seed, in seed order, over ``workers`` processes
    (:func:`navsuite.rollout.episode_stream`), in the checkpoint's env with ``env_kwargs`` over its
    options. The layouts come from an env of the same options here: a layout depends on its seed only."""
    card = NetPolicy.from_checkpoint(checkpoint).card
    factory = EnvFactory(card.task, {**card.env_kwargs, **(env_kwargs or {})})
    env = factory.make(privileged=False)
    paths = {}
    for seed in seeds:
        env.reset(seed=seed)
        paths[seed] = np.array(env.unwrapped.task.path)
    env.close()
    played = episode_stream(factory, partial(probe, checkpoint), seeds, workers=workers)
    return [episode(e, paths[e.seed]) for e in played]


def failure_kind(episode: dict) -> str:
    kind = f"{episode['outcome']} at {episode['where']}"
    return f"{kind} ({episode['doing']})" if episode["outcome"] == "time limit" else kind


def summarise(name: str, task: str, checkpoint: str, episodes: list[dict]) -> Row:
    counts = Counter(failure_kind(e) for e in episodes if e["outcome"] != "success")
    return {
        "name": name, "task": task, "checkpoint": checkpoint, "episodes": len(episodes),
        "success_rate": float(np.mean([e["outcome"] == "success" for e in episodes])),
        "success_by_first_turn": {
            turn: [sum(e["outcome"] == "success" for e in episodes if e["first_turn"] == turn),
                   sum(e["first_turn"] == turn for e in episodes)] for turn in ("left", "right")},
        "failures": dict(sorted(counts.items())),
        "mean_turn_reversals": float(np.mean([e["turn_reversals"] for e in episodes])),
        "agreement": float(np.mean([e["agreement"] for e in episodes])),
        "per_episode": episodes,
    }


def results_table(path: Path) -> ResultTable:
    """One row per policy name: measuring a name again replaces its row."""
    return ResultTable(path, ("name",))


def write_markdown(record: dict, path: Path) -> None:
    kinds = sorted({kind for row in record["rows"] for kind in row["failures"]})
    lines = ["# Follow the line: where policies fail", "",
             f"`python experiments/follow_line_failures.py` (each row's command below). Evaluation seeds "
             f"{EVAL_SEED_BASE}+; \"corner\" is within {CORNER:g} m of a corner along the centre line; \"first turn left/right\": "
             "successes / episodes whose first corner turns that way; a turn reversal is a "
             f"TURN_LEFT right after a TURN_RIGHT or the other way round; \"the flag\" is within {FLAG_END:g} m of it; "
             f"a time limit names what the policy did in its last {TAIL} actions (cycling: turning in place left and "
             "right in alternation); agreement: the share of the policy's actions that were the teacher's for "
             "the state (— in rows measured before it was recorded).", "",
             "| policy | task | episodes | success | first turn left | first turn right | turn reversals per episode | "
             "agreement | " + " | ".join(kinds) + " |",
             "|---|---|---|---|---|---|---|---|" + "---|" * len(kinds)]
    for row in record["rows"]:
        cells = " | ".join(str(row["failures"].get(kind, 0)) for kind in kinds)
        by_turn = " | ".join(f"{won}/{of}" for won, of in (row["success_by_first_turn"][t] for t in ("left", "right")))
        agreement = f"{row['agreement']:.0%}" if "agreement" in row else "—"
        lines.append(f"| {row['name']} | {row.get('task', 'follow_line')} | {row['episodes']} | {row['success_rate']:.0%} "
                     f"| {by_turn} | {row['mean_turn_reversals']:.1f} | {agreement} | {cells} |")
    lines += checkpoint_row_sources(record["rows"])
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoints", nargs="+", required=True, metavar="NAME=PATH")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    parser.add_argument("--workers", type=int, default=2, help="processes playing episodes")
    parser.add_argument("--env-kwargs", type=json.loads, default={},
                        help='JSON env options over the checkpoint\'s, e.g. \'{"mirror_layout": true}\': each seed\'s layout '
                             "reflected across the room's diagonal")
    parser.add_argument("--out", default="experiments/results/follow_line_failures")
    args = parser.parse_args()
    out = Path(args.out)
    table = results_table(out.with_suffix(".json"))
    for name, checkpoint in named_checkpoints(args.checkpoints):
        task = NetPolicy.from_checkpoint(checkpoint).card.task
        if task not in TASKS:
            raise SystemExit(f"{checkpoint} was trained on {task}, not on one of {TASKS}")
        seeds = range(args.seed, args.seed + args.episodes)
        row = timed(lambda: summarise(name, task, checkpoint, play_all(checkpoint, seeds, args.workers, args.env_kwargs)))
        row["env_kwargs"] = args.env_kwargs
        table.upsert(row)
        write_markdown(table.save(), out.with_suffix(".md"))
        print(f"{name}: {row['success_rate']:.0%} success; failures {row['failures']}; "
              f"{row['mean_turn_reversals']:.1f} turn reversals per episode", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
