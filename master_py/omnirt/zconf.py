"""Zenoh session options shared by every omnirt process, tool and test (one place, one style).

No multicast scouting and no gossip anywhere: a robot's processes find each other through the
configured endpoints only, so two robots on one network never join by accident.
"""

from __future__ import annotations

import base64
import json
import ctypes
import os
import threading
from typing import Any, Sequence

import zenoh

from .config import RobotConfig
from .hints import deploy_command
from .security import Credentials, CredentialsError, acl_config, credentials, users_file

__all__ = ["router_config", "client_config", "master_config", "peer_config", "part_config",
           "robot_router_config", "use_lean_runtime", "LEAN_RUNTIME", "router_tls",
           "on_link_thread", "put_congestion", "tls_client"]


def on_link_thread(fn: Any) -> Any:
    """A subscriber handler that runs ``fn`` on the Zenoh thread reading the link, in arrival
    order across the session's subscribers (zenoh-python's default gives each subscriber a
    thread of its own, so two keys sent in one order can be handled in the other). ``fn`` must
    be short and must never wait for a lock held across a Zenoh call: that thread reads the
    link for everyone."""
    def run(sample: Any) -> None:
        if not getattr(_link_thread, "kept", False):
            _keep_thread_state()
        fn(sample)
    return zenoh.handlers.Callback(run, indirect=False)


_link_thread = threading.local()


def _keep_thread_state() -> None:
    """Keep the Python thread state of the Zenoh thread this runs on (with the GIL held) for
    the thread's life. A Zenoh thread is not Python's: for every callback the binding takes the
    GIL with PyGILState_Ensure, which builds a fresh thread state (and maps its frame stack),
    and drops it after (unmapping the stack again). That was a few µs of every sample's
    callback; one Ensure never released keeps the state, and the binding's own Release then
    only hands the GIL back. The state is left to the thread's exit."""
    ctypes.pythonapi.PyGILState_Ensure()
    _link_thread.kept = True


def put_congestion(lockstep: bool) -> zenoh.CongestionControl:
    """How a robot process's puts meet a congested link. In lockstep they block: nothing may be
    lost from a run that must be the same on every machine (a lost setpoint is a slave's tick
    waiting for it), and a blocked put only holds sim time, which waits anyway. In real time
    they drop: the next period's message is fresher than a late one."""
    return zenoh.CongestionControl.BLOCK if lockstep else zenoh.CongestionControl.DROP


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


def _usrpwd(creds: Credentials | None) -> dict[str, Any]:
    return {"user": creds.user, "password": creds.password} if creds is not None else {}


def tls_client(eps: Sequence[str], creds: Credentials | None) -> dict[str, Any] | None:
    """The TLS block of a session joining ``eps``, when one of them is ``tls/``: the robot's CA
    and the part's client certificate, inline. No name check: the robot's own CA signs one
    server certificate, so the chain proves the robot (omnirt.deploy._tls)."""
    tls_eps = [e for e in eps if e.startswith("tls/")]
    if not tls_eps:
        return None
    if creds is None or creds.tls is None:
        raise CredentialsError(f"{tls_eps[0]}: a TLS link needs the robot's certificates: on the robot, run "
                               f"{deploy_command()} keys ROBOT.toml --for PART --export FILE, and here set "
                               "OMNIRT_CREDENTIALS=FILE")

    def b64(pem: str) -> str:
        return base64.b64encode(pem.encode()).decode()

    return {"root_ca_certificate_base64": b64(creds.tls.ca), "connect_certificate_base64": b64(creds.tls.cert),
            "connect_private_key_base64": b64(creds.tls.key), "enable_mtls": True,
            "verify_name_on_connect": False}


def router_dict(listen: Sequence[str], connect: Sequence[str] = (), *, users_file: str | None = None,
                acl: dict[str, Any] | None = None, creds: Credentials | None = None,
                tls: dict[str, Any] | None = None) -> dict[str, Any]:
    """``router_config`` as a plain dict (what the serial router reads from a JSON5 file).
    ``tls``: the ``transport/link/tls`` block of a router with ``tls/`` listeners."""
    conf: dict[str, Any] = {"mode": "router", "listen": {"endpoints": list(listen)}, "scouting": _NO_SCOUTING,
                            "timestamping": {"enabled": False}}
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
    usrpwd = _usrpwd(creds)
    if users_file is not None:
        usrpwd["dictionary_file"] = users_file
    if usrpwd:
        conf["transport"] = {"auth": {"usrpwd": usrpwd}}
    if tls is not None:
        conf.setdefault("transport", {})["link"] = {"tls": tls}
    if acl is not None:
        conf["access_control"] = acl
    return conf


def router_config(listen: Sequence[str], connect: Sequence[str] = (), *, users_file: str | None = None,
                  acl: dict[str, Any] | None = None, creds: Credentials | None = None,
                  tls: dict[str, Any] | None = None) -> zenoh.Config:
    """Router mode listening on ``listen`` (``tcp/HOST:PORT``), optionally linked to other routers.
    No timestamps: a router would add one (26 bytes) to every sample it routes, and no omnirt
    process reads them; on a 115200-baud board line they were a third of each setpoint.
    ``users_file`` (a usrpwd dictionary) makes every session sign in; ``acl`` is an
    ``access_control`` block (omnirt.security.acl_config); ``creds`` sign this router in to the
    routers it connects to."""
    return zenoh.Config.from_json5(json.dumps(router_dict(listen, connect, users_file=users_file,
                                                          acl=acl, creds=creds, tls=tls)))


def client_config(connect: Sequence[str] | str, connect_timeout_s: float = 10.0,
                  creds: Credentials | None = None) -> zenoh.Config:
    """Client mode connecting to the router(s) at ``connect``; retries for ``connect_timeout_s``
    (the router may start after us) and then fails instead of waiting forever. ``creds`` sign in
    (usrpwd)."""
    eps = [connect] if isinstance(connect, str) else list(connect)
    conf: dict[str, Any] = {
        "mode": "client",
        "connect": {"endpoints": eps, "timeout_ms": int(connect_timeout_s * 1000), "exit_on_failure": True},
        "scouting": _NO_SCOUTING,
    }
    if creds is not None:
        conf["transport"] = {"auth": {"usrpwd": _usrpwd(creds)}}
    tls = tls_client(eps, creds)
    if tls is not None:
        conf["transport"]["link"] = {"tls": tls}
    return zenoh.Config.from_json5(json.dumps(conf))


def part_config(cfg: RobotConfig, part: str, connect: Sequence[str] | str,
                connect_timeout_s: float = 10.0) -> zenoh.Config:
    """A client session of ``cfg``'s robot signed in as ``part`` (its credentials found as
    omnirt.security.credentials says; none when the robot runs without security). Raises
    CredentialsError when security is on and the part has none."""
    return client_config(connect, connect_timeout_s, credentials(cfg, part))


def robot_router_config(cfg: RobotConfig, listen: Sequence[str], connect: Sequence[str] = ()) -> zenoh.Config:
    """The robot's own router: with security on it holds the robot's usrpwd dictionary and
    enforces the access control generated from the key table per role."""
    if not cfg.security.enabled:
        return router_config(listen, connect)
    return router_config(listen, connect, users_file=str(users_file(cfg)), acl=acl_config(cfg),
                         tls=router_tls(cfg, listen))


def router_tls(cfg: RobotConfig, listen: Sequence[str]) -> dict[str, Any] | None:
    """The TLS block of the robot's router when it listens on ``tls/``: mutual TLS with the
    robot's CA and router certificate (omnirt-deploy keys makes them). Raises CredentialsError
    when they do not exist yet."""
    if not any(ep.startswith("tls/") for ep in listen):
        return None
    from .keystore import keys_dir, tls_files

    f = tls_files(keys_dir(cfg))
    if not f.exist():
        raise CredentialsError(f"no TLS certificates for robot {cfg.name} ({f.ca.parent} has none): run "
                               f"{deploy_command()} keys {cfg.path}")
    return {"root_ca_certificate": str(f.ca), "listen_certificate": str(f.router),
            "listen_private_key": str(f.router_key), "enable_mtls": True}


def peer_config(listen: Sequence[str]) -> zenoh.Config:
    """Peer mode listening on ``listen`` (tests of the C client against a peer)."""
    return zenoh.Config.from_json5(json.dumps({
        "mode": "peer", "listen": {"endpoints": list(listen)}, "scouting": _NO_SCOUTING,
    }))


def master_config(cfg: RobotConfig) -> zenoh.Config:
    """The master's session: the embedded router (mode router) or a client of external routers."""
    if cfg.zenoh.mode == "router":
        return robot_router_config(cfg, cfg.zenoh.listen, cfg.zenoh.connect)
    return part_config(cfg, "master", cfg.zenoh.connect)
