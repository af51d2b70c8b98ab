"""The generated Python codec against the golden vectors and against zenoh.ext's serializer.

Mirrors slave_c/tests/test_om_msg.c, which reads the same files.
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
import zenoh.ext as zx

from omnirt import messages as m

ROOT = Path(__file__).resolve().parent.parent
VECTORS = ROOT / "schemas" / "vectors"


@dataclass
class Vector:
    kind: str  # valid | length | version | value
    name: str
    data: bytes
    fields: dict[str, int | float]


def _parse_value(text: str) -> int | float:
    return float.fromhex(text) if "0x" in text or "p" in text else int(text)


def read_vectors(name: str) -> list[Vector]:
    out = []
    for line in (VECTORS / f"{name}.txt").read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        parts = line.split(" ")
        if parts[0] == "valid":
            fields = dict(kv.split("=", 1) for kv in parts[3:])
            out.append(Vector("valid", parts[1], bytes.fromhex(parts[2]),
                              {k: _parse_value(v) for k, v in fields.items()}))
        else:
            assert parts[0] == "invalid", line
            data = b"" if parts[3] == "-" else bytes.fromhex(parts[3])
            out.append(Vector(parts[1], parts[2], data, {}))
    return out


def zenoh_types(cls: type) -> type:
    types = tuple(getattr(zx, t) for t in cls.ZENOH_TYPES)  # type: ignore[attr-defined]
    return tuple.__class_getitem__(types)  # type: ignore[no-any-return]


ALL = sorted(m.MESSAGES)


def test_schema_lists_every_design_message() -> None:
    assert set(ALL) == {"Twist", "Polar", "WheelSetpoint", "WheelState", "WheelTest", "WheelConfig", "Odometry",
                        "Status", "SimEncoder", "SimDrive", "Clock", "BoardSetpoint", "BoardState", "Imu"}


def test_generated_files_are_fresh() -> None:
    r = subprocess.run([sys.executable, str(ROOT / "schemas" / "gen.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("name", ALL)
def test_decode_validVectors_matchFieldsAndZenoh(name: str) -> None:
    cls = m.MESSAGES[name]
    valid = [v for v in read_vectors(name) if v.kind == "valid"]
    assert len(valid) >= 4
    for v in valid:
        msg = cls.decode(v.data)
        for field, want in v.fields.items():
            got = getattr(msg, field)
            if isinstance(want, float):
                assert math.copysign(1, got) == math.copysign(1, want) and got == want, (v.name, field)
            else:
                assert got == want, (v.name, field)
        assert set(v.fields) == set(cls.FIELDS)
        # Encode gives the same bytes back, and so does zenoh's own serializer.
        assert msg.encode() == v.data
        ztuple = zx.z_deserialize(zenoh_types(cls), zenoh.ZBytes(v.data))
        assert ztuple[0] == cls.VERSION
        assert list(ztuple[1:]) == [getattr(msg, f) for f in cls.FIELDS]
        zvals = tuple(getattr(zx, t)(x) for t, x in zip(cls.ZENOH_TYPES, ztuple))
        assert zx.z_serialize(zvals).to_bytes() == v.data


@pytest.mark.parametrize("name", ALL)
def test_decode_invalidVectors_raiseTypedErrors(name: str) -> None:
    cls = m.MESSAGES[name]
    errors = {"length": m.BadLength, "version": m.BadVersion, "value": m.BadValue}
    seen = {k: 0 for k in errors}
    for v in read_vectors(name):
        if v.kind == "valid":
            continue
        with pytest.raises(errors[v.kind]) as e:
            cls.decode(v.data)
        assert e.value.message == name
        assert name in str(e.value)
        if v.kind == "value":
            # the message names the offending field: vectors are called <field>_<nan|inf|neg_inf>
            assert v.name.startswith(e.value.field + "_")
        seen[v.kind] += 1
    assert seen["length"] >= 3 and seen["version"] >= 2
    has_float = any(t.startswith("Float") for t in cls.ZENOH_TYPES)
    if has_float:
        assert seen["value"] >= 1


def test_decode_acceptsMemoryviewAndBytearray() -> None:
    data = m.WheelSetpoint(seq=7, stamp_ns=5, omega=2.5, flags=m.SETPOINT_ENABLE).encode()
    assert m.WheelSetpoint.decode(memoryview(data)).omega == 2.5
    assert m.WheelSetpoint.decode(bytearray(data)).seq == 7


def test_encode_valueOutOfRange_raisesEncodeError() -> None:
    with pytest.raises(m.EncodeError):
        m.WheelSetpoint(seq=-1).encode()
    with pytest.raises(m.EncodeError):
        m.Twist(vx=1e40).encode()


def test_status_cmdAge_mayBeNonFinite() -> None:
    # cmd_age_ms is declared finite = false: "never" is sent as -1 but inf is tolerated too.
    s = m.Status.decode(m.Status(cmd_age_ms=math.inf).encode())
    assert math.isinf(s.cmd_age_ms)


def test_layouts_aLayoutChangedUnderItsVersion_stopsTheGenerator() -> None:
    """schemas/layouts.toml keeps each version's layout: a field added without a bump (what
    WheelState's setpoint_age_ms did under version 1) stops gen.py; the bump records the new one."""
    import dataclasses
    import importlib.util
    spec = importlib.util.spec_from_file_location("omnirt_gen", ROOT / "schemas" / "gen.py")
    assert spec is not None and spec.loader is not None
    gen = importlib.util.module_from_spec(spec)
    sys.modules["omnirt_gen"] = gen  # its dataclasses look their module up there
    try:
        spec.loader.exec_module(gen)
    finally:
        del sys.modules["omnirt_gen"]
    msgs, _ = gen.load()
    assert gen.gen_layouts(msgs) == (ROOT / "schemas" / "layouts.toml").read_text(encoding="utf-8")
    ws = next(x for x in msgs if x.name == "WheelState")
    extra = dataclasses.replace(ws.fields[-1], name="extra_field")
    grown = dataclasses.replace(ws, fields=(*ws.fields, extra))
    with pytest.raises(SystemExit, match="WheelState: its layout changed under version 2 .*bump its version"):
        gen.gen_layouts([grown if x is ws else x for x in msgs])
    bumped = dataclasses.replace(grown, version=3)
    text = gen.gen_layouts([bumped if x is ws else x for x in msgs])
    assert f'3 = "{gen.fingerprint(bumped)}"' in text and '1 = "' in text.split("[WheelState]")[1]
    older = dataclasses.replace(ws, version=1)
    with pytest.raises(SystemExit, match="changed under version 1"):
        gen.gen_layouts([older if x is ws else x for x in msgs])  # 1's layout was the one without the age


def test_decode_anotherVersionOfAnotherLength_isUnknownVersion() -> None:
    """A board flashed before WheelState 2 sends 75 bytes of version 1: the master is told the
    version, which names the fix (reflash), rather than a wrong length."""
    old = bytes([1]) + m.WheelState(wheel=3).encode()[1:-2]
    with pytest.raises(m.BadVersion, match="version 1, this codec reads 2"):
        m.WheelState.decode(old)
