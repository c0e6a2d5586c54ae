"""The command line: teacher summaries to JSON, videos to mp4, clear errors."""
from __future__ import annotations

import json
import subprocess
import sys

import imageio.v2 as imageio
import pytest

from navsuite.cli import main


def test_teacher_command_writes_summary(tmp_path, capsys):
    out = tmp_path / "teacher.json"
    assert main(["teacher", "--task", "reach_flag", "--episodes", "3", "--workers", "1", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    for key in ("success_rate", "mean_score", "mean_steps", "success_rate_ci95", "command", "date", "seed"):
        assert key in record
    assert record["episodes"] == 3 and record["success_rate"] == 1.0
    assert "success 100.0%" in capsys.readouterr().out


def test_teacher_command_on_the_grid(tmp_path):
    out = tmp_path / "grid.json"
    assert main(["teacher", "--task", "grid30", "--episodes", "2", "--workers", "1", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["success_rate"] == 1.0 and record["mean_steps"] == 57


def test_eat_all_disks_reports_disks(tmp_path):
    out = tmp_path / "disks.json"
    main(["teacher", "--task", "eat_all_disks", "--episodes", "2", "--workers", "2", "--json", str(out)])
    record = json.loads(out.read_text())
    assert record["disks_eaten_total"] >= 4 and "disks_eaten_per_episode" in record


def test_unknown_task_lists_the_valid_ones():
    result = subprocess.run(
        [sys.executable, "-m", "navsuite", "teacher", "--task", "reach_the_moon"], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert "unknown task 'reach_the_moon'" in result.stderr and "follow_line" in result.stderr


def test_teacher_option_names_the_tasks_teachers(tmp_path, capsys):
    """``--teacher`` reaches the env of any task that has several teachers, and is refused, with
    the valid names, where it does not apply."""
    out = tmp_path / "teacher.json"
    assert main(["teacher", "--task", "follow_line", "--teacher", "mash", "--episodes", "1", "--workers", "1",
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["teacher"] == "mash"
    assert main(["teacher", "--task", "follow_line", "--teacher", "reveal", "--episodes", "1", "--workers", "1"]) == 2
    assert "follow_line has the teachers lookahead, mash" in capsys.readouterr().err
    assert main(["teacher", "--task", "reach_flag", "--teacher", "mash", "--episodes", "1", "--workers", "1"]) == 2
    assert "reach_flag has one teacher and no --teacher" in capsys.readouterr().err


def test_video_command_writes_mp4(tmp_path):
    out = tmp_path / "episode.mp4"
    assert main(["video", "--task", "reach_flag", "--policy", "teacher", "--seed", "2000001", "--out", str(out)]) == 0
    reader = imageio.get_reader(out)
    frames = [frame for frame in reader]
    assert len(frames) >= 10
    height, width, _ = frames[0].shape
    assert width > height  # egocentric and top-down side by side


def test_demos_train_eval_commands(tmp_path, capsys):
    data, runs = tmp_path / "data", tmp_path / "runs"
    assert main(["demos", "--task", "reach_flag", "--samples", "120", "--test-samples", "60", "--workers", "1",
                 "--out", str(data)]) == 0
    assert main(["train", "--task", "reach_flag", "--algo", "bc", "--data", str(data), "--net", "fast",
                 "--epochs", "1", "--threads", "1", "--runs", str(runs)]) == 0
    out = capsys.readouterr().out
    assert "test error" in out
    run = next((runs / "reach_flag" / "bc").iterdir())
    assert main(["train", "--task", "reach_flag", "--algo", "bc", "--data", str(data), "--net", "fast",
                 "--epochs", "2", "--threads", "1", "--runs", str(runs), "--resume", str(run)]) == 0
    report = tmp_path / "eval.json"
    assert main(["eval", "--task", "reach_flag", "--checkpoint", str(run), "--episodes", "2", "--workers", "1",
                 "--time-limit-scale", "0.5,1", "--json", str(report)]) == 0
    record = json.loads(report.read_text())
    assert set(record["results"]) == {"0.5", "1.0"} and record["episodes"] == 2 and "command" in record
    assert record["acting"] == "greedy"
    # Sampled actions: seeded by the episode, so one worker or two play the same episodes.
    sampled = []
    for workers in ("1", "2"):
        assert main(["eval", "--task", "reach_flag", "--checkpoint", str(run), "--episodes", "2", "--workers", workers,
                     "--sample", "--json", str(report)]) == 0
        sampled.append(json.loads(report.read_text()))
    assert sampled[0]["acting"] == "sampled" and sampled[0]["traces"] == sampled[1]["traces"]
    with pytest.raises(SystemExit, match="give a --checkpoint"):
        main(["eval", "--task", "reach_flag", "--sample"])
    video = tmp_path / "policy.mp4"
    assert main(["video", "--task", "reach_flag", "--checkpoint", str(run), "--out", str(video)]) == 0
    assert video.stat().st_size > 1000


def test_eval_rejects_a_checkpoint_of_another_task(tmp_path):
    from navsuite.learn.nets import PolicyNet
    from navsuite.learn.runs import PolicyCard, save_checkpoint

    net = PolicyNet("fast", (90, 120, 1), 3)
    path = tmp_path / "c.pt"
    save_checkpoint(path, PolicyCard("follow_line", "bc", "fast", (90, 120, 1), 3), model=net.state_dict())
    result = subprocess.run([sys.executable, "-m", "navsuite", "eval", "--task", "reach_flag", "--checkpoint",
                             str(path), "--episodes", "1"], capture_output=True, text=True)
    assert result.returncode != 0 and "trained on follow_line" in result.stderr


def test_pipeline_runs_every_stage(tmp_path, capsys):
    # DAgger labels every state, so its 15 labels take one episode; the entropy rule, which a
    # one-epoch student rarely triggers, played dozens (minutes). test_active covers that rule.
    args = ["pipeline", "--task", "reach_flag", "--samples", "150", "--test-samples", "60", "--net", "fast",
            "--epochs", "1", "--episodes", "2", "--active-budget", "0.1", "--active-query", "dagger",
            "--active-epochs", "1", "--workers", "1", "--data-root", str(tmp_path / "data"), "--runs", str(tmp_path / "runs")]
    assert main(args) == 0
    out = capsys.readouterr().out
    for row in ("| imitation |", "| dagger 10% |", "| teacher |"):
        assert row in out
    summary = json.loads(next((tmp_path / "runs" / "reach_flag" / "active").glob("*/summary.json")).read_text())
    assert set(summary["results"]) == {"imitation", "dagger 10%", "teacher"}
    assert (tmp_path / "data" / "reach_flag" / "train" / "manifest.json").is_file()
    assert summary["video"].endswith("video.mp4")


def test_train_dqn_command_then_eval_its_checkpoint(tmp_path, capsys):
    runs = tmp_path / "runs"
    assert main(["train", "--task", "grid5", "--algo", "dqn", "--steps", "150", "--threads", "1", "--runs", str(runs)]) == 0
    out = capsys.readouterr().out
    assert "150 env steps" in out
    checkpoint = next(runs.glob("grid5/dqn/*/checkpoints/last.pt"))
    assert main(["eval", "--task", "grid5", "--checkpoint", str(checkpoint), "--episodes", "2", "--workers", "1"]) == 0
    assert "success" in capsys.readouterr().out


def test_init_variants_need_an_imitation_checkpoint(capsys):
    assert main(["train", "--task", "grid5", "--algo", "dqn_init", "--steps", "10"]) == 2
    assert "error: --algo dqn_init needs --init" in capsys.readouterr().err


def test_train_a3c_demos_command_reads_the_dataset_directory(tmp_path, capsys):
    data, runs = tmp_path / "data", tmp_path / "runs"
    assert main(["demos", "--task", "grid5", "--samples", "20", "--test-samples", "7", "--workers", "1",
                 "--out", str(data)]) == 0
    assert main(["train", "--task", "grid5", "--algo", "a3c_demos", "--steps", "200", "--workers", "1",
                 "--data", str(data), "--runs", str(runs)]) == 0
    assert "env steps" in capsys.readouterr().out
    import csv

    with (next(runs.glob("grid5/a3c_demos/*")) / "metrics.csv").open() as f:
        assert any(row["demo_loss"] for row in csv.DictReader(f))  # the demonstrations were used
