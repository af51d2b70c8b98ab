"""Monitor: a Zenoh subscriber feeding a logging thread that writes one rerun recording."""

from __future__ import annotations

import queue
import re
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Union

import numpy as np
import numpy.typing as npt
import rerun as rr
import zenoh

from ..config import RobotConfig
from ..security import credentials
from ._blueprint import blueprint
from ._geometry import RobotShape, default_shape, shape_from_config
from ._rrd import optimize_rrd
from ._logger import RerunLogger
from ._source import KINDS, Backlog, Item, Source, open_session

__all__ = ["Monitor", "MonitorStats", "Sink", "record"]

_LOCATOR = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/")

# What a recording goes to: rerun sinks (rr.FileSink, rr.GrpcSink, rr.GrpcServerSink, ...);
# an empty sequence disables rerun (the benchmark's baseline: same work up to the SDK call).
Sink = Union[rr.FileSink, rr.GrpcSink, rr.GrpcServerSink]


@dataclass
class MonitorStats:
    received: dict[str, int] = field(default_factory=dict)  # per kind, including bad ones
    bad: dict[str, int] = field(default_factory=dict)  # payloads dropped as undecodable, per kind
    logged: int = 0  # high-rate samples handed to rerun
    batches: int = 0
    max_queue: int = 0  # deepest backlog seen by the logging thread
    dropped_behind: int = 0  # samples dropped because the backlog was full (the monitor fell behind)
    queue_depth: int = 0


class Monitor:
    """Watch one robot over Zenoh and log it to rerun.

    ``robot`` is a loaded config (geometry, wheel count, prefix and endpoint come from it) or a
    robot name, then ``endpoint`` is required and the geometry is a placeholder with ``wheels``
    wheels. ``session``: subscribe on a Zenoh session the caller owns (it is not closed by
    ``stop()``); a locator given as the second argument (``Monitor(cfg, "tcp/h:p")``) is taken
    as the endpoint. ``flush_s`` is the logging thread's batch period (lag vs CPU and file size: see
    docs/monitor.md). ``start(sinks)`` connects (retrying until ``stop()``) and starts the logging thread;
    ``stop()`` closes the session, drains the queue and flushes the recording.
    """

    def __init__(
        self,
        robot: RobotConfig | str,
        prefix: str | None = None,
        endpoint: str | None = None,
        *,
        wheels: int = 4,
        flush_s: float = 0.02,
        draw_hz: float = 20.0,
        application_id: str = "omnirt",
        recording_id: str | None = None,
        session: zenoh.Session | None = None,
    ) -> None:
        if prefix is not None and _LOCATOR.match(prefix) and endpoint is None:
            prefix, endpoint = None, prefix  # Monitor(cfg, "tcp/host:port"): an endpoint, not a prefix
        self._own_session = session is None
        if isinstance(robot, RobotConfig):
            self.robot = robot.name
            self.prefix = prefix or robot.prefix
            self.endpoint = endpoint or robot.zenoh.slave_endpoint()
            self.shape: RobotShape = shape_from_config(robot)
            self._creds = credentials(robot, "monitor") if session is None else None
        else:
            self._creds = None
            if endpoint is None and session is None:
                raise ValueError("Monitor: an endpoint (or a session) is needed when the robot is given by name")
            self.robot, self.prefix, self.endpoint = robot, prefix or "omni", endpoint or "(caller's session)"
            self.shape = default_shape(wheels)
        self.flush_s = flush_s
        self._draw_hz = draw_hz
        self._app_id = application_id
        self._recording_id = recording_id
        self._queue = Backlog()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._session: zenoh.Session | None = session
        self._source: Source | None = None
        self._logger: RerunLogger | None = None
        self.rec: rr.RecordingStream | None = None
        self._stats = MonitorStats(received=dict.fromkeys(KINDS, 0), bad=dict.fromkeys(KINDS, 0))
        self._stats_lock = threading.Lock()
        self.optimize_on_stop: list[str] = []  # .rrd files to optimise once the recording is closed

    def blueprint(self) -> rr.blueprint.Blueprint:
        return blueprint(self.shape, self.robot)

    def start(self, sinks: Sequence[Sink] | Sink, *, rec: rr.RecordingStream | None = None) -> bool:
        """Connect and start logging to ``sinks``; False if ``stop()`` came before a router answered.

        Pass ``rec`` to log into a recording stream the caller already set up (sinks then ignored).
        """
        sink_list: list[Sink] = list(sinks) if isinstance(sinks, Sequence) else [sinks]
        if rec is None and sink_list:
            rec = rr.RecordingStream(self._app_id, recording_id=self._recording_id)
            rec.set_sinks(*sink_list, default_blueprint=self.blueprint())
        if rec is not None:
            rec.set_log_time_enabled(False)  # robot_time is the only timeline: recordings line up
            rec.set_log_tick_enabled(False)
            rec.send_recording_name(f"{self.prefix}/{self.robot}")
        self.rec = rec  # None: rerun disabled (the benchmark's baseline)
        self._logger = RerunLogger(rec, self.shape, draw_hz=self._draw_hz)
        session = self._session
        if session is None:
            session = open_session(self.endpoint, self._stop, lambda s: print(f"omnirt monitor: {s}", file=sys.stderr),
                                   self._creds)
            if session is None:
                return False
            self._session = session
        self._source = Source(session, self.prefix, self.robot, self._queue)
        self._thread = threading.Thread(target=self._run, name="omnirt-monitor-log", daemon=True)
        self._thread.start()
        return True

    def start_save(self, path: str) -> bool:
        """``start([rr.FileSink(path)])``: record to an .rrd file (optimised at ``stop``)."""
        self.optimize_on_stop.append(path)
        return self.start([rr.FileSink(path)])

    def _drain(self, cap: int = 50_000) -> list[Item]:
        items: list[Item] = []
        try:
            while len(items) < cap:
                items.append(self._queue.get_nowait())
        except queue.Empty:
            pass
        return items

    def _run(self) -> None:
        assert self._logger is not None
        next_flush = time.monotonic()
        next_stats = next_flush + 1.0
        last_counts: dict[str, int] = {}
        last_stats_t = time.monotonic()
        last_bad = 0
        last_dropped = 0
        while True:
            stopping = self._stop.wait(max(0.0, next_flush - time.monotonic()))
            next_flush = time.monotonic() + self.flush_s
            items = self._drain()
            depth = len(items)
            if items:
                self._logger.process(items)
            with self._stats_lock:
                self._stats.batches += 1
                self._stats.max_queue = max(self._stats.max_queue, depth)
                self._stats.logged = self._logger.logged
            now = time.monotonic()
            done = stopping and self._queue.empty()
            if (now >= next_stats or done) and self._source is not None:
                received, bad = self._source.counts()
                dt = now - last_stats_t
                rates = {k: (v - last_counts.get(k, 0)) / max(dt, 1e-3) for k, v in received.items() if v}
                self._logger.monitor_stats(received, bad, rates, self._queue.qsize())
                nbad = sum(bad.values())
                if self._queue.dropped > last_dropped:
                    self._logger.warn_monitor(f"behind: dropped the {self._queue.dropped - last_dropped} oldest "
                                              f"samples waiting to be logged (totals: {self._queue.dropped})")
                    last_dropped = self._queue.dropped
                if nbad > last_bad:
                    detail = ", ".join(f"{k} {v}" for k, v in bad.items() if v)
                    self._logger.warn_monitor(f"dropped {nbad - last_bad} bad payloads (totals: {detail})")
                    last_bad = nbad
                last_counts, last_stats_t, next_stats = received, now, now + 1.0
            if done:
                self._logger.finish()
                return

    def stats(self) -> MonitorStats:
        with self._stats_lock:
            s = MonitorStats(logged=self._stats.logged, batches=self._stats.batches, max_queue=self._stats.max_queue)
        if self._source is not None:
            s.received, s.bad = self._source.counts()
        s.queue_depth = self._queue.qsize()
        s.dropped_behind = self._queue.dropped
        return s

    def take_lags(self) -> npt.NDArray[np.int64]:
        """Lag (ns) between each high-rate sample's stamp and its hand-over to rerun, since the last call.

        Only meaningful when the publisher stamps with the wall clock (``time.time_ns()``)."""
        if self._logger is None:
            return np.zeros(0, dtype=np.int64)
        return self._logger.take_lags()

    def _settle(self, source: Source, quiet_s: float = 0.05, limit_s: float = 0.5) -> None:
        """Let messages already in flight arrive: wait until nothing new came for ``quiet_s``."""
        deadline = time.monotonic() + limit_s
        last = sum(source.counts()[0].values())
        while time.monotonic() < deadline:
            time.sleep(quiet_s)
            now = sum(source.counts()[0].values())
            if now == last:
                return
            last = now

    def stop(self) -> None:
        """Stop subscribing, log what is queued, flush and close the recording. Idempotent."""
        if self._source is not None:
            self._settle(self._source)
            self._source.close()
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._session is not None and self._own_session:
            self._session.close()  # type: ignore[no-untyped-call]
        self._session = None
        if self.rec is not None:
            self.rec.flush()
            self.rec.disconnect()
            self.rec = None
        for path in self.optimize_on_stop:
            sizes = optimize_rrd(path)
            if sizes is not None:
                print(f"omnirt monitor: {path}: {sizes[0] / 1e6:.1f} MB -> {sizes[1] / 1e6:.1f} MB (rerun rrd optimize)",
                      file=sys.stderr)
        self.optimize_on_stop = []


def record(robot: RobotConfig | str, save_path: str, stop_event: threading.Event, *, prefix: str | None = None, endpoint: str | None = None) -> MonitorStats:
    """Record ``robot`` to ``save_path`` (.rrd) until ``stop_event`` is set; returns the counters.

    For ``omnirt drive`` / the main job: run it on a thread next to the work and set the event after.
    """
    mon = Monitor(robot, prefix, endpoint)

    def relay() -> None:  # a stop during a connect that still waits for a router
        stop_event.wait()
        mon._stop.set()

    threading.Thread(target=relay, daemon=True).start()
    try:
        if mon.start_save(save_path):
            stop_event.wait()
    finally:
        mon.stop()
    return mon.stats()
