"""A TCP proxy that delays every byte by a settable time, both ways, order kept.

Stands in for ``tc netem delay`` (not in this kernel): a process that connects to the proxy sees
its peer ``delay_s`` further away. Changing ``delay_s`` applies to bytes already queued too, so
setting it back to 0 flushes them at once, as a link whose latency recovers would.
"""

from __future__ import annotations

import collections
import socket
import threading
import time

__all__ = ["DelayProxy"]


class _Pump:
    """One direction: a reader queues (arrival time, bytes); a writer sends each when it is due."""

    def __init__(self, proxy: "DelayProxy", src: socket.socket, dst: socket.socket) -> None:
        self._proxy, self._src, self._dst = proxy, src, dst
        self._q: collections.deque[tuple[float, bytes]] = collections.deque()
        self._closed = False
        self.threads = [threading.Thread(target=self._read, daemon=True),
                        threading.Thread(target=self._write, daemon=True)]
        for t in self.threads:
            t.start()

    def _read(self) -> None:
        while True:
            try:
                data = self._src.recv(65536)
            except OSError:
                data = b""
            with self._proxy.cond:
                if not data:
                    self._closed = True
                    self._proxy.cond.notify_all()
                    return
                self._q.append((time.monotonic(), data))
                self._proxy.cond.notify_all()

    def _write(self) -> None:
        cond = self._proxy.cond
        while True:
            with cond:
                while True:
                    if self._proxy.stopping or (self._closed and not self._q):
                        self._dst_shutdown()
                        return
                    if self._q:
                        due = self._q[0][0] + self._proxy.delay_s - time.monotonic()
                        if due <= 0:
                            data = self._q.popleft()[1]
                            break
                        cond.wait(due)  # until it is due, or the delay changes
                    else:
                        cond.wait()
            try:
                self._dst.sendall(data)
            except OSError:
                return

    def _dst_shutdown(self) -> None:
        try:
            self._dst.shutdown(socket.SHUT_WR)
        except OSError:
            pass


class DelayProxy:
    """Listens on 127.0.0.1:``port``; each connection is joined to ``target`` through two pumps."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.cond = threading.Condition()
        self.delay_s = 0.0
        self.stopping = False
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(0.2)
        self.port = int(self._listener.getsockname()[1])
        self._socks: list[socket.socket] = []
        self._pumps: list[_Pump] = []
        self._acceptor = threading.Thread(target=self._accept, daemon=True)
        self._acceptor.start()

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def set_delay(self, seconds: float) -> None:
        with self.cond:
            self.delay_s = seconds
            self.cond.notify_all()

    def _accept(self) -> None:
        while not self.stopping:
            try:
                down, _ = self._listener.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            try:
                up = socket.create_connection(self.target, timeout=5)
            except OSError:
                down.close()
                continue
            for s in (down, up):
                s.settimeout(None)
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self.cond:
                self._socks += [down, up]
                self._pumps += [_Pump(self, down, up), _Pump(self, up, down)]

    def close(self) -> None:
        with self.cond:
            self.stopping = True
            self.cond.notify_all()
        self._listener.close()
        self._acceptor.join(5)
        for s in self._socks:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()
        for p in self._pumps:
            for t in p.threads:
                t.join(5)

    def __enter__(self) -> "DelayProxy":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
