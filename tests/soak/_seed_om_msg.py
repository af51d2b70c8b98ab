"""Seed corpus for fuzz_om_msg: every golden vector of schemas/vectors as an unpack record, and
a few wheel scenarios (config, setpoints, steps) built from the valid vectors."""

from __future__ import annotations

import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ORDER = ["Twist", "Polar", "WheelSetpoint", "WheelState", "WheelConfig", "Odometry", "Status",
         "SimEncoder", "SimDrive", "Clock"]  # om_msg_descs order


def vectors(name: str) -> list[tuple[str, bytes]]:
    out = []
    for line in (ROOT / "schemas" / "vectors" / f"{name}.txt").read_text().splitlines():
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        hexs = parts[2] if parts[0] == "valid" else parts[3]
        out.append((parts[0], b"" if hexs == "-" else bytes.fromhex(hexs)))
    return out


def main(corpus: Path) -> None:
    corpus.mkdir(parents=True, exist_ok=True)
    k = 0
    for idx, name in enumerate(ORDER):
        for _, body in vectors(name):
            (corpus / f"v{k:03d}").write_bytes(b"\x00\x00" + bytes([idx, len(body)]) + body)
            k += 1
    setpoints = [b for kind, b in vectors("WheelSetpoint") if kind == "valid"]
    configs = [b for kind, b in vectors("WheelConfig") if kind == "valid"]
    step = b"\x03" + struct.pack("<HI", 10, 0)  # 1 ms, count 0
    for j, (sp, cf) in enumerate(zip(setpoints, configs)):
        rec = b"\x80" + b"\x02" + cf + b"\x01" + sp + step * 5 + b"\x03" + struct.pack("<HI", 0x8000 | 10, 50) + step * 3
        (corpus / f"w{j:03d}").write_bytes(rec)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
