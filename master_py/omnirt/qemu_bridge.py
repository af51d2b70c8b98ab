"""``omnirt qemu-bridge``: the wheels of a firmware image running in QEMU, joined to the simulator.

QEMU's netduinoplus2 has no encoder mode, PWM or GPIO, so the QEMU board's wheel HAL
(slave_c/hal/stm32f4/om_hal_qemu.c) sends each slot's drive over a second USART and takes its
encoder count back. This bridge is the host end of that USART (QEMU's unix-socket chardev): it
publishes every drive as the wheel's SimDrive and sends the newest SimEncoder count of every
slot at ``--rate`` (QEMU hands a guest USART about 10-15 kB/s: four wheels at 200 Hz are 6.4 kB/s).
It reconnects whenever QEMU restarts. Realtime simulator only: a lockstep tick cannot wait on
an emulated UART.

Frames (little-endian, 8 bytes, sync byte and XOR check; a bad frame is dropped and counted):
  guest -> host  0xA5 slot duty:i16(x32767) enabled:u8 seq:u8 0x00 xor
  host -> guest  0x5A slot count:u32 0x00 xor
"""

from __future__ import annotations

import argparse
import logging
import socket
import struct
import sys
import threading
import time

import zenoh

from . import messages as M
from ._signals import stop_on_signals
from .config import ConfigError, load_robot
from .zconf import client_config

__all__ = ["main", "encode_count", "decode_drive", "FrameReader"]

log = logging.getLogger("omnirt.qemu_bridge")

SYNC_DRIVE = 0xA5
SYNC_COUNT = 0x5A
FRAME = 8


def _xor(b: bytes) -> int:
    x = 0
    for c in b:
        x ^= c
    return x


def encode_count(slot: int, count: int) -> bytes:
    body = struct.pack("<BBIB", SYNC_COUNT, slot, count & 0xFFFFFFFF, 0)
    return body + bytes([_xor(body)])


def decode_drive(frame: bytes) -> tuple[int, float, bool] | None:
    """(slot, duty, enabled) of a whole drive frame, or None when it is not a good one."""
    if len(frame) != FRAME or frame[0] != SYNC_DRIVE or _xor(frame[:-1]) != frame[-1] or frame[4] > 1:
        return None
    slot, duty, enabled = struct.unpack_from("<BhB", frame, 1)
    return slot, max(-1.0, min(1.0, duty / 32767.0)), bool(enabled)


class FrameReader:
    """Cuts the guest's byte stream into drive frames, resynchronising on the sync byte."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.bad = 0

    def feed(self, data: bytes) -> list[tuple[int, float, bool]]:
        self.buf += data
        out: list[tuple[int, float, bool]] = []
        while True:
            i = self.buf.find(SYNC_DRIVE)
            if i < 0:
                self.buf.clear()
                return out
            del self.buf[:i]
            if len(self.buf) < FRAME:
                return out
            d = decode_drive(bytes(self.buf[:FRAME]))
            if d is None:
                self.bad += 1
                del self.buf[:1]
                continue
            out.append(d)
            del self.buf[:FRAME]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="omnirt qemu-bridge", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", required=True, metavar="FILE", help="robot file (TOML)")
    ap.add_argument("--board", required=True, help="the [[boards]] name the image was built for")
    ap.add_argument("--socket", required=True, help="QEMU's chardev socket of the sim USART (USART2)")
    ap.add_argument("--connect", help="router to join (default: the robot file's)")
    ap.add_argument("--rate", type=float, default=200.0, help="encoder frames per wheel per second (default 200)")
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s qemu-bridge %(levelname)s %(message)s")
    try:
        cfg = load_robot(args.robot)
    except ConfigError as e:
        print(f"omnirt qemu-bridge: {e}", file=sys.stderr)
        return 2
    board = next((b for b in cfg.boards if b.name == args.board), None)
    if board is None:
        print(f"omnirt qemu-bridge: {cfg.path}: no [[boards]] named {args.board!r} "
              f"(there are: {', '.join(b.name for b in cfg.boards)})", file=sys.stderr)
        return 2
    if not 10.0 <= args.rate <= 2000.0:
        print("omnirt qemu-bridge: --rate must be 10..2000 frames per second", file=sys.stderr)
        return 2
    wheels = board.wheels
    counts = [0] * len(wheels)
    ticks = [0] * len(wheels)
    have = [False] * len(wheels)
    lock = threading.Lock()
    connect = args.connect or cfg.zenoh.slave_endpoint()
    with stop_on_signals() as stop:
        session = zenoh.open(client_config(connect, 30.0))
        subs = []
        pubs = [session.declare_publisher(cfg.key("sim", "wheel", n, "drive")) for n in wheels]

        def on_encoder(slot: int):  # type: ignore[no-untyped-def]
            def cb(sample: zenoh.Sample) -> None:
                try:
                    e = M.SimEncoder.decode(sample.payload.to_bytes())
                except M.DecodeError:
                    return
                if e.wheel != wheels[slot]:
                    return
                with lock:
                    counts[slot], ticks[slot], have[slot] = e.count, e.tick, True
            return cb

        for i, n in enumerate(wheels):
            subs.append(session.declare_subscriber(cfg.key("sim", "wheel", n, "encoder"), on_encoder(i)))
        reader = FrameReader()
        drives = 0
        log.info("board %s (wheels %s) on %s, %.0f encoder frames/s per wheel, router %s",
                 board.name, ",".join(map(str, wheels)), args.socket, args.rate, connect)
        try:
            while not stop.is_set():
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                try:
                    s.connect(args.socket)
                except OSError:
                    s.close()
                    stop.wait(0.05)  # QEMU not up (yet)
                    continue
                log.info("QEMU's sim USART connected")
                s.settimeout(0.0)
                period = 1.0 / args.rate
                nxt = time.monotonic()
                try:
                    while not stop.is_set():
                        now = time.monotonic()
                        if now >= nxt:
                            with lock:
                                frames = b"".join(encode_count(i, counts[i]) for i in range(len(wheels)) if have[i])
                            if frames:
                                s.sendall(frames)
                            nxt = max(nxt + period, now)
                        try:
                            data = s.recv(4096)
                            if not data:
                                break
                        except BlockingIOError:
                            data = b""
                        for slot, duty, enabled in reader.feed(data):
                            if slot >= len(wheels):
                                reader.bad += 1
                                continue
                            with lock:
                                tick = ticks[slot]
                            pubs[slot].put(M.SimDrive(wheel=wheels[slot], tick=tick, duty=duty,
                                                      enabled=1 if enabled else 0).encode())
                            drives += 1
                        if not data:
                            stop.wait(min(0.001, max(0.0, nxt - time.monotonic())))
                except OSError as e:
                    log.warning("QEMU's sim USART: %s", e)
                finally:
                    s.close()
                log.info("QEMU's sim USART closed (%d drives, %d bad frames so far)", drives, reader.bad)
        finally:
            for x in subs:
                x.undeclare()  # type: ignore[no-untyped-call]
            session.close()  # type: ignore[no-untyped-call]
    return 0


if __name__ == "__main__":
    sys.exit(main())
