"""Look at the bus, as ``ros2 topic echo`` / ``ros2 topic hz`` / ``ros2 topic list`` do.

    omnirt echo KEY [--robot FILE] [--connect LOCATOR] [--count N] [--rate] [--seconds S]
    omnirt topics [--robot FILE] [--connect LOCATOR] [--seconds S]

KEY is relative to the robot (``wheel/1/state``, ``odom``, ``board/base/state``, wildcards as in
Zenoh: ``wheel/*/state``); a key that starts with the robot's prefix is taken as it is. Each
sample is decoded by what its key carries (docs/design.md's key table): one line per message, its
fields by name. A payload that does not decode is shown as such (its length and why) and
counted, never fatal. ``--rate`` prints, once a second, each key's rate and the spread of its
intervals instead of the messages. ``topics`` listens for ``--seconds`` and lists every key that
was published, with its message type, count, rate and size.
"""

from __future__ import annotations

import argparse
import functools
import re
import statistics
import sys
import threading
import time
from dataclasses import dataclass, field, fields
from typing import Any, Callable

import zenoh

from . import messages as M
from .config import ConfigError, RobotConfig, load_robot
from .door import EXIT_USAGE, SessionError, open_part
from .keys import PAYLOADS, template_of

__all__ = ["message_type", "describe", "main_echo", "main_topics"]

def message_type(rel_key: str) -> str | None:
    """The message a robot-relative key carries (the schema's key table, omnirt.keys), "path (JSON)"
    for the path, or None when the key is not one of omnirt's or carries no payload (a token)."""
    name = template_of(rel_key)
    payload = PAYLOADS.get(name or "")
    if payload is None or payload == "token":
        return None
    return "path (JSON)" if payload == "json" else payload


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


_FIELD_LINE = re.compile(r"^\s*(\w+): \w+, ([^.]+)\. (.*)$")


@functools.cache
def _field_docs(cls: Any) -> dict[str, tuple[str, str]]:
    """name -> (unit, doc) of a generated message class, read from its docstring (gen.py writes
    one ``name: type, unit. doc`` line per field, from the schema)."""
    out: dict[str, tuple[str, str]] = {}
    for line in (cls.__doc__ or "").splitlines():
        m = _FIELD_LINE.match(line)
        if m:
            out[m.group(1)] = (m.group(2), m.group(3))
    return out


@functools.cache
def _prefixed(prefix: str) -> dict[int, str]:
    return {v: k[len(prefix):].lower() for k, v in vars(M).items() if k.startswith(prefix) and isinstance(v, int)}


def _named(unit: str, doc: str, v: Any) -> str:
    """A field's value as a user reads it: an enum by its name, a wheel mask by its wheels, fault
    bits by their names; the raw number stays beside a name."""
    if not isinstance(v, int):
        return _fmt(v)
    if unit == "enum":
        names = _prefixed("MODE_") if doc.startswith("MODE_") else {
            int(n): w for n, w in re.findall(r"(?:^|, )(\d+) ([\w-]+)", doc)}
        return f"{names[v]}({v})" if v in names else str(v)
    if unit == "bits":
        if doc.startswith("bit n-1 set when wheel n"):
            return ",".join(str(i + 1) for i in range(16) if v >> i & 1) or "none"
        if doc.startswith("FAULT_"):
            faults = _prefixed("FAULT_")
            return "|".join(faults.get(1 << i, f"bit{i}") for i in range(16) if v >> i & 1) or "0"
        return f"0x{v:x}"
    return str(v)


def describe(rel_key: str, payload: bytes) -> tuple[bool, str]:
    """(decoded, one line) for a sample on ``rel_key``."""
    kind = message_type(rel_key)
    if kind is None:
        return True, f"{len(payload)} bytes: {payload[:32].hex()}{'…' if len(payload) > 32 else ''}"
    if kind == "path (JSON)":
        try:
            return True, payload.decode("utf-8")[:200]
        except UnicodeDecodeError as e:
            return False, f"undecodable path ({len(payload)} bytes): {e}"
    cls: Any = M.MESSAGES[kind]
    try:
        msg = cls.decode(payload)
    except M.DecodeError as e:
        return False, f"undecodable {kind} ({len(payload)} bytes): {e}"
    docs = _field_docs(cls)
    body = " ".join(f"{f.name}={_named(*docs.get(f.name, ('', '')), getattr(msg, f.name))}" for f in fields(msg))
    return True, f"{kind} {body}"


@dataclass
class _KeyStats:
    kind: str
    count: int = 0
    bad: int = 0
    size: int = 0
    times: list[float] = field(default_factory=list)


class _Listener:
    """Every sample under ``<prefix>/<robot>/<pattern>``: counted per key, and handed to ``on``."""

    def __init__(self, session: zenoh.Session, cfg: RobotConfig, pattern: str,
                 on: Callable[[str, bool, str], None] | None = None) -> None:
        self.base = f"{cfg.prefix}/{cfg.name}/"
        self.lock = threading.Lock()
        self.stats: dict[str, _KeyStats] = {}
        self._on = on
        key = pattern if pattern.startswith(self.base) else self.base + pattern.lstrip("/")
        self._sub = session.declare_subscriber(key, self._sample)

    def _sample(self, sample: zenoh.Sample) -> None:
        full = str(sample.key_expr)
        rel = full[len(self.base):] if full.startswith(self.base) else full
        payload = sample.payload.to_bytes()
        ok, line = describe(rel, payload)
        with self.lock:
            st = self.stats.setdefault(rel, _KeyStats(message_type(rel) or "?"))
            st.count += 1
            st.size = len(payload)
            st.bad += 0 if ok else 1
            st.times.append(time.monotonic())
            if len(st.times) > 2000:
                del st.times[:1000]
        if self._on is not None:
            self._on(rel, ok, line)

    def close(self) -> None:
        self._sub.undeclare()  # type: ignore[no-untyped-call]


def _robot_session(args: argparse.Namespace, prog: str) -> tuple[RobotConfig, zenoh.Session] | int:
    """The robot file and a session to its router, or the exit code (the reason printed) when
    either fails: 2 for a bad file, 1 when the robot cannot be reached, as every tool."""
    try:
        cfg = load_robot(args.robot)
    except ConfigError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return EXIT_USAGE
    endpoint = args.connect or cfg.zenoh.slave_endpoint()
    try:
        return cfg, open_part(cfg, "monitor", endpoint, prog)
    except SessionError as e:
        print(e, file=sys.stderr)
        return e.code


def _common(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--robot", default="deploy/robots/seed-sim.toml", metavar="FILE",
                    help="robot file (default: deploy/robots/seed-sim.toml)")
    ap.add_argument("--connect", metavar="LOCATOR", help="router to join (default: the robot file's)")


def _rate_line(rel: str, st: _KeyStats, now: float) -> str:
    recent = [t for t in st.times if now - t <= 1.0]
    gaps = [b - a for a, b in zip(recent, recent[1:])]
    spread = (f"interval min {min(gaps) * 1e3:.1f} / mean {statistics.fmean(gaps) * 1e3:.1f} / "
              f"max {max(gaps) * 1e3:.1f} ms") if gaps else "no interval yet"
    return f"{rel}: {len(recent)} Hz ({spread}), {st.count} in all" + (f", {st.bad} undecodable" if st.bad else "")


def main_echo(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="omnirt echo", description="Print the messages on a key of the robot, decoded.")
    ap.add_argument("key", help="robot-relative key, e.g. wheel/1/state, odom, wheel/*/state, board/base/state")
    _common(ap)
    ap.add_argument("--count", type=int, default=0, metavar="N", help="stop after N messages (default: until Ctrl-C)")
    ap.add_argument("--rate", action="store_true", help="print each key's rate once a second instead of the messages")
    ap.add_argument("--seconds", type=float, default=0.0, metavar="S", help="stop after S seconds (default: never)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if args.count < 0 or args.seconds < 0:
        print("omnirt echo: --count and --seconds must not be negative", file=sys.stderr)
        return 2
    opened = _robot_session(args, "omnirt echo")
    if isinstance(opened, int):
        return opened
    cfg, session = opened
    rel0 = args.key[len(f"{cfg.prefix}/{cfg.name}/"):] if args.key.startswith(f"{cfg.prefix}/{cfg.name}/") else args.key
    if "*" not in rel0 and message_type(rel0) is None:
        print(f"omnirt echo: note: {rel0!r} is not one of omnirt's keys (docs/design.md); showing raw bytes", file=sys.stderr)
    done = threading.Event()
    printed = [0]
    out_lock = threading.Lock()

    def on(rel: str, ok: bool, line: str) -> None:
        if args.rate or done.is_set():
            return
        with out_lock:
            if done.is_set():
                return
            print(f"{rel}: {line}" if ok else f"{rel}: ! {line}", flush=True)
            printed[0] += 1
            if args.count and printed[0] >= args.count:
                done.set()

    with session:
        lst = _Listener(session, cfg, args.key, on)
        t0 = time.monotonic()
        try:
            while not done.is_set():
                done.wait(1.0)
                if args.rate:
                    now = time.monotonic()
                    with lst.lock:
                        lines = [_rate_line(k, st, now) for k, st in sorted(lst.stats.items())]
                    print("\n".join(lines) if lines else f"(nothing on {args.key} yet)", flush=True)
                if args.seconds and time.monotonic() - t0 >= args.seconds:
                    break
        except KeyboardInterrupt:
            pass
        lst.close()
    return 0


def _print_ros_graph(cfg: RobotConfig, graph: list[Any]) -> None:
    """The ROS 2 topics of the robot's domain, from rmw_zenoh's graph tokens on its router."""
    print(f"ROS 2 graph on the robot's router (rmw_zenoh, domain {cfg.ros2.domain_id}, {cfg.ros2.distro}):")
    if not graph:
        print("  (no ROS 2 topics)")
    else:
        width = max(len(g.topic) for g in graph)
        twidth = max(len(g.ros_type) for g in graph)
        print(f"  {'topic':{width}}  {'type':{twidth}}  pubs  subs  nodes")
        for g in graph:
            print(f"  {g.topic:{width}}  {g.ros_type:{twidth}}  {g.publishers:4d}  {g.subscribers:4d}  "
                  f"{', '.join(sorted(g.nodes))}")
    print()


def main_topics(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="omnirt topics", description="List what is being published on the robot's keys.")
    _common(ap)
    ap.add_argument("--seconds", type=float, default=2.0, metavar="S", help="how long to listen (default 2)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if not 0.1 <= args.seconds <= 600:
        print("omnirt topics: --seconds must be 0.1..600", file=sys.stderr)
        return 2
    opened = _robot_session(args, "omnirt topics")
    if isinstance(opened, int):
        return opened
    cfg, session = opened
    graph: list[Any] | None = None
    with session:
        lst = _Listener(session, cfg, "**")
        t0 = time.monotonic()
        time.sleep(args.seconds)  # a listening window, not a synchronisation
        span = time.monotonic() - t0
        lst.close()
        with lst.lock:
            stats = dict(lst.stats)
        if cfg.ros2.enabled and cfg.ros2.rmw == "zenoh":
            from .ros2 import ros_graph
            graph = ros_graph([str(r.ok.key_expr) for r in session.liveliness().get(
                f"@ros2_lv/{cfg.ros2.domain_id}/**", timeout=2.0) if r.ok is not None])
    if graph is not None:
        _print_ros_graph(cfg, graph)
    if not stats:
        print(f"nothing published under {cfg.prefix}/{cfg.name}/ in {args.seconds:g} s: is the robot up?")
        return 1
    width = max(len(k) for k in stats)
    print(f"{'key':{width}}  {'message':14} {'rate':>9} {'count':>7} {'bytes':>6}")
    for k, st in sorted(stats.items()):
        bad = f"  ({st.bad} undecodable)" if st.bad else ""
        print(f"{k:{width}}  {st.kind:14} {st.count / span:7.1f}Hz {st.count:7d} {st.size:6d}{bad}")
    return 0
