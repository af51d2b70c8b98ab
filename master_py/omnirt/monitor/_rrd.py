"""Recordings: a saved .rrd optimised when the run ends, and the addresses a served viewer is
reached at.

rerun writes a chunk per entity per logging batch (every ``flush_ms``): a 10 s demo run was
17 MB, nearly all chunk overhead ("unoptimized" says rerun). ``rerun rrd optimize`` (the rerun
executable of the rerun-sdk package) merges them: the same data, ~1 MB.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

__all__ = ["optimize_rrd", "quiet_logs_env", "viewer_hosts"]


def quiet_logs_env() -> dict[str, str]:
    """Environment for rerun's Rust side (and tools it runs): no ANSI colour codes in logs that
    go to a file or a journal (NO_COLOR for tracing, RUST_LOG_STYLE for env_logger)."""
    return {"NO_COLOR": "1", "RUST_LOG_STYLE": "never"}


def _rerun_exe() -> str | None:
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.is_file() else shutil.which("rerun")


def optimize_rrd(path: str | Path) -> tuple[int, int] | None:
    """Optimise ``path`` in place (written to a sibling, then renamed: a failure leaves the
    original). Returns (bytes before, bytes after), or None when it could not (the reason on
    stderr; the recording is then kept as written)."""
    src = Path(path)
    if not src.is_file() or src.stat().st_size == 0:
        return None
    exe = _rerun_exe()
    if exe is None:
        print(f"omnirt monitor: no rerun executable to optimise {src}; kept as written", file=sys.stderr)
        return None
    tmp = src.with_name(src.name + ".optimizing")
    before = src.stat().st_size
    try:
        r = subprocess.run([exe, "rrd", "optimize", str(src), "-o", str(tmp)], capture_output=True, text=True,
                           timeout=300, check=False,
                           env={**os.environ, **quiet_logs_env(), "RUST_LOG": "warn"})
        if r.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
            print(f"omnirt monitor: rerun rrd optimize failed on {src} ({r.stderr.strip()[-300:]}); kept as "
                  "written", file=sys.stderr)
            return None
        after = tmp.stat().st_size
        os.replace(tmp, src)
        return before, after
    except (OSError, subprocess.TimeoutExpired) as e:
        print(f"omnirt monitor: cannot optimise {src} ({e}); kept as written", file=sys.stderr)
        return None
    finally:
        tmp.unlink(missing_ok=True)


def viewer_hosts() -> list[str]:
    """Where a viewer on this machine's servers is reached: loopback, then every interface's IPv4
    address (for a browser on another machine)."""
    from ..config import interface_address
    hosts = ["127.0.0.1"]
    for _, name in socket.if_nameindex():
        if name == "lo":
            continue
        try:
            hosts.append(interface_address(name))
        except ValueError:
            continue  # down, or no IPv4 address
    return list(dict.fromkeys(hosts))
