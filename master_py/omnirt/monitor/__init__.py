"""``omnirt monitor``: watch a robot over Zenoh and log it to rerun (live or to an .rrd file).

- ``Monitor(robot, prefix, endpoint)`` with ``.start(sinks)`` / ``.stop()``: the library form.
- ``record(robot, save_path, stop_event)``: write a recording while something else drives.
- ``main(argv)``: the command line (``omnirt monitor --help``).
"""

from __future__ import annotations

from ._blueprint import VIEW_NAMES, blueprint
from ._cli import main
from ._geometry import RobotShape, WheelShape, default_shape, shape_from_config
from ._monitor import Monitor, MonitorStats, Sink, record
from ._paths import TIMELINE

__all__ = [
    "Monitor",
    "MonitorStats",
    "Sink",
    "record",
    "main",
    "blueprint",
    "VIEW_NAMES",
    "RobotShape",
    "WheelShape",
    "default_shape",
    "shape_from_config",
    "TIMELINE",
]
