"""A wheel's motor model from measured motion, and the gains it implies (docs/tuning.md).

The model, in duty units (what the slave's feed-forward and PID speak):

    duty = kS·sgn(ω) + kV·ω + kA·dω/dt

kS is the duty that overcomes Coulomb friction, kV the duty per rad/s at steady speed (back-EMF
and viscous friction), kA the duty per rad/s² (inertia). With the input held over a sample
period T, this first-order system is exact in discrete time, as WPILib's SysId fits it:

    v[k+1] = a·v[k] + b·u + c·sgn(v),   a = exp(−T·kV/kA),  b = (1 − a)/kV,  c = −b·kS

and since a linear system's mean over a period obeys the same recursion, v[k] is the wheel's
mean speed over report period k (its position difference over the stamps' difference): no
finite-difference acceleration and no filtered speed estimate enter the fit. Least squares
gives a, b, c and so kS, kV, kA, with R² and the residual RMS of the fit; each row keeps its own
period T (a board's reports need not be evenly spaced), so the fit is linear in b and c for a
given time constant kA/kV, which a golden-section search finds (with every period equal this is
the ordinary least squares of v[k+1] on v[k], u and sgn(v)).

Gains for the slave's PI loop (``pid.kp``, ``pid.ki``) by pole placement on the identified plant
kA·ω' + kV·ω = u: the closed loop's characteristic polynomial kA·s² + (kV + kp)·s + ki is made
kA·(s² + 2ζλ·s + λ²) (λ = 2π·bandwidth), so kp = 2ζλ·kA − kV and ki = λ²·kA. With ζ = 3 the two
poles are real, at 0.17λ and 5.8λ, and the PI zero (at ki/kp ≈ 0.18λ) all but cancels the slow
one (within 20 %): a setpoint step follows at the fast pole's rate without the overshoot the zero gives a
critically damped loop (on the simulated robot's wheels on the floor ζ = 3 gives 3 % at 7 Hz).
The feed-forward (``pid.kv``, ``pid.ks``) is the model itself, so the loop only corrects what
the model misses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["Sample", "Fit", "FitRefused", "fit_wheel", "Gains", "gains_for", "check_bandwidth", "MIN_R2", "MIN_ROWS"]

DAMPING = 3.0  # the closed loop's damping ratio (module docstring)
MIN_R2 = 0.98  # a fit explaining less of the speed's variance than this is refused
MIN_ROWS = 40  # fewer usable periods than this: refused (too little data)
MOVING = 0.05  # rad/s: a mean speed below this is standing (stiction, not the model's kS)
SAME_INPUT = 0.01  # duty: the input counts as held over a row when it moved less than this


class FitRefused(ValueError):
    """The data cannot give a trustworthy model; ``str()`` says why and what to do."""


@dataclass(frozen=True)
class Sample:
    """One wheel report: its stamp (s), position (rad, inversion applied) and applied duty."""
    t: float
    position: float
    duty: float


@dataclass(frozen=True)
class Fit:
    ks: float  # duty
    kv: float  # duty/(rad/s)
    ka: float  # duty/(rad/s²)
    r2: float
    rms: float  # rad/s, residual of the one-period speed prediction
    rows: int
    period_s: float
    max_speed: float  # rad/s: the fastest mean speed the data reached
    max_duty: float  # |duty| the data covered

    @property
    def time_constant_s(self) -> float:
        return self.ka / self.kv

    def predict(self, segment: Sequence[Sample]) -> tuple[list[float], list[float], list[float]]:
        """The fit against its data: for each report period k of ``segment`` after the first, its
        end time (s), the measured mean speed, and the model's one-period prediction from period
        k-1 (the recursion the fit minimised, with each period's own length): (t, measured,
        predicted), rad/s."""
        v = [(b.position - a.position) / (b.t - a.t) for a, b in zip(segment, segment[1:])]
        t, meas, pred = [], [], []
        for k in range(1, len(v)):
            dt = segment[k + 1].t - segment[k].t
            a = math.exp(-dt * self.kv / self.ka)
            sgn = 1.0 if v[k - 1] > 0 else -1.0 if v[k - 1] < 0 else 0.0
            t.append(segment[k + 1].t)
            meas.append(v[k])
            pred.append(a * v[k - 1] + (1 - a) / self.kv * (segment[k + 1].duty - self.ks * sgn))
        return t, meas, pred


def _rows(segment: Sequence[Sample]) -> tuple[list[list[float]], list[float], list[float]]:
    """Regression rows of a run of reports in time order: [v_k, u, sgn] -> v_{k+1}, and each
    row's period."""
    x: list[list[float]] = []
    y: list[float] = []
    dts: list[float] = []
    v = [(b.position - a.position) / (b.t - a.t) for a, b in zip(segment, segment[1:])]
    dt = [b.t - a.t for a, b in zip(segment, segment[1:])]
    # Period k runs from report k to k+1; its input is the duty report k+1 shows (the slave takes a
    # new duty within its tick, so the report that closes a period carries the duty of most of it).
    u = [b.duty for b in segment[1:]]
    for k in range(1, len(v) - 1):
        if max(u[k - 1], u[k], u[k + 1]) - min(u[k - 1], u[k], u[k + 1]) > SAME_INPUT:
            continue  # the input changed inside these periods: the recursion does not hold
        if abs(v[k]) < MOVING or abs(v[k + 1]) < MOVING or (v[k] > 0) != (v[k + 1] > 0):
            continue  # standing or reversing: friction is stiction there, not kS
        if abs(dt[k + 1] - dt[k]) > 0.05 * dt[k]:
            continue  # a report lost or late between them: not one period apart
        x.append([v[k], u[k + 1], 1.0 if v[k] > 0 else -1.0])
        y.append(v[k + 1])
        dts.append(dt[k])
    return x, y, dts


def fit_wheel(segments: Sequence[Sequence[Sample]]) -> Fit:
    """The model of one wheel from its runs (each a list of reports in time order). Raises
    FitRefused with the reason when the data cannot give one worth writing."""
    xs: list[list[float]] = []
    ys: list[float] = []
    dts: list[float] = []
    fastest = 0.0
    duty = 0.0
    for seg in segments:
        x, y, dt = _rows(seg)
        xs += x
        ys += y
        dts += dt
        duty = max([duty, *(abs(s.duty) for s in seg)])
        fastest = max([fastest, *(abs(b.position - a.position) / (b.t - a.t) for a, b in zip(seg, seg[1:]))])
    if fastest < 10 * MOVING:
        raise FitRefused(f"the wheel did not move (fastest {fastest:.2f} rad/s at duty up to {duty:.2f}): check the "
                         "motor's power and driver wiring, and that the encoder counts (omnirt wheel-test)")
    if len(ys) < MIN_ROWS:
        raise FitRefused(f"only {len(ys)} report periods with the wheel moving under a steady input (at least "
                         f"{MIN_ROWS} needed): raise the report rate or the run's length")
    period = float(np.median(dts))
    X = np.asarray(xs)
    Y = np.asarray(ys)
    T = np.asarray(dts)
    v0, u, s = X[:, 0], X[:, 1], X[:, 2]

    def solve(tau: float) -> tuple[float, npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """For a time constant ``tau``: the least-squares (1/kV, kS/kV) and the residual, each
        row with its own period (a board's reports need not be evenly spaced)."""
        a = np.exp(-T / tau)
        design = np.column_stack([(1 - a) * u, -(1 - a) * s])
        p, *_ = np.linalg.lstsq(design, Y - a * v0, rcond=None)
        resid = Y - a * v0 - design @ p
        return float(resid @ resid), p, resid

    # With every period equal this is the linear least squares of v[k+1] on (v[k], u, sgn); with
    # periods that vary it still is the model's fit. The residual is smooth in log tau: golden
    # section over a wide bracket (a fiftieth to fifty times the median period).
    lo, hi = math.log(period / 50), math.log(period * 50)
    g = (math.sqrt(5) - 1) / 2
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fd = solve(math.exp(c))[0], solve(math.exp(d))[0]
    for _ in range(80):
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - g * (hi - lo)
            fc = solve(math.exp(c))[0]
        else:
            lo, c, fc = c, d, fd
            d = lo + g * (hi - lo)
            fd = solve(math.exp(d))[0]
    tau = math.exp((lo + hi) / 2)
    ss_res, params, _ = solve(tau)
    inv_kv, ks_kv = float(params[0]), float(params[1])
    ss_tot = float(((Y - Y.mean()) ** 2).sum())
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 0.0
    rms = math.sqrt(ss_res / len(Y))
    if inv_kv <= 0.0:
        raise FitRefused(f"the fit is not a motor (duty per rad/s {1 / inv_kv if inv_kv else math.inf:.4f}): the "
                         "wheel turned against its duty (a reversed motor or encoder: run omnirt calibrate first) "
                         "or did not follow it")
    if tau < period / 3 * 1.01:
        raise FitRefused(f"the wheel settles within one report period: its time constant is under "
                         f"{period / 3 * 1e3:.1f} ms; raise --report-hz")
    if tau > period * 50 * 0.99:
        raise FitRefused(f"the wheel's speed hardly follows its duty within {period * 50:.1f} s: a loaded or "
                         "binding wheel, or a link that drops its reports")
    kv = 1.0 / inv_kv
    ks = ks_kv * kv
    ka = kv * tau
    if r2 < MIN_R2:
        raise FitRefused(f"the model explains only R² {r2:.3f} of the wheel's motion (at least {MIN_R2} needed; "
                         f"residual {rms:.3f} rad/s): a loaded, binding or slipping wheel, or a noisy encoder")
    if ks < -0.02:
        raise FitRefused(f"the fit gives a negative friction (kS {ks:.4f}): the data do not fit a motor with friction")
    return Fit(max(ks, 0.0), kv, ka, r2, rms, len(Y), period, fastest, duty)


@dataclass(frozen=True)
class Gains:
    kv: float
    ks: float
    kp: float
    ki: float
    speed_filter_hz: float
    bandwidth_hz: float


def check_bandwidth(bandwidth_hz: float, pid_hz: float) -> None:
    """ValueError when a closed loop of ``bandwidth_hz`` cannot be had at ``pid_hz`` (the loop
    runs at most a tenth of its rate)."""
    if not 0 < bandwidth_hz <= pid_hz / 10:
        raise ValueError(f"a closed-loop bandwidth of {bandwidth_hz:g} Hz needs a PID of at least "
                         f"{10 * bandwidth_hz:g} Hz (pid_hz is {pid_hz:g})")


def gains_for(fit: Fit, bandwidth_hz: float, pid_hz: float, damping: float = DAMPING) -> Gains:
    """Feed-forward from the model and PI gains placing the closed-loop poles at natural
    frequency 2π·bandwidth and ``damping`` (module docstring); the speed estimate's low-pass at
    ten times the bandwidth (at most a quarter of ``pid_hz``), so its lag stays small against the
    loop's. Raises ValueError as ``check_bandwidth`` does."""
    check_bandwidth(bandwidth_hz, pid_hz)
    lam = 2 * math.pi * bandwidth_hz
    kp = max(0.0, 2 * damping * lam * fit.ka - fit.kv)
    ki = lam * lam * fit.ka
    return Gains(fit.kv, fit.ks, kp, ki, min(10 * bandwidth_hz, pid_hz / 4), bandwidth_hz)
