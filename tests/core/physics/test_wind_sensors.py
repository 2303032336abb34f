"""Wind field and sensor models."""

import numpy as np
import pytest

from groundstation.core.frames import GRAVITY, euler_to_quat
from groundstation.core.physics.sensors import (
    Imu,
    ImuConfig,
    Mocap,
    MocapConfig,
    SensorSuite,
)
from groundstation.core.physics.wind import BlowerZone, WindConfig, WindState, wind_at
from groundstation.core.physics.world import World
from groundstation.core.vehicle import paper_team

BLOWER = BlowerZone((0.0, -1.0, 0.0), (2.0, 1.0, 2.5), direction=(0.0, 1.0, 0.0), edge=0.4)


def test_blower_speed_in_range_inside_and_zero_outside():
    cfg = WindConfig(blowers=(BLOWER,))
    ws = WindState(cfg, n_bodies=1, seed=5)
    inside = np.array([[1.0, 0.0, 1.2], [0.25, 0.75, 0.3]])  # ≥ edge/2 from every face
    outside = np.array([[-0.25, 0.0, 1.2], [1.0, 1.3, 1.0], [5.0, 5.0, 1.0], [1.0, 0.0, 2.71]])
    speeds = []
    for _ in range(3000):  # 30 s at 100 Hz
        ws.advance(0.01)
        w_in = wind_at(inside, cfg, ws.speed)
        speeds.append(np.linalg.norm(w_in, axis=1))
        np.testing.assert_allclose(w_in[:, [0, 2]], 0.0)
        assert np.all(wind_at(outside, cfg, ws.speed) == 0.0)
    speeds = np.array(speeds)
    assert speeds.min() >= 3.0 and speeds.max() <= 7.0
    assert speeds.min() < 3.6 and speeds.max() > 6.4  # it really fluctuates over the range
    # on a face the profile is one half; a smooth ramp across it
    face = wind_at([[0.0, 0.0, 1.2]], cfg, ws.speed)[0, 1]
    assert face == pytest.approx(0.5 * ws.speed[0])
    ramp = [wind_at([[x, 0.0, 1.2]], cfg, ws.speed)[0, 1] for x in np.linspace(-0.2, 0.2, 21)]
    assert np.all(np.diff(ramp) >= 0) and np.max(np.diff(ramp)) < 0.1 * ws.speed[0]


def test_gusts_have_the_configured_intensity_and_correlation():
    cfg = WindConfig(gust_intensity=1.5, gust_length_scale=4.0, gust_reference_speed=2.0)
    ws = WindState(cfg, n_bodies=200, seed=1)
    g = []
    for _ in range(400):
        ws.advance(0.01)
        g.append(ws.gust.copy())
    g = np.array(g)  # (T, bodies, 3)
    assert np.std(g[..., 0]) == pytest.approx(1.5, rel=0.05)
    assert np.std(g[..., 2]) == pytest.approx(0.75, rel=0.05)
    # lag-1 s autocorrelation ≈ exp(−1 s / τ), τ = L / V = 2 s
    x = g[:-100, :, 0].ravel()
    y = g[100:, :, 0].ravel()
    assert np.corrcoef(x, y)[0, 1] == pytest.approx(np.exp(-0.5), abs=0.05)


def test_world_drone_in_blower_feels_drag_along_its_direction():
    w = World(paper_team(1), wind=WindConfig(blowers=(BLOWER,)))
    w.reset(np.array([[1.0, 0.0, 1.5]]), payload_pos=[[1.0, 0.0, 0.31]], fixed=[True])
    w.step(np.zeros(1), np.zeros((1, 3)), 50)
    D = w.true_force_disturbance()[0]
    wd = w.wind_drones[0]
    assert 3.0 <= wd[1] <= 7.0
    drag = 0.5 * 1.225 * 0.04 * wd[1] ** 2
    T, q = w.tension[0], w.cable_directions()[0]
    assert D[1] - T * q[1] == pytest.approx(drag, rel=2e-3)  # q read after the step: ~1e-3 off


def test_mocap_latency_rate_and_dropouts():
    cfg = MocapConfig(rate_hz=100.0, latency=0.02, pos_noise=0.0, att_noise=0.0, dropout_prob=0.2,
                      dropout_burst=3.0)  # fmt: skip
    m = Mocap(cfg, n=2, n_payloads=1, seed=0)
    dt = 0.001
    got = []
    for k in range(20001):
        t = k * dt
        pos = np.array([[t, 0.0, 1.0], [0.0, t, 1.0]])  # x = t: the position encodes the time
        s = m.update(t, pos, np.tile([1.0, 0, 0, 0], (2, 1)), [[0.0, 0.0, 0.0]])
        if s is not None:
            got.append((t, s))
    times = np.array([t for t, _ in got])
    assert np.diff(times) == pytest.approx(0.01, abs=1e-9)  # 100 Hz
    assert times[0] == pytest.approx(0.02, abs=1e-9)  # the first sample, taken at t=0
    valid = np.array([s.drone_valid for _, s in got])
    for t, s in got:
        assert t - s.t == pytest.approx(0.02, abs=1e-9)
        if s.drone_valid[0]:
            assert s.drone_pos[0, 0] == pytest.approx(s.t, abs=1e-12)
        else:
            assert np.isnan(s.drone_pos[0]).all()
    assert 1.0 - valid.mean() == pytest.approx(0.2, abs=0.03)
    # mean burst length of losses
    lost = ~valid[:, 0]
    starts = np.sum(lost[1:] & ~lost[:-1])
    assert lost.sum() / starts == pytest.approx(3.0, rel=0.2)


def test_mocap_noise_level():
    m = Mocap(MocapConfig(pos_noise=0.001), n=50, seed=2)
    errs = []
    for k in range(1000):
        s = m.update(k / 120.0, np.zeros((50, 3)), np.tile([1.0, 0, 0, 0], (50, 1)))
        if s is not None:
            errs.append(s.drone_pos)
    assert np.std(errs) == pytest.approx(0.001, rel=0.05)


def test_imu_specific_force_and_bias():
    cfg = ImuConfig(gyro_noise=0.0, accel_noise=0.0, gyro_bias_walk=0.0, accel_bias_walk=0.0)
    imu = Imu(cfg, n=2, seed=0)
    quat = euler_to_quat(np.array([[0.3, -0.2, 1.0], [0.0, 0.0, 0.0]]))
    s = imu.sample(0.001, np.zeros((2, 3)), quat, np.zeros((2, 3)))
    # at rest, the accelerometer reads g along body z rotated: Rᵀ g e3
    from groundstation.core.frames import quat_to_rot

    R = quat_to_rot(quat)
    expect = np.einsum("nji,j->ni", R, [0, 0, GRAVITY]) + imu.accel_bias
    np.testing.assert_allclose(s.accel, expect, atol=1e-12)
    np.testing.assert_allclose(s.gyro, imu.gyro_bias, atol=1e-12)
    # in free fall it reads only the bias
    s = imu.sample(0.001, np.tile([0, 0, -GRAVITY], (2, 1)), quat, np.zeros((2, 3)))
    np.testing.assert_allclose(s.accel, imu.accel_bias, atol=1e-12)


def test_sensor_suite_on_a_resting_world():
    w = World(paper_team(3))
    w.reset(np.array([[0, 0], [1, 0], [0, 1.0]]))
    suite = SensorSuite(w, seed=4)
    n_mocap = 0
    for _ in range(100):
        w.step(np.zeros(3), np.zeros((3, 3)), 1)
        r = suite.poll()
        assert r.imu.accel.shape == (3, 3)
        n_mocap += r.mocap is not None
    assert n_mocap in (10, 11)  # 120 Hz, 10 ms latency over 0.1 s
    assert np.abs(r.imu.accel[:, 2] - GRAVITY).max() < 0.5


@pytest.mark.parametrize("threads", [1, 2])
def test_parallel_mocap_frames_equal_serial_bit_for_bit(threads: int):
    """Mocap(parallel=True) draws each frame's noise and dropouts on numba's threads, range by
    range: every body has its own stream and dropout state, so the frames (and the state left
    behind) are those of the serial mocap, bit for bit, whatever the number of ranges."""
    import numba

    cfg = MocapConfig(dropout_prob=0.2, dropout_burst=3.0, latency=0.0)
    n, p = 37, 5
    rng = np.random.default_rng(4)
    pos = rng.normal(0.0, 1.0, (n, 3))
    quat = rng.normal(0.0, 1.0, (n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    pay = rng.normal(0.0, 1.0, (p, 3))
    serial = Mocap(cfg, n, p, seed=9)
    par = Mocap(cfg, n, p, seed=9, parallel=True)
    before = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        for k in range(40):
            t = k / cfg.rate_hz
            a = serial.update(t, pos, quat, pay)
            b = par.update(t, pos, quat, pay)
            assert a is not None and b is not None
            for f in (
                "drone_pos",
                "drone_quat",
                "drone_valid",
                "payload_pos",
                "payload_valid",
                "yaw",
            ):
                np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
        assert not serial._lost.all() and serial._lost.any()  # dropouts did happen
        np.testing.assert_array_equal(serial._lost, par._lost)
        np.testing.assert_array_equal(serial._gd, par._gd)
        np.testing.assert_array_equal(serial._gp, par._gp)
    finally:
        numba.set_num_threads(before)
