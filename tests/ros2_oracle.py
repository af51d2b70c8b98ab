"""ROS 2's own code as the oracle: rclpy's serialization and the wheels' type hashes.

Run with the ROS 2 environment's Python (.venv-ros2); one JSON request per line on stdin, one
JSON answer per line on stdout (floats as Python's json writes them: NaN, Infinity, -0.0 and
subnormals round-trip exactly):

  {"op": "decode", "type": "nav_msgs/msg/Odometry", "hex": "..."}  -> {"value": {...}} or {"error": "..."}
  {"op": "encode", "type": "geometry_msgs/msg/Twist", "value": {...}} -> {"hex": "..."}
  {"op": "hash", "type": "geometry_msgs/msg/Twist"}                -> {"hash": "RIHS01_..."} (share/<pkg>/msg/<Type>.json)

Not omnirt code: it imports only rclpy and the generated message packages.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from typing import Any

from rclpy.serialization import deserialize_message, serialize_message


def cls(name: str) -> Any:
    pkg, _, typ = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), typ)


def to_py(v: Any) -> Any:
    if hasattr(v, "get_fields_and_field_types"):
        return {f: to_py(getattr(v, f)) for f in v.get_fields_and_field_types()}
    if isinstance(v, (str, bytes, bool, int, float)) or v is None:
        return v
    try:
        return [to_py(x) for x in v]
    except TypeError:
        return float(v)


def fill(msg: Any, value: dict[str, Any]) -> Any:
    for k, v in value.items():
        cur = getattr(msg, k)
        if isinstance(v, dict):
            fill(cur, v)
        else:
            setattr(msg, k, v)
    return msg


def main() -> int:
    share = os.path.join(sys.prefix, "share")
    for line in sys.stdin:
        req = json.loads(line)
        try:
            if req["op"] == "decode":
                out = {"value": to_py(deserialize_message(bytes.fromhex(req["hex"]), cls(req["type"])))}
            elif req["op"] == "encode":
                out = {"hex": serialize_message(fill(cls(req["type"])(), req["value"])).hex()}
            elif req["op"] == "hash":
                pkg, _, typ = req["type"].split("/")
                with open(os.path.join(share, pkg, "msg", typ + ".json")) as f:
                    out = {"hash": json.load(f)["type_hashes"][0]["hash_string"]}
            else:
                out = {"error": f"no op {req['op']!r}"}
        except Exception as e:  # noqa: BLE001 - the answer says what failed
            out = {"error": f"{type(e).__name__}: {e}"}
        sys.stdout.write(json.dumps(out) + "\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
