"""Zenoh session options shared by the simulator (and its tests and bench)."""

from __future__ import annotations

import json

import zenoh

__all__ = ["client_config", "router_config"]

_NO_SCOUTING = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


def client_config(endpoint: str, connect_timeout_s: float = 10.0) -> zenoh.Config:
    """Client mode connecting to the router at ``endpoint`` (``tcp/HOST:PORT``), no scouting.
    Keeps retrying for ``connect_timeout_s`` seconds (the master may start after the sim)."""
    return zenoh.Config.from_json5(json.dumps({
        "mode": "client",
        "connect": {"endpoints": [endpoint], "timeout_ms": int(connect_timeout_s * 1000),
                    "exit_on_failure": True},
        "scouting": _NO_SCOUTING,
    }))


def router_config(endpoint: str) -> zenoh.Config:
    """Router mode listening on ``endpoint``, no scouting (stands in for the master in tests)."""
    return zenoh.Config.from_json5(json.dumps({
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": _NO_SCOUTING,
    }))
