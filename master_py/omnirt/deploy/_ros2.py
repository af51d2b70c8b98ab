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
from pathlib import Path

from ..config import RobotConfig, split_endpoint
from ..security import Credentials

__all__ = ["session_endpoint", "session_config"]

_WILDCARDS = ("0.0.0.0", "[::]", "::")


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
    if h in _WILDCARDS:
        h = host or socket.gethostname()
    return f"{proto}/{h}:{port}"


def session_config(cfg: RobotConfig, creds: Credentials | None, endpoint: str,
                   tls_files: tuple[Path, Path, Path] | None) -> str:
    """The JSON5 text: client mode at ``endpoint``, no scouting, the part's usrpwd sign-in and,
    for a TLS endpoint, mutual TLS with ``tls_files`` (CA, certificate, key)."""
    conf: dict[str, object] = {
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "timestamping": {"enabled": {"router": True, "peer": True, "client": True}},
        "queries_default_timeout": 600000,
    }
    transport: dict[str, object] = {}
    if creds is not None:
        transport["auth"] = {"usrpwd": {"user": creds.user, "password": creds.password}}
    if endpoint.startswith("tls/"):
        if tls_files is None:
            raise ValueError(f"{endpoint}: a TLS endpoint needs the part's TLS files")
        ca, cert, key = tls_files
        transport["link"] = {"tls": {"root_ca_certificate": str(ca), "connect_certificate": str(cert),
                                     "connect_private_key": str(key), "enable_mtls": True}}
    if transport:
        conf["transport"] = transport
    head = (f"// rmw_zenoh session config for robot {cfg.name}'s ROS 2 part (written by omnirt-deploy keys --for ros2).\n"
            "// On the ROS 2 machine: export RMW_IMPLEMENTATION=rmw_zenoh_cpp ZENOH_SESSION_CONFIG_URI=<this file>\n"
            "// It holds a password: keep it private (mode 0600).\n")
    return head + json.dumps(conf, indent=2) + "\n"
