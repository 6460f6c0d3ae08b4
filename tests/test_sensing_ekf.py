"""The vectorised EKF against filterpy, and its latency handling against no latency."""

import copy

import filterpy.kalman as filterpy  # the independent EKF the tests hold ours against
import numpy as np
import pytest

from formation_mj.sensing.ekf import PoseEKF
from formation_mj.sensing.sensors import (
    Encoders,
    Gyro,
    PoseFixes,
    odometry_inputs,
)

N_ROBOTS, STEPS, H = 3, 400, 0.01
Q = np.array([1e-8, 2e-8, 1e-7])


def _scenario(seed: int, latency: int, period: int = 2):
    """Random inputs and fixes: (u, var, fixes[(arrival, stamp, z, mask, r)])."""
    rng = np.random.default_rng(seed)
    u = np.empty((STEPS + 1, N_ROBOTS, 2))
    u[:, :, 0] = 0.0035 + 0.002 * rng.standard_normal((STEPS + 1, N_ROBOTS))
    u[:, :, 1] = 0.03 * rng.standard_normal((STEPS + 1, N_ROBOTS))
    var = np.empty_like(u)
    var[:, :, 0] = 1e-8 * (1.0 + rng.random((STEPS + 1, N_ROBOTS)))
    var[:, :, 1] = 5e-9 * (1.0 + rng.random((STEPS + 1, N_ROBOTS)))
    fixes = []
    masks = np.array([0, 0b011, 0b111, 0b100, 0b101])
    for j in range(0, STEPS - 3 * latency - 5, period):
        z = rng.standard_normal((N_ROBOTS, 3)) * [0.005, 0.005, 0.02]
        z[:, :2] += rng.uniform(-3, 3, (N_ROBOTS, 2))
        z[:, 2] = rng.uniform(-np.pi, np.pi, N_ROBOTS)  # angle wrapping exercised
        mask = masks[rng.integers(0, masks.size, N_ROBOTS)]
        r = np.tile([2.5e-5, 3e-5, 4e-4], (N_ROBOTS, 1)) * (1 + rng.random((N_ROBOTS, 3)))
        fixes.append((j + latency, j, z, mask, r))
    return u, var, fixes


def _run_ours(u, var, fixes, buffer_steps=16):
    x0 = np.array([[0.0, 0.0, 0.5], [1.0, -1.0, 3.1], [-2.0, 1.0, -3.1]])
    ekf = PoseEKF(x0, np.diag([1e-4, 1e-4, 1e-3]), Q, buffer_steps=buffer_steps)
    xs, Ps = [ekf.x.copy()], [ekf.P.copy()]
    by_arrival = {}
    for f in fixes:
        by_arrival.setdefault(f[0], []).append(f)
    for k in range(STEPS + 1):
        if k:
            ekf.predict(u[k], var[k])
        for _, stamp, z, mask, r in by_arrival.get(k, []):
            ekf.fix(stamp, z, mask, r)
        if k:
            xs.append(ekf.x.copy())
            Ps.append(ekf.P.copy())
        else:
            xs, Ps = [ekf.x.copy()], [ekf.P.copy()]
    return np.array(xs), np.array(Ps), ekf


# -- filterpy reference: one robot at a time, the module's equations written again ----------

def _f(x, u):
    mid = x[2, 0] + 0.5 * u[1]
    return x + np.array([[u[0] * np.cos(mid)], [u[0] * np.sin(mid)], [u[1]]])


def _jacobians(x, u):
    mid = x[2, 0] + 0.5 * u[1]
    c, s = np.cos(mid), np.sin(mid)
    F = np.array([[1.0, 0.0, -u[0] * s], [0.0, 1.0, u[0] * c], [0.0, 0.0, 1.0]])
    G = np.array([[c, -0.5 * u[0] * s], [s, 0.5 * u[0] * c], [0.0, 1.0]])
    return F, G


class _Odometry(filterpy.ExtendedKalmanFilter):
    def predict_x(self, u=0):
        self.x = _f(self.x, u)


def _residual(z, hx, rows):
    y = z - hx
    for a, c in enumerate(rows):
        if c == 2:
            y[a, 0] = (y[a, 0] + np.pi) % (2 * np.pi) - np.pi
    return y


def _fp_predict(kf, u, var):
    F, G = _jacobians(kf.x, u)
    kf.F = F
    kf.Q = G @ np.diag(var) @ G.T + np.diag(Q)
    kf.predict(u)


def _fp_update(kf, z, mask, r):
    rows = [c for c in range(3) if (mask >> c) & 1]
    if not rows:
        return
    H = np.eye(3)[rows]
    kf.update(z[rows].reshape(-1, 1), lambda x: H, lambda x: H @ x, R=np.diag(r[rows]),
              residual=lambda a, b: _residual(a, b, rows))


def _run_filterpy(i, u, var, fixes):
    """Robot i with filterpy, delayed fixes handled by re-running from the stamp."""
    x0 = np.array([[0.0, 0.0, 0.5], [1.0, -1.0, 3.1], [-2.0, 1.0, -3.1]])[i]
    kf = _Odometry(dim_x=3, dim_z=3)
    kf.x = x0.reshape(3, 1).copy()
    kf.P = np.diag([1e-4, 1e-4, 1e-3])
    priors = {0: copy.deepcopy(kf)}
    applied: dict[int, list] = {}
    by_arrival = {}
    for f in fixes:
        by_arrival.setdefault(f[0], []).append(f)
    xs, Ps = [], []
    for k in range(STEPS + 1):
        if k:
            _fp_predict(kf, u[k, i], var[k, i])
            priors[k] = copy.deepcopy(kf)
        for _, stamp, z, mask, r in by_arrival.get(k, []):
            if not mask[i]:
                continue
            applied.setdefault(stamp, []).append((z[i], mask[i], r[i]))
            kf = copy.deepcopy(priors[stamp])
            for z_, m_, r_ in applied[stamp]:
                _fp_update(kf, z_, m_, r_)
            for step in range(stamp + 1, k + 1):
                _fp_predict(kf, u[step, i], var[step, i])
                priors[step] = copy.deepcopy(kf)
                for z_, m_, r_ in applied.get(step, []):
                    _fp_update(kf, z_, m_, r_)
        xs.append(kf.x[:, 0].copy())
        Ps.append(kf.P.copy())
    return np.array(xs), np.array(Ps)


@pytest.mark.parametrize("latency", [0, 3])
def test_matches_filterpy(latency):
    u, var, fixes = _scenario(seed=1 + latency, latency=latency)
    xs, Ps, ekf = _run_ours(u, var, fixes)
    assert ekf.dropped.sum() == 0
    n_fixes = sum(int((f[3] != 0).sum()) for f in fixes)
    assert n_fixes > 300
    for i in range(N_ROBOTS):
        fx, fP = _run_filterpy(i, u, var, fixes)
        np.testing.assert_allclose(xs[:, i], fx, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Ps[:, i], fP, rtol=0, atol=1e-9)
    # The filter really corrected: the estimate is not the dead reckoning.
    dead = _run_ours(u, var, [])[0]
    assert np.abs(xs[-1, :, :2] - dead[-1, :, :2]).max() > 0.1


@pytest.mark.parametrize("latency", [1, 5, 15])
def test_latency_equals_fixes_at_their_true_time(latency):
    u, var, fixes = _scenario(seed=7, latency=latency, period=1)
    on_time = [(stamp, stamp, z, m, r) for _, stamp, z, m, r in fixes]
    xs_late, Ps_late, ekf = _run_ours(u, var, fixes, buffer_steps=latency + 1)
    xs_now, Ps_now, _ = _run_ours(u, var, on_time, buffer_steps=1)
    assert ekf.dropped.sum() == 0
    last = fixes[-1][0]
    # Once the last fix has arrived, identical to the filter that had every fix on time.
    np.testing.assert_allclose(xs_late[last:], xs_now[last:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(Ps_late[last:], Ps_now[last:], rtol=0, atol=1e-12)
    # Before: at step k it knows the fixes up to k - latency, i.e. the on-time
    # filter's posterior at k - latency predicted `latency` steps with the inputs.
    for k in range(latency, last, 17):
        ref = PoseEKF(xs_now[k - latency], Ps_now[k - latency], Q, buffer_steps=1)
        for step in range(k - latency + 1, k + 1):
            ref.predict(u[step], var[step])
        np.testing.assert_allclose(xs_late[k], ref.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Ps_late[k], ref.P, rtol=0, atol=1e-12)
    # Ignoring the latency (applying the fix as if it were now) is measurably worse.
    ignored = [(a, a, z, m, r) for a, _, z, m, r in fixes]
    xs_ign = _run_ours(u, var, ignored, buffer_steps=1)[0]
    assert np.abs(xs_ign[last] - xs_now[last]).max() > 1e-4


def test_fixes_older_than_the_buffer_are_dropped():
    u, var, fixes = _scenario(seed=3, latency=4)
    xs, _, ekf = _run_ours(u, var, fixes, buffer_steps=4)
    assert ekf.dropped.sum() == sum(int((f[3] != 0).sum()) for f in fixes)
    dead = _run_ours(u, var, [])[0]
    np.testing.assert_array_equal(xs, dead)


def test_heading_innovation_is_wrapped():
    ekf = PoseEKF(np.array([[0.0, 0.0, np.pi - 0.01]]), np.diag([1e-4, 1e-4, 1e-2]),
                  np.zeros(3))
    ekf.fix(0, np.array([[0.0, 0.0, -np.pi + 0.01]]), np.array([0b100]),
            np.array([[1.0, 1.0, 1e-2]]))
    # Equal variances: halfway along the short way round, across ±π.
    assert ekf.x[0, 2] == pytest.approx(np.pi, abs=1e-12)
    assert ekf.pose[0, 2] == pytest.approx(np.pi, abs=1e-12)


def test_encoder_quantisation_and_odometry_inputs():
    enc = Encoders(1024)
    delta = 2 * np.pi / 1024
    assert enc.read(np.array([0.5 * delta, -0.5 * delta, 3 * delta + 1e-9])).tolist() == \
        pytest.approx([0.0, -delta, 3 * delta], abs=1e-15)
    assert enc.increment_variance == pytest.approx(delta ** 2 / 6)
    # A robot on an arc: wheels 5 / 12 rad/s, r = 0.06, b = 0.15, h = 0.01.
    r, b, h = 0.06, 0.15, 0.01
    w = np.array([[5.0, 12.0]])
    rate = r / (2 * b) * (w[0, 1] - w[0, 0])
    u, var = odometry_inputs(np.zeros((1, 2)), w * h, np.array([rate]), np.array([rate]),
                             np.array([r]), h, enc.increment_variance, 0.01)
    assert u[0, 0] == pytest.approx(r / 2 * (5 + 12) * h, rel=1e-12)
    assert u[0, 1] == pytest.approx(rate * h, rel=1e-12)
    assert var[0, 0] == pytest.approx(r * r / 4 * 2 * delta ** 2 / 6)
    assert var[0, 1] == pytest.approx(0.5 * (h * 0.01) ** 2)
    gyro = Gyro(0.01, bias=0.002)
    reads = gyro.read(np.zeros(20000), np.random.default_rng(0))
    assert reads.mean() == pytest.approx(0.002, abs=3e-4)
    assert reads.std() == pytest.approx(0.01, rel=0.03)


def test_pose_fixes_rate_latency_and_noise():
    fixes = PoseFixes(2, period_steps=2, latency_steps=3, position_std=0.005, heading=False)
    rng = np.random.default_rng(0)
    delivered = []
    truth = np.array([[1.0, 2.0, 0.3], [-1.0, 0.0, 3.0]])
    for k in range(2000):
        fixes.sample(k, truth, rng)
        for f in fixes.deliver(k):
            delivered.append((k, f))
    assert [f.stamp for _, f in delivered[:3]] == [0, 2, 4]
    assert all(k - f.stamp == 3 for k, f in delivered)
    z = np.array([f.z for _, f in delivered])
    assert z[:, :, :2].std(axis=0) == pytest.approx(np.full((2, 2), 0.005), rel=0.1)
    assert (delivered[0][1].mask == 0b011).all()  # position only (UWB)


@pytest.mark.parametrize(("period", "latency", "heading"), [(1, 0, True), (2, 3, True),
                                                            (5, 2, False)])
def test_the_fused_step_is_the_components_bit_for_bit(period, latency, heading):
    """FusedPoseLayer (one compiled call per step) against PoseFixes, odometry_step and
    PoseEKF called one by one, on the same draws."""
    from formation_mj.sensing.ekf import FusedPoseLayer
    from formation_mj.sensing.sensors import odometry_step, pose_rows

    n, h, steps = 3, 0.01, 300
    rng = np.random.default_rng(7)
    truth = np.cumsum(rng.normal(0, 0.003, (steps, n, 3)), axis=0)
    angles = np.cumsum(rng.uniform(0, 0.2, (steps, n, 2)), axis=0)
    rates = rng.normal(0, 0.5, (steps, n))
    r = np.full(n, 0.06)
    enc, gyro = Encoders(1024), Gyro(0.01, bias=0.002)

    def parts():
        fixes = PoseFixes(n, period, latency, 0.005, 0.01, heading)
        x0 = truth[0].copy()
        ekf = PoseEKF(x0, np.diag([1e-6, 1e-6, 1e-4]), Q, buffer_steps=latency + 2)
        return fixes, ekf

    f1, e1 = parts()
    noise1, sens1 = np.random.default_rng(1), np.random.default_rng(2)
    e_prev = enc.read(angles[0])
    g_prev = gyro.read(rates[0], sens1)
    u, var = np.zeros((n, 2)), np.zeros((n, 2))
    stamp = np.zeros(n, dtype=np.int64)
    ref_seen, ref_rows = [], []
    for k in range(steps):
        f1.sample(k, truth[k], noise1)
        if k > 0:
            odometry_step(angles[k], rates[k], sens1.standard_normal(n), enc.resolution,
                          gyro.bias, gyro.noise_std, e_prev, g_prev, r, h,
                          enc.increment_variance, u, var)
            e1.predict(u, var)
        for fix in f1.deliver(k):
            e1.fix(fix.stamp, fix.z, fix.mask, fix.r)
            stamp[:] = fix.stamp
        rows = np.empty((6, n))
        pose_rows(e1.pose, truth[k], stamp, k, h, rows)
        ref_seen.append(e1.pose)
        ref_rows.append(rows)

    f2, e2 = parts()
    noise2, sens2 = np.random.default_rng(1), np.random.default_rng(2)
    fused = FusedPoseLayer(e2, f2, enc.read(angles[0]), gyro.read(rates[0], sens2),
                           enc.resolution, gyro.bias, gyro.noise_std, enc.increment_variance,
                           r, h)
    for k in range(steps):
        rows = np.empty((6, n))
        seen = fused.step(k, np.ascontiguousarray(truth[k]), angles[k], rates[k], noise2,
                          sens2, rows)
        np.testing.assert_array_equal(seen, ref_seen[k])
        np.testing.assert_array_equal(rows, ref_rows[k])
    np.testing.assert_array_equal(e2.P, e1.P)
    assert fused.taken == f1.taken
