"""MCU slave firmware for one wheel: build it with the wheel's settings baked in (via
slave_c/firmware/build-firmware), measure it, and say how to flash it."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from ..config import RobotConfig, load_robot
from ._paths import Tools, repo_root
from ._plan import parse_endpoint

__all__ = ["FirmwareError", "FirmwareResult", "BOARDS", "build_firmware", "flash_commands"]

_WILDCARD_HOSTS = ("0.0.0.0", "::")


class FirmwareError(RuntimeError):
    """The wheel cannot get firmware, or the build failed."""


@dataclass(frozen=True)
class Board:
    flash_base: int
    openocd_target: str
    openocd_interface: str = "interface/stlink.cfg"


BOARDS: dict[str, Board] = {
    "stm32f4": Board(flash_base=0x0800_0000, openocd_target="target/stm32f4x.cfg"),
}


@dataclass(frozen=True)
class FirmwareResult:
    elf: Path | None
    bin: Path | None
    sizes: dict[str, int]  # text, data, bss (bytes; from arm-none-eabi-size), bin
    flash: tuple[str, ...]
    output: str  # what build-firmware printed


def flash_commands(board: str, bin_path: Path | None, elf_path: Path | None) -> tuple[str, ...]:
    b = BOARDS.get(board)
    if b is None:
        return (f"(no flashing recipe for board {board!r}; use the board's vendor tool)",)
    out = []
    if bin_path is not None:
        out.append(f"st-flash --reset write {bin_path} 0x{b.flash_base:08x}")
    if elf_path is not None:
        out.append(f'openocd -f {b.openocd_interface} -f {b.openocd_target} '
                   f'-c "program {elf_path} verify reset exit"')
    return tuple(out)


def _sizes(elf: Path | None, binf: Path | None) -> dict[str, int]:
    sizes: dict[str, int] = {}
    tool = shutil.which("arm-none-eabi-size")
    if elf is not None and tool:
        r = subprocess.run([tool, str(elf)], capture_output=True, text=True, check=False)
        rows = r.stdout.strip().splitlines()
        if r.returncode == 0 and len(rows) >= 2:
            head, vals = rows[0].split(), rows[1].split()
            for k, v in zip(head, vals):
                if k in ("text", "data", "bss") and v.isdigit():
                    sizes[k] = int(v)
    if binf is not None:
        sizes["bin"] = binf.stat().st_size
    return sizes


def _pick(out: Path, suffix: str, robot: str, wheel: int) -> Path | None:
    named = out / f"omnirt-fw-{robot}-w{wheel}{suffix}"  # build-firmware's naming
    if named.is_file():
        return named
    found = sorted(out.glob(f"*{suffix}"), key=lambda p: p.stat().st_mtime, reverse=True)
    exact = [p for p in found if re.search(rf"(^|\D){wheel}(\D|$)", p.stem)]
    best = exact or found
    return best[0] if best else None


def build_firmware(cfg_path: Path | str, wheel: int, out_dir: Path | str | None = None,
                   endpoint: str | None = None, force: bool = False,
                   tools: Tools | None = None, lwip: Path | str | None = None) -> FirmwareResult:
    """Build wheel ``wheel``'s firmware with its robot name, wheel number, key prefix, router
    endpoint, PID rate and encoder width baked in. endpoint: the router address the board
    connects to (default: the config's; a wildcard listen address needs this). lwip: the lwIP
    tree for a real network stack (default ``$OMNIRT_LWIP``; without it the stub build).
    Raises ConfigError, FirmwareError."""
    cfg: RobotConfig = load_robot(cfg_path)
    tools = tools or Tools.default()
    if not 1 <= wheel <= len(cfg.wheels):
        raise FirmwareError(f"--wheel: {cfg.path} has wheels 1..{len(cfg.wheels)}, got {wheel}")
    w = cfg.wheels[wheel - 1]
    if w.host != "mcu" and not force:
        raise FirmwareError(f"{cfg.path}: wheels[{wheel - 1}].host is {w.host!r}: wheel {wheel} ({w.name}) "
                            "runs as a Linux slave, not firmware (set host = \"mcu\", or --force)")
    ep = endpoint or cfg.zenoh.slave_endpoint()
    host, _ = parse_endpoint(ep, "--endpoint" if endpoint else "zenoh endpoint")
    if host in _WILDCARD_HOSTS:
        raise FirmwareError(f"{cfg.path}: the router endpoint {ep} is a wildcard address the board cannot "
                            "connect to; give --endpoint tcp/<address of the router seen from the board>:PORT")
    if w.port not in BOARDS and not force:
        raise FirmwareError(f"{cfg.path}: wheels[{wheel - 1}].board {w.port!r} has no port "
                            f"(available: {', '.join(BOARDS)})")
    script = tools.build_firmware
    if not (script.is_file() and os.access(script, os.X_OK)):
        raise FirmwareError(f"{script} is not there yet: the MCU port (slave_c/firmware) is not part of "
                            "this checkout, so no firmware can be built")
    out = Path(out_dir) if out_dir is not None else repo_root() / "build-firmware" / cfg.name / f"wheel-{wheel}"
    out.mkdir(parents=True, exist_ok=True)
    argv = [str(script), "--robot", cfg.name, "--wheel", str(wheel), "--endpoint", ep, "--out", str(out),
            "--prefix", cfg.prefix, "--pid-hz", str(cfg.rates.pid_hz), "--encoder-bits", str(w.encoder_bits)]
    lwip = lwip if lwip is not None else os.environ.get("OMNIRT_LWIP")
    if lwip:
        argv += ["--lwip", str(lwip)]
    r = subprocess.run(argv, capture_output=True, text=True, check=False)
    text = (r.stdout + r.stderr).strip()
    if r.returncode != 0:
        raise FirmwareError(f"{' '.join(argv)} failed (exit {r.returncode}):\n{text}")
    elf, binf = _pick(out, ".elf", cfg.name, wheel), _pick(out, ".bin", cfg.name, wheel)
    if elf is None and binf is None:
        raise FirmwareError(f"build-firmware succeeded but left no .elf or .bin in {out}:\n{text}")
    return FirmwareResult(elf, binf, _sizes(elf, binf), flash_commands(w.port, binf, elf), text)
