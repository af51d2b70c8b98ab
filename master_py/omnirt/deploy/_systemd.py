"""systemd units for a robot on its SBC: a target grouping the robot's services, the router
(client-mode configs), the master and one service per Linux slave."""

from __future__ import annotations

import getpass
import os
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from ._keys import keys_dir, make_keys
from ..config import RobotConfig, load_robot
from ._paths import Tools
from ._plan import board_processes, on_serial_router, parse_endpoint, process_name, ros2_node_process, serial_router_argv

__all__ = ["InstallResult", "unit_names", "render_units", "install", "systemd_is_init"]

_RESTART_SEC = 2
_STOP_TIMEOUT_S = 10
CONFIG_DIR = Path("/etc/omnirt")
UNIT_DIR = Path("/etc/systemd/system")


@dataclass(frozen=True)
class InstallResult:
    units: tuple[Path, ...]
    config: Path
    enabled: bool
    notes: tuple[str, ...] = field(default=())


def unit_names(cfg: RobotConfig, router: bool) -> dict[str, str]:
    """role → unit file name: target, [router], master, [serial-router], and one per board that
    runs as a Linux process (``slave-<n>`` for a wheel of its own, ``board-<name>`` for a board of
    one to four wheels: its process names in ``up``)."""
    r = cfg.name
    names = {"target": f"omnirt-{r}.target"}
    if router:
        names["router"] = f"omnirt-router-{r}.service"
    names["master"] = f"omnirt-master-{r}.service"
    if any(on_serial_router(b, sim=False) for b in cfg.boards):
        names["serial-router"] = f"omnirt-serial-router-{r}.service"
    for b in cfg.boards:
        if b.kind == "linux":  # slave-<n> -> omnirt-slave-<r>-<n>, board-<x> -> omnirt-board-<r>-<x>
            kind, _, which = process_name(b).partition("-")
            names[process_name(b)] = f"omnirt-{kind}-{r}-{which}.service"
    if cfg.ros2.enabled and cfg.ros2.rmw == "dds":
        names["ros2-node"] = f"omnirt-ros2-node-{r}.service"
    return names


def _quote(args: Sequence[str]) -> str:
    """systemd ExecStart quoting: double quotes around words with spaces or quotes."""
    out = []
    for a in args:
        if a and not any(c in a for c in ' \t"\'\\;$%'):
            out.append(a)
        else:
            out.append('"' + a.replace("\\", "\\\\").replace('"', '\\"').replace("%", "%%")
                       .replace("$", "$$") + '"')
    return " ".join(out)


def _service(description: str, target: str, after: list[str], wants: list[str], argv: Sequence[str],
             user: str | None, keys: Path | None = None) -> str:
    lines = ["[Unit]", f"Description={description}", f"PartOf={target}",
             f"After={' '.join(after)}", f"Wants={' '.join(wants)}", "",
             "[Service]", "Type=simple"]
    if user:
        lines.append(f"User={user}")
    lines += [f"ExecStart={_quote(argv)}",
              "Environment=PYTHONUNBUFFERED=1",
              *([f"Environment={_quote([f'OMNIRT_KEYS={keys}'])}"] if keys is not None else []),
              "Restart=on-failure", f"RestartSec={_RESTART_SEC}",
              # SIGTERM: the master sends zero setpoints, a slave drives its motor to 0, then exit.
              "KillSignal=SIGTERM", "KillMode=control-group", f"TimeoutStopSec={_STOP_TIMEOUT_S}",
              "NoNewPrivileges=yes", "",
              "[Install]", f"WantedBy={target}", ""]
    return "\n".join(lines)


def render_units(cfg: RobotConfig, tools: Tools, config_path: Path, user: str | None,
                 router: bool) -> dict[str, str]:
    """Unit file name → text. ``config_path`` is where the config lives on the target system."""
    names = unit_names(cfg, router)
    target = names["target"]
    z = cfg.zenoh
    connect = z.slave_endpoint()
    net = ["network-online.target"]
    units: dict[str, str] = {}
    upstream: list[str] = []
    # Security on: every process finds the robot's credentials in the same folder, whatever the
    # service user's home.
    keys = keys_dir(cfg).parent if cfg.security.enabled else None

    def service(description: str, after: list[str], argv: Sequence[str]) -> str:
        return _service(description, target, after, after, argv, user, keys)

    if router:
        ep = z.connect[0]
        units[names["router"]] = service(
            f"omnirt Zenoh router for robot {cfg.name} ({ep})", net,
            [str(tools.python), "-m", "omnirt.router", "--listen", ep, "--robot", str(config_path)])
        upstream = [names["router"]]
    units[names["master"]] = service(
        f"omnirt master of robot {cfg.name}", net + upstream,
        [str(tools.omnirt), "master", "--robot", str(config_path)])
    serial_links, boards = board_processes(cfg, str(config_path), tools, connect, sim=False)
    dep = [names["master"]] + upstream
    if serial_links:
        units[names["serial-router"]] = service(
            f"omnirt serial router of robot {cfg.name} (its boards' serial lines)", dep,
            serial_router_argv(str(config_path), tools, serial_links, connect))
    for p in boards:
        what = (f"wheel {p.wheel} ({cfg.wheels[p.wheel - 1].name})" if p.name.startswith("slave-")
                else f"board {p.name.removeprefix('board-')}, wheels {', '.join(map(str, p.wheels))}")
        units[names[p.name]] = service(f"omnirt slave of robot {cfg.name}, {what}", dep, p.argv)
    node = ros2_node_process(cfg, str(config_path), tools, connect)
    if node is not None:
        units[names["ros2-node"]] = service(f"omnirt ROS 2 node of robot {cfg.name} (DDS)", dep, node.argv)
    members = [n for role, n in names.items() if role != "target"]
    units[target] = "\n".join([
        "[Unit]", f"Description=omnirt robot {cfg.name} (all its processes)",
        f"Wants={' '.join(members)}", f"After={' '.join(members)}", "",
        "[Install]", "WantedBy=multi-user.target", ""])
    return units


def systemd_is_init() -> bool:
    """True when systemd is PID 1 (the check ``sd_booted`` makes)."""
    return Path("/run/systemd/system").is_dir()


def _default_user() -> str | None:
    user = os.environ.get("SUDO_USER") or getpass.getuser()
    return None if user == "root" else user


def install(cfg_path: Path | str, root: Path | str | None = None, user: str | None = None,
            tools: Tools | None = None, router: bool | None = None) -> InstallResult:
    """Write the units and copy the config (to ``root`` when given, else the real /etc, then
    daemon-reload and enable the target when systemd runs). router: write a router unit;
    default: when the config is in client mode. Raises ConfigError, OSError, RuntimeError."""
    src = Path(cfg_path)
    cfg = load_robot(src)
    tools = tools or Tools.default()
    if cfg.security.enabled:  # the parts' credentials, made now if still missing
        make_keys(cfg)
    with_router = cfg.zenoh.mode == "client" if router is None else router
    if cfg.zenoh.mode == "client":
        parse_endpoint(cfg.zenoh.connect[0], "zenoh.connect[0]")
    prefix = Path(root) if root is not None else Path("/")
    need = [tools.omnirt] + ([tools.python] if with_router else []) + \
        ([tools.ros2] if cfg.ros2.enabled and cfg.ros2.rmw == "dds" else [])
    if any(b.kind == "linux" for b in cfg.boards):
        need.append(tools.slave)
    missing = [str(p) for p in need if not (p.is_file() or (prefix / str(p).lstrip("/")).is_file())]
    if missing:
        raise RuntimeError(f"ExecStart programs missing: {', '.join(missing)} (run ./setup.sh, or "
                           "give --venv / --slave-bin)")
    config_path = CONFIG_DIR / f"{cfg.name}.toml"
    units = render_units(cfg, tools, config_path, user if user is not None else _default_user(),
                         with_router)
    unit_dir = prefix / str(UNIT_DIR).lstrip("/")
    conf_dir = prefix / str(CONFIG_DIR).lstrip("/")
    unit_dir.mkdir(parents=True, exist_ok=True)
    conf_dir.mkdir(parents=True, exist_ok=True)
    installed_cfg = conf_dir / config_path.name
    shutil.copyfile(src, installed_cfg)
    load_robot(installed_cfg)  # the copy must still be valid
    written = []
    for name, text in units.items():
        path = unit_dir / name
        path.write_text(text)
        written.append(path)
    notes: list[str] = []
    enabled = False
    target = unit_names(cfg, with_router)["target"]
    if root is not None:
        notes.append(f"written under {prefix}; nothing enabled (--root)")
    elif not systemd_is_init():
        notes.append(f"systemd is not PID 1 here: run `systemctl daemon-reload && systemctl enable --now "
                     f"{target}` on the robot")
    else:
        for cmd in (["systemctl", "daemon-reload"], ["systemctl", "enable", target]):
            r = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if r.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
        enabled = True
        notes.append(f"enabled {target}; start it with `systemctl start {target}`")
    return InstallResult(tuple(written), installed_cfg, enabled, tuple(notes))
