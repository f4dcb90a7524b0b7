"""PID position controller: limits, anti-windup, settling on an ideal thrust actuator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from finsim.controllers.pid import DEFAULT_GAINS, PID, PIDConfig

MASS_KG = 6.0  # point mass of the test plant (includes added mass), kg
DRAG_LIN_N_S_M = 0.5  # linear drag, N/(m/s)
DRAG_QUAD_N_S2_M2 = 8.0  # quadratic drag, N/(m/s)^2


def simulate(pid: PID, target_m: float, n_cycles: int, disturbance_n: float = 0.0,
             cycle_s=(0.6, 0.9, 1.2), sub_dt_s: float = 0.005):
    """Ideal thrust actuator: thrust applied = request, held over each cycle.

    The cycle length varies (as it does with the gait frequency); the PID sees the
    true position and the length of the cycle that just ended.
    """
    x = v = 0.0
    dt_prev = cycle_s[0]
    xs, us = [], []
    for k in range(n_cycles):
        u = pid.update(target_m, x, dt_prev, velocity_m_s=v)
        dt = cycle_s[k % len(cycle_s)]
        n = int(round(dt / sub_dt_s))
        for _ in range(n):
            f = u + disturbance_n - DRAG_LIN_N_S_M * v - DRAG_QUAD_N_S2_M2 * v * abs(v)
            v += f / MASS_KG * sub_dt_s
            x += v * sub_dt_s
        dt_prev = n * sub_dt_s
        xs.append(x)
        us.append(u)
    return np.array(xs), np.array(us)


def test_settles_without_steady_state_error_with_integral_action():
    # A constant disturbance force (a current): only the integral removes the offset.
    cfg = PIDConfig(kp_n_per_m=2.0, ki_n_per_m_s=0.3, kd_n_s_per_m=4.0, integral_zone_m=math.inf)
    xs, us = simulate(PID(cfg), 1.0, 150, disturbance_n=-0.3)
    assert abs(xs[-1] - 1.0) < 1e-3
    assert np.all(np.abs(xs[-20:] - 1.0) < 1e-2)
    # At rest on the target the request cancels the disturbance exactly.
    assert us[-1] == pytest.approx(0.3, abs=1e-3)


def test_pd_alone_keeps_the_closed_form_offset():
    # Without integral action the offset is F_d / kp at rest (drag is zero at v = 0).
    cfg = PIDConfig(kp_n_per_m=2.0, ki_n_per_m_s=0.0, kd_n_s_per_m=4.0)
    xs, _ = simulate(PID(cfg), 1.0, 150, disturbance_n=-0.3)
    assert xs[-1] == pytest.approx(1.0 - 0.3 / 2.0, abs=1e-3)


def test_default_gains_settle_on_ideal_actuator():
    # 80 cycles: the MuJoCo-tuned gains (kd / kp = 2 s) approach this heavier-drag test
    # plant more slowly than the earlier (3, 6) did in 60; the bounds are unchanged.
    for disturbance_n in (0.0, -0.1):
        xs, us = simulate(PID(DEFAULT_GAINS), 2.0, 80, disturbance_n=disturbance_n)
        assert abs(xs[-1] - 2.0) < 1e-3
        assert xs.max() < 2.05  # overshoot under 5 cm on a 2 m step
        assert np.all(np.abs(us) <= 1.2 + 1e-12)


def test_integral_zone_freezes_far_from_target():
    pid = PID(PIDConfig(kp_n_per_m=0.01, ki_n_per_m_s=0.1, kd_n_s_per_m=0.0, integral_zone_m=0.5))
    pid.update(1.0, 0.0, 1.0, velocity_m_s=0.0)  # |e| = 1 > 0.5: no integration
    assert pid.integral_m_s == 0.0
    pid.update(1.0, 0.6, 1.0, velocity_m_s=0.0)  # |e| = 0.4: integrates 0.4 m s
    assert pid.integral_m_s == pytest.approx(0.4)


def test_output_respects_limits():
    cfg = PIDConfig(kp_n_per_m=50.0, ki_n_per_m_s=1.0, kd_n_s_per_m=1.0,
                    output_min_n=-0.7, output_max_n=0.9)
    _, us = simulate(PID(cfg), 8.0, 60)
    assert us.max() == pytest.approx(0.9)
    assert us.min() >= -0.7
    _, us = simulate(PID(cfg), -8.0, 60)
    assert us.min() == pytest.approx(-0.7)


def test_conditional_integration_freezes_integral_in_saturation():
    # Vehicle stuck at 0, target far away: the output saturates at once, and the
    # integral must not grow at all (closed form: stays exactly 0).
    pid = PID(PIDConfig(kp_n_per_m=1.0, ki_n_per_m_s=0.5, kd_n_s_per_m=0.0, integral_zone_m=math.inf))
    for _ in range(100):
        assert pid.update(10.0, 0.0, 0.5, velocity_m_s=0.0) == 1.2
    assert pid.integral_m_s == 0.0
    # When the error changes sign the output leaves saturation at once.
    out = pid.update(-0.5, 0.0, 0.5, velocity_m_s=0.0)
    assert out == pytest.approx(-0.5 + 0.5 * (-0.25))


def test_integral_is_exact_sum_when_unsaturated_and_bounded():
    pid = PID(PIDConfig(kp_n_per_m=0.1, ki_n_per_m_s=0.2, kd_n_s_per_m=0.0, integral_zone_m=math.inf))
    dts = [0.5, 0.8, 1.1, 0.6]
    for dt in dts:
        pid.update(1.0, 0.0, dt, velocity_m_s=0.0)
    assert pid.integral_m_s == pytest.approx(sum(dts))
    # Integrating long enough reaches the bound ki * I <= output_max_n, never more.
    for _ in range(200):
        pid.update(1.0, 0.0, 1.0, velocity_m_s=0.0)
        assert pid.config.ki_n_per_m_s * pid.integral_m_s <= 1.2 + 1e-12


def test_derivative_on_measurement_no_kick_on_target_step():
    pid = PID(PIDConfig(kp_n_per_m=0.1, ki_n_per_m_s=0.0, kd_n_s_per_m=5.0))
    pid.update(0.0, 0.0, 0.5)
    out = pid.update(1.0, 0.0, 0.5)  # target steps, position still: only kp * e
    assert out == pytest.approx(0.1)


def test_differenced_velocity_is_low_passed():
    cfg = PIDConfig(kp_n_per_m=0.0, ki_n_per_m_s=0.0, kd_n_s_per_m=1.0, derivative_tau_s=0.5)
    pid = PID(cfg)
    pid.update(0.0, 0.0, 0.5)
    out = pid.update(0.0, 0.1, 0.5)  # raw velocity 0.2 m/s, alpha = 0.5 / (0.5 + 0.5)
    assert out == pytest.approx(-0.5 * 0.2)


@pytest.mark.parametrize("field, value", [
    ("kp_n_per_m", -1.0), ("ki_n_per_m_s", math.nan), ("kd_n_s_per_m", math.inf),
    ("derivative_tau_s", -0.1), ("output_max_n", math.nan), ("integral_zone_m", 0.0),
])
def test_bad_gains_raise(field, value):
    with pytest.raises(ValueError, match=field):
        PIDConfig(**{field: value})


def test_unordered_limits_raise():
    with pytest.raises(ValueError, match="output_min_n"):
        PIDConfig(output_min_n=1.0, output_max_n=-1.0)


def test_bad_update_inputs_raise():
    pid = PID()
    with pytest.raises(ValueError, match="dt_s"):
        pid.update(1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="position_m"):
        pid.update(1.0, math.nan, 0.5)
