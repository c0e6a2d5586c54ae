"""Where a cloned policy disagrees with its teacher on held-out demonstrations: the share of the
teacher's labels it predicts (its recall), by kind of frame.

A frame's kind comes from the run of equal labels it sits in: ``forward`` (a GO_FORWARD run),
``turn start`` / ``turn middle`` / ``turn end`` (the first ``EDGE`` frames, the frames between and
the last ``EDGE`` frames of a run of more than ``SHORT`` equal turns: a turn in place), and
``correction`` (a run of at most ``SHORT`` turns: a heading correction between forward steps). A
memoryless student has to tell the start of a turn and a correction from one frame each, where
the teacher's switch is a function of a position it cannot see exactly; the test error averages
these frames away under the many forward ones.

    python experiments/label_recall.py --checkpoints NAME=PATH [NAME=PATH ...] --data data/follow_line_mash-teacher=mash

Results: experiments/results/label_recall.{json,md}; rows of other names are kept.
"""
from __future__ import annotations

import navsuite  # noqa: F401  (first: it sets MUJOCO_GL before mujoco is imported)

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from navsuite.data.demos import split_episodes
from navsuite.experiment import checkpoint_row_sources, named_checkpoints
from navsuite.learn.policy import NetPolicy
from navsuite.results import ResultTable, Row, timed

SHORT = 2
"""Runs of at most this many equal turn labels are heading corrections."""
EDGE = 3
"""Frames at either end of a longer run that count as its start and its end."""
KINDS = ("forward", "turn start", "turn middle", "turn end", "correction")
BATCH = 1000


def frame_kinds(labels: np.ndarray, forward: int) -> list[str]:
    """The kind of every frame of one episode, from the runs of its teacher labels."""
    kinds: list[str] = []
    start = 0
    while start < len(labels):
        end = start
        while end < len(labels) and labels[end] == labels[start]:
            end += 1
        length = end - start
        for index in range(length):
            if labels[start] == forward:
                kinds.append("forward")
            elif length <= SHORT:
                kinds.append("correction")
            else:
                kinds.append("turn start" if index < EDGE else "turn end" if length - index <= EDGE else "turn middle")
        start = end
    return kinds


def recall(policy: NetPolicy, split: Path) -> dict[str, list[int]]:
    """For each kind, [frames the policy labels as the teacher does, frames of that kind]."""
    manifest, episodes = split_episodes(split)
    forward = manifest["action_names"].index("GO_FORWARD")
    hits: Counter = Counter()
    totals: Counter = Counter()
    for episode in episodes:
        with torch.no_grad():
            predicted = np.concatenate([policy.net(torch.from_numpy(np.ascontiguousarray(episode.frames[i:i + BATCH])))
                                        .argmax(dim=1).numpy() for i in range(0, len(episode.frames), BATCH)])
        for kind, right in zip(frame_kinds(episode.actions, forward), predicted == episode.actions):
            totals[kind] += 1
            hits[kind] += bool(right)
    return {kind: [hits[kind], totals[kind]] for kind in KINDS}


def write_markdown(record: dict, path: Path) -> None:
    lines = ["# Recall of the teacher's labels on held-out demonstrations, by kind of frame", "",
             "`python experiments/label_recall.py` (each row's command below). A frame's kind comes from the run of equal "
             f"teacher labels it sits in: turn start / middle / end are the first {EDGE}, the inner and the last {EDGE} frames "
             f"of a run of more than {SHORT} equal turns; a correction is a run of at most {SHORT} turns. Each cell: the "
             "share of frames of that kind whose label the policy predicts (frames of that kind).", "",
             "| policy | test split | " + " | ".join(KINDS) + " |", "|---|---|" + "---|" * len(KINDS)]
    for row in record["rows"]:
        cells = " | ".join(f"{hit / total:.0%} ({total})" if total else "—" for hit, total in (row["recall"][k] for k in KINDS))
        lines.append(f"| {row['name']} | `{row['split']}` | {cells} |")
    lines += checkpoint_row_sources(record["rows"])
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoints", nargs="+", required=True, metavar="NAME=PATH")
    parser.add_argument("--data", required=True, help="a dataset directory; its test split is read")
    parser.add_argument("--out", default="experiments/results/label_recall")
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    table = ResultTable(out.with_suffix(".json"), ("name",))
    split = Path(args.data) / "test"
    for name, checkpoint in named_checkpoints(args.checkpoints):
        row: Row = timed(lambda: {"name": name, "checkpoint": checkpoint, "split": str(split),
                                  "recall": recall(NetPolicy.from_checkpoint(checkpoint), split)})
        table.upsert(row)
        write_markdown(table.save(), out.with_suffix(".md"))
        print(name, {kind: f"{hit}/{total}" for kind, (hit, total) in row["recall"].items()}, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
