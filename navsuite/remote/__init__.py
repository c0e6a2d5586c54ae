"""Environments over TCP (paper §5.3: the agent decoupled from the simulator).

``python -m navsuite serve`` runs envs in a server; :class:`RemoteEnv` (also
``gymnasium.make("navsuite/Remote-v0", host=..., port=..., task=...)``) drives one from another
process or machine. The binary protocol is specified in ``docs/remote.md``.
"""
from __future__ import annotations

from navsuite.remote.client import RemoteEnv, RemoteError, make_remote_env, parse_address
from navsuite.remote.protocol import DEFAULT_PORT, PROTOCOL_VERSION
from navsuite.remote.server import RemoteServer, ServerConfig, run_server

__all__ = [
    "DEFAULT_PORT",
    "PROTOCOL_VERSION",
    "RemoteEnv",
    "RemoteError",
    "RemoteServer",
    "ServerConfig",
    "make_remote_env",
    "parse_address",
    "run_server",
]
