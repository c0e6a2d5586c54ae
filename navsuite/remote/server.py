"""The environment server: ``python -m navsuite serve``.

One thread per connection, and each connection owns its own env, created, stepped, rendered and
closed in that thread: the envs create their GL contexts lazily on first render and a context is
current in one thread at a time, so keeping an env on one thread is all EGL needs (several threads
rendering at once give the same frames as one: ``tests/test_remote.py``). Threads rather than a
process per client because they cost nothing measurable: two clients on one server step as fast
as two clients on two servers (``experiments/results/bench_remote.json``), and a session starts
without importing navsuite again.

Any failure of one connection — bad bytes, a timeout, a client that vanishes — ends that
connection alone and closes its env; the other clients never notice.

A connection holds a client slot only once its HELLO has been accepted: before that it has
``handshake_timeout`` seconds to send one, so sockets that connect and stay silent cannot keep
clients out. The HELLO's env options are allow-listed and bounded (:mod:`navsuite.remote.limits`)
before any env is built; with a ``token`` the HELLO must carry it. What the server promises and
the faults it was tested against: ``docs/security.md``.
"""
from __future__ import annotations

import hmac
import ipaddress
import logging
import math
import selectors
import signal
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium
import numpy as np
from gymnasium import spaces

from navsuite.envs.registration import make_env, task_spec
from navsuite.remote.limits import env_kwargs_problem
from navsuite.remote.protocol import (
    DEFAULT_PORT,
    MAGIC,
    PROTOCOL_VERSION,
    REQUESTS,
    Channel,
    ConnectionClosed,
    ErrorCode,
    Message,
    MsgType,
    ProtocolError,
    array_blob,
    array_header,
    encode,
    space_to_json,
)

log = logging.getLogger(__name__)

EnvFactory = Callable[..., gymnasium.Env]
"""``factory(task_slug, **env_kwargs)``; :func:`make_env` (in this process, never remote) unless a test wants to watch the envs."""

_LINGER_S = 1.0
"""How long a connection closed after a fatal error is drained, so the peer reads the error
reply instead of a reset (closing a socket with unread input sends RST)."""


@dataclass(frozen=True)
class ServerConfig:
    """Where to listen and the limits every connection gets."""

    host: str = "127.0.0.1"
    """Loopback by default: without a ``token`` anyone who reaches the port can run envs."""
    port: int = DEFAULT_PORT
    """0 picks a free port (see :attr:`RemoteServer.address`)."""
    tasks: tuple[str, ...] = ()
    """Tasks clients may ask for; the first is the default for a HELLO without a task. Empty: any
    registered task, and the client must name it."""
    max_clients: int = 8
    """Clients served at once (each holds one env); only connections past HELLO count."""
    max_clients_per_address: int | None = None
    """Clients served at once from one IP address; None: no cap beyond ``max_clients``."""
    max_pending: int = 64
    """Connections still in their handshake; more are closed at once."""
    max_message_bytes: int = 1 << 20
    """Largest request accepted; requests are small JSON, so 1 MiB is generous."""
    max_reply_bytes: int = 64 << 20
    """Largest reply sent; a bigger one (an env asked for huge frames) is refused with OVERSIZED."""
    handshake_timeout: float = 5.0
    """Time a new connection has to complete its HELLO."""
    idle_timeout: float = 300.0
    """A connection with no request for this long is dropped (its env freed)."""
    read_timeout: float = 10.0
    """Time for the rest of a frame once its first byte arrived, and for sending a reply."""
    token: str | None = None
    """A shared secret every HELLO must carry (``--token`` or ``NAVSUITE_TOKEN``); None: no check."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "tasks", tuple(task_spec(task).slug for task in self.tasks))
        for name in ("max_clients", "max_pending", "max_message_bytes", "max_reply_bytes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.max_clients_per_address is not None and self.max_clients_per_address < 1:
            raise ValueError(f"max_clients_per_address must be >= 1 or None, got {self.max_clients_per_address}")
        for name in ("handshake_timeout", "idle_timeout", "read_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number of seconds > 0, got {value}")
        if self.token is not None and not self.token:
            raise ValueError("token must not be empty (None disables it)")

    @property
    def exposed(self) -> bool:
        """Whether the server listens beyond this machine's loopback interface."""
        if self.host == "localhost":
            return False
        try:
            return not ipaddress.ip_address(self.host).is_loopback
        except ValueError:  # a host name: it may resolve anywhere
            return True


class RemoteServer:
    """Listens on ``config.host:config.port`` (bound at construction) and serves envs.

    ``serve_forever()`` runs the accept loop until :meth:`request_stop`; ``close()`` stops it and
    releases the sockets. Usable as a context manager.
    """

    def __init__(self, config: ServerConfig = ServerConfig(), env_factory: EnvFactory = make_env) -> None:
        self.config = config
        self._factory = env_factory
        self._listener = socket.create_server((config.host, config.port), backlog=64)
        self._wake_recv, self._wake_send = socket.socketpair()
        self._stop = threading.Event()
        self._not_serving = threading.Event()
        self._not_serving.set()
        self._lock = threading.Lock()
        self._sessions: dict[int, tuple[socket.socket, threading.Thread]] = {}
        """Every connection with a thread: in its handshake or served."""
        self._served: dict[int, str] = {}
        """Connections past HELLO (holding a client slot) -> their IP address."""
        self._next_id = 0

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        host, port = self._listener.getsockname()[:2]
        return host, port

    @property
    def active_sessions(self) -> int:
        """Clients being served now (past HELLO; each holds one env)."""
        with self._lock:
            return len(self._served)

    @property
    def open_connections(self) -> int:
        """Connections with a thread: served, or still in their handshake."""
        with self._lock:
            return len(self._sessions)

    def serve_forever(self) -> None:
        """Accept connections until :meth:`request_stop`, then end every session."""
        self._not_serving.clear()
        try:
            with selectors.DefaultSelector() as selector:
                selector.register(self._listener, selectors.EVENT_READ)
                selector.register(self._wake_recv, selectors.EVENT_READ)
                while not self._stop.is_set():
                    ready = {key.fileobj for key, _ in selector.select()}
                    if self._wake_recv in ready:
                        break
                    self._accept()
        finally:
            self._end_sessions()
            self._not_serving.set()

    def request_stop(self) -> None:
        """Ask the accept loop to stop. Safe from a signal handler: sets a flag, writes one byte."""
        self._stop.set()
        try:
            self._wake_send.send(b"\0")
        except OSError:
            pass

    def close(self) -> None:
        """Stop serving (waiting for the accept loop to finish) and release the sockets."""
        self.request_stop()
        self._not_serving.wait()
        for sock in (self._listener, self._wake_recv, self._wake_send):
            sock.close()

    def __enter__(self) -> RemoteServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- connections -------------------------------------------------------------------------------

    def _accept(self) -> None:
        try:
            conn, peer = self._listener.accept()
        except OSError as error:  # e.g. the peer reset before accept: nothing to serve
            log.warning("accept failed: %s", error)
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        _keepalive(conn)
        with self._lock:
            pending = len(self._sessions) - len(self._served)
            if pending >= self.config.max_pending:
                thread = None
            else:
                session_id, self._next_id = self._next_id, self._next_id + 1
                thread = threading.Thread(
                    target=self._serve, args=(session_id, conn, peer), name=f"navsuite-remote-{session_id}", daemon=True
                )
                self._sessions[session_id] = (conn, thread)
        if thread is None:  # a flood of handshakes: no thread, no reply, no linger
            log.warning("refusing %s: %d connections already in their handshake", peer, self.config.max_pending)
            conn.close()
        else:
            thread.start()

    def _serve(self, session_id: int, conn: socket.socket, peer: Any) -> None:
        try:
            _Session(conn, peer, self.config, self._factory, lambda: self._claim_slot(session_id, peer)).run()
        finally:
            with self._lock:
                del self._sessions[session_id]
                self._served.pop(session_id, None)

    def _claim_slot(self, session_id: int, peer: Any) -> None:
        """Give a connection whose HELLO was accepted a client slot, or raise a fatal SERVER_FULL."""
        address = str(peer[0]) if isinstance(peer, tuple) else str(peer)
        cap = self.config.max_clients_per_address
        with self._lock:
            if len(self._served) >= self.config.max_clients:
                message = f"the server serves at most {self.config.max_clients} clients"
            elif cap is not None and sum(a == address for a in self._served.values()) >= cap:
                message = f"the server serves at most {cap} clients per address, and {address} has {cap}"
            else:
                self._served[session_id] = address
                return
        log.warning("refusing %s: %s", peer, message)
        raise ProtocolError(ErrorCode.SERVER_FULL, message, fatal=True)

    def _end_sessions(self) -> None:
        """Wake every session (its blocking read sees EOF), then wait for them to close their envs."""
        with self._lock:
            sessions = list(self._sessions.values())
        for conn, _ in sessions:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        deadline = time.monotonic() + self.config.read_timeout
        for _, thread in sessions:
            thread.join(max(0.0, deadline - time.monotonic()))


def _keepalive(conn: socket.socket) -> None:
    """TCP keepalive, so that a peer that vanished without a FIN (a crashed machine, a dropped
    network) is noticed within about two minutes even while its session waits for a request."""
    conn.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    for option, value in (("TCP_KEEPIDLE", 60), ("TCP_KEEPINTVL", 15), ("TCP_KEEPCNT", 4)):
        if hasattr(socket, option):  # Linux names; other systems keep their defaults
            conn.setsockopt(socket.IPPROTO_TCP, getattr(socket, option), value)


def run_server(config: ServerConfig, ready: Callable[[RemoteServer], None] | None = None) -> None:
    """Serve until SIGINT or SIGTERM, then end every session and return; call it from the main
    thread (signal handlers live there). ``ready`` is called once the socket is bound (the CLI
    prints the address there: with port 0 it is only known then)."""
    with RemoteServer(config) as server:
        previous = {sig: signal.signal(sig, lambda *_: server.request_stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            if ready is not None:
                ready(server)
            server.serve_forever()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def _fail(channel: Channel, error: ProtocolError, config: ServerConfig) -> None:
    """Send a fatal error, then drain and close so the peer reads the reply instead of a reset."""
    conn = channel.sock
    try:
        channel.send(error.reply(), config.read_timeout)
        conn.shutdown(socket.SHUT_WR)
        deadline = time.monotonic() + _LINGER_S
        drained = 0
        while drained < config.max_message_bytes and (remaining := deadline - time.monotonic()) > 0:
            conn.settimeout(remaining)
            chunk = conn.recv(65536)
            if not chunk:
                break
            drained += len(chunk)
    except OSError:
        pass
    finally:
        conn.close()


# -- one connection ------------------------------------------------------------------------------------


class _Session:
    """The handshake, then requests one at a time, each answered by exactly one reply."""

    def __init__(self, conn: socket.socket, peer: Any, config: ServerConfig, factory: EnvFactory,
                 claim_slot: Callable[[], None]) -> None:
        self.channel = Channel(conn, REQUESTS, config.max_message_bytes)
        self.peer = peer
        self.config = config
        self.factory = factory
        self.claim_slot = claim_slot
        self.env: gymnasium.Env | None = None
        self.handlers: dict[MsgType, Callable[[dict[str, Any]], Message]] = {
            MsgType.RESET: self._reset,
            MsgType.STEP: self._step,
            MsgType.RENDER: self._render,
            MsgType.TEACHER_ACTION: lambda _: self._value(self.env.unwrapped.teacher_action()),
            MsgType.PRIVILEGED_STATE: lambda _: self._value(self.env.unwrapped.privileged_state()),
            MsgType.CLOSE: lambda _: Message(MsgType.BYE),
        }

    def run(self) -> None:
        try:
            self._handshake()
            self._serve_requests()
        except ProtocolError as error:
            log.warning("%s: %s; closing", self.peer, error)
            _fail(self.channel, error, self.config)
        except TimeoutError as error:
            log.info("%s: %s; dropping", self.peer, error)
            _fail(self.channel, ProtocolError(ErrorCode.TIMEOUT, str(error), fatal=True), self.config)
        except ConnectionClosed:
            log.info("%s: disconnected", self.peer)
        except OSError as error:
            log.info("%s: connection lost: %s", self.peer, error)
        except Exception:  # a bug must cost this connection only, and say where it is
            log.exception("%s: internal error; closing", self.peer)
        finally:
            if self.env is not None:
                self.env.close()
            self.channel.close()

    # -- handshake -------------------------------------------------------------------------------

    def _handshake(self) -> None:
        """HELLO -> WELCOME, or a fatal error. Everything wrong before WELCOME is fatal; the
        checks that cost nothing (token, task, options) come before the slot and the env."""
        try:
            timeout = self.config.handshake_timeout
            hello = self.channel.receive(timeout, min(timeout, self.config.read_timeout))
        except ProtocolError as error:
            raise ProtocolError(error.code, error.message, fatal=True, **error.extra) from None
        if hello.type != MsgType.HELLO:
            raise ProtocolError(ErrorCode.HANDSHAKE_REQUIRED, f"expected HELLO, got {hello.type.name}", fatal=True)
        header = hello.header
        if header.get("magic") != MAGIC:
            raise ProtocolError(ErrorCode.BAD_MAGIC, f"magic must be {MAGIC!r}", fatal=True)
        version = header.get("version")
        if version != PROTOCOL_VERSION or isinstance(version, bool):
            raise ProtocolError(
                ErrorCode.VERSION_MISMATCH, f"protocol version {version!r} is not supported; this server speaks {PROTOCOL_VERSION}",
                fatal=True, supported_versions=[PROTOCOL_VERSION],
            )
        if self.config.token is not None:
            token = header.get("token")
            if not (isinstance(token, str) and hmac.compare_digest(token.encode(), self.config.token.encode())):
                raise ProtocolError(ErrorCode.UNAUTHORIZED, "this server needs its token in HELLO (NAVSUITE_TOKEN)", fatal=True)
        task, env_kwargs = header.get("task"), header.get("env_kwargs", {})
        if not (task is None or isinstance(task, str)) or not isinstance(env_kwargs, dict) or hello.blob:
            raise ProtocolError(ErrorCode.BAD_REQUEST, "HELLO needs task (string or null), env_kwargs (object), no blob", fatal=True)
        slug = self._resolve_task(task)
        fixed = sorted(set(env_kwargs) & set(task_spec(slug).kwargs))
        if fixed:  # e.g. a grid's size: it is what the task is, and a huge one would exhaust memory
            raise ProtocolError(ErrorCode.BAD_REQUEST, f"{slug} fixes {', '.join(fixed)}", fatal=True)
        problem = env_kwargs_problem(env_kwargs)
        if problem:
            # as ValueError, which the in-process env raises for a bad option, so that clients see the same
            raise ProtocolError(ErrorCode.BAD_REQUEST, problem, fatal=True, exception="ValueError")
        self.claim_slot()
        try:
            self.env = self.factory(slug, **env_kwargs)
            welcome = self._welcome(slug)
        except Exception as error:  # any failure to build the env is the client's to read
            raise ProtocolError(ErrorCode.ENV_ERROR, str(error), fatal=True, exception=type(error).__name__) from None
        self.channel.send(welcome, self.config.read_timeout)
        log.info("%s: serving %s %s", self.peer, slug, env_kwargs or "")

    def _resolve_task(self, task: str | None) -> str:
        allowed = self.config.tasks
        if task is None:
            if not allowed:
                raise ProtocolError(ErrorCode.UNKNOWN_TASK, "this server has no default task: name one", fatal=True)
            return allowed[0]
        try:
            slug = task_spec(task).slug
        except ValueError as error:
            raise ProtocolError(ErrorCode.UNKNOWN_TASK, str(error), fatal=True) from None
        if allowed and slug not in allowed:
            raise ProtocolError(ErrorCode.TASK_NOT_ALLOWED, f"{slug} is not served here; allowed: {', '.join(allowed)}", fatal=True)
        return slug

    def _welcome(self, slug: str) -> Message:
        env = self.env
        return Message(MsgType.WELCOME, {
            "version": PROTOCOL_VERSION,
            "task": slug,
            "env_id": task_spec(slug).env_id,
            "observation_space": space_to_json(env.observation_space),
            "action_space": space_to_json(env.action_space),
            "render_mode": env.render_mode,
            "metadata": {key: env.metadata[key] for key in ("render_modes", "render_fps") if key in env.metadata},
            "max_episode_steps": env.spec.max_episode_steps if env.spec else None,
            "limits": {
                "max_message_bytes": self.config.max_message_bytes,
                "max_reply_bytes": self.config.max_reply_bytes,
                "idle_timeout_s": self.config.idle_timeout,
                "read_timeout_s": self.config.read_timeout,
            },
        })

    # -- requests --------------------------------------------------------------------------------

    def _serve_requests(self) -> None:
        """Answer requests until CLOSE, EOF or a fatal error; a non-fatal error is answered and the
        connection goes on."""
        while True:
            try:
                request = self.channel.receive(self.config.idle_timeout, self.config.read_timeout)
                frame = self._answer(request)
            except ProtocolError as error:
                if error.fatal:
                    raise
                log.info("%s: %s", self.peer, error)
                self.channel.send(error.reply(), self.config.read_timeout)
                continue
            if len(frame) > self.config.max_reply_bytes:
                error = ProtocolError(ErrorCode.OVERSIZED, f"the {len(frame)}-byte reply exceeds the server's limit of "
                                      f"{self.config.max_reply_bytes}", fatal=False)
                log.info("%s: %s", self.peer, error)
                self.channel.send(error.reply(), self.config.read_timeout)
                continue
            self.channel.send_frame(frame, self.config.read_timeout)
            if request.type == MsgType.CLOSE:
                return

    def _answer(self, request: Message) -> bytes:
        """The encoded reply; whatever the env raises becomes a non-fatal ENV_ERROR."""
        if request.type == MsgType.HELLO:
            raise ProtocolError(ErrorCode.BAD_REQUEST, "HELLO was already received", fatal=False)
        if request.blob:
            raise ProtocolError(ErrorCode.BAD_REQUEST, f"{request.type.name} carries no blob", fatal=False)
        try:
            return encode(self.handlers[request.type](request.header))
        except ProtocolError:
            raise
        except Exception as error:  # the env's own errors (bad action, step before reset...)
            raise ProtocolError(ErrorCode.ENV_ERROR, str(error), fatal=False, exception=type(error).__name__) from None

    def _reset(self, header: dict[str, Any]) -> Message:
        seed, options = header.get("seed"), header.get("options")
        if not (seed is None or (isinstance(seed, int) and not isinstance(seed, bool))):
            raise ProtocolError(ErrorCode.BAD_REQUEST, f"seed must be an integer or null, got {seed!r}", fatal=False)
        if not (options is None or isinstance(options, dict)):
            raise ProtocolError(ErrorCode.BAD_REQUEST, f"options must be an object or null, got {options!r}", fatal=False)
        obs, info = self.env.reset(seed=seed, options=options)
        return Message(MsgType.RESET_RESULT, {"obs": array_header(obs), "info": info}, array_blob(obs))

    def _step(self, header: dict[str, Any]) -> Message:
        if "action" not in header:
            raise ProtocolError(ErrorCode.BAD_REQUEST, "STEP needs an action", fatal=False)
        action = header["action"]
        if isinstance(self.env.action_space, spaces.Box):
            action = np.asarray(action, dtype=self.env.action_space.dtype)
        obs, reward, terminated, truncated, info = self.env.step(action)
        result = {"reward": float(reward), "terminated": bool(terminated), "truncated": bool(truncated), "info": info}
        return Message(MsgType.STEP_RESULT, {"obs": array_header(obs), **result}, array_blob(obs))

    def _render(self, _: dict[str, Any]) -> Message:
        frame = self.env.render()
        if frame is None:
            return Message(MsgType.FRAME, {"frame": None})
        return Message(MsgType.FRAME, {"frame": array_header(frame)}, array_blob(frame))

    @staticmethod
    def _value(value: Any) -> Message:
        return Message(MsgType.VALUE, {"value": value})

