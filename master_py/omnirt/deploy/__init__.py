"""Deployment of one robot's processes on a Linux machine (``omnirt-deploy``): start them
detached with logs and a state file, check them, stop them; systemd units; MCU firmware.

``up``/``status``/``down``/``restart`` are the API the demo and the integration tests share
with the command line; ``main(argv)`` is the command line (docs/deploy.md).
"""

from ._cli import format_status, main
from ._firmware import FirmwareError, FirmwareResult, build_firmware
from ._paths import Tools, default_run_dir
from ._runner import (DeployError, Deployment, ProcStatus, StatusReport, WheelStatus, down, restart,
                      status, up)
from ._state import DeployState, ProcRecord, StateError
from ._systemd import InstallResult, install, render_units

__all__ = [
    "main", "up", "down", "status", "restart", "install", "build_firmware", "format_status",
    "Deployment", "DeployError", "StateError", "FirmwareError", "StatusReport", "ProcStatus",
    "WheelStatus", "DeployState", "ProcRecord", "InstallResult", "FirmwareResult", "Tools",
    "default_run_dir", "render_units",
]
