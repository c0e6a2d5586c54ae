"""The switch to a Ray cluster without a cluster (navsuite/cluster.py): which addresses ``--ray``
takes, that it reaches the processes a command starts, that nothing imports Ray while it is off,
and the message a user without Ray installed gets. The cluster itself: tests/test_cluster.py."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from navsuite import cluster
from navsuite.cli import main
from navsuite.rollout import EnvFactory, TeacherPolicy, episode_stream


@pytest.mark.parametrize("address", ["auto", "local", "head.example:6379", "10.0.0.5:6380"])
def test_ray_takes_auto_local_or_a_head_address(address):
    assert cluster.check_address(address) == address


@pytest.mark.parametrize("address", ["", "head", "head:", "head:port", ":6379", "head:70000", "auto:1:x"])
def test_any_other_ray_address_is_refused_naming_the_forms(address):
    with pytest.raises(ValueError, match="auto, local or HOST:PORT"):
        cluster.check_address(address)


def test_the_cli_refuses_a_bad_address_before_doing_anything(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["eval", "--task", "grid5", "--ray", "nowhere"])
    assert stopped.value.code == 2 and "--ray takes auto, local or HOST:PORT" in capsys.readouterr().err


def test_use_ray_sets_the_variable_that_started_processes_inherit(monkeypatch):
    monkeypatch.setenv(cluster.RAY_VARIABLE, "recorded")  # so that the variable is restored as it was
    monkeypatch.delenv(cluster.RAY_VARIABLE)
    cluster.use_ray(None)
    assert cluster.ray_address() is None
    cluster.use_ray("127.0.0.1:6379")
    child = subprocess.run([sys.executable, "-c", "from navsuite.cluster import ray_address; print(ray_address())"],
                           capture_output=True, text=True, check=True)
    assert child.stdout.strip() == "127.0.0.1:6379"


def test_without_the_switch_no_command_imports_ray():
    code = ("import sys\nfrom navsuite.cli import main\n"
            "main(['teacher', '--task', 'grid5', '--episodes', '2', '--workers', '1'])\n"
            "print('ray' in sys.modules)\n")
    env = {name: value for name, value in os.environ.items() if name != cluster.RAY_VARIABLE}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert result.stdout.strip().splitlines()[-1] == "False"


def test_the_switch_without_ray_installed_says_how_to_install_it(monkeypatch):
    monkeypatch.setenv(cluster.RAY_VARIABLE, "auto")
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ImportError, match=r"pip install 'navsuite\[ray\]'"):
        next(episode_stream(EnvFactory("grid5"), TeacherPolicy, [0]))


def test_a_job_worker_runs_in_the_drivers_directory_where_the_node_has_it(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    environment = cluster.worker_environment()
    assert environment["NAVSUITE_DRIVER_CWD"] == str(tmp_path) and environment["MUJOCO_GL"] == os.environ["MUJOCO_GL"]
    monkeypatch.chdir("/")
    monkeypatch.setenv("NAVSUITE_DRIVER_CWD", str(tmp_path))
    cluster.enter_driver_directory()
    assert os.getcwd() == str(tmp_path)
    monkeypatch.setenv("NAVSUITE_DRIVER_CWD", str(tmp_path / "not-on-this-node"))
    cluster.enter_driver_directory()  # a node without the driver's storage stays where it is
    assert os.getcwd() == str(tmp_path)


def test_a_head_address_where_nothing_listens_fails_at_once(monkeypatch):
    import socket

    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    monkeypatch.setenv(cluster.RAY_VARIABLE, f"127.0.0.1:{port}")
    with pytest.raises(ConnectionError, match=f"no Ray head node answers at 127.0.0.1:{port}"):
        cluster.connect()
