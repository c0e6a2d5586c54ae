"""The client: :class:`RemoteEnv`, a Gymnasium env whose simulation runs in a navsuite server.

It returns what the in-process env returns — the server's env is made by
:func:`~navsuite.envs.registration.make_env`, time limit included, so the client adds none — with
the differences JSON makes to ``info`` (tuples arrive as lists, numpy scalars as Python numbers).
"""
from __future__ import annotations

import logging
import os
import socket
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium.error import ResetNeeded

from navsuite.envs.registration import REMOTE_ENV_ID
from navsuite.remote.protocol import (
    DEFAULT_PORT,
    MAGIC,
    PROTOCOL_VERSION,
    REPLIES,
    Channel,
    ConnectionClosed,
    ErrorCode,
    Message,
    MsgType,
    ProtocolError,
    decode_array,
    space_from_json,
)

log = logging.getLogger(__name__)

TOKEN_VARIABLE = "NAVSUITE_TOKEN"
"""Where clients (and ``navsuite serve``) find the shared token when none is passed."""

MAX_REPLY_BYTES = 256 << 20
"""Largest reply accepted: a 480x480 env's side-by-side video frame is a few MiB, so this only
stops a broken server from making the client allocate gigabytes."""

_EXCEPTIONS: dict[str, type[Exception]] = {"ValueError": ValueError, "TypeError": TypeError, "ResetNeeded": ResetNeeded}
"""Env exceptions raised again as themselves, so that code written against the in-process env
(``pytest.raises(ValueError)`` on a bad action) behaves the same remotely."""


class RemoteError(RuntimeError):
    """An ERROR from the server, or a connection that broke; ``code`` is None for the latter."""

    def __init__(self, message: str, code: ErrorCode | None = None) -> None:
        super().__init__(message)
        self.code = code


class RemoteEnv(gymnasium.Env):
    """A navsuite env served by ``python -m navsuite serve`` at ``host:port``.

    ``task`` may be None when the server has a default task. Keyword arguments (``width``,
    ``observation``, ``max_episode_steps`` ...) go to the server's ``make_env``, merged over
    ``env_kwargs``: through ``gymnasium.make``, which takes ``max_episode_steps`` for itself (and
    would add a second, client-side time limit), pass ``env_kwargs={"max_episode_steps": n}``.
    ``timeout`` bounds the connection and every reply, in seconds. ``token`` is the server's
    shared secret, when it has one (default: the ``NAVSUITE_TOKEN`` environment variable).

    Besides the Gymnasium API it has the in-process envs' :meth:`teacher_action` and
    :meth:`privileged_state`; :attr:`welcome` is the server's handshake reply (task, spaces,
    limits). Server errors are raised as :class:`RemoteError`, except the env's own ValueError,
    TypeError and ResetNeeded, raised as themselves.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        task: str | None = None,
        *,
        render_mode: str | None = None,
        timeout: float = 60.0,
        token: str | None = None,
        env_kwargs: dict[str, Any] | None = None,
        **more_env_kwargs: Any,
    ) -> None:
        env_kwargs = {**(env_kwargs or {}), **more_env_kwargs}
        if render_mode is not None:
            env_kwargs["render_mode"] = render_mode
        self._timeout = timeout
        sock = socket.create_connection((host, port), timeout=timeout)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._channel: Channel | None = Channel(sock, REPLIES, MAX_REPLY_BYTES)
        hello = {"magic": MAGIC, "version": PROTOCOL_VERSION, "task": task, "env_kwargs": env_kwargs}
        token = token if token is not None else os.environ.get(TOKEN_VARIABLE)
        if token:
            hello["token"] = token
        try:
            welcome = self._request(MsgType.HELLO, hello, MsgType.WELCOME).header
        except BaseException:
            self._drop()
            raise
        try:
            self.observation_space = space_from_json(welcome["observation_space"])
            self.action_space = space_from_json(welcome["action_space"])
            self.task: str = welcome["task"]
            self.render_mode = welcome["render_mode"]
            self.metadata = {**self.metadata, **welcome["metadata"]}
        except (KeyError, TypeError, ValueError) as error:
            self._drop()
            raise RemoteError(f"the server's handshake reply is unusable: {error!r}") from None
        self.welcome: dict[str, Any] = welcome
        log.debug("connected to %s:%s, serving %s", host, port, self.task)

    # -- Gymnasium API -----------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        reply = self._request(MsgType.RESET, {"seed": seed, "options": options}, MsgType.RESET_RESULT)
        return self._array(reply.header.get("obs"), reply), self._field(reply, "info", dict)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        reply = self._request(MsgType.STEP, {"action": action}, MsgType.STEP_RESULT)
        obs = self._array(reply.header.get("obs"), reply)
        flags = [self._field(reply, key, bool) for key in ("terminated", "truncated")]
        return obs, float(self._field(reply, "reward", (int, float))), *flags, self._field(reply, "info", dict)

    def render(self) -> np.ndarray | None:
        """The server env's ``render()``: frames come as raw bytes."""
        reply = self._request(MsgType.RENDER, {}, MsgType.FRAME)
        spec = reply.header.get("frame")
        return None if spec is None else self._array(spec, reply)

    def close(self) -> None:
        """Say goodbye (the server closes its env) and drop the connection; idempotent."""
        if self._channel is None:
            return
        try:
            self._request(MsgType.CLOSE, {}, MsgType.BYE)
        except RemoteError as error:  # the server is gone already: nothing left to free
            log.debug("close: %s", error)
        finally:
            self._drop()

    # -- privileged access -----------------------------------------------------------------------

    def teacher_action(self) -> int:
        """The teacher's action for the current state (the in-process env's ``teacher_action()``)."""
        return self._field(self._request(MsgType.TEACHER_ACTION, {}, MsgType.VALUE), "value", int)

    def privileged_state(self) -> dict[str, Any]:
        """Robot pose and layout, or the grid's cell (the in-process env's ``privileged_state()``)."""
        return self._field(self._request(MsgType.PRIVILEGED_STATE, {}, MsgType.VALUE), "value", dict)

    # -- internals -------------------------------------------------------------------------------

    def _request(self, kind: MsgType, header: dict[str, Any], expected: MsgType) -> Message:
        """Send one request and return its reply. A broken connection or a reply that makes no
        sense drops the connection (the stream can no longer be trusted); an ERROR is raised."""
        if self._channel is None:
            raise RemoteError("the connection to the server is closed")
        try:
            self._channel.send(Message(kind, header), self._timeout)
            reply = self._channel.receive(self._timeout, self._timeout)
        except (OSError, ProtocolError) as error:
            self._drop()
            what = "closed the connection" if isinstance(error, ConnectionClosed) else f"failed: {error}"
            raise RemoteError(f"{kind.name}: the server {what}") from error
        if reply.type == MsgType.ERROR:
            raise self._error(reply.header)
        if reply.type != expected:
            self._drop()
            raise RemoteError(f"{kind.name}: expected {expected.name}, got {reply.type.name}")
        return reply

    def _error(self, header: dict[str, Any]) -> Exception:
        """The exception an ERROR reply stands for; a fatal one also drops the connection."""
        if header.get("fatal", True):
            self._drop()
        message = str(header.get("message", "error"))
        name = header.get("exception")
        exception = _EXCEPTIONS.get(name) if isinstance(name, str) else None
        if exception is not None:
            return exception(message)
        try:
            code = ErrorCode(header.get("code"))
        except ValueError:
            code = None
        return RemoteError(f"{header.get('name', 'ERROR')}: {message}", code)

    def _field(self, reply: Message, key: str, kind: type | tuple[type, ...]) -> Any:
        """``reply.header[key]``, checked: a reply without it means a broken server."""
        value = reply.header.get(key)
        if not isinstance(value, kind):
            self._drop()
            raise RemoteError(f"{reply.type.name}: {key} is {value!r}")
        return value

    def _array(self, spec: Any, reply: Message) -> np.ndarray:
        try:
            return decode_array(spec, reply.blob)
        except ValueError as error:
            self._drop()
            raise RemoteError(f"{reply.type.name}: {error}") from None

    def _drop(self) -> None:
        if self._channel is not None:
            self._channel.close()
            self._channel = None


def parse_address(address: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (``"[::1]:PORT"`` for IPv6) as ``(host, port)``."""
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got {address!r}")
    return host.removeprefix("[").removesuffix("]"), int(port)


def make_remote_env(address: str, task: str | None = None, **env_kwargs: Any) -> gymnasium.Env:
    """``make_env``'s remote twin: ``gymnasium.make("navsuite/Remote-v0", ...)`` on ``HOST:PORT``,
    with the same wrappers around it as an in-process env (order enforcing, env checker) but no
    second time limit: every env kwarg, ``max_episode_steps`` included, goes to the server."""
    host, port = parse_address(address)
    render_mode = env_kwargs.pop("render_mode", None)
    return gymnasium.make(REMOTE_ENV_ID, host=host, port=port, task=task, render_mode=render_mode, env_kwargs=env_kwargs)
