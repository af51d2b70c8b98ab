"""``omnirt characterize``: measure each wheel's motor, fit its model, derive the gains, and
write them into the robot file (docs/tuning.md).

Per direction, every selected wheel gets a quasistatic duty ramp and then duty steps, through
the slave's open-loop test (``wheel/<n>/test``, |duty| ≤ 0.5 and the wheel's duty_limit), while
the tool records the wheel's reports (at ``--report-hz`` for the run). ``omnirt.sysid`` fits
``duty = kS·sgn(ω) + kV·ω + kA·α`` per wheel from the reported positions and derives
``pid.kv``, ``pid.ks`` (the model) and ``pid.kp``, ``pid.ki`` (both closed-loop poles at the
``--bandwidth``). ``--lifted``: the wheels are off the ground, each turns alone (any subset with
``--wheel``). On the floor: every wheel at once in a spin in place, which loads each wheel alike
(its kA then includes its share of the chassis's inertia: that kA is what the loop drives).

Safe by default: duty bounded as above, a ramp ends at 90 % of the wheel's max_speed, a wheel
that does not move at duty 0.25 for half a second is stopped and reported as dead, a wheel whose
reports stop ends the run, and a wheel that turns against its duty is refused with "run
calibrate first". Like calibrate and wheel-test it takes the master's place (stop the master
first); it signs in as ``characterize``. Nothing is written without the diff and ``--yes`` or the
operator's yes (``--dry-run``: never). Exit 0 written or dry run shown, 1 a wheel refused or the
run failed, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import zenoh

from . import _tomledit as te
from . import messages as M
from ._args import add_robot, parse_with_robot
from ._edits import write_reviewed
from ._signals import stop_on_signals
from .calibrate import CalibrationError, Calibrator
from .config import ConfigError, RobotConfig, check_endpoint, load_robot
from .control import geometry_from_config
from .door import SessionError, open_tool
from .kinematics import ChassisSpeeds
from .sysid import Fit, FitRefused, Gains, Sample, check_bandwidth, fit_wheel, gains_for
from .timesource import ClockStalled, run_periods

__all__ = ["main", "Plan", "Characterizer", "spin_signs", "gains_edit"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
TEST_MS = 300  # each WheelTest lasts this long: the wheel stops on its own if the tool does
DEAD_DUTY = 0.25  # a wheel still at this duty after DEAD_S is dead (or its encoder is)
DEAD_S = 0.5


@dataclass(frozen=True)
class Plan:
    """The run's inputs: a ramp at ``ramp`` duty/s up to ``max_duty``, then a step to each of
    ``steps`` for ``step_s``, with ``rest_s`` at duty 0 between, in each direction."""
    ramp: float = 0.05
    max_duty: float = 0.5
    steps: tuple[float, ...] = (0.25, 0.45)
    step_s: float = 0.4
    rest_s: float = 0.4

    def phases(self) -> list[tuple[float, Callable[[float], float]]]:
        """(seconds, duty at t into the phase) in order, both directions."""
        def ramp(d: float) -> Callable[[float], float]:
            return lambda t: d * min(self.max_duty, self.ramp * t)

        def hold(v: float) -> Callable[[float], float]:
            return lambda t: v
        out: list[tuple[float, Callable[[float], float]]] = []
        for d in (1.0, -1.0):
            out += [(self.max_duty / self.ramp, ramp(d)), (self.rest_s, hold(0.0))]
            for s in self.steps:
                out += [(self.step_s, hold(d * s)), (self.rest_s, hold(0.0))]
        return out


def spin_signs(cfg: RobotConfig) -> dict[int, float]:
    """Each wheel's share of a spin in place (its speed for a unit yaw rate over the largest)."""
    speeds = geometry_from_config(cfg).to_wheel_speeds(ChassisSpeeds(0.0, 0.0, 1.0))
    top = max(abs(s) for s in speeds)
    return {w.number: s / top for w, s in zip(cfg.wheels, speeds)}


class Characterizer(Calibrator):
    """Drives the wheels open loop through their test message and records their reports."""

    def __init__(self, cfg: RobotConfig, session: zenoh.Session, stop: threading.Event) -> None:
        super().__init__(cfg, session, stop)
        self._pub_test = {w.number: session.declare_publisher(cfg.keys.wheel_test(w.number), express=True)
                          for w in cfg.wheels}
        self._rec: dict[int, list[M.WheelState]] = {}
        self._test_seq = time.time_ns() // 1_000_000  # newer than any earlier run's, which a slave remembers
        self.notes: dict[int, str] = {}  # wheel -> why it was stopped early
        # The full WheelStates alone (a board in a motor test sends them at its report rate): its
        # BoardStates' fast part comes from the board's own report, at other stamps.
        self._subs.append(session.declare_subscriber(cfg.keys.wheel_state("*"), self._on_full_state))

    def _on_full_state(self, sample: zenoh.Sample) -> None:
        try:
            msg = M.WheelState.decode(sample.payload.to_bytes())
        except M.DecodeError:
            return
        with self._lock:
            if msg.wheel in self._rec and str(sample.key_expr) == self.cfg.keys.wheel_state(msg.wheel):
                self._rec[msg.wheel].append(msg)

    def _test(self, duties: dict[int, float]) -> None:
        self._test_seq = (self._test_seq + 1) & 0xFFFFFFFF or 1
        for n, duty in duties.items():
            self._pub_test[n].put(M.WheelTest(seq=self._test_seq, duty=duty, duration_ms=TEST_MS).encode())

    def _speed(self, n: int, back_s: float) -> float | None:
        """The wheel's mean speed (rad/s) over its last ``back_s`` of reports; None: too few."""
        with self._lock:
            xs = self._rec[n]
            last = xs[-1] if xs else None
            first = next((x for x in reversed(xs) if last and last.stamp_ns - x.stamp_ns >= back_s * 1e9), None)
        if last is None or first is None:
            return None
        cpr = self.cfg.wheels[n - 1].counts_per_rev
        return (last.position - first.position) * 2 * math.pi / cpr / ((last.stamp_ns - first.stamp_ns) / 1e9)

    def run(self, wheels: dict[int, float], plan: Plan) -> dict[int, list[M.WheelState]]:
        """Every phase of ``plan`` on ``wheels`` (number -> share of the duty, signed); the
        reports each wheel sent meanwhile. Raises CalibrationError when reports stop."""
        with self._lock:
            self._rec = {n: [] for n in wheels}
        self.notes = {}
        period = 1_000_000_000 // self.cfg.rates.control_hz
        stopped: set[int] = set()
        for seconds, duty_of in plan.phases():
            t0: list[int] = []

            def act(now: int, duty_of: Callable[[float], float] = duty_of) -> None:
                if not t0:
                    t0.append(now)
                t = (now - t0[0]) / 1e9
                self._check(wheels, stopped, duty_of, t)
                self._test({n: 0.0 if n in stopped else share * duty_of(t) for n, share in wheels.items()})
            try:
                run_periods(self.clock, self.clock is self.sim_time, "characterize", period, int(seconds * 1e9),
                            act, self.stop)
            except ClockStalled as e:
                raise CalibrationError(str(e)) from None
            if self.stop.is_set():
                break
        self._test({n: 0.0 for n in wheels})
        with self._lock:
            return {n: list(xs) for n, xs in self._rec.items()}

    def _check(self, wheels: dict[int, float], stopped: set[int], duty_of: Callable[[float], float], t: float) -> None:
        """The run's guards, each period: a dead wheel, a wheel at its speed bound, lost reports."""
        for n, share in wheels.items():
            if n in stopped:
                continue
            w = self.cfg.wheels[n - 1]
            with self._lock:
                xs = self._rec[n]
                age = (xs[-1].stamp_ns if xs else None)
            if age is not None and self.clock is self.sim_time and self.clock.now_ns() - age > 0.2e9:
                raise CalibrationError(f"wheel {n} ({w.name}) stopped reporting: its link or board is down")
            v = self._speed(n, DEAD_S)
            if v is None:
                continue
            if abs(v) >= 0.9 * w.max_speed:
                stopped.add(n)
                self.notes[n] = f"stopped at 90 % of max_speed ({w.max_speed:g} rad/s)"
            elif abs(share * duty_of(t)) >= DEAD_DUTY and abs(v) < 0.05 and t >= DEAD_S:
                stopped.add(n)
                self.notes[n] = (f"did not move at duty {share * duty_of(t):+.2f}: a dead motor, its driver or "
                                 "its encoder (omnirt wheel-test --duty 0.3 says which)")


def samples(cfg: RobotConfig, n: int, states: list[M.WheelState]) -> list[Sample]:
    """The wheel's reports as the fit takes them: stamp (s), position (rad), applied duty."""
    cpr = cfg.wheels[n - 1].counts_per_rev
    xs = sorted({s.stamp_ns: s for s in states}.values(), key=lambda s: s.stamp_ns)  # a board's, once
    return [Sample(s.stamp_ns / 1e9, s.position * 2 * math.pi / cpr, s.duty) for s in xs if s.mode == M.MODE_TEST]


def gains_edit(text: str, g: Gains) -> str:
    """``text`` with [pid]'s kv, ks, kp, ki and speed_filter_hz set to ``g`` (layout kept)."""
    for key, value in (("kv", g.kv), ("ks", g.ks), ("kp", g.kp), ("ki", g.ki), ("speed_filter_hz", g.speed_filter_hz)):
        text = te.set_table_value(text, "pid", key, f"{value:.5g}" if "e" not in f"{value:.5g}" else f"{value:.6f}")
    return text


def _table(cfg: RobotConfig, fits: dict[int, Fit | str], lifted: bool) -> str:
    lines = [f"{'wheel':<16} {'kS duty':>9} {'kV duty/(rad/s)':>16} {'kA duty/(rad/s²)':>17} {'τ ms':>6} "
             f"{'R²':>7} {'resid rad/s':>11} {'rows':>5}  range"]
    for n, f in fits.items():
        name = f"{n} {cfg.wheels[n - 1].name}"
        if isinstance(f, str):
            lines.append(f"{name:<16} refused: {f}")
            continue
        lines.append(f"{name:<16} {f.ks:>9.5f} {f.kv:>16.6f} {f.ka:>17.3e} {f.time_constant_s * 1e3:>6.1f} "
                     f"{f.r2:>7.4f} {f.rms:>11.3f} {f.rows:>5}  |duty| ≤ {f.max_duty:.2f}, ≤ {f.max_speed:.1f} rad/s")
    lines.append("(lifted: each wheel alone)" if lifted else "(on the floor, a spin in place: kA includes the "
                 "wheel's share of the chassis)")
    return "\n".join(lines)


def _mean_fit(fits: list[Fit]) -> Fit:
    mean = statistics.fmean
    return replace(fits[0], ks=mean(f.ks for f in fits), kv=mean(f.kv for f in fits), ka=mean(f.ka for f in fits),
                   r2=min(f.r2 for f in fits), rows=sum(f.rows for f in fits))


RERUN_VIEWER = "rerun+http://127.0.0.1:9876/proxy"  # rerun's native viewer's default gRPC address


def _parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="omnirt characterize", description=(
        "Fit each wheel's motor model (kS, kV, kA) from an open-loop ramp and steps, derive the "
        "feed-forward and PI gains, and write them into the robot file. Run with the slaves (and "
        "simulator) up and the master stopped, after omnirt calibrate."))
    add_robot(ap, "robot config (TOML); the gains are written here")
    ap.add_argument("--connect", metavar="LOCATOR", help="join the robot's router here (default: the robot file's)")
    ap.add_argument("--wheel", type=int, action="append", metavar="N", help="with --lifted: only wheel N (repeatable)")
    ap.add_argument("--lifted", action="store_true", help="the wheels are off the ground (each measured alone); "
                    "without: on the floor, every wheel in a spin in place")
    ap.add_argument("--bandwidth", type=float, default=7.0, metavar="HZ",
                    help="closed-loop speed bandwidth the PI gains are placed for (default 7 Hz)")
    ap.add_argument("--max-duty", type=float, default=0.5, metavar="D", help="the ramp's top (default 0.5, the most a test takes)")
    ap.add_argument("--ramp", type=float, default=0.05, metavar="DUTY/S", help="quasistatic ramp rate (default 0.05 duty/s)")
    ap.add_argument("--report-hz", type=int, default=200, metavar="HZ", help="the wheels' report rate during the run (default 200)")
    ap.add_argument("--yes", action="store_true", help="write the gains without asking")
    ap.add_argument("--dry-run", action="store_true", help="measure and show the diff, never write")
    ap.add_argument("--plot", type=Path, metavar="FILE.png", help="also plot each wheel's data against its fitted model")
    ap.add_argument("--rerun", nargs="?", const=RERUN_VIEWER, metavar="URL|FILE.rrd",
                    help="and send the same series to a rerun viewer (default: the one on this machine, "
                         f"{RERUN_VIEWER}; `omnirt monitor` or `rerun` opens one) or to an .rrd file")
    ap.add_argument("--wait", type=float, default=20.0, metavar="S", help="wall s to wait for the wheels (default 20)")
    return parse_with_robot(ap, argv)


def main(argv: list[str] | None = None) -> int:
    args = _parse(sys.argv[1:] if argv is None else argv)
    prog = "omnirt characterize"
    try:
        cfg = load_robot(args.robot)
        if args.connect:
            check_endpoint(args.connect, "--connect")
        text = Path(args.robot).read_text(encoding="utf-8")
        te.get_table_value(text, "pid", "kv")
    except (ConfigError, te.TomlEditError, ValueError) as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return EXIT_USAGE
    numbers = [w.number for w in cfg.wheels]
    bad = [n for n in args.wheel or [] if n not in numbers]
    why = (f"--wheel: {cfg.path} has wheels {numbers[0]}..{numbers[-1]}, got {bad}" if bad else
           "--wheel needs --lifted: on the floor every wheel turns (a spin in place)" if args.wheel and not args.lifted else
           f"--max-duty must be in (0.1, 0.5], got {args.max_duty:g}" if not 0.1 < args.max_duty <= 0.5 else
           f"--ramp must be in [0.01, 0.5] duty/s, got {args.ramp:g}" if not 0.01 <= args.ramp <= 0.5 else
           f"--report-hz must be 50..1000, got {args.report_hz}" if not 50 <= args.report_hz <= 1000 else "")
    if why:
        print(f"{prog}: {why}", file=sys.stderr)
        return EXIT_USAGE
    try:
        check_bandwidth(args.bandwidth, cfg.rates.pid_hz)
    except ValueError as e:
        print(f"{prog}: --bandwidth: {e}", file=sys.stderr)
        return EXIT_USAGE
    shares = ({n: 1.0 for n in (args.wheel or numbers)} if args.lifted else spin_signs(cfg))
    plan = Plan(ramp=args.ramp, max_duty=min(args.max_duty, cfg.pid.duty_limit),
                steps=tuple(s for s in Plan().steps if s < min(args.max_duty, cfg.pid.duty_limit) + 1e-9))
    run_cfg = replace(cfg, boards=tuple(replace(b, report_hz=args.report_hz) for b in cfg.boards))
    with stop_on_signals() as stop:
        try:
            session = open_tool(cfg, "characterize", args.connect, prog)
        except SessionError as e:
            print(e, file=sys.stderr)
            return EXIT_USAGE if e.code == EXIT_USAGE else EXIT_FAILED
        with session:
            ch = Characterizer(cfg, session, stop)
            try:
                ch.wait_for_wheels(args.wait)
                ch.wait_for_truth(quiet_s=2.0, timeout_s=args.wait)
                ch.push_config(run_cfg, timeout_s=args.wait, hold=False)
                total = sum(s for s, _ in plan.phases())
                print(f"characterizing {cfg.name}: wheels {', '.join(map(str, shares))} "
                      f"{'lifted' if args.lifted else 'on the floor, spinning in place'}, "
                      f"{total:.0f} s of {'sim' if ch.clock is ch.sim_time else 'wall'} time", flush=True)
                record = ch.run(shares, plan)
            except CalibrationError as e:
                print(f"{prog}: {e}", file=sys.stderr)
                return EXIT_FAILED
            finally:
                ch.stop_wheels()
                try:
                    ch.push_config(cfg, timeout_s=0.0, wait=False)  # the file's report rate again
                except CalibrationError:
                    pass
                ch.close()
            if stop.is_set():
                print(f"{prog}: interrupted; nothing written", file=sys.stderr)
                return EXIT_FAILED
    fits: dict[int, Fit | str] = {}
    for n in shares:
        if n in ch.notes and "did not move" in ch.notes[n]:
            fits[n] = ch.notes[n]
            continue
        try:
            fits[n] = fit_wheel([samples(cfg, n, record[n])])
        except FitRefused as e:
            fits[n] = str(e)
    print(_table(cfg, fits, args.lifted))
    for n, note in ch.notes.items():
        if "did not move" not in note:
            print(f"  wheel {n}: {note}")
    good = [f for f in fits.values() if isinstance(f, Fit)]
    series = {n: samples(cfg, n, record[n]) for n in shares}
    if args.plot:
        from ._tuneplot import plot_fits
        plot_fits(args.plot, cfg, series, fits)
        print(f"plot: {args.plot}")
    if args.rerun:
        from ._tuneplot import rerun_fits
        rerun_fits(args.rerun, cfg, series, fits)
        print(f"rerun: the series sent to {args.rerun}")
    if len(good) != len(fits):
        print(f"{prog}: {len(fits) - len(good)} wheel(s) refused (above); nothing written", file=sys.stderr)
        return EXIT_FAILED
    fit = _mean_fit(good)
    spread = max(abs(f.kv / fit.kv - 1) for f in good)
    g = gains_for(fit, args.bandwidth, cfg.rates.pid_hz)
    print(f"\ngains for a {g.bandwidth_hz:g} Hz loop at pid_hz {cfg.rates.pid_hz} (one [pid] for every wheel: the "
          f"wheels' mean{'; their kV differ by up to %.0f %%' % (spread * 100) if spread > 0.05 else ''}):")
    print(f"  kv {g.kv:.5g}  ks {g.ks:.5g}  kp {g.kp:.5g}  ki {g.ki:.5g}  speed_filter_hz {g.speed_filter_hz:g}")
    print("  kV holds at the supply voltage of this run: on a battery, kV in duty units grows as the voltage "
          "sags (docs/tuning.md)")
    new = gains_edit(text, g)
    if new == text:
        print("the file already has these gains")
        return EXIT_OK
    written = write_reviewed(args.robot, text, new, prog, yes=args.yes, dry_run=args.dry_run, what="the gains")
    return EXIT_OK if written or args.dry_run else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
