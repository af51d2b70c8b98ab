"""CPU placement for the benches: a lockstep set measured with every process on one CPU."""

from __future__ import annotations

import os

__all__ = ["set_affinity"]


def set_affinity(cpus: set[int]) -> None:
    """Every thread of this process (Zenoh's runtime threads too) on ``cpus``; the processes it
    starts afterwards inherit it."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except OSError:
            pass  # a thread that just ended
