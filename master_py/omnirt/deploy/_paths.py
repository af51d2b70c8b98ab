"""Where the executables and run directories are.

Defaults come from this checkout (the venv running us, ``build/`` beside ``master_py/``);
environment variables override them for an installed system or a different build.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Tools", "repo_root", "default_run_base", "default_run_dir", "STATE_FILE"]

STATE_FILE = "deploy.json"


def repo_root() -> Path:
    """The checkout this package is imported from (master_py/omnirt/deploy/ → three up)."""
    return Path(__file__).resolve().parents[3]


def default_run_base() -> Path:
    """``$OMNIRT_RUN_DIR`` or ``<repo>/run`` (gitignored); one sub-folder per robot."""
    env = os.environ.get("OMNIRT_RUN_DIR")
    return Path(env) if env else repo_root() / "run"


def default_run_dir(robot: str) -> Path:
    return default_run_base() / robot


@dataclass(frozen=True)
class Tools:
    """Absolute paths of what the deployment runs."""

    python: Path  # the venv's python (runs the router module)
    omnirt: Path  # the venv's ``omnirt`` entry point (master, sim)
    slave: Path  # the C slave (build/omnirt-slave)
    build_firmware: Path  # slave_c/firmware/build-firmware
    ros2: Path = Path("/nonexistent/omnirt")  # the ROS 2 environment's ``omnirt`` (ros2-node; deploy/ros2/venv)

    @classmethod
    def default(cls) -> "Tools":
        """This checkout's tools; ``OMNIRT_VENV``, ``OMNIRT_SLAVE_BIN``, ``OMNIRT_BUILD_FIRMWARE``
        and ``OMNIRT_ROS2_VENV`` (the ROS 2 environment, default .venv-ros2) override them."""
        root = repo_root()
        venv = os.environ.get("OMNIRT_VENV")
        # sys.executable is the venv's own path (not resolved through the symlink to the base python).
        bindir = Path(venv) / "bin" if venv else Path(sys.executable).absolute().parent
        return cls(
            python=bindir / "python",
            omnirt=bindir / "omnirt",
            slave=Path(os.environ.get("OMNIRT_SLAVE_BIN", root / "build" / "omnirt-slave")),
            build_firmware=Path(os.environ.get("OMNIRT_BUILD_FIRMWARE",
                                               root / "slave_c" / "firmware" / "build-firmware")),
            ros2=Path(os.environ.get("OMNIRT_ROS2_VENV", root / ".venv-ros2")) / "bin" / "omnirt",
        )

    def missing(self, need_slave: bool, need_ros2: bool = False) -> list[str]:
        """Human-readable problems with the executables a deployment needs (empty: all good)."""
        out = []
        for label, p, hint in (("python", self.python, "create the venv with ./setup.sh"),
                               ("omnirt", self.omnirt, "pip install -e . in the venv (./setup.sh)"),
                               ("omnirt-slave", self.slave, "build it with ./setup.sh (cmake --build build)"),
                               ("ROS 2 environment", self.ros2, "[ros2] rmw = \"dds\" runs omnirt ros2-node from it: "
                                "make it with deploy/ros2/venv DIR (./setup.sh makes .venv-ros2), or set OMNIRT_ROS2_VENV")):
            if (label == "omnirt-slave" and not need_slave) or (label == "ROS 2 environment" and not need_ros2):
                continue
            if not (p.is_file() and os.access(p, os.X_OK)):
                out.append(f"{label}: {p} is missing or not executable ({hint})")
        return out
