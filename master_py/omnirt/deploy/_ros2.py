"""The session config a ROS 2 machine's rmw_zenoh reads (``ZENOH_SESSION_CONFIG_URI``) to join the
robot's router as its ``ros2`` part: written by ``omnirt-deploy keys ROBOT.toml --for ros2
--export FILE`` beside the credentials (docs/ros2.md).

rmw_zenoh replaces its own default session config (DEFAULT_RMW_ZENOH_SESSION_CONFIG.json5: a peer
that connects to tcp/localhost:7447) with this file as a whole, so the file says what it needs of
that default too: timestamping on and a long query timeout, as rmw_zenoh's own has them.
"""

from __future__ import annotations

import json
import socket
from typing import Any

from ..config import RobotConfig, split_endpoint
from ..robot import _WILDCARD_HOSTS
from ..security import Credentials
from ..zconf import tls_client

__all__ = ["session_endpoint", "session_config"]


def session_endpoint(cfg: RobotConfig, host: str | None = None) -> str:
    """Where a ROS 2 machine connects: the robot's TLS listener when it has one (a network
    interface's), else its first listener, else its router (client mode); a wildcard address
    becomes ``host`` (default: this machine's name, as ``keys`` runs on the robot)."""
    z = cfg.zenoh
    eps = [e for e in z.listen if e.startswith("tls/")] or list(z.listen) or list(z.connect)
    if not eps:
        raise ValueError(f"{cfg.path}: [zenoh] has no listen or connect endpoint for a ROS 2 machine to join")
    ep = eps[0].split("#", 1)[0]
    proto = ep.split("/", 1)[0]
    h, port, _ = split_endpoint("tcp/" + ep.split("/", 1)[1])
    if h in _WILDCARD_HOSTS:
        h = host or socket.gethostname()
    return f"{proto}/{h}:{port}"


def session_config(cfg: RobotConfig, creds: Credentials | None, endpoint: str) -> str:
    """The JSON5 text: a client of ``endpoint`` that keeps retrying while the robot is away (a ROS
    node may start first), no scouting, the part's usrpwd sign-in and, for a TLS endpoint, mutual
    TLS with the part's identity inline (one file to copy), as omnirt's own tools join: no name
    check, the robot's own CA signing its one server certificate (omnirt.zconf.tls_client)."""
    conf: dict[str, Any] = {
        "mode": "client",
        "connect": {"endpoints": [endpoint], "timeout_ms": -1, "exit_on_failure": False},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "timestamping": {"enabled": {"router": True, "peer": True, "client": True}},
        "queries_default_timeout": 600000,
    }
    transport: dict[str, Any] = {}
    if creds is not None:
        transport["auth"] = {"usrpwd": {"user": creds.user, "password": creds.password}}
    tls = tls_client([endpoint], creds)
    if tls is not None:
        transport["link"] = {"tls": tls}
    if transport:
        conf["transport"] = transport
    head = (f"// rmw_zenoh session config for robot {cfg.name}'s ROS 2 part (written by omnirt-deploy keys --for ros2).\n"
            "// On the ROS 2 machine: export RMW_IMPLEMENTATION=rmw_zenoh_cpp ZENOH_SESSION_CONFIG_URI=<this file>\n"
            "// It holds a password and a private key: keep it private (mode 0600).\n")
    return head + json.dumps(conf, indent=2) + "\n"
