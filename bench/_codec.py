"""bench/codec: per-message encode+decode cost, Python codec vs zenoh.ext, plus the C codec."""

from __future__ import annotations

import os
import subprocess
import timeit
from pathlib import Path

import zenoh
import zenoh.ext as zx

from omnirt import messages as m


def sample(cls: type) -> object:
    """A message with every field non-zero, so no path is trivially short."""
    msg = cls()
    for i, f in enumerate(cls.FIELDS):  # type: ignore[attr-defined]
        cur = getattr(msg, f)
        setattr(msg, f, (i + 1) * 0.5 if isinstance(cur, float) else (i + 1) % 200)
    return msg


def best(fn: object, number: int) -> float:
    """Best of 5 repeats, in microseconds per call."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6  # type: ignore[arg-type]


def main() -> None:
    build = Path(os.environ.get("OMNIRT_BUILD", "build"))
    c_ns: dict[str, float] = {}
    exe = build / "bench_om_msg"
    if exe.exists():
        for line in subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines():
            name, ns = line.split()
            c_ns[name] = float(ns)
    print(f"{'message':14} {'bytes':>5} {'omnirt.py µs':>13} {'zenoh.ext µs':>13} {'ratio':>6} {'C ns':>7}")
    n = 20000
    for name in sorted(m.MESSAGES):
        cls = m.MESSAGES[name]
        msg = sample(cls)
        data = msg.encode()  # type: ignore[attr-defined]
        ztypes = tuple(getattr(zx, t) for t in cls.ZENOH_TYPES)  # type: ignore[attr-defined]
        ttype = tuple.__class_getitem__(ztypes)
        values = [cls.VERSION] + [getattr(msg, f) for f in cls.FIELDS]  # type: ignore[attr-defined]

        def ours() -> None:
            cls.decode(msg.encode())  # type: ignore[attr-defined]

        def theirs() -> None:
            zb = zx.z_serialize(tuple(t(v) for t, v in zip(ztypes, values)))
            zx.z_deserialize(ttype, zb)

        assert zx.z_serialize(tuple(t(v) for t, v in zip(ztypes, values))).to_bytes() == data
        assert list(zx.z_deserialize(ttype, zenoh.ZBytes(data))) == values
        a = best(ours, n)
        b = best(theirs, n)
        c = f"{c_ns[name]:7.1f}" if name in c_ns else "    n/a"
        print(f"{name:14} {cls.SIZE:5d} {a:13.2f} {b:13.2f} {b / a:5.1f}x {c}")
    print("\nratio = zenoh.ext time / omnirt time (same run); C: build/bench_om_msg, -O2, one core.")


if __name__ == "__main__":
    main()
