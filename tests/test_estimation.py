"""Kalman filter on the position sensor: closed forms (least squares, Riccati) and noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from finsim.controllers.estimation import KalmanConfig, PositionKalman, process_noise, steady_state_gain, transition


def test_zero_process_noise_equals_least_squares_line():
    # q = 0 and a diffuse prior: the filter is recursive least squares, so its estimate
    # at the last sample is the least-squares straight line through the readings.
    rng = np.random.default_rng(3)
    t = np.arange(1, 41) * 0.05
    z = 1.5 + 0.4 * t + rng.normal(0.0, 0.03, t.size)
    cfg = KalmanConfig(position_noise_m=0.03, accel_noise_psd_m2_s3=0.0,
                       initial_position_std_m=1e4, initial_velocity_std_m_s=1e4)
    kf = PositionKalman(cfg)
    kf.reset(0.0, 0.0)
    kf.update_samples(t, z)
    slope, intercept = np.polyfit(t, z, 1)
    assert kf.velocity_m_s == pytest.approx(slope, abs=1e-6)
    assert kf.position_m == pytest.approx(intercept + slope * t[-1], abs=1e-6)


def test_constant_velocity_converges_to_truth():
    rng = np.random.default_rng(4)
    t = np.arange(1, 2001) * 0.02
    truth = 2.0 - 0.3 * t
    kf = PositionKalman(KalmanConfig(position_noise_m=0.05, accel_noise_psd_m2_s3=1e-4))
    kf.reset(0.0, 0.0)
    kf.update_samples(t, truth + rng.normal(0.0, 0.05, t.size))
    sd = np.sqrt(np.diag(kf.covariance))
    assert abs(kf.position_m - truth[-1]) < 4 * sd[0]
    assert abs(kf.velocity_m_s + 0.3) < 4 * sd[1]
    assert sd[0] < 0.05 / 3


def test_gain_converges_to_discrete_riccati_solution():
    cfg = KalmanConfig(position_noise_m=0.02, accel_noise_psd_m2_s3=0.05)
    dt = 0.04
    kf = PositionKalman(cfg)
    kf.reset(0.0, 0.0)
    kf.update_samples(np.arange(1, 401) * dt, np.zeros(400))
    np.testing.assert_allclose(kf.gain, steady_state_gain(dt, cfg), rtol=1e-8)


def test_estimate_beats_raw_sensor_and_matches_riccati_variance():
    # Truth: a random-acceleration trajectory from exactly the filter's model.
    rng = np.random.default_rng(5)
    cfg = KalmanConfig(position_noise_m=0.05, accel_noise_psd_m2_s3=0.02)
    dt, n = 0.02, 6000
    F, _ = transition(dt)
    L = np.linalg.cholesky(process_noise(dt, cfg.accel_noise_psd_m2_s3))
    x = np.zeros(2)
    kf = PositionKalman(cfg)
    kf.reset(0.0, 0.0)
    est_err, raw_err = [], []
    for k in range(1, n + 1):
        x = F @ x + L @ rng.normal(size=2)
        z = x[0] + rng.normal(0.0, cfg.position_noise_m)
        kf.update_samples([k * dt], [z])
        if k > 200:
            est_err.append(kf.position_m - x[0])
            raw_err.append(z - x[0])
    rms_est = float(np.sqrt(np.mean(np.square(est_err))))
    rms_raw = float(np.sqrt(np.mean(np.square(raw_err))))
    assert rms_est < 0.6 * rms_raw
    # Posterior steady-state std from the Riccati solution: (I - K H) P_prior.
    K = steady_state_gain(dt, cfg)
    import scipy.linalg
    P = scipy.linalg.solve_discrete_are(F.T, np.array([[1.0], [0.0]]),
                                        process_noise(dt, cfg.accel_noise_psd_m2_s3),
                                        np.array([[cfg.position_noise_m**2]]))
    post = (np.eye(2) - K @ np.array([[1.0, 0.0]])) @ P
    assert rms_est == pytest.approx(math.sqrt(post[0, 0]), rel=0.1)


def test_known_acceleration_input_removes_lag():
    # Constant acceleration, low process noise: with u the estimate has no lag.
    t = np.arange(1, 301) * 0.02
    a = 0.2
    truth = 0.5 * a * t**2
    cfg = KalmanConfig(position_noise_m=0.01, accel_noise_psd_m2_s3=1e-6)
    with_u, without_u = PositionKalman(cfg), PositionKalman(cfg)
    for kf in (with_u, without_u):
        kf.reset(0.0, 0.0)
    with_u.update_samples(t, truth, accel_m_s2=a)
    without_u.update_samples(t, truth)
    assert abs(with_u.position_m - truth[-1]) < 1e-6
    assert abs(with_u.velocity_m_s - a * t[-1]) < 1e-6
    assert abs(without_u.velocity_m_s - a * t[-1]) > 1e-3


@pytest.mark.parametrize("field, value", [
    ("position_noise_m", -0.1), ("position_noise_m", 0.0), ("accel_noise_psd_m2_s3", -1.0),
    ("initial_position_std_m", math.nan),
])
def test_bad_noise_raises(field, value):
    with pytest.raises(ValueError, match=field):
        KalmanConfig(**{field: value})


def test_samples_going_backwards_raise():
    kf = PositionKalman()
    kf.reset(0.0, 1.0)
    with pytest.raises(ValueError, match="increase"):
        kf.update_samples([0.5], [0.0])
    with pytest.raises(ValueError, match="finite"):
        kf.update_sample(1.1, float("nan"))
    with pytest.raises(ValueError, match="increase"):
        kf.update_sample(0.5, 0.0)


def test_update_samples_is_bit_identical_to_filterpy():
    # PositionKalman runs filterpy's predict/update arithmetic itself (no bookkeeping);
    # filterpy's own methods on the same sequence must give the same bits.
    from filterpy.kalman import KalmanFilter

    from finsim.controllers.estimation import PositionKalman, process_noise, transition

    rng = np.random.default_rng(7)
    kf = PositionKalman()
    kf.reset(0.3, 0.0)
    ref = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    ref.H = np.array([[1.0, 0.0]])
    ref.R = np.array([[kf.config.position_noise_m ** 2]])
    ref.x = kf.kf.x.copy()
    ref.P = kf.kf.P.copy()
    t_prev = 0.0
    times = np.cumsum(rng.choice([0.024, 0.024, 0.036], size=200))
    for i, tk in enumerate(times):
        zk, ak = float(rng.normal(0.3, 0.05)), float(rng.normal(0.0, 0.2))
        if i % 2:  # the one-sample call (floats) and the array path alike
            kf.update_sample(tk, zk, accel_m_s2=ak)
        else:
            kf.update_samples(np.array([tk]), np.array([zk]), accel_m_s2=np.array(ak))
        F, B = transition(tk - t_prev)
        ref.predict(u=np.array([[ak]]), B=B, F=F, Q=process_noise(tk - t_prev, kf.config.accel_noise_psd_m2_s3))
        ref.update(np.array([[zk]]))
        t_prev = tk
        np.testing.assert_array_equal(kf.kf.x, ref.x)
        np.testing.assert_array_equal(kf.kf.P, ref.P)
        np.testing.assert_array_equal(kf.gain, ref.K)


def test_one_sample_path_checks_like_the_array_path():
    from finsim.controllers.estimation import PositionKalman

    kf = PositionKalman()
    kf.reset(0.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        kf.update_samples([1.1], [float("nan")])
    with pytest.raises(ValueError, match="increase"):
        kf.update_samples([0.5], [0.0])


@pytest.mark.parametrize("psd, noise", [(0.01, 0.02), (0.3, 0.005), (1e-5, 0.1)])
def test_scalar_filter_is_filterpys_filter_over_long_irregular_runs(psd, noise):
    """The closed-form update (Python floats) against filterpy's own predict/update.

    2000 samples with irregular intervals and predict_to splits (as the closed loop
    makes them): the estimate within 1e-12 relative of filterpy's, and on this
    machine's numpy bit-identical.
    """
    from filterpy.kalman import KalmanFilter

    from finsim.controllers.estimation import KalmanConfig, PositionKalman, process_noise, transition

    rng = np.random.default_rng(11)
    kf = PositionKalman(KalmanConfig(position_noise_m=noise, accel_noise_psd_m2_s3=psd))
    kf.reset(-0.7, 0.0, velocity_m_s=0.2)
    ref = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    ref.H = np.array([[1.0, 0.0]])
    ref.R = np.array([[noise ** 2]])
    ref.x = kf.kf.x.copy()
    ref.P = kf.kf.P.copy()
    t_prev = 0.0
    for tk in np.cumsum(rng.uniform(0.001, 0.05, size=2000)):
        ak = float(rng.normal(0.0, 0.5))
        if rng.random() < 0.3:  # a cycle boundary between samples
            t_mid = t_prev + 0.5 * (tk - t_prev)
            kf.predict_to(t_mid)
            F, B = transition(t_mid - t_prev)
            ref.predict(u=np.array([[0.0]]), B=B, F=F, Q=process_noise(t_mid - t_prev, psd))
            t_prev = t_mid
        zk = float(rng.normal(0.3, 0.5))
        kf.update_sample(tk, zk, accel_m_s2=ak)
        F, B = transition(tk - t_prev)
        ref.predict(u=np.array([[ak]]), B=B, F=F, Q=process_noise(tk - t_prev, psd))
        ref.update(np.array([[zk]]))
        t_prev = tk
        np.testing.assert_allclose([kf.position_m, kf.velocity_m_s], ref.x[:, 0], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(kf.covariance, ref.P, rtol=1e-12, atol=1e-18)
        np.testing.assert_array_equal(kf.kf.x, ref.x)
        np.testing.assert_array_equal(kf.kf.P, ref.P)
        np.testing.assert_array_equal(kf.gain, ref.K)


@pytest.mark.parametrize("use_kernel", [True, False])
def test_thrust_driven_cycles_are_the_per_sample_path_bit_for_bit(use_kernel):
    """update_samples_with_thrust (the C loop when built, or its Python loop) against the
    closed loop's former per-sample calls: accel from SurgeParameters.acceleration_m_s2 at
    the current velocity, then update_sample; bit-identical, and filterpy's within 1e-12."""
    from filterpy.kalman import KalmanFilter

    from finsim.controllers import estimation
    from finsim.controllers.estimation import KalmanConfig, PositionKalman, process_noise, transition
    from finsim.plant.base import SurgeParameters

    if use_kernel and (estimation._kalman is None or not estimation._kernel_agrees()):
        pytest.skip("the Kalman kernel is not built, or its F P F' rounds unlike this numpy")
    rng = np.random.default_rng(13)
    cfg = KalmanConfig(position_noise_m=0.02, accel_noise_psd_m2_s3=0.05)
    vehicle = SurgeParameters()
    new, old = PositionKalman(cfg), PositionKalman(cfg)
    new.use_kernel = use_kernel
    ref = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    ref.H, ref.R = np.array([[1.0, 0.0]]), np.array([[cfg.position_noise_m ** 2]])
    for kf in (new, old):
        kf.reset(0.2, 0.0, velocity_m_s=-0.1)
    ref.x, ref.P, t_ref = old.kf.x.copy(), old.kf.P.copy(), 0.0
    t0 = 0.0
    for _ in range(60):  # cycles: a predict_to at the cycle start, then its samples
        t_cycle = t0 + float(rng.uniform(0.4, 1.2))
        times = np.arange(t0 + 0.024 - (t0 % 0.024), t_cycle, 0.024)
        readings = rng.normal(0.5, 0.3, times.size)
        thrust = float(rng.normal(0.0, 0.8))
        new.update_samples_with_thrust(times, readings, thrust, vehicle.effective_mass_kg,
                                       vehicle.drag_linear_n_s_m, vehicle.drag_quadratic_n_s2_m2)
        for ts, zs in zip(times, readings):
            acc = vehicle.acceleration_m_s2(thrust, old.velocity_m_s)
            old.update_sample(ts, zs, accel_m_s2=acc)
            F, B = transition(float(ts) - t_ref)
            ref.predict(u=np.array([[acc]]), B=B, F=F, Q=process_noise(float(ts) - t_ref, cfg.accel_noise_psd_m2_s3))
            ref.update(np.array([[zs]]))
            t_ref = float(ts)
        assert (new.position_m, new.velocity_m_s, new.time_s) == (old.position_m, old.velocity_m_s, old.time_s)
        np.testing.assert_array_equal(new.covariance, old.covariance)
        np.testing.assert_array_equal(new.gain, old.gain)
        np.testing.assert_allclose([new.position_m, new.velocity_m_s], ref.x[:, 0], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(new.covariance, ref.P, rtol=1e-12, atol=1e-18)
        t0 = t_cycle
        for kf in (new, old):
            kf.predict_to(t0)
        F, B = transition(t0 - t_ref)
        ref.predict(u=np.array([[0.0]]), B=B, F=F, Q=process_noise(t0 - t_ref, cfg.accel_noise_psd_m2_s3))
        t_ref = t0


def test_thrust_driven_update_checks_its_inputs():
    from finsim.controllers.estimation import PositionKalman

    kf = PositionKalman()
    kf.reset(0.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        kf.update_samples_with_thrust([1.1], [float("nan")], 0.1, 7.7, 0.05, 1.7)
    with pytest.raises(ValueError, match="finite"):
        kf.update_samples_with_thrust([1.1], [0.0], float("inf"), 7.7, 0.05, 1.7)
    with pytest.raises(ValueError, match="increase"):
        kf.update_samples_with_thrust([0.5], [0.0], 0.1, 7.7, 0.05, 1.7)
    with pytest.raises(ValueError, match="increase"):
        kf.update_samples_with_thrust([1.2, 1.1], [0.0, 0.0], 0.1, 7.7, 0.05, 1.7)
    with pytest.raises(ValueError, match="same length"):
        kf.update_samples_with_thrust([1.2, 1.3], [0.0], 0.1, 7.7, 0.05, 1.7)
