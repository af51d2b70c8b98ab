"""CPU placement and CPU time for the benches: a lockstep set measured with every process on one
CPU; a process's CPU seconds so far."""

from __future__ import annotations

import os

__all__ = ["set_affinity", "cpu_s"]


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) of every thread of ``pid`` so far."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for t in os.listdir(f"/proc/{pid}/task"):
        f = open(f"/proc/{pid}/task/{t}/stat").read().rsplit(")", 1)[1].split()
        total += int(f[11]) + int(f[12])
    return total / tick


def set_affinity(cpus: set[int]) -> None:
    """Every thread of this process (Zenoh's runtime threads too) on ``cpus``; the processes it
    starts afterwards inherit it."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except OSError:
            pass  # a thread that just ended
