"""The navsuite remote protocol, version 1: framing, message types, error codes, codecs.

Every message is one frame::

    length  u32 big-endian   bytes that follow (type + header length + header + blob)
    type    u8               a :class:`MsgType`
    hlen    u32 big-endian   length of the JSON header
    header  hlen bytes       UTF-8 JSON object: the small fields
    blob    the rest         raw bytes (observations, frames); often empty

Small fields travel as JSON because info dicts are small and already JSON-friendly; pixels travel
raw because JSON would triple their size and cost more than the step that rendered them. The
specification, with every message and limit, is ``docs/remote.md``; this module is its one
implementation, shared by the server and the client so that they cannot drift apart.
"""
from __future__ import annotations

import json
import math
import socket
import struct
import time
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
from gymnasium import spaces

MAGIC = "navsuite-remote"
PROTOCOL_VERSION = 1
DEFAULT_PORT = 11200
"""MASH's default port, for old habits."""

_U32 = struct.Struct(">I")
MIN_FRAME = 1 + _U32.size
"""The shortest legal frame body: a type and an empty-header length."""


class MsgType(IntEnum):
    """Message types: requests (client to server) below 0x80, replies (server to client) above."""

    HELLO = 0x01
    RESET = 0x02
    STEP = 0x03
    RENDER = 0x04
    TEACHER_ACTION = 0x05
    PRIVILEGED_STATE = 0x06
    CLOSE = 0x07
    WELCOME = 0x81
    RESET_RESULT = 0x82
    STEP_RESULT = 0x83
    FRAME = 0x84
    VALUE = 0x85
    BYE = 0x87
    ERROR = 0xFF


_TYPES = {int(t): t for t in MsgType}
REQUESTS = frozenset(t for t in MsgType if t < 0x80)
REPLIES = frozenset(t for t in MsgType if t >= 0x80)


class ErrorCode(IntEnum):
    """The ``code`` of an ERROR reply. Fatal ones are followed by the server closing the connection."""

    BAD_MAGIC = 1
    VERSION_MISMATCH = 2
    OVERSIZED = 3
    TRUNCATED = 4
    MALFORMED = 5
    UNKNOWN_TYPE = 6
    HANDSHAKE_REQUIRED = 7
    BAD_REQUEST = 8
    UNKNOWN_TASK = 9
    TASK_NOT_ALLOWED = 10
    ENV_ERROR = 11
    SERVER_FULL = 12
    TIMEOUT = 13
    UNAUTHORIZED = 14


class ProtocolError(Exception):
    """A message that breaks the protocol; ``fatal`` when the connection cannot go on after it."""

    def __init__(self, code: ErrorCode, message: str, *, fatal: bool, **extra: Any) -> None:
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message
        self.fatal = fatal
        self.extra = extra
        """Fields the ERROR reply carries beyond these (``supported_versions``, ``exception``)."""

    def reply(self) -> Message:
        """The ERROR message that tells the peer about this error."""
        header = {"code": int(self.code), "name": self.code.name, "message": self.message, "fatal": self.fatal}
        return Message(MsgType.ERROR, {**header, **self.extra})


class ConnectionClosed(ConnectionError):
    """The peer closed the connection cleanly, between two messages."""


@dataclass
class Message:
    """One decoded frame. ``blob`` is a ``bytearray`` so arrays built on it are writable."""

    type: MsgType
    header: dict[str, Any] = field(default_factory=dict)
    blob: bytes | bytearray = b""


# -- framing -----------------------------------------------------------------------------------


def _json_default(value: Any) -> Any:
    """numpy scalars and arrays as their Python equivalents; info dicts may hold either."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


_ENCODER = json.JSONEncoder(separators=(",", ":"), default=_json_default)
"""Built once: ``json.dumps`` with any non-default argument builds a new encoder per call."""


def encode(message: Message) -> bytes:
    """The frame of ``message``, ready for one ``sendall``."""
    header = _ENCODER.encode(message.header).encode()
    length = 1 + _U32.size + len(header) + len(message.blob)
    return b"".join((_U32.pack(length), bytes((message.type,)), _U32.pack(len(header)), header, message.blob))


def decode(body: bytearray, allowed: frozenset[MsgType]) -> Message:
    """A frame body (everything after the length prefix) as a :class:`Message`.

    The frame was read whole, so the stream is still in step: every error here is non-fatal.
    """
    if len(body) < MIN_FRAME:
        raise ProtocolError(ErrorCode.MALFORMED, f"frame of {len(body)} bytes is shorter than {MIN_FRAME}", fatal=False)
    kind = _TYPES.get(body[0])
    if kind is None:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"unknown message type 0x{body[0]:02x}", fatal=False)
    if kind not in allowed:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"{kind.name} is not accepted here", fatal=False)
    (header_length,) = _U32.unpack_from(body, 1)
    end = MIN_FRAME + header_length
    if end > len(body):
        raise ProtocolError(ErrorCode.MALFORMED, f"header length {header_length} runs past the frame", fatal=False)
    try:
        header = json.loads(body[MIN_FRAME:end].decode("utf-8")) if header_length else {}
    except (UnicodeDecodeError, ValueError, RecursionError) as error:  # RecursionError: "[[[[..."
        raise ProtocolError(ErrorCode.MALFORMED, f"header is not UTF-8 JSON: {error}", fatal=False) from None
    if not isinstance(header, dict):
        raise ProtocolError(ErrorCode.MALFORMED, "header must be a JSON object", fatal=False)
    return Message(kind, header, body[end:])


class Channel:
    """A connected socket that speaks frames.

    Per message it costs one ``recv`` and one ``send`` system call, usually: reads are buffered,
    and timeouts are the kernel's (``SO_RCVTIMEO``/``SO_SNDTIMEO`` on a blocking socket, set only
    when they change) rather than Python's, which adds a ``poll`` to every call and two ``fcntl``
    to every change. On loopback this per-message cost is what a remote step loses against an
    in-process one.
    """

    _CHUNK = 1 << 16

    def __init__(self, sock: socket.socket, allowed: frozenset[MsgType], max_bytes: int) -> None:
        sock.settimeout(None)
        self.sock = sock
        self.allowed = allowed
        self.max_bytes = max_bytes
        self._buffer = bytearray()
        self._timeouts: dict[int, float | None] = {socket.SO_RCVTIMEO: None, socket.SO_SNDTIMEO: None}

    def send(self, message: Message, timeout: float) -> None:
        """Send one message; a peer that does not read for ``timeout`` seconds raises ``TimeoutError``."""
        self.send_frame(encode(message), timeout)

    def send_frame(self, frame: bytes, timeout: float) -> None:
        """Send a frame :func:`encode` made (callers that must catch encoding errors encode first)."""
        self._set_timeout(socket.SO_SNDTIMEO, timeout)
        try:
            self.sock.sendall(frame)
        except BlockingIOError:  # what the kernel's send timeout looks like from Python
            raise TimeoutError(f"the peer read nothing for {timeout} s") from None

    def receive(self, idle_timeout: float | None, read_timeout: float) -> Message:
        """Receive one frame.

        Waits up to ``idle_timeout`` (None: forever) for a frame to start, then gives the whole
        frame ``read_timeout`` (so a peer that trickles bytes cannot hold a connection). A length
        above ``max_bytes`` is refused before anything of that size is allocated. Raises
        :class:`ConnectionClosed` on a clean EOF, ``TimeoutError`` on either timeout and
        :class:`ProtocolError` otherwise.
        """
        if not self._buffer:
            if not self._recv(idle_timeout, f"no message for {idle_timeout} s"):
                raise ConnectionClosed("peer closed the connection")
        deadline = time.monotonic() + read_timeout
        self._fill(_U32.size, deadline)
        (length,) = _U32.unpack_from(self._buffer)
        if length > self.max_bytes:
            raise ProtocolError(ErrorCode.OVERSIZED, f"message of {length} bytes exceeds the limit of {self.max_bytes}", fatal=True)
        end = _U32.size + length
        self._fill(end, deadline)
        body = self._buffer[_U32.size : end]
        del self._buffer[:end]
        return decode(body, self.allowed)

    def close(self) -> None:
        self.sock.close()

    def _fill(self, size: int, deadline: float) -> None:
        """Buffer at least ``size`` bytes before ``deadline``; EOF first is a truncated frame."""
        while len(self._buffer) < size:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError("frame not completed in time")
            if not self._recv(remaining, "frame not completed in time", size - len(self._buffer)):
                raise ProtocolError(ErrorCode.TRUNCATED, f"connection closed {size - len(self._buffer)} bytes short of a frame", fatal=True)

    def _recv(self, timeout: float | None, timeout_message: str, wanted: int = 0) -> int:
        """One ``recv`` into the buffer; the number of bytes, 0 at EOF."""
        self._set_timeout(socket.SO_RCVTIMEO, timeout)
        try:
            chunk = self.sock.recv(max(self._CHUNK, wanted))
        except BlockingIOError:  # the kernel's receive timeout
            raise TimeoutError(timeout_message) from None
        self._buffer += chunk
        return len(chunk)

    def _set_timeout(self, option: int, timeout: float | None) -> None:
        """``timeout`` seconds (None: never) on a kernel socket timeout, if it changed."""
        if timeout != self._timeouts[option]:
            micros = 0 if timeout is None else max(1, round(timeout * 1e6))
            self.sock.setsockopt(socket.SOL_SOCKET, option, struct.pack("ll", *divmod(micros, 1_000_000)))
            self._timeouts[option] = timeout


# -- arrays --------------------------------------------------------------------------------------


def array_header(array: np.ndarray) -> dict[str, Any]:
    """How a blob is to be read back: numpy dtype string (with byte order) and shape."""
    return {"dtype": array.dtype.str, "shape": list(array.shape)}


def array_blob(array: np.ndarray) -> bytes:
    """The array's bytes in C order."""
    return np.ascontiguousarray(array).tobytes()


def decode_array(spec: Any, blob: bytes | bytearray) -> np.ndarray:
    """The array described by ``spec`` (an :func:`array_header`) on ``blob``; refuses anything that
    does not add up, since ``np.frombuffer`` would otherwise build nonsense from a bad peer."""
    if not isinstance(spec, dict) or not isinstance(spec.get("dtype"), str) or not isinstance(spec.get("shape"), list):
        raise ValueError(f"bad array description {spec!r}")
    try:
        dtype = np.dtype(spec["dtype"])
    except TypeError:
        raise ValueError(f"bad dtype {spec['dtype']!r}") from None
    shape = spec["shape"]
    if dtype.kind not in "biuf" or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise ValueError(f"bad array description {spec!r}")
    if math.prod(shape) * dtype.itemsize != len(blob):
        raise ValueError(f"{len(blob)} bytes do not hold a {dtype} array of shape {shape}")
    return np.frombuffer(blob, dtype=dtype).reshape(shape)


# -- spaces --------------------------------------------------------------------------------------


def space_to_json(space: spaces.Space) -> dict[str, Any]:
    """A Box or Discrete space as JSON; constant bounds are sent as one number."""
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": space.dtype.str,
            "low": _bound(space.low),
            "high": _bound(space.high),
        }
    raise ValueError(f"spaces of type {type(space).__name__} are not supported by the remote protocol")


def _bound(values: np.ndarray) -> Any:
    flat = values.ravel()
    return flat[0].item() if flat.size and (flat == flat[0]).all() else values.tolist()


def space_from_json(spec: dict[str, Any]) -> spaces.Space:
    """The space :func:`space_to_json` described."""
    if spec.get("type") == "Discrete":
        return spaces.Discrete(spec["n"], start=spec["start"])
    if spec.get("type") == "Box":
        dtype = np.dtype(spec["dtype"])
        shape = tuple(spec["shape"])
        low, high = (np.full(shape, spec[key], dtype=dtype) for key in ("low", "high"))
        return spaces.Box(low, high, shape, dtype)
    raise ValueError(f"unsupported space {spec!r}")
