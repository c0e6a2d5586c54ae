"""Envs over TCP (navsuite.remote): remote episodes equal in-process ones, several clients at
once, and a server that survives vanishing clients, wrong versions, oversized and random bytes.

The server runs in-process on an ephemeral loopback port (one thread per client, as in
production), so tests can watch its sessions and the envs they close.
"""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import tracemalloc
from typing import Any, Callable, Iterator

import gymnasium
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from navsuite.cli import main as cli_main
from navsuite.envs.registration import REMOTE_ENV_ID, TASKS, make_env
from navsuite.remote import (
    RemoteEnv,
    RemoteError,
    RemoteServer,
    ServerConfig,
    make_remote_env,
    parse_address,
)
from navsuite.remote.protocol import (
    MAGIC,
    PROTOCOL_VERSION,
    REPLIES,
    ErrorCode,
    Message,
    MsgType,
    decode,
    encode,
)

SMALL = {"width": 40, "height": 30}
CASES = [("reach_flag", SMALL), ("grid5", {"random_start": True})]


class _Recorder(gymnasium.Wrapper):
    """Marks the envs the server closed."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        self.closed = False

    def close(self) -> None:
        self.closed = True
        super().close()


class _Factory:
    """``make_env`` that remembers what it made."""

    def __init__(self) -> None:
        self.envs: list[_Recorder] = []

    def __call__(self, task: str, **kwargs: Any) -> gymnasium.Env:
        env = _Recorder(make_env(task, **kwargs))
        self.envs.append(env)
        return env


def _start(config: ServerConfig, factory: Callable[..., gymnasium.Env] = make_env) -> tuple[RemoteServer, threading.Thread]:
    server = RemoteServer(config, env_factory=factory)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    return server, thread


@pytest.fixture(scope="module")
def factory() -> _Factory:
    return _Factory()


@pytest.fixture(scope="module")
def server(factory: _Factory) -> Iterator[RemoteServer]:
    server, thread = _start(ServerConfig(host="127.0.0.1", port=0, read_timeout=5.0, idle_timeout=60.0), factory)
    yield server
    server.close()
    thread.join(10)


@pytest.fixture
def strict_server() -> Iterator[RemoteServer]:
    """Tight limits: one client, half a second of idleness or of a half-sent frame (a generous
    handshake, so that a slow machine's client still gets in)."""
    server, thread = _start(ServerConfig(host="127.0.0.1", port=0, max_clients=1, idle_timeout=0.5, read_timeout=0.5,
                                         handshake_timeout=30.0))
    yield server
    server.close()
    thread.join(10)


@pytest.fixture
def one_client_server() -> Iterator[RemoteServer]:
    """One client slot and timeouts no test waits out, however busy the machine."""
    server, thread = _start(ServerConfig(host="127.0.0.1", port=0, max_clients=1, idle_timeout=300.0, handshake_timeout=60.0))
    yield server
    server.close()
    thread.join(10)


def _remote(server: RemoteServer, task: str | None, **kwargs: Any) -> gymnasium.Env:
    host, port = server.address
    return make_remote_env(f"{host}:{port}", task, **kwargs)


def _wait_for(condition: Callable[[], bool], timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def _episode(env: gymnasium.Env, seed: int, policy: Callable[[dict[str, Any]], int], max_steps: int = 400) -> list[tuple]:
    """Every transition as comparable values: obs bytes (with shape and dtype), reward, flags, info."""
    obs, info = env.reset(seed=seed)
    records: list[tuple] = [(obs.dtype, obs.shape, obs.tobytes(), info)]
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(policy(info))
        records.append((obs.dtype, obs.shape, obs.tobytes(), type(reward), reward, terminated, truncated, info))
        if terminated or truncated:
            break
    return records


def _teacher(info: dict[str, Any]) -> int:
    return max(0, info["teacher_action"])  # the grid's teacher answers -1 on the target


# -- raw bytes ----------------------------------------------------------------------------------------


def _frame(kind: int, header: bytes = b"{}", blob: bytes = b"") -> bytes:
    body = bytes((kind,)) + struct.pack(">I", len(header)) + header + blob
    return struct.pack(">I", len(body)) + body


def _hello(version: Any = PROTOCOL_VERSION, magic: Any = MAGIC, task: Any = "grid5", env_kwargs: Any = None) -> bytes:
    header = {"magic": magic, "version": version, "task": task, "env_kwargs": env_kwargs or {}}
    return encode(Message(MsgType.HELLO, header))


def _parse_replies(data: bytes) -> list[Message]:
    """Split what a server sent into messages; anything that is not a well-formed reply fails."""
    messages, offset = [], 0
    while offset < len(data):
        (length,) = struct.unpack_from(">I", data, offset)
        body = bytearray(data[offset + 4 : offset + 4 + length])
        assert len(body) == length, "the server sent a truncated frame"
        messages.append(decode(body, REPLIES))
        offset += 4 + length
    return messages


def _exchange(server: RemoteServer, data: bytes, *, half_close: bool = True, timeout: float = 60.0) -> list[Message]:
    """Send ``data`` on a fresh connection (then end our side), read until the server closes."""
    with socket.create_connection(server.address, timeout=timeout) as sock:
        try:
            sock.sendall(data)
            if half_close:
                sock.shutdown(socket.SHUT_WR)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server may close first, after a fatal error early in ``data``
        received = bytearray()
        while True:
            try:
                chunk = sock.recv(65536)
            except ConnectionResetError:
                break
            if not chunk:
                break
            received += chunk
    return _parse_replies(bytes(received))


def _assert_fatal(replies: list[Message], code: ErrorCode) -> None:
    assert replies and replies[-1].type == MsgType.ERROR, replies
    assert replies[-1].header["code"] == code and replies[-1].header["fatal"] is True


# -- same episodes ------------------------------------------------------------------------------------


@pytest.mark.parametrize("task,kwargs", CASES, ids=[case[0] for case in CASES])
def test_remote_episode_equals_in_process(server, task, kwargs):
    local, remote = make_env(task, **kwargs), _remote(server, task, **kwargs)
    try:
        assert remote.observation_space == local.observation_space
        assert remote.action_space == local.action_space
        for seed in (3, 4):
            expected = _episode(local, seed, _teacher)
            assert _episode(remote, seed, _teacher) == expected
            assert expected[-1][5], "the teacher finishes the episode"
            assert remote.unwrapped.privileged_state() == local.unwrapped.privileged_state()
            assert remote.unwrapped.teacher_action() == local.unwrapped.teacher_action()
    finally:
        local.close()
        remote.close()


def test_the_time_limit_is_the_servers_alone(server):
    local, remote = make_env("grid5", max_episode_steps=4), _remote(server, "grid5", max_episode_steps=4)
    wall = lambda info: 0  # noqa: E731  (LEFT from cell 1: bumps, never terminates)
    expected = _episode(local, 0, wall)
    assert len(expected) == 5 and expected[-1][6] is True
    assert _episode(remote, 0, wall) == expected
    chain, env = [], remote
    while isinstance(env, gymnasium.Wrapper):
        chain.append(type(env))
        env = env.env
    assert gymnasium.wrappers.TimeLimit not in chain
    remote.close()


def test_gymnasium_make_and_registration(server):
    host, port = server.address
    env = gymnasium.make(REMOTE_ENV_ID, host=host, port=port, task="grid5")
    assert env.spec.max_episode_steps is None and env.unwrapped.task == "grid5"
    assert REMOTE_ENV_ID not in [spec.env_id for spec in TASKS.values()]
    assert env.unwrapped.welcome["max_episode_steps"] == TASKS["grid5"].max_episode_steps
    env.close()
    assert parse_address("[::1]:8000") == ("::1", 8000)
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_address("localhost")


def test_render_sends_raw_frames(server):
    local = make_env("grid5", render_mode="rgb_array")
    remote = _remote(server, "grid5", render_mode="rgb_array")
    local.reset(seed=0)
    remote.reset(seed=0)
    assert remote.render_mode == "rgb_array"
    np.testing.assert_array_equal(remote.render(), local.render())
    remote.close()
    plain = RemoteEnv(*server.address, task="grid5")
    with pytest.raises(gymnasium.error.ResetNeeded):  # as in-process: the server's env enforces the order
        plain.render()
    plain.reset(seed=0)
    assert plain.render() is None
    plain.close()


def test_two_clients_at_once(server):
    seeds = (11, 12)
    expected = {}
    for seed in seeds:
        env = make_env("reach_flag", **SMALL)
        expected[seed] = _episode(env, seed, _teacher, max_steps=40)
        env.close()
    barrier, results, errors = threading.Barrier(len(seeds)), {}, []

    def client(seed: int) -> None:
        try:
            env = _remote(server, "reach_flag", **SMALL)
            barrier.wait(10)
            results[seed] = _episode(env, seed, _teacher, max_steps=40)
            env.close()
        except Exception as error:  # reported below: pytest does not see a thread's exception
            errors.append(error)
            barrier.abort()

    threads = [threading.Thread(target=client, args=(seed,)) for seed in seeds]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(60)
    assert not errors and results == expected


# -- robustness -----------------------------------------------------------------------------------


def test_errors_are_answered_and_the_connection_goes_on(server):
    env = _remote(server, "reach_flag", **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="invalid action"):
        env.unwrapped.step(7)
    with pytest.raises(ValueError):
        env.unwrapped.step(True)
    env.step(0)
    env.close()
    requests = [_frame(0x42), _frame(MsgType.RESET, b"not json"), _frame(MsgType.RESET, b"[" * 100_000),
                _frame(MsgType.STEP, b'{"action": 1}', b"blob"), _frame(MsgType.RESET, b'{"seed": 1}')]
    replies = _exchange(server, _hello() + b"".join(requests))
    kinds = [(reply.type, reply.header.get("name")) for reply in replies]
    assert kinds == [
        (MsgType.WELCOME, None), (MsgType.ERROR, "UNKNOWN_TYPE"), (MsgType.ERROR, "MALFORMED"), (MsgType.ERROR, "MALFORMED"),
        (MsgType.ERROR, "BAD_REQUEST"), (MsgType.RESET_RESULT, None),
    ]
    assert replies[1].header["fatal"] is False


@pytest.mark.parametrize("reset", [False, True], ids=["eof", "rst"])
def test_a_client_that_disappears_frees_its_env(server, factory, reset):
    env = _remote(server, "reach_flag", **SMALL)
    env.reset(seed=1)
    for _ in range(3):
        env.step(0)
    made = factory.envs[-1]
    sock = env.unwrapped._channel.sock
    if reset:  # an abortive close (RST), as when a process is killed mid-write
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()
    assert _wait_for(lambda: made.closed)
    assert _wait_for(lambda: server.active_sessions == 0)
    again = _remote(server, "grid5")
    assert again.reset(seed=0)[1]["cell"] == 1
    again.close()


def test_version_mismatch_and_bad_handshakes_are_refused(server, factory):
    made = len(factory.envs)
    replies = _exchange(server, _hello(version=PROTOCOL_VERSION + 1), half_close=False)
    assert len(replies) == 1
    _assert_fatal(replies, ErrorCode.VERSION_MISMATCH)
    assert replies[0].header["supported_versions"] == [PROTOCOL_VERSION]
    _assert_fatal(_exchange(server, _hello(magic="mash")), ErrorCode.BAD_MAGIC)
    _assert_fatal(_exchange(server, _frame(MsgType.RESET)), ErrorCode.HANDSHAKE_REQUIRED)
    _assert_fatal(_exchange(server, _hello(task="reach_the_moon")), ErrorCode.UNKNOWN_TASK)
    _assert_fatal(_exchange(server, _hello(env_kwargs={"size": 100000})), ErrorCode.BAD_REQUEST)
    assert len(factory.envs) == made, "no env was made for a refused handshake"
    with pytest.raises(ValueError, match="width"):
        RemoteEnv(*server.address, task="reach_flag", width=3)


def test_an_oversized_length_prefix_closes_without_allocating(server):
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        before, _ = tracemalloc.get_traced_memory()
        replies = _exchange(server, struct.pack(">I", 0xFFFFFFF0), half_close=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    _assert_fatal(replies, ErrorCode.OVERSIZED)
    assert peak - before < 1 << 20


def test_a_full_server_refuses_the_next_client(one_client_server):
    env = RemoteEnv(*one_client_server.address, task="grid5")
    env.reset(seed=0)
    with pytest.raises(RemoteError) as full:
        RemoteEnv(*one_client_server.address, task="grid5")
    assert full.value.code == ErrorCode.SERVER_FULL
    env.close()
    assert _wait_for(lambda: one_client_server.active_sessions == 0)
    RemoteEnv(*one_client_server.address, task="grid5").close()  # the slot is free again


def test_idle_clients_and_slow_frames_are_dropped(strict_server):
    env = RemoteEnv(*strict_server.address, task="grid5")
    env.reset(seed=0)
    time.sleep(1.0)  # twice the idle timeout: the server has dropped us, however late its thread runs
    with pytest.raises(RemoteError):
        env.step(0)
    assert _wait_for(lambda: strict_server.active_sessions == 0)
    half_frame = _hello()[:-3]
    _assert_fatal(_exchange(strict_server, half_frame, half_close=False), ErrorCode.TIMEOUT)


# -- limits on what a client can take ------------------------------------------------------------------


def _rss_bytes() -> int:
    with open("/proc/self/status") as status:
        line = next(line for line in status if line.startswith("VmRSS:"))
    return int(line.split()[1]) * 1024


@pytest.mark.parametrize("env_kwargs,match", [
    ({"frame_stack": 20000}, r"frame_stack must be in \[1, 16\]"),
    ({"control_period": 2000}, r"control_period must be in \[0.01, 1\]"),
    ({"action_repeat": 10**9}, "action_repeat"),
    ({"width": 1e9}, "width must be an integer"),
    ({"time_limit_scale": float("inf")}, "time_limit_scale must be a finite number"),
    ({"observation": ["rgb"]}, "observation must be one of"),
    ({"__class__": 1}, "options not served: '__class__'"),
])
def test_hello_options_are_allow_listed_and_bounded(server, factory, env_kwargs, match):
    made, before = len(factory.envs), _rss_bytes()
    replies = _exchange(server, _hello(task="reach_flag", env_kwargs=env_kwargs))
    _assert_fatal(replies, ErrorCode.BAD_REQUEST)
    assert re.search(match, replies[-1].header["message"]), replies[-1].header["message"]
    assert len(factory.envs) == made and _rss_bytes() - before < 50 << 20


def test_silent_sockets_hold_no_client_slot(server):
    """Eight connections that never speak (the default --max-clients) leave room for a real client."""
    assert server.config.max_clients == 8
    silent = [socket.create_connection(server.address) for _ in range(8)]
    try:
        assert _wait_for(lambda: server.open_connections >= 8)
        env = _remote(server, "grid5")
        assert env.reset(seed=0)[1]["cell"] == 1
        env.close()
    finally:
        for sock in silent:
            sock.close()


def test_a_silent_socket_is_closed_after_the_handshake_timeout():
    fast = ServerConfig(host="127.0.0.1", port=0, handshake_timeout=0.2)
    server, thread = _start(fast)
    try:
        _assert_fatal(_exchange(server, b"", half_close=False), ErrorCode.TIMEOUT)
        assert _wait_for(lambda: server.open_connections == 0)
    finally:
        server.close()
        thread.join(10)


def _hello_from(server: RemoteServer, source: str) -> socket.socket:
    """A connection from loopback address ``source`` (Linux routes all of 127/8 to lo) that has
    sent a valid HELLO and read its reply; returns the socket (kept open) and the reply."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.settimeout(30)
    sock.bind((source, 0))
    sock.connect(server.address)
    sock.sendall(_hello())
    (length,) = struct.unpack(">I", _recv_exactly(sock, 4))
    return sock, decode(bytearray(_recv_exactly(sock, length)), REPLIES)


def _recv_exactly(sock: socket.socket, size: int) -> bytes:
    data = bytearray()
    while len(data) < size:
        chunk = sock.recv(size - len(data))
        assert chunk, "the server closed the connection"
        data += chunk
    return bytes(data)


def test_a_per_address_cap_leaves_room_for_other_addresses():
    server, thread = _start(ServerConfig(host="127.0.0.1", port=0, max_clients=4, max_clients_per_address=1))
    held = []
    try:
        first, welcome = _hello_from(server, "127.0.0.2")
        held.append(first)
        assert welcome.type == MsgType.WELCOME
        second, refusal = _hello_from(server, "127.0.0.2")
        held.append(second)
        assert refusal.type == MsgType.ERROR and refusal.header["code"] == ErrorCode.SERVER_FULL
        assert "per address" in refusal.header["message"]
        other, welcome = _hello_from(server, "127.0.0.3")
        held.append(other)
        assert welcome.type == MsgType.WELCOME
    finally:
        for sock in held:
            sock.close()
        server.close()
        thread.join(10)


def test_a_token_is_required_when_set(monkeypatch):
    server, thread = _start(ServerConfig(host="127.0.0.1", port=0, token="s3cret"))
    try:
        monkeypatch.delenv("NAVSUITE_TOKEN", raising=False)
        with pytest.raises(RemoteError) as refused:
            RemoteEnv(*server.address, task="grid5")
        assert refused.value.code == ErrorCode.UNAUTHORIZED
        with pytest.raises(RemoteError):
            RemoteEnv(*server.address, task="grid5", token="guess")
        RemoteEnv(*server.address, task="grid5", token="s3cret").close()
        monkeypatch.setenv("NAVSUITE_TOKEN", "s3cret")
        RemoteEnv(*server.address, task="grid5").close()
    finally:
        server.close()
        thread.join(10)


def test_a_reply_over_the_limit_is_refused_not_sent():
    server, thread = _start(ServerConfig(host="127.0.0.1", port=0, max_reply_bytes=1000))
    try:
        env = RemoteEnv(*server.address, task="reach_flag", **SMALL)  # 40x30 frames: 1200 bytes
        with pytest.raises(RemoteError) as refused:
            env.reset(seed=0)
        assert refused.value.code == ErrorCode.OVERSIZED
        assert env.teacher_action() in (0, 1, 2)  # not fatal: the connection goes on
        env.close()
    finally:
        server.close()
        thread.join(10)


@pytest.mark.parametrize("flags", [["--idle-timeout", "inf"], ["--idle-timeout", "nan"], ["--handshake-timeout", "0"],
                                   ["--port", "70000"]])
def test_serve_refuses_bad_limits(flags, capsys):
    with pytest.raises(SystemExit) as exited:
        cli_main(["serve", "--port", "0", *flags])
    assert exited.value.code == 2 and "error:" in capsys.readouterr().err


def test_serving_beyond_loopback_without_a_token_warns_loudly():
    assert ServerConfig(host="0.0.0.0").exposed and ServerConfig(host="").exposed
    assert not ServerConfig(host="127.0.0.1").exposed and not ServerConfig(host="localhost").exposed
    serve = subprocess.Popen([sys.executable, "-m", "navsuite", "serve", "--host", "0.0.0.0", "--port", "0"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={key: value for key, value in os.environ.items() if key != "NAVSUITE_TOKEN"})
    try:
        first_line = serve.stdout.readline()
        assert first_line.startswith("serving")
    finally:
        serve.send_signal(signal.SIGTERM)
        _, stderr = serve.communicate(timeout=60)
    assert "WARNING: serving 0.0.0.0 without a token" in stderr


# -- random and mutated messages -----------------------------------------------------------------------

_json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=6), children, max_size=3),
    max_leaves=8,
)
_headers = st.one_of(
    _json_values.map(lambda value: json.dumps(value).encode()),
    st.fixed_dictionaries({"seed": _json_values}).map(lambda value: json.dumps(value).encode()),
    st.fixed_dictionaries({"action": _json_values}).map(lambda value: json.dumps(value).encode()),
    st.just(b'{"seed": 5}'),
    st.just(b'{"action": 1}'),
    st.binary(max_size=24),
)
_types = st.one_of(st.sampled_from(sorted(int(t) for t in MsgType)), st.integers(0, 255))


@st.composite
def _frames(draw: st.DrawFn) -> bytes:
    """A frame whose type, header and blob are random, and whose length field may lie."""
    header, blob = draw(_headers), draw(st.binary(max_size=16))
    body = bytes((draw(_types),)) + struct.pack(">I", draw(st.sampled_from([len(header), 0, 2**32 - 1]))) + header + blob
    length = draw(st.sampled_from([len(body), 0, 3, len(body) + 7, 2**31, 2**32 - 1]))
    return struct.pack(">I", length) + body


_hellos = st.builds(
    _hello,
    version=st.sampled_from([PROTOCOL_VERSION, PROTOCOL_VERSION + 1, 0, "1", True, None]),
    magic=st.sampled_from([MAGIC, MAGIC.upper(), ""]),
    task=st.sampled_from(["grid5", "grid15", None, "nope", 5]),
    env_kwargs=st.sampled_from([{}, {"random_start": True}, {"bogus": 1}, {"size": 9}, {"max_episode_steps": 3}, [1]]),
)
_valid_requests = st.sampled_from([
    encode(Message(MsgType.RESET, {"seed": 2})),
    encode(Message(MsgType.STEP, {"action": 2})),
    encode(Message(MsgType.TEACHER_ACTION)),
    encode(Message(MsgType.RENDER)),
    encode(Message(MsgType.CLOSE)),
])


@st.composite
def _streams(draw: st.DrawFn) -> bytes:
    """A connection's bytes: random, or a (perhaps bad) HELLO and requests, then perhaps mutated."""
    kind = draw(st.sampled_from(["bytes", "no hello", "any hello", "good hello", "good hello", "good hello"]))
    if kind == "bytes":
        data = draw(st.binary(max_size=96))
    else:
        parts = {"no hello": [], "any hello": [draw(_hellos)], "good hello": [_hello()]}[kind]
        parts += draw(st.lists(st.one_of(_valid_requests, _frames()), max_size=5))
        data = b"".join(parts)
    mutation = draw(st.sampled_from(["none", "none", "none", "truncate", "flip", "huge prefix"]))
    if data and mutation == "truncate":
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif data and mutation == "flip":
        index = draw(st.integers(0, len(data) - 1))
        data = data[:index] + bytes((data[index] ^ draw(st.integers(1, 255)),)) + data[index + 1 :]
    elif mutation == "huge prefix":
        data = struct.pack(">I", draw(st.integers(2**20 + 1, 2**32 - 1))) + data
    return data


def test_random_and_mutated_messages_never_break_the_server(server):
    """Hundreds of hostile connections while one good client is mid-episode: every reply is a
    well-formed frame, a fatal error is always the last word, and the good client notices nothing."""
    steady = _remote(server, "grid5", random_start=True)
    local = make_env("grid5", random_start=True)
    _, local_info = local.reset(seed=7)
    _, remote_info = steady.reset(seed=7)
    assert remote_info == local_info

    @settings(max_examples=400, deadline=None, database=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_streams())
    def hostile(data: bytes) -> None:
        replies = _exchange(server, data)
        fatal = [i for i, reply in enumerate(replies) if reply.type == MsgType.ERROR and reply.header["fatal"]]
        assert fatal in ([], [len(replies) - 1])

    hostile()
    assert _wait_for(lambda: server.active_sessions == 1)
    step = _teacher(local_info)
    local_step, remote_step = local.step(step), steady.step(step)
    assert remote_step[0].tobytes() == local_step[0].tobytes() and remote_step[1:] == local_step[1:]
    steady.close()
    assert _episode(_remote(server, "reach_flag", **SMALL), 5, _teacher, 20) == _episode(make_env("reach_flag", **SMALL), 5, _teacher, 20)


# -- the command -------------------------------------------------------------------------------------


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_serve_command_serves_and_stops_cleanly(stop):
    process = subprocess.Popen(
        [sys.executable, "-m", "navsuite", "serve", "--task", "grid5", "--host", "127.0.0.1", "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        line = process.stdout.readline()
        match = re.search(r"on (127\.0\.0\.1:\d+)", line)
        assert match, line + process.stderr.read()
        env = make_remote_env(match.group(1))  # no task: the server's default
        assert env.unwrapped.task == "grid5"
        assert env.reset(seed=0)[1]["cell"] == 1
        with pytest.raises(RemoteError) as refused:
            make_remote_env(match.group(1), "grid15")
        assert refused.value.code == ErrorCode.TASK_NOT_ALLOWED
        process.send_signal(stop)
        assert process.wait(20) == 0
        assert "server stopped" in process.stdout.read()
        with pytest.raises(RemoteError):
            env.step(0)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_cli_remote_flag_runs_workers_against_the_server(server, tmp_path):
    """``--remote`` reaches the spawned worker processes: the teacher's numbers match in-process."""
    from navsuite.cli import main

    host, port = server.address
    before = len(factory_envs(server))
    remote_json, local_json = tmp_path / "remote.json", tmp_path / "local.json"
    assert main(["teacher", "--task", "reach_flag", "--episodes", "2", "--workers", "2",
                 "--remote", f"{host}:{port}", "--json", str(remote_json)]) == 0
    assert len(factory_envs(server)) > before, "the episodes ran on the server"
    assert main(["teacher", "--task", "reach_flag", "--episodes", "2", "--workers", "1", "--json", str(local_json)]) == 0
    remote, local = json.loads(remote_json.read_text()), json.loads(local_json.read_text())
    for key in ("success_rate", "mean_score", "mean_steps"):
        assert remote[key] == local[key]


def factory_envs(server: RemoteServer) -> list:
    return server._factory.envs
