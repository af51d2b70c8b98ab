"""Zenoh session options of the simulator: the project's shared ones (``omnirt.zconf``), in the
one-endpoint form the simulator, its tests and its bench use."""

from __future__ import annotations

import zenoh

from omnirt import zconf
from omnirt.security import Credentials

__all__ = ["client_config", "router_config"]


def client_config(endpoint: str, connect_timeout_s: float = 10.0,
                  creds: Credentials | None = None) -> zenoh.Config:
    """Client mode connecting to the router at ``endpoint``; retries for ``connect_timeout_s``
    (the master may start after the sim); ``creds`` sign in."""
    return zconf.client_config(endpoint, connect_timeout_s, creds)


def router_config(endpoint: str) -> zenoh.Config:
    """Router mode listening on ``endpoint`` (stands in for the master in tests)."""
    return zconf.router_config([endpoint])
