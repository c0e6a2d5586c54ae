"""What happened inside the A3C runs of ``demos_plus_rl.json``, read from each row's
``metrics.csv``: when a run lost the policy, how far the anchored ones moved from their start, the
critic's early error. The README's and docs/a3c.md's figures of that kind come from here.

    python experiments/a3c_run_stats.py --task reach_flag

Reads the runs under ``runs/`` (not committed): a row whose run directory is gone is listed as
such. Writes experiments/results/a3c_run_stats.md.
"""
from __future__ import annotations

import navsuite  # noqa: F401

import argparse
import csv
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from navsuite.experiment import A3C_OPTIONS
from navsuite.results import command_line, library_versions, read_results

LOST = 0.3
"""A training row whose sampled episodes succeed less often than this marks the policy lost."""
EARLY_FRAMES = 25_000
"""The first test epoch: the critic's error over it is what the first updates saw."""


def run_stats(run_dir: Path) -> dict[str, Any]:
    """The training rows' story of one run: the first frame where the episodes' success fell
    under :data:`LOST`, the mean KL to the initial policy (anchored runs), the entropy of the
    last training row, the mean value loss over the first :data:`EARLY_FRAMES` and the mean env
    steps per second of training (test phases left out, as in ``metrics.csv``)."""
    with (run_dir / "metrics.csv").open() as f:
        training = [row for row in csv.DictReader(f) if row.get("entropy")]
    lost = next((int(row["step"]) for row in training if row["episode_success"] and float(row["episode_success"]) < LOST), None)
    kl = [float(row["anchor_kl"]) for row in training if row.get("anchor_kl")]
    early = [float(row["value_loss"]) for row in training if int(row["step"]) <= EARLY_FRAMES]
    sps = [float(row["sps"]) for row in training if row.get("sps")]
    return {"lost_at": lost, "anchor_kl": float(np.mean(kl)) if kl else None, "sps": float(np.mean(sps)) if sps else None,
            "final_entropy": float(training[-1]["entropy"]) if training else None,
            "early_value_loss": float(np.mean(early)) if early else None}


def options_label(row: dict[str, Any]) -> str:
    return ", ".join(f"{option.label} {row[name]}" for name, option in A3C_OPTIONS.items() if row.get(name) is not None) or "default"


def _cell(value: Any, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", default="experiments/results/demos_plus_rl.json")
    parser.add_argument("--task", default="reach_flag")
    parser.add_argument("--out", default="experiments/results/a3c_run_stats.md")
    args = parser.parse_args()
    rows = [row for row in read_results(Path(args.results)).get("rows", [])
            if row["task"] == args.task and row["method"].startswith("a3c")]
    lines = [f"# Inside the A3C runs of {args.results} ({args.task})", "",
             f"Command: `{command_line()}` ({datetime.now(timezone.utc).isoformat(timespec='seconds')}; "
             f"{', '.join(f'{k} {v}' for k, v in library_versions().items())}). From each row's `metrics.csv`: "
             f"the first training row whose sampled episodes succeed under {LOST:.0%} (a dip, or the start of a loss: the test phases tell which), the mean "
             f"`anchor_kl`, the last training row's entropy, the mean value loss over the first {EARLY_FRAMES} frames, "
             "the mean env steps/s of training (under whatever else ran on the machine then: not a benchmark), "
             "and the test phases' success (`curve` in the row).", "",
             "| method | options | seed | frames | code | success | first row under 30 % | mean KL to start | final entropy | "
             "early value loss | env steps/s | test success per phase |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in sorted(rows, key=lambda r: (r["method"], options_label(r), r["steps"], r["seed"], r.get("date", ""))):
        run_dir = Path(row["run_dir"])
        stats = run_stats(run_dir) if (run_dir / "metrics.csv").is_file() else None
        tests = " ".join(f"{point['test_success']:.1f}" for point in row.get("curve", []))
        cells = ([_cell(stats["lost_at"]), _cell(stats["anchor_kl"]), _cell(stats["final_entropy"], 2),
                  _cell(stats["early_value_loss"], 1), _cell(stats["sps"], 0)] if stats else ["run not on disk"] + ["—"] * 4)
        lines.append(f"| {row['method']} | {options_label(row)} | {row['seed']} | {row['steps']} | {row.get('code', '—')} | "
                     f"{row['eval']['success_rate']:.1%} | " + " | ".join(cells) + f" | {tests} |")
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out} ({len(rows)} rows)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
