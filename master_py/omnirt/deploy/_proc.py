"""Detached processes on Linux: start one in its own session, tell whether a recorded one still
runs (same pid *and* same start time, read from /proc), stop it, and check TCP ports.

No Zenoh and no robot knowledge here: the runner decides what to start and in which order.
"""

from __future__ import annotations

import errno
import os
import signal
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

__all__ = [
    "ProcStat",
    "read_stat",
    "is_running",
    "spawn_detached",
    "stop_group",
    "group_members",
    "uptime_s",
    "port_in_use",
    "port_accepts",
    "wait_port_accepts",
]

_CLK_TCK = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class ProcStat:
    """The fields of /proc/<pid>/stat that identify a process and its group."""

    pid: int
    state: str  # R, S, D, Z (zombie), X (dead), ...
    pgid: int
    start_ticks: int  # clock ticks after boot; unique per pid incarnation


def read_stat(pid: int) -> ProcStat | None:
    """/proc/<pid>/stat, or None when there is no such process."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    # comm (field 2) may contain spaces and parentheses: split after the last ')'.
    rest = raw[raw.rindex(")") + 2:].split()
    return ProcStat(pid=pid, state=rest[0], pgid=int(rest[2]), start_ticks=int(rest[19]))


def _reap(pid: int) -> None:
    """Collect ``pid`` if it happens to be our own exited child (else it would stay a zombie)."""
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        pass


def is_running(pid: int, start_ticks: int) -> bool:
    """True when ``pid`` is alive and is the process that was started at ``start_ticks``
    (a recycled pid belongs to another process and does not count)."""
    _reap(pid)
    st = read_stat(pid)
    return st is not None and st.start_ticks == start_ticks and st.state not in ("Z", "X")


def _boot_time() -> float:
    for line in Path("/proc/stat").read_text().splitlines():
        if line.startswith("btime "):
            return float(line.split()[1])
    raise RuntimeError("/proc/stat has no btime")


def uptime_s(start_ticks: int) -> float:
    """Seconds since a process started, from its /proc start time."""
    return max(0.0, time.time() - (_boot_time() + start_ticks / _CLK_TCK))


def spawn_detached(argv: Sequence[str], log: Path, cwd: Path, env: Mapping[str, str]) -> ProcStat:
    """Start ``argv`` in a new session, stdin from /dev/null, stdout+stderr appended to ``log``.

    A short-lived ``sh`` (session leader) backgrounds the command and exits, so the command is
    re-parented to init: it is nobody's child, outlives the caller and never lingers as a zombie.
    Returns the command's identity; raises OSError when it cannot be started.
    """
    script = 'exec </dev/null; "$@" >>"$OMNIRT_LOG" 2>&1 & echo $!'
    full_env = {**env, "OMNIRT_LOG": str(log)}
    out = subprocess.run(["/bin/sh", "-c", script, "omnirt-launch", *argv], cwd=cwd, env=full_env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, check=False, timeout=10)
    if out.returncode != 0 or not out.stdout.strip().isdigit():
        raise OSError(f"cannot start {argv[0]}: {out.stderr.strip() or out.stdout.strip()}")
    pid = int(out.stdout.strip())
    st = read_stat(pid)
    if st is None:  # it already exited; report what we know, the caller checks liveness
        return ProcStat(pid=pid, state="X", pgid=pid, start_ticks=-1)
    return st


def group_members(pgid: int) -> list[int]:
    """Live processes in process group ``pgid`` (children a process may have left behind)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            st = read_stat(int(d.name))
            if st is not None and st.pgid == pgid and st.state not in ("Z", "X"):
                out.append(st.pid)
    return out


def _signal(pid: int, pgid: int, sig: int) -> None:
    # Signal the whole group when it is the one we created (never our own group).
    try:
        if pgid > 1 and pgid != os.getpgrp():
            os.killpg(pgid, sig)
        else:
            os.kill(pid, sig)
    except ProcessLookupError:
        pass
    except PermissionError as e:
        raise OSError(errno.EPERM, f"not allowed to signal pid {pid}: {e}") from None


def stop_group(procs: Sequence[tuple[int, int, int]], grace_s: float) -> list[int]:
    """Stop processes given as (pid, pgid, start_ticks): SIGTERM now, SIGKILL for those still
    alive after ``grace_s``; then SIGKILL any leftover member of their groups.
    Returns the pids that had to be killed (empty when all stopped on SIGTERM)."""
    live = [p for p in procs if is_running(p[0], p[2])]
    for pid, pgid, _ in live:
        _signal(pid, pgid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while live and time.monotonic() < deadline:
        live = [p for p in live if is_running(p[0], p[2])]
        if live:
            time.sleep(0.02)
    killed = [p[0] for p in live]
    for pid, pgid, _ in live:
        _signal(pid, pgid, signal.SIGKILL)
    for pid, pgid, ticks in procs:
        for member in group_members(pgid) if pgid > 1 and pgid != os.getpgrp() else []:
            try:
                os.kill(member, signal.SIGKILL)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and any(is_running(p[0], p[2]) for p in procs):
        time.sleep(0.02)
    return killed


PORTS_ENV = "OMNIRT_PORTS"
_next_port: dict[tuple[int, int], int] = {}
_next_port_lock = threading.Lock()


def port_range() -> tuple[int, int] | None:
    """The range ``free_port`` picks from, from OMNIRT_PORTS=FIRST-LAST (None when unset).
    Raises ValueError naming the variable when it is not such a range."""
    raw = os.environ.get(PORTS_ENV, "").strip()
    if not raw:
        return None
    try:
        lo, hi = (int(x) for x in raw.split("-", 1))
    except ValueError:
        raise ValueError(f"{PORTS_ENV}={raw!r}: want FIRST-LAST, e.g. 20000-21399") from None
    if not 1024 <= lo <= hi <= 65535:
        raise ValueError(f"{PORTS_ENV}={raw!r}: want 1024 <= FIRST <= LAST <= 65535")
    return lo, hi


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nothing listens on now, for a listener started next: the kernel's pick, or
    with OMNIRT_PORTS=FIRST-LAST the next one of that range that is free. Between this check
    and the listener's bind another process can take the port; processes that run side by
    side (parallel test workers) each set a range of their own, so they never pick the same one."""
    rng = port_range()
    if rng is None:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind((host, 0))
            return int(s.getsockname()[1])
    lo, hi = rng
    size = hi - lo + 1
    with _next_port_lock:
        # A process's first pick starts at an offset of its own: a test's child processes
        # share its range.
        k = _next_port.get(rng, os.getpid() * 7919 % size)
        for _ in range(size):
            port = lo + k % size
            k += 1
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                try:
                    s.bind((host, port))  # no SO_REUSEADDR: a port still in TIME_WAIT is skipped
                except OSError:
                    continue
            _next_port[rng] = k
            return port
    raise OSError(f"no free TCP port on {host} in {PORTS_ENV}={lo}-{hi}")


def port_in_use(host: str, port: int) -> bool:
    """True when something listens on host:port (a bind with SO_REUSEADDR fails; TIME_WAIT
    leftovers of a closed listener do not count)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                return True
            if e.errno == errno.EADDRNOTAVAIL:  # not an address of this machine: not ours to check
                return False
            raise
    return False


def port_accepts(host: str, port: int, timeout_s: float = 0.5) -> bool:
    """True when a TCP connection to host:port succeeds."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def wait_port_accepts(host: str, port: int, timeout_s: float, alive: "Sequence[tuple[int, int]]" = (),
                      gone: Callable[[], bool] | None = None) -> bool:
    """Wait until host:port accepts connections; gives up early when one of ``alive``
    (pid, start_ticks) dies, or ``gone()`` says the listener's process has (for a child the
    caller waits on itself: ``is_running`` would reap it). Returns whether the port accepts."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if port_accepts(host, port):
            return True
        if any(not is_running(pid, ticks) for pid, ticks in alive) or (gone is not None and gone()):
            return False
        time.sleep(0.05)
    return port_accepts(host, port)
