"""A lossy IP link into a network namespace, in userspace: this kernel has neither ``sch_netem``
nor the ``gact`` action, so tc cannot drop packets at random.

Two TUN devices, one in the namespace (``ns_ip``) and one on the host (``host_ip``), joined by a
forwarder process (this file run as a script) that copies IP packets between them and drops each
with probability ``loss``, independently in both directions. TUN devices carry whole IP packets
with their checksums computed (no offloads), so what TCP sees is real packet loss: it retransmits,
backs off, and recovers when the loss goes.

The forwarder takes new loss values as lines on its stdin and answers each with
``loss P forwarded N dropped M``; it deletes the namespace when stdin closes or it is killed.
"""

from __future__ import annotations

import fcntl
import os
import random
import select
import signal
import struct
import subprocess
import sys
import threading
from types import FrameType

_TUNSETIFF = 0x400454CA
_IFF_TUN, _IFF_NO_PI = 0x0001, 0x1000


def _sh(*argv: str) -> None:
    r = subprocess.run(list(argv), capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({r.returncode}): {r.stderr.strip()}")


def _tun(name: str) -> int:
    fd = os.open("/dev/net/tun", os.O_RDWR)
    fcntl.ioctl(fd, _TUNSETIFF, struct.pack("16sH", name.encode(), _IFF_TUN | _IFF_NO_PI))
    return fd


class LossyLink:
    """The namespace ``ns`` reaches the host's ``host_ip`` over a link that drops ``loss`` of the
    packets each way. Same attributes as the network test's ``Netns``: ``ns``, ``host_ip``,
    ``ns_ip``."""

    def __init__(self, rto_min: str | None = None) -> None:
        """``rto_min`` (e.g. "20ms"): TCP's minimum retransmission timeout on the routes over the
        link, both ends (``ip route … rto_min``); None keeps the kernel's 200 ms."""
        self._rto_min = rto_min or ""
        tag = os.getpid() % 100000
        self.ns, self._tag = f"oml{tag}", tag
        sub = 10 + tag % 240
        self.host_ip, self.ns_ip = f"10.201.{sub}.1", f"10.201.{sub}.2"
        self._p: subprocess.Popen[str] | None = None

    def __enter__(self) -> "LossyLink":
        self._p = subprocess.Popen([sys.executable, __file__, self.ns, str(self._tag), self.host_ip, self.ns_ip,
                                    self._rto_min],
                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self._p.stdout is not None
        line = self._p.stdout.readline()
        if line.strip() != "ready":
            self.__exit__()
            raise AssertionError(f"lossy link did not come up: {line!r}")
        return self

    def set_loss(self, loss: float) -> tuple[int, int]:
        """Drop ``loss`` (0..1) of the packets from now on; returns (forwarded, dropped) so far."""
        assert self._p is not None and self._p.stdin is not None and self._p.stdout is not None
        self._p.stdin.write(f"{loss}\n")
        self._p.stdin.flush()
        words = self._p.stdout.readline().split()
        return int(words[3]), int(words[5])

    def __exit__(self, *exc: object) -> None:
        if self._p is not None:
            try:
                if self._p.stdin is not None:
                    self._p.stdin.close()
                self._p.wait(5)
            except subprocess.TimeoutExpired:
                self._p.kill()
                self._p.wait(5)
            self._p = None
        subprocess.run(["ip", "netns", "del", self.ns], capture_output=True, check=False)


def _serve(ns: str, tag: str, host_ip: str, ns_ip: str, rto_min: str) -> None:
    a, b = f"olA{tag}", f"olB{tag}"
    fa, fb = _tun(a), _tun(b)
    try:
        _sh("ip", "netns", "add", ns)
        _sh("ip", "link", "set", a, "netns", ns)  # the open fd stays attached to the moved device
        for cmd in (("ip", "addr", "add", ns_ip, "peer", host_ip, "dev", a), ("ip", "link", "set", a, "up"),
                    ("ip", "link", "set", "lo", "up")):
            _sh("ip", "netns", "exec", ns, *cmd)
        _sh("ip", "addr", "add", host_ip, "peer", ns_ip, "dev", b)
        _sh("ip", "link", "set", b, "up")
        if rto_min:
            _sh("ip", "route", "replace", ns_ip, "dev", b, "rto_min", rto_min)
            _sh("ip", "netns", "exec", ns, "ip", "route", "replace", host_ip, "dev", a, "rto_min", rto_min)
    except BaseException:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
        raise
    loss = 0.0
    counts = [0, 0]  # forwarded, dropped
    rng = random.Random(int(tag))
    lock = threading.Lock()

    def forward() -> None:
        peer = {fa: fb, fb: fa}
        while True:
            ready, _, _ = select.select([fa, fb], [], [])
            for f in ready:
                try:
                    pkt = os.read(f, 65536)
                except OSError:
                    return
                with lock:
                    drop = rng.random() < loss
                    counts[1 if drop else 0] += 1
                if not drop:
                    try:
                        os.write(peer[f], pkt)
                    except OSError:
                        pass  # the other side is not up (yet): the packet is lost, as on a wire

    def stop(_sig: int, _frame: FrameType | None) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop)
    threading.Thread(target=forward, daemon=True).start()
    print("ready", flush=True)
    try:
        for line in sys.stdin:
            with lock:
                loss = min(1.0, max(0.0, float(line)))
                fwd, dropped = counts
            print(f"loss {loss} forwarded {fwd} dropped {dropped}", flush=True)
    finally:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)


if __name__ == "__main__":
    _serve(*sys.argv[1:6])
