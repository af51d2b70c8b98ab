"""The ``omnirt`` command: one entry point, one sub-command per process or tool.

Argument parsing lives here and in each tool's own ``main(argv)``; the modules below take
explicit arguments. Sub-commands are imported lazily so ``omnirt --help`` stays fast.
"""

from __future__ import annotations

import importlib
import sys
from typing import Callable

__all__ = ["main"]

# name -> (module, function, one-line help)
_COMMANDS: dict[str, tuple[str, str, str]] = {
    "demo": ("omnirt.demo", "main", "the main job: simulated seed robot drives a figure-eight, prints a summary"),
    "master": ("omnirt.master", "main", "run the master (router, control loop, odometry, supervision)"),
    "sim": ("omnisim.cli", "main", "run the pymunk simulator in place of motors and encoders"),
    "drive": ("omnirt.drive", "main", "follow a path (square, circle, figure8 or a CSV file)"),
    "teleop": ("omnirt.teleop", "main", "drive with the keyboard or a gamepad (cmd/twist)"),
    "calibrate": ("omnirt.calibrate", "main", "check motor/encoder directions and wheel numbering, fix the config"),
    "wheel-test": ("omnirt.wheel_test", "main", "spin one wheel (open or closed loop) and print what its encoder saw"),
    "characterize": ("omnirt.characterize", "main", "fit each wheel's motor model, derive the gains, write them"),
    "monitor": ("omnirt.monitor", "main", "live monitoring in rerun"),
    "ros2-node": ("omnirt.ros2_node", "main", "the robot on ROS 2's DDS: an rclpy node for cmd_vel, odom, tf, joint_states"),
    "router": ("omnirt.router", "main", "a bare Zenoh router (serial/ locators: the serial router) for boards and fleets"),
    "qemu-bridge": ("omnirt.qemu_bridge", "main", "join a firmware image's wheels in QEMU to the simulator"),
    "deploy": ("omnirt.deploy", "main", "start/stop/check the whole set (same as deploy/omnirt-deploy)"),
    "echo": ("omnirt.bus", "main_echo", "print the messages on a key, decoded (--rate: how often)"),
    "topics": ("omnirt.bus", "main_topics", "list what is being published on the robot's keys, at what rate"),
    "info": ("omnirt.cli", "info", "print what is installed"),
}


def info(argv: list[str] | None = None) -> int:
    """Print the installed versions and where the C build is."""
    import importlib.metadata as md
    if argv and argv[0] in ("-h", "--help"):
        print("usage: omnirt info\n\nPrint the installed versions of omnirt and its packages, and where the C build is.")
        return 0
    if argv:
        print(f"omnirt info: takes no arguments, got {' '.join(argv)}", file=sys.stderr)
        return 2
    from pathlib import Path

    for dist in ("omnirt", "eclipse-zenoh", "pymunk", "rerun-sdk", "numpy"):
        try:
            print(f"{dist:14} {md.version(dist)}")
        except md.PackageNotFoundError:
            print(f"{dist:14} (missing)")
    root = Path(__file__).resolve().parents[2]
    for exe in ("omnirt-slave", "zw-pub", "zw-sub"):
        p = root / "build" / exe
        print(f"{exe:14} {p if p.exists() else '(not built)'}")
    return 0


def _usage() -> str:
    lines = ["usage: omnirt COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:10} {help_}" for name, (_, _, help_) in _COMMANDS.items()]
    lines += ["", "omnirt COMMAND --help for the options of one command."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``omnirt COMMAND ARGS``; returns the process exit code."""
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in _COMMANDS:
        print(f"omnirt: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module, func, _ = _COMMANDS[name]
    try:
        entry: Callable[[list[str]], int] = getattr(importlib.import_module(module), func)
    except ModuleNotFoundError as e:
        print(f"omnirt: {name} is not available in this build ({e})", file=sys.stderr)
        return 2
    return int(entry(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
