"""The stage chain behind ``make paper`` (navsuite/stages.py): stages run after what they need,
a finished stage with the same code and arguments is skipped, a failed or killed one runs again
while the stages before it are not, and any change to the arguments makes a stage run again; and
the rows a driver skips (navsuite/results.py) are only those the code running now measured."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from navsuite.results import ResultTable, code_content, code_fingerprint, read_results, timed
from navsuite.stages import Stage, in_order, run_stages

SCRIPT = Path(__file__)


def chain(**args: tuple[str, ...]) -> list[Stage]:
    return [Stage("report", SCRIPT, args.get("report", ()), needs=("rl", "imitation")),
            Stage("rl", SCRIPT, args.get("rl", ())),
            Stage("imitation", SCRIPT, args.get("imitation", ())),
            Stage("active", SCRIPT, args.get("active", ()), needs=("imitation",))]


class Recorder:
    """Runs nothing: records the stages asked for and fails those in ``failing``."""

    def __init__(self, failing: tuple[str, ...] = ()) -> None:
        self.ran: list[str] = []
        self.failing = failing

    def __call__(self, command: list[str]) -> int:
        name = command[-1]
        self.ran.append(name)
        return 1 if name in self.failing else 0


def named(stages: list[Stage]) -> list[Stage]:
    """The stages with their name as last argument, so the recorder can tell them apart."""
    return [Stage(s.name, s.script, (*s.args, s.name), s.needs) for s in stages]


def test_stages_run_after_what_they_need_and_in_the_given_order_otherwise() -> None:
    assert [s.name for s in in_order(chain())] == ["rl", "imitation", "report", "active"]
    with pytest.raises(ValueError, match="not a stage"):
        in_order([Stage("a", SCRIPT, (), needs=("b",))])
    with pytest.raises(ValueError, match="needs itself"):
        in_order([Stage("a", SCRIPT, (), needs=("b",)), Stage("b", SCRIPT, (), needs=("a",))])
    with pytest.raises(ValueError, match="unique"):
        in_order([Stage("a", SCRIPT, ()), Stage("a", SCRIPT, ())])


def test_a_finished_stage_is_skipped_and_a_failed_one_resumes(tmp_path: Path) -> None:
    state = tmp_path / "state.json"
    first = Recorder(failing=("report",))
    with pytest.raises(SystemExit, match="stage report failed"):
        run_stages(named(chain()), state, runner=first, log=lambda _: None)
    assert first.ran == ["rl", "imitation", "report"]
    assert sorted(json.loads(state.read_text())) == ["imitation", "rl"]
    again = Recorder()
    recorded = run_stages(named(chain()), state, runner=again, log=lambda _: None)
    assert again.ran == ["report", "active"]  # the finished stages are not run again
    assert sorted(recorded) == ["active", "imitation", "report", "rl"]
    assert all(entry["command"].startswith("python tests/test_stages.py") for entry in recorded.values())
    third = Recorder()
    run_stages(named(chain()), state, runner=third, log=lambda _: None)
    assert third.ran == []


def test_other_arguments_make_a_stage_run_again(tmp_path: Path) -> None:
    state = tmp_path / "state.json"
    run_stages(named(chain()), state, runner=Recorder(), log=lambda _: None)
    changed = Recorder()
    run_stages(named(chain(rl=("--steps", "500"))), state, runner=changed, log=lambda _: None)
    assert changed.ran == ["rl"]
    assert Stage("a", SCRIPT, ("1",)).fingerprint() != Stage("a", SCRIPT, ("2",)).fingerprint()
    assert Stage("a", SCRIPT, ("1",)).fingerprint() == Stage("b", SCRIPT, ("1",), needs=("c",)).fingerprint()


def test_rows_carry_their_provenance_and_count_as_done_only_for_the_same_code(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    table = ResultTable(path, ("task", "seed"))
    table.upsert(timed(lambda: {"task": "grid5", "seed": 0}))
    table.upsert({"task": "grid5", "seed": 1, "command": "python experiments/old.py", "code": "0" * 16})
    table.save()
    rows = ResultTable(path, ("task", "seed"))
    fresh, old = rows.find(task="grid5", seed=0), rows.find(task="grid5", seed=1)
    assert fresh["code"] == code_fingerprint() and fresh["wall_s"] >= 0 and "mujoco" in fresh["versions"]
    assert fresh["command"].startswith("python") and fresh["date"]
    assert old["command"] == "python experiments/old.py"  # a row's own provenance wins
    assert rows.find_current(task="grid5", seed=0) == fresh
    assert rows.find_current(task="grid5", seed=1) is None  # measured by other code: measure it again
    assert rows.find_current(task="grid5", seed=2) is None
    assert {r["seed"] for r in read_results(path)["rows"]} == {0, 1}


def test_the_code_fingerprint_covers_the_driver_script(tmp_path: Path) -> None:
    one, two = tmp_path / "one.py", tmp_path / "two.py"
    one.write_text("x = 1\n")
    two.write_text("x = 2\n")
    assert code_fingerprint(one) != code_fingerprint(two) != code_fingerprint()


def test_docstrings_comments_and_layout_leave_the_fingerprint_but_code_does_not(tmp_path: Path) -> None:
    plain, documented, changed = tmp_path / "plain.py", tmp_path / "documented.py", tmp_path / "changed.py"
    plain.write_text("def f(x):\n    return x + 1\n\nLIMIT = 3\n")
    documented.write_text('"""A module."""\n\n\ndef f(x):  # why\n    """Doc."""\n    return (x +\n            1)\n\n'
                          'LIMIT = 3\n"""An attribute docstring."""\n')
    changed.write_text('"""A module."""\n\n\ndef f(x):\n    """Doc."""\n    return x + 2\n\nLIMIT = 3\n')
    assert code_content(plain) == code_content(documented) != code_content(changed)
    # a string that is a value, not a statement, is code
    assert code_content(plain) != code_content(_written(tmp_path / "named.py", 'def f(x):\n    return x + 1\n\nLIMIT = "3"\n'))
    # a function left with only its docstring keeps a body
    assert "Pass" in code_content(_written(tmp_path / "empty.py", 'def f():\n    """Nothing yet."""\n')).decode()
    # other files count byte for byte
    assert code_content(_written(tmp_path / "a.xml", "<a/>\n")) != code_content(_written(tmp_path / "b.xml", "<a />\n"))


def _written(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# -- a sweep's jobs (run on a cluster by tests/test_cluster.py) -------------------------------------


def test_a_stage_splits_into_one_job_per_combination_of_its_axes():
    stage = Stage("rl", SCRIPT, ("--tasks", "a", "b", "--algos", "dqn", "a3c", "--steps", "5"), needs=("imitation",),
                  axes=("--tasks", "--algos"), cpus=2)
    jobs = stage.jobs()
    assert [job.name for job in jobs] == ["rl[a,dqn]", "rl[a,a3c]", "rl[b,dqn]", "rl[b,a3c]"]
    assert jobs[1].args == ("--tasks", "a", "--algos", "a3c", "--steps", "5")
    assert all(job.group == "rl" and job.needs == ("imitation",) and job.cpus == 2 and not job.axes for job in jobs)
    assert len({job.fingerprint() for job in jobs}) == 4, "each job is its own entry in the state file"
    assert Stage("teachers", SCRIPT, ("--episodes", "9")).jobs() == [Stage("teachers", SCRIPT, ("--episodes", "9"), group="teachers")]


def test_an_axis_that_is_not_among_the_arguments_is_an_error():
    with pytest.raises(ValueError, match="axis --seeds is not among"):
        Stage("rl", SCRIPT, ("--tasks", "a"), axes=("--seeds",)).jobs()


def test_the_paper_chain_splits_every_multi_run_stage_by_task_method_and_seed():
    paper = _paper()
    jobs = [job for stage in paper.stages(paper.BUDGETS["smoke"], paper.Paths.of("smoke")) for job in stage.jobs()]
    names = [job.name for job in jobs]
    assert "rl[reach_flag,dqn]" in names and "imitation[reach_flag_mash,fast]" in names
    assert not any(arg.count(" ") for job in jobs for arg in job.args)
    for job in jobs:  # one task, one algorithm or method and one seed per job
        for flag in ("--tasks", "--algos", "--methods", "--seeds", "--nets"):
            if flag in job.args:
                position = job.args.index(flag)
                following = job.args[position + 2] if position + 2 < len(job.args) else "--"
                assert following.startswith("--"), f"{job.name} keeps several {flag}"


def _paper():
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location("paper_driver", Path(__file__).resolve().parents[1] / "experiments" / "paper.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module
