"""Turn changes in Status and WheelState into text-log events with a level (pure functions)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from .. import messages as m

__all__ = ["Event", "status_events", "wheel_events", "FAULT_NAMES", "fault_text"]

Event = tuple[str, str]  # (rerun TextLogLevel name: "ERROR" | "WARN" | "INFO" | "DEBUG", text)

# bit -> (name, level when it appears)
FAULT_NAMES: dict[int, tuple[str, str]] = {
    m.FAULT_WATCHDOG_RAMP: ("watchdog ramp (setpoint stale)", "WARN"),
    m.FAULT_WATCHDOG_DISABLE: ("watchdog disable (motor off)", "ERROR"),
    m.FAULT_ENCODER_STALL: ("encoder stall", "ERROR"),
    m.FAULT_CONFIG_REFUSED: ("config refused", "WARN"),
    m.FAULT_SETPOINT_RANGE: ("setpoint out of range", "WARN"),
    m.FAULT_HAL: ("hardware layer error", "ERROR"),
}
_STATE_NAMES = {
    m.STATUS_STARTING: ("starting", "INFO"),
    m.STATUS_RUNNING: ("running", "INFO"),
    m.STATUS_STOPPED: ("stopped (no command)", "INFO"),
    m.STATUS_FAULT: ("FAULT (a wheel lost or faulted)", "ERROR"),
}
_MODE_NAMES = {m.MODE_IDLE: "idle", m.MODE_RUNNING: "running", m.MODE_RAMPING: "ramping down", m.MODE_DISABLED: "disabled"}
_LEVEL_RANK = {"DEBUG": 0, "INFO": 1, "WARN": 2, "ERROR": 3}


def fault_text(bits: int) -> str:
    names = [name for bit, (name, _) in FAULT_NAMES.items() if bits & bit]
    unknown = bits & ~sum(FAULT_NAMES)
    if unknown:
        names.append(f"unknown 0x{unknown:x}")
    return ", ".join(names) if names else "none"


def _bits(mask: int, count: int) -> list[int]:
    """Wheel numbers (1-based) whose bit is set."""
    return [n for n in range(1, max(count, 16) + 1) if mask & (1 << (n - 1))]


def status_events(prev: m.Status | None, cur: m.Status, wheel_name: Callable[[int], str]) -> list[Event]:
    """Events for what changed from ``prev`` to ``cur``; ``prev`` None means everything is new."""
    out: list[Event] = []
    p = prev if prev is not None else m.Status(state=-1, wheels_healthy=0)
    if cur.state != p.state:
        name, level = _STATE_NAMES.get(cur.state, (f"unknown state {cur.state}", "WARN"))
        out.append((level, f"master {name}"))

    def diff(field: str, on: tuple[str, str], off: tuple[str, str] | None) -> None:
        a, b = getattr(p, field), getattr(cur, field)
        for n in _bits(b & ~a, cur.wheel_count):
            out.append((on[0], f"wheel {wheel_name(n)} {on[1]}"))
        if off is not None and prev is not None:
            for n in _bits(a & ~b, cur.wheel_count):
                out.append((off[0], f"wheel {wheel_name(n)} {off[1]}"))

    diff("wheels_lost", ("ERROR", "lost (state stopped arriving)"), ("INFO", "back"))
    diff("wheels_faulted", ("ERROR", "faulted"), ("INFO", "fault cleared"))
    diff("wheels_config_refused", ("WARN", "refused its config"), ("INFO", "config accepted"))
    if prev is not None:
        if cur.loop_overruns > prev.loop_overruns:
            out.append(("WARN", f"control loop overran {cur.loop_overruns - prev.loop_overruns}x (total {cur.loop_overruns})"))
        if cur.rx_rejected > prev.rx_rejected:
            out.append(("WARN", f"master rejected {cur.rx_rejected - prev.rx_rejected} invalid messages (total {cur.rx_rejected})"))
        if cur.cmd_source != prev.cmd_source:
            src = {0: "none", 1: "twist", 2: "polar", 3: "trajectory"}.get(cur.cmd_source, str(cur.cmd_source))
            out.append(("INFO", f"command source: {src}"))
    return out


def wheel_events(prev: m.WheelState | None, cur: m.WheelState) -> list[Event]:
    """Fault bits that appeared or cleared, mode changes and config refusals of one wheel."""
    out: list[Event] = []
    pf = prev.faults if prev is not None else 0
    new, gone = cur.faults & ~pf, pf & ~cur.faults
    if new:
        level = max((FAULT_NAMES.get(b, ("", "WARN"))[1] for b in _set_bits(new)), key=_LEVEL_RANK.__getitem__)
        out.append((level, f"fault: {fault_text(new)} (faults now: {fault_text(cur.faults)})"))
    if gone:
        out.append(("INFO", f"fault cleared: {fault_text(gone)} (faults now: {fault_text(cur.faults)})"))
    if prev is None or cur.mode != prev.mode:
        level = "WARN" if cur.mode in (m.MODE_RAMPING, m.MODE_DISABLED) and prev is not None else "INFO"
        was = "" if prev is None else f"{_MODE_NAMES.get(prev.mode, str(prev.mode))} -> "
        out.append((level, f"mode {was}{_MODE_NAMES.get(cur.mode, str(cur.mode))}"))
    if cur.config_refused_id and (prev is None or cur.config_refused_id != prev.config_refused_id):
        out.append(("WARN", f"refused config id {cur.config_refused_id} (error {cur.config_error}); running id {cur.config_id}"))
    if prev is not None and cur.config_id != prev.config_id:
        out.append(("INFO", f"config id {prev.config_id} -> {cur.config_id}"))
    return out


def _set_bits(mask: int) -> Sequence[int]:
    return [1 << i for i in range(16) if mask & (1 << i)]
