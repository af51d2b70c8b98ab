"""Zenoh session options shared by every omnirt process, tool and test (one place, one style).

No multicast scouting and no gossip anywhere: a robot's processes find each other through the
configured endpoints only, so two robots on one network never join by accident.
"""

from __future__ import annotations

import json
import os
from typing import Any, Sequence

import zenoh

from .config import RobotConfig

__all__ = ["router_config", "client_config", "master_config", "peer_config", "use_lean_runtime",
           "LEAN_RUNTIME"]

# Zenoh's runtime (its tokio thread pools) as one worker thread that every pool hands over to.
# Zenoh reads ZENOH_RUNTIME once, when the first session of the process opens. On a 2-core board
# the default pools (a dozen and more threads) cost more in wake-ups and migrations than they give
# a client that moves a few small messages per tick (the simulator: bench/sim measures it). Not for
# a router that also runs Python callbacks (the master): its one thread would route only while no
# callback waits for the GIL, and samples to slow subscribers get dropped.
LEAN_RUNTIME = ("(app: (worker_threads: 1), tx: (handover: app), rx: (handover: app), "
                "acc: (handover: app), net: (handover: app))")


def use_lean_runtime() -> None:
    """Ask for ``LEAN_RUNTIME`` unless the environment already sets ZENOH_RUNTIME (a user's own
    choice wins). Only takes effect before the process opens its first Zenoh session."""
    if not os.environ.get("ZENOH_RUNTIME"):
        os.environ["ZENOH_RUNTIME"] = LEAN_RUNTIME

_NO_SCOUTING: dict[str, Any] = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


def router_config(listen: Sequence[str], connect: Sequence[str] = ()) -> zenoh.Config:
    """Router mode listening on ``listen`` (``tcp/HOST:PORT``), optionally linked to other routers.
    No timestamps: a router would add one (26 bytes) to every sample it routes, and no omnirt
    process reads them; on a 115200-baud board line they were a third of each setpoint."""
    conf: dict[str, Any] = {"mode": "router", "listen": {"endpoints": list(listen)}, "scouting": _NO_SCOUTING,
                            "timestamping": {"enabled": False}}
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
    return zenoh.Config.from_json5(json.dumps(conf))


def client_config(connect: Sequence[str] | str, connect_timeout_s: float = 10.0) -> zenoh.Config:
    """Client mode connecting to the router(s) at ``connect``; retries for ``connect_timeout_s``
    (the router may start after us) and then fails instead of waiting forever."""
    eps = [connect] if isinstance(connect, str) else list(connect)
    return zenoh.Config.from_json5(json.dumps({
        "mode": "client",
        "connect": {"endpoints": eps, "timeout_ms": int(connect_timeout_s * 1000), "exit_on_failure": True},
        "scouting": _NO_SCOUTING,
    }))


def peer_config(listen: Sequence[str]) -> zenoh.Config:
    """Peer mode listening on ``listen`` (tests of the C client against a peer)."""
    return zenoh.Config.from_json5(json.dumps({
        "mode": "peer", "listen": {"endpoints": list(listen)}, "scouting": _NO_SCOUTING,
    }))


def master_config(cfg: RobotConfig) -> zenoh.Config:
    """The master's session: the embedded router (mode router) or a client of external routers."""
    if cfg.zenoh.mode == "router":
        return router_config(cfg.zenoh.listen, cfg.zenoh.connect)
    return client_config(cfg.zenoh.connect)
