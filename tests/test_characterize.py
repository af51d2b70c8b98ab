"""omnirt characterize (docs/tuning.md): the fit against the simulator's motor, whose constants are
known (sim/omnisim/_motor.py), and the command end to end on the simulated robot.

The analytical model of a lifted wheel, in duty units, from the wheel-side constants:
kV = (ke + R·b/kt)/V, kS = R·c/(kt·V), kA = J·R/(kt·V). On the floor in a spin in place each of
N wheels at distance L from the centre (drive direction tangential, radius r) also turns its
share of the chassis: J_eff = J + I_z·r²/(N·L²)."""

from __future__ import annotations

import math
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest

from conftest import OMNIRT, ROOT
from omnirt import _tomledit as te
from omnirt.characterize import Plan, gains_edit, spin_signs
from omnirt.config import RobotConfig, load_robot
from omnirt.sysid import Fit, FitRefused, Sample, fit_wheel, gains_for
from omnisim._motor import MotorModel
from omnisim._world import World

SEED = ROOT / "deploy" / "robots" / "seed-sim.toml"
# A second motor, unlike the seed's in every constant: 24 V, a higher-resistance motor on a
# 10:1 gear with more friction, a heavier wheel (written into a copy of the seed file); its
# time constant (33 ms) is more than twice the seed's (14 ms).
OTHER_MOTOR = {"voltage": "24.0", "resistance": "3.0", "kt": "0.03", "ke": "0.03", "gear": "10.0",
               "rotor_inertia": "5.0e-6", "wheel_inertia": "5.0e-4", "viscous": "2.0e-6", "coulomb": "0.003"}


def analytical(cfg: RobotConfig, extra_inertia: float = 0.0) -> tuple[float, float, float]:
    """(kS, kV, kA) of the simulator's motor for ``cfg`` (wheel side)."""
    m = MotorModel.from_config(cfg.motor)
    kvolt = m.kt * m.voltage
    return (m.resistance * m.coulomb / kvolt, (m.ke + m.resistance * m.viscous / m.kt) / m.voltage,
            (m.inertia + extra_inertia) * m.resistance / kvolt)


def other_motor_robot(tmp: Path) -> Path:
    text = SEED.read_text(encoding="utf-8")
    for k, v in OTHER_MOTOR.items():
        text = te.set_table_value(text, "motor", k, v)
    path = tmp / "other-motor.toml"
    path.write_text(text, encoding="utf-8")
    return path


def run_world(cfg: RobotConfig, shares: dict[int, float], plan: Plan, lifted: bool,
              report_hz: int = 200) -> dict[int, list[Sample]]:
    """The run characterize makes, on the simulator's world in this process: the plan's duty at
    each control period, the wheels' encoder counts at each report (quantised, with the file's
    encoder noise)."""
    w = World.from_config(cfg, lifted=lifted)
    per_tick = round(1.0 / w.dt)
    control, report = per_tick // cfg.rates.control_hz, per_tick // report_hz
    out: dict[int, list[Sample]] = {n: [] for n in shares}
    duty = {n: 0.0 for n in shares}
    for seconds, duty_of in plan.phases():
        for k in range(round(seconds * per_tick)):
            if k % control == 0:
                duty = {n: s * duty_of(k / per_tick) for n, s in shares.items()}
                for n, d in duty.items():
                    w.set_duty(n, d)
            w.step()
            if w.tick % report == 0:
                for n in shares:
                    cpr = cfg.wheels[n - 1].counts_per_rev
                    out[n].append(Sample(w.time, w.encoder_count(n) * 2 * math.pi / cpr, duty[n]))
    return out


def _errors(fit: Fit, truth: tuple[float, float, float]) -> tuple[float, float, float]:
    return tuple(abs(got / want - 1) for got, want in zip((fit.ks, fit.kv, fit.ka), truth))  # type: ignore[return-value]


BOUNDS = (0.10, 0.03, 0.10)  # kS, kV, kA: the issue's


@pytest.mark.parametrize("which", ["seed", "other motor"])
@pytest.mark.parametrize("noise", [0.0, 2.0])
def test_lifted_fitWithinBounds_ofTheAnalyticalModel(tmp_path: Path, which: str, noise: float) -> None:
    cfg = load_robot(SEED if which == "seed" else other_motor_robot(tmp_path))
    cfg = replace(cfg, sim=replace(cfg.sim, encoder_noise=noise))
    truth = analytical(cfg)
    data = run_world(cfg, {1: 1.0, 2: 1.0}, Plan(), lifted=True)
    for n, xs in data.items():
        fit = fit_wheel([xs])
        errs = _errors(fit, truth)
        bounds = tuple(b * (2 if noise else 1) for b in BOUNDS)
        assert all(e <= b for e, b in zip(errs, bounds)), (
            f"wheel {n} ({which}, noise {noise}): fitted kS {fit.ks:.5f} kV {fit.kv:.6f} kA {fit.ka:.3e} against "
            f"{truth[0]:.5f} {truth[1]:.6f} {truth[2]:.3e}: errors {[f'{e:.1%}' for e in errs]}, bounds {bounds}")
        assert fit.r2 >= 0.98 and fit.max_duty == pytest.approx(0.5, abs=0.01)


def test_floorSpin_kaIsTheWheelsShareOfTheChassis() -> None:
    """On the floor, a spin in place: kA is the wheel's plus its share of the chassis's inertia,
    within 15 % (the chassis is most of it)."""
    cfg = load_robot(SEED)
    lever = [math.hypot(w.x, w.y) for w in cfg.wheels]
    assert max(lever) - min(lever) < 1e-9  # the seed's wheels sit on one circle, driving tangentially
    r, big_l, n = cfg.wheels[0].radius, lever[0], len(cfg.wheels)
    truth = analytical(cfg, extra_inertia=cfg.chassis.inertia * r * r / (n * big_l * big_l))
    data = run_world(cfg, spin_signs(cfg), Plan(), lifted=False)
    for k, xs in data.items():
        fit = fit_wheel([xs])
        assert abs(fit.ka / truth[2] - 1) <= 0.15, f"wheel {k}: kA {fit.ka:.3e} on the floor, derived {truth[2]:.3e}"
        assert fit.ka > 2 * analytical(cfg)[2]  # not the lifted wheel's


def test_spinSigns_theSeedsWheelsTurnAlike() -> None:
    signs = spin_signs(load_robot(SEED))
    assert all(abs(abs(s) - 1) < 1e-9 for s in signs.values())


def test_deadMotor_refusedWithTheReason() -> None:
    cfg = load_robot(SEED)
    still = [Sample(k * 0.005, 0.0, 0.3) for k in range(400)]
    with pytest.raises(FitRefused, match="did not move"):
        fit_wheel([still])


def test_reversedMotor_refused_runCalibrateFirst() -> None:
    cfg = load_robot(SEED)
    data = run_world(cfg, {1: 1.0}, Plan(steps=(0.3,)), lifted=True)
    flipped = [Sample(s.t, -s.position, s.duty) for s in data[1]]  # the encoder counts against the duty
    with pytest.raises(FitRefused, match="run omnirt calibrate first"):
        fit_wheel([flipped])


def test_gains_polePlacement_closedLoopPolesAtTheBandwidth() -> None:
    fit = Fit(ks=0.0167, kv=0.025125, ka=3.61e-4, r2=1, rms=0, rows=100, period_s=0.005, max_speed=19, max_duty=0.5)
    lam = 2 * math.pi * 10
    g = gains_for(fit, 10.0, 1000, damping=1.0)
    # kA·s² + (kV + kp)·s + ki has a double root at −2π·10.
    disc = (fit.kv + g.kp) ** 2 - 4 * fit.ka * g.ki
    assert abs(disc) < 1e-9 and (fit.kv + g.kp) / (2 * fit.ka) == pytest.approx(lam)
    # The default damping 3: real poles whose product is λ² and whose sum is 6λ; the PI zero sits
    # next to the slow one.
    g = gains_for(fit, 10.0, 1000)
    b, c = (fit.kv + g.kp) / fit.ka, g.ki / fit.ka
    slow, fast = (b - math.sqrt(b * b - 4 * c)) / 2, (b + math.sqrt(b * b - 4 * c)) / 2
    assert slow * fast == pytest.approx(lam * lam) and slow + fast == pytest.approx(6 * lam)
    assert abs(g.ki / g.kp / slow - 1) < 0.25
    assert (g.kv, g.ks) == (fit.kv, fit.ks)
    with pytest.raises(ValueError, match="pid_hz"):
        gains_for(fit, 200.0, 1000)


def test_gainsEdit_changesOnlyThePidValues_keepsComments() -> None:
    text = SEED.read_text(encoding="utf-8")
    fit = Fit(ks=0.0167, kv=0.025125, ka=3.61e-4, r2=1, rms=0, rows=100, period_s=0.005, max_speed=19, max_duty=0.5)
    new = gains_edit(text, gains_for(fit, 10.0, 1000))
    changed = [(a, b) for a, b in zip(text.splitlines(), new.splitlines()) if a != b]
    assert {a.split("=")[0].strip() for a, _ in changed} == {"kv", "ks", "kp", "ki", "speed_filter_hz"}
    assert len(text.splitlines()) == len(new.splitlines())
    cfg = load_robot(SEED)
    assert cfg.pid.kv == 0.025  # the file itself is not touched


def test_badArguments_exit2_nothingStarted(tmp_path: Path) -> None:
    for argv, word in ((["--wheel", "9", "--lifted"], "--wheel"), (["--wheel", "1"], "--lifted"),
                       (["--max-duty", "0.9"], "--max-duty"), (["--bandwidth", "500"], "--bandwidth")):
        r = subprocess.run([*OMNIRT, "characterize", "--robot", str(SEED), *argv], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2 and word in r.stderr, (argv, r.stderr)


def _wrong_gains(text: str) -> str:
    """The seed's [pid] with no feed-forward and a proportional gain ten times too high."""
    for key, value in (("kv", "0.0"), ("ks", "0.0"), ("kp", "0.8")):
        text = te.set_table_value(text, "pid", key, value)
    return text


def test_wrongGains_characterizeYes_thenTheStepMeetsItsTargets(tmp_path: Path) -> None:
    """A robot file with wrong gains; `omnirt-deploy characterize --sim --yes` on the floor (a spin
    in place) writes the fitted ones; then a 10 rad/s step (bench/closed_loop's) meets rise
    <= 50 ms, overshoot <= 5 % and steady error <= 1 % on every wheel. Before, it did not."""
    from rig import Rig, measure_wheel_step, robot_copy
    path = robot_copy(tmp_path, edit=_wrong_gains)
    (tmp_path / "before").mkdir()
    with Rig(path, tmp_path / "before") as rig:
        before = measure_wheel_step(rig)
    assert any(m.overshoot_pct > 5 or m.steady_error_pct > 1 or m.rise_ms > 50 for m in before), before
    r = subprocess.run([str(ROOT / "deploy" / "omnirt-deploy"), "characterize", "--robot", str(path), "--sim", "--yes",
                        "--run-dir", str(tmp_path / "run")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"written: {path}" in r.stdout
    cfg = load_robot(path)
    assert cfg.pid.kv > 0.02 and cfg.pid.ks > 0.01 and cfg.pid.kp < 0.8, cfg.pid
    (tmp_path / "after").mkdir()
    with Rig(path, tmp_path / "after") as rig:
        after = measure_wheel_step(rig)
    for n, m in enumerate(after, 1):
        assert m.rise_ms <= 50 and m.overshoot_pct <= 5 and m.steady_error_pct <= 1, f"wheel {n} after: {m}"


def test_deadMotor_onTheSim_refusedNothingWritten(tmp_path: Path) -> None:
    from rig import robot_copy
    path = robot_copy(tmp_path)
    text = path.read_text(encoding="utf-8")
    r = subprocess.run([str(ROOT / "deploy" / "omnirt-deploy"), "characterize", "--robot", str(path), "--sim",
                        "--lifted", "--yes", "--fault", "dead_motor:3", "--run-dir", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "3 rear_right" in r.stdout and "did not move at duty" in r.stdout, r.stdout
    assert "nothing written" in r.stderr
    assert path.read_text(encoding="utf-8") == text


def test_rerunSeries_theFitAgainstItsData_asThePlotShowsIt(tmp_path: Path) -> None:
    """--rerun FILE.rrd: per wheel the measured mean speed, the duty and the model's one-period
    prediction (Fit.predict, what the PNG plots), at the reports' stamps on robot_time."""
    from omnirt._tuneplot import plot_fits, rerun_fits
    from test_monitor import read_rrd, rows
    cfg = load_robot(SEED)
    data = run_world(cfg, {1: 1.0, 2: 1.0}, Plan(), lifted=True)
    fits: dict[int, Fit | str] = {1: fit_wheel([data[1]]), 2: "refused: a reason"}
    rrd = tmp_path / "fit.rrd"
    rerun_fits(str(rrd), cfg, data, fits)
    plot_fits(tmp_path / "fit.png", cfg, data, fits)
    assert (tmp_path / "fit.png").stat().st_size > 10_000
    tab = read_rrd(rrd)
    t, meas, pred = fits[1].predict(data[1])  # type: ignore[union-attr]
    assert rows(tab, "/characterize/wheel/1/model", "Scalars:scalars") == [[p] for p in pred]
    assert rows(tab, "/characterize/wheel/1/model", "robot_time") == [round(x * 1e9) for x in t]
    assert rows(tab, "/characterize/wheel/1/measured", "Scalars:scalars")[:len(meas)] == [[v] for v in meas]
    assert len(rows(tab, "/characterize/wheel/2/duty", "Scalars:scalars")) == len(data[2]) - 2
    assert "/characterize/wheel/2/model" not in tab  # a refused fit has no model
    # The prediction is the fit's: away from the input's jumps (which the fit leaves out) it is
    # as close to the data as the fit's residual says.
    errs = sorted(abs(a - b) for a, b in zip(meas, pred))
    assert errs[len(errs) // 2] < 2 * fits[1].rms  # type: ignore[union-attr]


def test_deployCharacterize_onAFreshMachine_makesTheCredentialsItSignsInWith(tmp_path: Path) -> None:
    """No keys yet (a new user's first command): `omnirt-deploy characterize --sim` makes them, as
    `up` does, before the tool signs in (it used to exit 2: "no credentials for robot seed")."""
    import os
    from rig import free_port
    path = tmp_path / "seed-sim.toml"
    path.write_text(SEED.read_text(encoding="utf-8").replace("127.0.0.1:7447", f"127.0.0.1:{free_port()}"))
    env = {**os.environ, "OMNIRT_KEYS": str(tmp_path / "keys")}  # empty: nothing made yet
    r = subprocess.run([str(ROOT / "deploy" / "omnirt-deploy"), "characterize", "--robot", str(path), "--sim",
                        "--lifted", "--wheel", "1", "--dry-run", "--run-dir", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "security: made credentials for" in r.stdout + r.stderr and "dry run: not written" in r.stdout
    assert (tmp_path / "keys" / "seed" / "characterize.pw").exists()
