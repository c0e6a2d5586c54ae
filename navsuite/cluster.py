"""The switch to a Ray cluster (issue #23): one environment variable, read where work is spread.

``NAVSUITE_RAY`` — set by every parallel command's ``--ray auto|local|HOST:PORT`` (and by ``make
... NAVSUITE_RAY=...``) — names the cluster; without it nothing changes and ``ray`` is never
imported. It is an environment variable rather than an argument threaded through every call so
that one switch reaches everything a command starts: the episode streams of demonstrations,
evaluation and active learning (:func:`navsuite.rollout.episode_stream`), A3C's actor-learners
(:mod:`navsuite.learn.a3c_ray`) and the stages of ``make paper`` (:mod:`navsuite.stages`), which
are processes of their own and inherit it.

The values are Ray's own (``ray.init(address=...)``): ``auto`` joins the cluster this machine
belongs to (``ray start --head`` / ``ray start --address``), ``HOST:PORT`` a head node's GCS
address, and ``local`` starts a private one-machine instance for the command. Ray is the optional
extra ``navsuite[ray]``. Code on the cluster finds the same files at the same paths as the driver
(shared storage, docs/cluster.md): workers run in the driver's working directory when it exists
there.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import socket
import sys
from collections.abc import Iterator
from types import ModuleType
from typing import Any

RAY_VARIABLE = "NAVSUITE_RAY"
RETRIES = 3
"""How often a task whose worker died (a killed process, a lost node) is run again before the
command fails: enough for a transient loss, few enough that a worker crashing on every start stops
the command instead of looping."""
FORWARDED = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "LP_NUM_THREADS", "OMP_NUM_THREADS", "NAVSUITE_DEBUG",
             "NAVSUITE_TOKEN")
"""The driver's environment variables that decide how its workers render and run. Ray starts
workers with the environment of whoever started the node, so these travel with each actor."""


def ray_address() -> str | None:
    """The cluster named by ``NAVSUITE_RAY``, or None (the local process pools)."""
    return os.environ.get(RAY_VARIABLE) or None


def use_ray(address: str | None) -> None:
    """Make ``address`` the cluster of this process and of the processes it starts; None leaves
    the switch as it is."""
    if address is not None:
        check_address(address)
        os.environ[RAY_VARIABLE] = address


def check_address(address: str) -> str:
    """``auto``, ``local`` or ``HOST:PORT``; anything else is a ValueError naming the forms."""
    host, _, port = address.rpartition(":")
    if address in ("auto", "local") or (host and port.isdigit() and 0 < int(port) < 65536):
        return address
    raise ValueError(f"--ray takes auto, local or HOST:PORT (a head node's address), got {address!r}")


def address_flag(value: str) -> str:
    """The argparse type of ``--ray``: :func:`check_address`, its error as the flag's message."""
    try:
        return check_address(value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def import_ray() -> ModuleType:
    """``ray``, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ImportError(f"{RAY_VARIABLE}/--ray needs Ray: pip install 'navsuite[ray]' "
                          "(make does it when NAVSUITE_RAY is set)") from None
    return ray


def connect() -> ModuleType:
    """``ray``, connected to the cluster of ``NAVSUITE_RAY`` (once per process)."""
    address = ray_address()
    if address is None:
        raise RuntimeError(f"{RAY_VARIABLE} is not set: no cluster to connect to")
    loaded = sys.modules.get("ray")
    if loaded is None or not loaded.is_initialized():
        _check_reachable(address)  # a wrong address first, whether or not Ray is installed
    ray = import_ray()
    if not ray.is_initialized():
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        ray.init(address=check_address(address), log_to_driver=bool(os.environ.get("NAVSUITE_DEBUG")),
                 runtime_env={"env_vars": worker_environment()})
    return ray


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """A ConnectionError unless something listens at a ``HOST:PORT`` address: Ray itself retries
    an address where no head node runs for minutes before it gives up."""
    if address in ("auto", "local"):
        return
    host, _, port = address.rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as error:
        raise ConnectionError(f"no Ray head node answers at {address} ({error}); start one with "
                              "`ray start --head` or check the address") from None


def worker_environment() -> dict[str, str]:
    """What every worker of this command is started with: the rendering settings of
    :data:`FORWARDED` as the driver has them (importing navsuite has set their defaults), and
    the driver's working directory."""
    forwarded = {name: os.environ[name] for name in FORWARDED if name in os.environ}
    return {**forwarded, "NAVSUITE_DRIVER_CWD": os.getcwd()}


def enter_driver_directory() -> None:
    """Run in the driver's working directory where this node has it (shared storage), so the
    relative paths of data, runs and checkpoints mean what they meant to the driver."""
    directory = os.environ.get("NAVSUITE_DRIVER_CWD")
    if directory and os.path.isdir(directory):
        os.chdir(directory)


def actor_options(ray: ModuleType, count: int) -> dict[str, Any]:
    """Options of ``count`` navsuite actors that run side by side: one CPU each, or an equal share
    when the cluster has fewer CPUs than actors (an actor waiting for a CPU that its siblings hold
    would wait for ever, and the work queued on it with it); restarted after their process dies,
    their interrupted calls run again (at most :data:`RETRIES` times)."""
    cpus = min(1.0, float(ray.cluster_resources().get("CPU", 1.0)) / count)
    return {"num_cpus": cpus, "max_restarts": RETRIES, "max_task_retries": RETRIES}

LOOPBACK = "127.0.0.1"
KEEP_LOOPBACK = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
"""Ray replaces a loopback address with the machine's routable one when it connects (right for a
cluster of machines). Its single-machine mode, which this variable selects, keeps 127.0.0.1, so a
cluster on one machine talks over loopback only. Read when ``ray`` is imported: set it in the
environment of every process that connects before that process imports Ray."""


@contextlib.contextmanager
def local_cluster(nodes: int = 2, cpus_per_node: int = 1, object_store_mb: int = 200) -> Iterator[str]:
    """A Ray cluster of ``nodes`` nodes on this machine, bound to loopback — how the tests and
    ``make bench`` try the cluster path without a cluster (Ray's ``cluster_utils``: a head and
    worker nodes, each with its own raylet and object store). Yields its address, the value for
    ``NAVSUITE_RAY``; :data:`KEEP_LOOPBACK` is set meanwhile for this process and those it starts.
    Tears the cluster down and restores the environment on exit."""
    saved = {name: os.environ.get(name) for name in ("RAY_USAGE_STATS_ENABLED", *KEEP_LOOPBACK)}
    os.environ.update({**KEEP_LOOPBACK, "RAY_USAGE_STATS_ENABLED": "0"})
    try:
        ray = import_ray()
        from ray.cluster_utils import Cluster

        if ray._private.ray_constants.ENABLE_RAY_CLUSTER:
            raise RuntimeError(f"ray was imported before {KEEP_LOOPBACK} was set: set it before importing ray")
        node = {"num_cpus": cpus_per_node, "node_ip_address": LOOPBACK, "object_store_memory": object_store_mb << 20}
        started = Cluster(initialize_head=True, head_node_args={**node, "include_dashboard": False})
        try:
            for _ in range(nodes - 1):
                started.add_node(**node)
            started.wait_for_nodes()
            yield started.address
        finally:
            if ray.is_initialized():
                ray.shutdown()
            started.shutdown()
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
