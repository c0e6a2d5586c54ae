"""``make paper BUDGET=smoke`` end to end (experiments/paper.py): on tiny budgets every stage
runs, the report holds every row of Tables 3 and 4 and of Figs. 10-15 that the budget measures
(none shown from another budget, by older code or left empty) and every figure, each row names
its command and versions; run again, it runs nothing. It is the suite's longest test (about 5
minutes on one core)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TITLES = ("Table 3 (default)", "Table 4 (default)", "Table 3 (mash)", "Fig. 10", "Fig. 11",
          "Figs. 12 and 13", "Fig. 14", "Fig. 14 with MASH's teacher", "Fig. 15", "MASH's reach-the-correct-object teacher",
          "Beyond the paper's protocol")
FIGURES = ("grid_rl.png", "imitation_time_limits.png", "mash_rl.png", "active_follow_line.png",
           "demos_plus_rl_reach_flag.png")


def paper(results: Path, *extra: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "experiments/paper.py", "--budget", "smoke", "--results", str(results),
                           *extra], cwd=ROOT, env=env, capture_output=True, text=True, timeout=2000)


def table_rows(text: str) -> list[str]:
    """The report's table rows that hold a measurement (not headers, separators or stages)."""
    return [line for line in text.splitlines() if line.startswith("| ") and ": " in line.split("|")[1]
            and not line.startswith("| stage")]


@pytest.mark.long
@pytest.mark.timeout(2400)  # minutes on one free core; several times that on a busy machine
def test_make_paper_smoke_fills_every_row_and_figure_and_then_skips_everything(tmp_path: Path) -> None:
    results = tmp_path / "results"
    first = paper(results)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    report = (results / "paper.md").read_text()
    for title in TITLES:
        assert title in report
    for png in FIGURES:
        assert (results / png).stat().st_size > 0 and f"({png})" in report
    rows = table_rows(report)
    assert len(rows) >= 35
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert "†" not in cells[1] and "‡" not in cells[1] and cells[1] != "—", row  # measured now, at this budget
        assert cells[7].startswith("`python experiments/"), row  # its command
        assert "mujoco" in cells[8], row  # its library versions
    assert "## Not at this budget yet\n\n- nothing" in report
    assert re.search(r"\| rl \| `python experiments/mash_rl.py .*--steps 200 ", report)

    again = paper(results)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    stages = re.findall(r"\[paper\] ([\w-]+): (.*)", again.stdout)
    assert len(stages) == 9 and all(what.startswith("done (") and what.endswith("skipped") for _, what in stages)
