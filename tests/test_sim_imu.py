"""The simulator's IMU model (omnisim._imu) and its faults: what a chip on the chassis reads."""

from __future__ import annotations

import math
import statistics

import pytest

from omnisim._faults import Fault, FaultError
from omnisim._imu import GRAVITY, ImuModel, mount_matrix


def test_atRest_flat_readsGravityUp_andItsBias() -> None:
    m = ImuModel(gyro_bias=0.01, gyro_noise=0.002, gyro_bias_walk=0.0, accel_noise=0.01)
    xs = [m.sample(k * m.dt, 0.0, (0.0, 0.0)) for k in range(2000)]
    assert all(x is not None for x in xs)
    gz = statistics.fmean(x.gyro[2] for x in xs)  # type: ignore[union-attr]
    az = statistics.fmean(x.accel[2] for x in xs)  # type: ignore[union-attr]
    assert gz == pytest.approx(0.01, abs=3 * 0.002 / math.sqrt(2000) + 1e-4)
    assert az == pytest.approx(GRAVITY, abs=0.005)
    assert statistics.stdev(x.gyro[2] for x in xs) == pytest.approx(0.002, rel=0.1)  # type: ignore[union-attr]


def test_mounting_yaw90_forwardAccelerationOnTheChipsMinusY() -> None:
    """A chip turned 90° about z: the body's forward (x) is its -y; the yaw rate stays on z."""
    m = ImuModel(rotation_deg=(0, 0, 90), gyro_noise=0.0, gyro_bias_walk=0.0, accel_noise=0.0)
    s = m.sample(0.0, 0.5, (2.0, 0.0))
    assert s is not None
    assert s.accel == pytest.approx((0.0, -2.0, GRAVITY), abs=1e-12)
    assert s.gyro == pytest.approx((0.0, 0.0, 0.5), abs=1e-12)
    # Upside down (roll 180°): gravity and the yaw rate read negative.
    u = ImuModel(rotation_deg=(180, 0, 0), gyro_noise=0.0, gyro_bias_walk=0.0, accel_noise=0.0).sample(0.0, 0.5, (0, 0))
    assert u is not None and u.accel[2] == pytest.approx(-GRAVITY) and u.gyro[2] == pytest.approx(-0.5)
    R = mount_matrix((10, 20, 30))
    for i in range(3):  # a rotation: orthonormal rows
        for j in range(3):
            assert sum(R[i][k] * R[j][k] for k in range(3)) == pytest.approx(1.0 if i == j else 0.0, abs=1e-12)


def test_scaleAndBiasWalk_asConfigured() -> None:
    m = ImuModel(gyro_noise=0.0, gyro_bias_walk=0.0, gyro_scale=0.01, accel_noise=0.0)
    s = m.sample(0.0, 2.0, (0, 0))
    assert s is not None and s.gyro[2] == pytest.approx(2.02)
    ends = []
    for seed in range(40):
        w = ImuModel(gyro_noise=0.0, gyro_bias_walk=1e-3, accel_noise=0.0, seed=seed)
        for k in range(10_000):  # 100 s at 100 Hz
            last = w.sample(k * w.dt, 0.0, (0, 0))
        assert last is not None
        ends.append(last.gyro[2])
    assert statistics.pstdev(ends) == pytest.approx(1e-3 * math.sqrt(100), rel=0.35)  # σ·√t


def test_faults_dropoutAndBiasStep() -> None:
    d = Fault.parse("imu_dropout:1.0:0.5", 4)
    b = Fault.parse("imu_bias:0.02:2", 4)
    assert (d.wheel, d.value, d.duration) == (0, 1.0, 0.5) and (b.value, b.at) == (0.02, 2.0)
    m = ImuModel(gyro_noise=0.0, gyro_bias_walk=0.0, accel_noise=0.0, dropout=(d.value, d.duration),
                 bias_step=(b.value, b.at))
    got = {round(k * m.dt, 2): m.sample(k * m.dt, 0.0, (0, 0)) for k in range(300)}
    assert all(s is None for t, s in got.items() if 1.0 <= t < 1.5)
    assert all(s is not None for t, s in got.items() if not 1.0 <= t < 1.5)
    assert got[1.99].gyro[2] == 0.0 and got[2.0].gyro[2] == pytest.approx(0.02)  # type: ignore[union-attr]
    for bad in ("imu_dropout", "imu_dropout:x", "imu_bias", "imu_bias:2", "imu_bias:0.1:-1", "imu_dropout:1:2:3"):
        with pytest.raises(FaultError):
            Fault.parse(bad, 4)


def test_simCli_refusesImuFaults_untilABoardDeliversThem() -> None:
    import subprocess
    from conftest import OMNIRT
    from rig import SEED_SIM
    r = subprocess.run([*OMNIRT, "sim", "--robot", str(SEED_SIM), "--fault", "imu_dropout:1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "docs/fusion.md" in r.stderr, r.stderr
