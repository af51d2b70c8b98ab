"""Who may do what on a robot's keys (issue: only the robot's own parts may drive it).

The single definition: ``ROLE_KEYS`` below is the key table per role. From it come the
access-control block of the robot's router (``access_control``: default deny, subjects by usrpwd
user name, ingress and egress rules) and the table in docs/security.md (``key_table_markdown``;
a test keeps the two equal).

Every part of a robot signs in as its own user (``omnirt-deploy keys`` makes them): ``master``,
``sim``, ``drive``, ``teleop``, ``monitor``, ``calibrate``, ``wheel-test``, ``board-<name>`` for
each board, and ``serial-router`` when boards are on serial lines (it carries its boards'
traffic, so it holds the union of their rights). The master's embedded router does not filter
its own session (eclipse-zenoh does not), so the master's rights matter only when it is a client
of an external router.

Verbs, each a pair of ACL flows (default deny needs both; ../shared/zenoh-security.md):
  pub    put/delete in; subscriber declarations out, on the whole robot (so the part learns
         who listens, wildcard subscriptions too)
  sub    declare_subscriber in; put/delete out
  token  liveliness_token in
  watch  liveliness subscriber and query in; tokens and replies out
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import RobotConfig, split_endpoint
from .hints import deploy_command
from .keystore import KeyError_, keys_dir, read_password

__all__ = ["ROLE_KEYS", "Credentials", "TlsIdentity", "CredentialsError", "acl_config", "role_keys", "user_of",
           "credentials", "key_table_markdown", "TOOL_ROLES", "parts_of", "is_loopback",
           "users_file"]

TOOL_ROLES = ("master", "sim", "drive", "teleop", "monitor", "calibrate", "wheel-test", "characterize")

# Keys relative to <prefix>/<robot>/. In a board's rows {n} stands for each of its wheels and
# {board} for its name. "**" is the robot's whole key space.
ROLE_KEYS: dict[str, dict[str, tuple[str, ...]]] = {
    "master": {
        "pub": ("wheel/*/setpoint", "wheel/*/config", "board/*/setpoint", "odom", "status",
                "clock/sync/master"),
        "sub": ("**",),
        "token": ("clock/sync/master",),
        "watch": ("**",),
    },
    "board": {
        "pub": ("wheel/{n}/state", "board/{board}/state", "board/{board}/imu", "sim/wheel/{n}/drive"),
        "sub": ("wheel/{n}/setpoint", "wheel/{n}/config", "wheel/{n}/test", "board/{board}/setpoint",
                "sim/wheel/{n}/encoder", "clock"),
        "token": ("wheel/{n}/alive",),
        "watch": (),
    },
    "sim": {
        "pub": ("clock", "sim/truth", "sim/wheel/*/encoder"),
        "sub": ("**",),
        "token": (),
        "watch": ("wheel/*/alive", "clock/sync/*"),
    },
    "drive": {
        "pub": ("cmd/twist", "cmd/polar", "path", "clock/sync/drive"),
        "sub": ("**",),
        "token": ("drive/active", "clock/sync/drive"),
        "watch": ("drive/active",),
    },
    "teleop": {
        "pub": ("cmd/twist", "cmd/polar"),
        "sub": ("**",),
        "token": (),
        "watch": (),
    },
    "monitor": {
        "pub": (),
        "sub": ("**",),
        "token": (),
        "watch": ("**",),
    },
    "calibrate": {
        "pub": ("wheel/*/setpoint", "wheel/*/config", "wheel/*/test", "board/*/setpoint", "clock/sync/calibrate"),
        "sub": ("**",),
        "token": ("clock/sync/calibrate",),
        "watch": ("**",),
    },
    "wheel-test": {
        "pub": ("wheel/*/setpoint", "wheel/*/test", "board/*/setpoint", "clock/sync/wheel-test"),
        "sub": ("**",),
        "token": ("clock/sync/wheel-test",),
        "watch": ("**",),
    },
    "characterize": {
        "pub": ("wheel/*/setpoint", "wheel/*/config", "wheel/*/test", "board/*/setpoint", "clock/sync/characterize"),
        "sub": ("**",),
        "token": ("clock/sync/characterize",),
        "watch": ("**",),
    },
    # omnirt ros2-node ([ros2] rmw = "dds"): a command source's and a monitor's rights.
    "ros2-node": {
        "pub": ("cmd/twist",),
        "sub": ("**",),
        "token": (),
        "watch": ("**",),
    },
}

_FLOWS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # verb: (ingress messages, egress messages)
    "pub": (("put", "delete"), ("declare_subscriber",)),
    "sub": (("declare_subscriber",), ("put", "delete")),
    "token": (("liveliness_token",), ()),
    "watch": (("declare_liveliness_subscriber", "liveliness_query"), ("liveliness_token", "reply")),
}


class CredentialsError(RuntimeError):
    """A part's credentials are missing or unusable (the message says what to run)."""


@dataclass(frozen=True)
class TlsIdentity:
    """A client's mutual-TLS identity for the robot's TLS listener, PEM text: the robot's CA,
    the part's certificate and its private key (omnirt.deploy._tls)."""
    ca: str
    cert: str
    key: str


@dataclass(frozen=True)
class Credentials:
    user: str
    password: str
    tls: TlsIdentity | None = None


def user_of(cfg: RobotConfig, part: str) -> str:
    """The usrpwd user name of a part: ``<robot>.<part>`` (``seed.master``, ``seed.board-base``),
    unique across the robots of a fleet sharing one router."""
    return f"{cfg.name}.{part}"


def role_keys(cfg: RobotConfig, part: str) -> dict[str, list[str]]:
    """The full keys (with prefix and robot) ``part`` may use, per verb. A board's rows are
    filled in with its wheels and name; ``serial-router`` gets the union of its boards'."""
    if part == "serial-router":
        out: dict[str, list[str]] = {v: [] for v in _FLOWS}
        for b in cfg.boards:
            if b.serial:
                for verb, board_keys in role_keys(cfg, f"board-{b.name}").items():
                    out[verb] += [k for k in board_keys if k not in out[verb]]
        return out
    if part.startswith("board-"):
        name = part[len("board-"):]
        board = next((b for b in cfg.boards if b.name == name), None)
        if board is None:
            raise KeyError(f"{cfg.name} has no board {name!r}")
        rows = ROLE_KEYS["board"]
        out = {}
        for verb, templates in rows.items():
            keys: list[str] = []
            for t in templates:
                for n in (board.wheels if "{n}" in t else (0,)):
                    k = cfg.keys.expand(t.format(n=n, board=board.name))
                    if k not in keys:
                        keys.append(k)
            out[verb] = keys
        return out
    if part == "ros2":
        return ros2_keys(cfg)
    if part not in ROLE_KEYS:
        raise KeyError(f"no role {part!r}")
    out = {verb: [cfg.keys.expand(t) for t in templates] for verb, templates in ROLE_KEYS[part].items()}
    if part == "monitor" and cfg.ros2.enabled and cfg.ros2.rmw == "zenoh":
        out["watch"].append(f"@ros2_lv/{cfg.ros2.domain_id}/**")  # omnirt topics lists the ROS 2 graph
    return out


def ros2_keys(cfg: RobotConfig) -> dict[str, list[str]]:
    """The ``ros2`` role (a ROS 2 machine on the robot's router, ``[ros2] enabled``): rmw_zenoh's
    keys of the robot's ROS domain, outside the robot's own space. It may command the base
    (cmd_vel), read the domain's topics, and take part in the graph (its liveliness tokens); it
    reaches none of the robot's omni/<robot>/ keys."""
    r = cfg.ros2
    d = r.domain_id
    ns = r.namespace.strip("/")
    cmd = "/".join(p for p in (str(d), ns, r.cmd_vel_topic.strip("/")) if p)
    return {"pub": [f"{cmd}/**"], "sub": [f"{d}/**"], "token": [f"@ros2_lv/{d}/**"],
            "watch": [f"@ros2_lv/{d}/**"]}


def parts_of(cfg: RobotConfig) -> list[str]:
    """Every part that opens a session: the tools, each board, the serial router if any, and
    a ROS 2 machine when the robot has its ROS face on."""
    parts = list(TOOL_ROLES)
    parts += [f"board-{b.name}" for b in cfg.boards]
    if any(b.serial for b in cfg.boards):
        parts.append("serial-router")
    if cfg.ros2.enabled:
        parts.append("ros2" if cfg.ros2.rmw == "zenoh" else "ros2-node")
    return parts


def acl_config(cfg: RobotConfig, parts: list[str] | None = None) -> dict[str, Any]:
    """The ``access_control`` block for a router of this robot: default deny, one subject per
    part (its usrpwd user), the part's rules from ``ROLE_KEYS``."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for part in parts if parts is not None else parts_of(cfg):
        ids = []
        for verb, keys in role_keys(cfg, part).items():
            if not keys:
                continue
            ingress, egress = _FLOWS[verb]
            for flow, messages in (("ingress", ingress), ("egress", egress)):
                if messages:
                    rid = f"{cfg.name}.{part}-{verb}-{flow}"
                    # A publisher learns of subscribers by their declarations, whose keys may be
                    # wildcards (the sim's clock/sync/*) that no single key of the part includes:
                    # it hears every declaration on the robot (key names only; no data).
                    robot_space = f"{cfg.ros2.domain_id}/**" if part == "ros2" else cfg.keys.everything()
                    scope = [robot_space] if (verb, flow) == ("pub", "egress") else list(keys)
                    rules.append({"id": rid, "messages": list(messages), "flows": [flow],
                                  "permission": "allow", "key_exprs": scope})
                    ids.append(rid)
        subjects.append({"id": f"{cfg.name}.{part}", "usernames": [user_of(cfg, part)]})
        policies.append({"rules": ids, "subjects": [f"{cfg.name}.{part}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


_ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                 "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")


def serial_router_acl(cfg: RobotConfig) -> dict[str, Any]:
    """The serial router's access control: each board on its lines only its own rights; its
    link up to the robot's router (TCP, the one link it does not listen for: it listens on serial
    lines only) carries the robot's keys both ways, since that router signs nobody in to this one.
    The robot's router in turn holds the serial router to the union of its boards' rights."""
    acl = acl_config(cfg, [f"board-{b.name}" for b in cfg.boards if b.serial])
    rid = f"{cfg.name}.upstream"
    acl["rules"].append({"id": rid, "messages": list(_ALL_MESSAGES), "flows": ["ingress", "egress"],
                         "permission": "allow", "key_exprs": [cfg.keys.everything()]})
    acl["subjects"].append({"id": rid, "link_protocols": ["tcp"]})
    acl["policies"].append({"rules": [rid], "subjects": [rid]})
    return acl


def credentials(cfg: RobotConfig, part: str) -> Credentials | None:
    """``part``'s credentials for ``cfg``'s robot, or None when the robot runs without security.

    Where they come from, first found: ``$OMNIRT_CREDENTIALS`` (a file written by
    ``omnirt-deploy keys --for PART --export FILE``, for a laptop), else the robot's keys
    folder (``omnirt-deploy keys``: $OMNIRT_KEYS/<robot> or ~/.config/omnirt/keys/<robot>).
    Raises CredentialsError naming what to run when security is on and there are none."""
    if not cfg.security.enabled:
        return None
    export = os.environ.get("OMNIRT_CREDENTIALS")
    if export:
        path = Path(export)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
            user, pw, robot = str(data["user"]), str(data["password"]), str(data.get("robot", cfg.name))
            t = data.get("tls")
            tls = TlsIdentity(str(t["ca"]), str(t["cert"]), str(t["key"])) if isinstance(t, dict) else None
        except (OSError, tomllib.TOMLDecodeError, KeyError) as e:
            raise CredentialsError(f"$OMNIRT_CREDENTIALS={path}: not a credentials file ({e})") from None
        if robot != cfg.name:
            raise CredentialsError(f"$OMNIRT_CREDENTIALS={path}: credentials for robot {robot!r}, not {cfg.name!r}")
        return Credentials(user, pw, tls)
    f = keys_dir(cfg) / f"{part}.pw"
    if not f.exists():
        raise CredentialsError(f"no credentials for {part} of robot {cfg.name} ({f} missing): run "
                               f"{deploy_command()} keys {cfg.path}, or set [security] enabled = false in "
                               f"{cfg.path} to run without")
    try:
        return Credentials(user_of(cfg, part), read_password(f))
    except KeyError_ as e:
        raise CredentialsError(str(e)) from None


def is_loopback(endpoint: str) -> bool:
    """Whether a ``tcp/HOST:PORT[#iface=NAME]`` endpoint listens on this machine only."""
    host, _, iface = split_endpoint(endpoint)
    if iface:
        return iface == "lo"
    return host.strip("[]") in ("localhost", "::1") or host.startswith("127.")


def users_file(cfg: RobotConfig) -> Path:
    """The robot's usrpwd dictionary (``users.txt`` in its keys folder), which its routers read.
    Raises CredentialsError naming what to run when it does not exist yet."""
    users = keys_dir(cfg) / "users.txt"
    if not users.exists():
        raise CredentialsError(f"no credentials for robot {cfg.name} ({users} missing): run "
                               f"{deploy_command()} keys {cfg.path}, or set [security] enabled = false in "
                               f"{cfg.path} to run without")
    return users


def key_table_markdown() -> str:
    """The key table per role, as docs/security.md shows it."""
    lines = ["| role | publishes | subscribes | liveliness tokens | watches tokens |",
             "|---|---|---|---|---|"]
    for role, rows in ROLE_KEYS.items():
        def cell(verb: str) -> str:
            return ", ".join(f"`{k}`" for k in rows[verb]) or "—"
        lines.append(f"| {role} | {cell('pub')} | {cell('sub')} | {cell('token')} | {cell('watch')} |")
    return "\n".join(lines) + "\n"
