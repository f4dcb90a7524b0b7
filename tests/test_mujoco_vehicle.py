"""finsim.plant.mujoco_vehicle: the MuJoCo vehicle driven one gait per cycle, against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from finsim import gait as gait_mod
from finsim import hydro
from finsim.plant.mujoco_vehicle import (EnvConfig, PhysicsDivergedError, UUVEnv, scene_path)
from finsim.motor import DEFAULT_MOTOR

C1 = 0.05  # linear hull drag, N/(m/s) (models/mjcf/uuv.xml hull_surge damping)
C2 = 1.767  # quadratic hull drag, N/(m/s)^2 (custom numeric hull_drag_quadratic_n_s2_m2)


class ConstantThrust:
    """Fake forward model: a flat thrust history (the same for every gait)."""

    def __init__(self, thrust_n):
        self.thrust_n = thrust_n

    def thrust_history_n(self, gaits):
        return np.full((np.atleast_2d(gaits).shape[0], 50), self.thrust_n)


class SineThrust:
    """Fake forward model: mean + amplitude * sin(2 pi j / 50)."""

    def thrust_history_n(self, gaits):
        j = np.arange(50)
        return np.broadcast_to(0.4 + 0.3 * np.sin(2 * np.pi * j / 50), (np.atleast_2d(gaits).shape[0], 50))


GAIT = np.array([35.0, 20.0, 2.0, 0.0])  # attainable at 2 Hz


def test_constant_force_without_drag_accelerates_at_f_over_m_eff():
    thrust = 0.8
    env = UUVEnv(EnvConfig(drag_scale=0.0), forward_model=ConstantThrust(thrust))
    m_eff = env.surge_parameters().effective_mass_kg
    assert m_eff == pytest.approx(7.7283, rel=1e-4)  # hull + fins + added mass (test_mjcf)
    dt = env.config.physics_dt_s
    steps = 0
    for _ in range(4):
        obs = env.step(GAIT)
        steps += obs.n_physics_steps
    a = thrust / m_eff
    t = steps * dt
    assert obs.true_velocity_m_s == pytest.approx(a * t, rel=1e-9)
    # semi-implicit Euler: x_n = a dt^2 n (n + 1) / 2, the closed form a t^2 / 2 + a t dt / 2
    assert obs.true_position_m == pytest.approx(a * dt * dt * steps * (steps + 1) / 2, rel=1e-9)
    assert obs.true_position_m == pytest.approx(0.5 * a * t * t, rel=2 * dt / t)
    assert obs.thrust_applied_n == pytest.approx(thrust)


def test_free_model_follows_the_same_surge_law():
    env = UUVEnv(EnvConfig(model="free", drag_scale=0.0), forward_model=ConstantThrust(0.8))
    obs = [env.step(GAIT) for _ in range(4)][-1]
    a = 0.8 / env.surge_parameters().effective_mass_kg
    assert obs.true_velocity_m_s == pytest.approx(a * obs.time_s, rel=1e-3)


def test_with_drag_reaches_the_analytic_terminal_speed():
    thrust = 1.0
    env = UUVEnv(EnvConfig(), forward_model=ConstantThrust(thrust))
    p = env.surge_parameters()
    assert (p.drag_linear_n_s_m, p.drag_quadratic_n_s2_m2) == pytest.approx((C1, C2))
    v_term = (-C1 + math.sqrt(C1 * C1 + 4 * C2 * thrust)) / (2 * C2)
    for _ in range(80):  # 40 s, about 14 time constants m / (2 c2 v)
        obs = env.step(GAIT)
    assert obs.true_velocity_m_s == pytest.approx(v_term, rel=1e-4)
    assert p.terminal_speed_m_s(thrust) == pytest.approx(v_term, rel=1e-12)


def test_position_servos_track_a_2_hz_history():
    # Documented in models/mjcf/README.md: within 1 deg at 2 Hz (measured ~0.5 deg).
    env = UUVEnv(EnvConfig(plant="blade-element", record_fin_history=True))
    for _ in range(3):
        obs = env.step(GAIT)
    n = obs.n_physics_steps
    assert n == 250
    # fin history row k is after step k, i.e. at phase (k + 1) / n
    h = DEFAULT_MOTOR.histories(GAIT[None], samples_per_cycle=n, start_cycle=1.0 / n)
    ref = np.radians(np.stack([h.stroke_deg[0], h.pitch_deg[0]], axis=1))
    err_deg = np.degrees(np.abs(obs.fin_history_rad[:, :2] - ref))
    assert err_deg.max() < 1.0
    assert np.sqrt(np.mean(err_deg ** 2)) < 0.3
    # the mirror fins move identically
    assert np.array_equal(obs.fin_history_rad[:, :2], obs.fin_history_rad[:, 2:])


def test_same_seed_same_trajectory_and_noise():
    def run(seed):
        env = UUVEnv(EnvConfig(position_noise_m=0.02, velocity_noise_m_s=0.01),
                     forward_model=SineThrust(), rng=np.random.default_rng(seed))
        return [env.step(g) for g in ([30, 20, 1.5, 0.0], [40, 25, 1.0, 0.0625], GAIT)]

    a, b, c = run(7), run(7), run(8)
    for x, y in zip(a, b):
        assert np.array_equal(x.as_vector(), y.as_vector())
        assert np.array_equal(x.sample_positions_m, y.sample_positions_m)
    assert not np.array_equal(a[-1].sample_positions_m, c[-1].sample_positions_m)
    assert a[-1].true_position_m == c[-1].true_position_m  # noise never feeds back


def test_sensor_samples_are_on_the_global_sensor_clock():
    env = UUVEnv(EnvConfig(sensor_period_s=0.02), forward_model=ConstantThrust(0.5))
    t_all = []
    for g in ([30, 20, 0.75, 0.0], [30, 20, 1.3, 0.0]):
        obs = env.step(g)
        assert obs.cycle_duration_s == pytest.approx(round(1 / (g[2] * 0.002)) * 0.002)
        t_all.extend(obs.sample_times_s)
    t_all = np.array(t_all)
    assert np.allclose(np.diff(t_all), 0.02)
    assert t_all[0] == pytest.approx(0.02)
    # zero noise: the readings are the true positions (the last one, at the cycle end)
    if math.isclose(t_all[-1], obs.time_s):
        assert obs.sample_positions_m[-1] == obs.true_position_m


def test_surrogate_thrust_history_is_interpolated_over_the_cycle():
    env = UUVEnv(EnvConfig(), forward_model=SineThrust())
    obs = env.step(GAIT)  # 250 steps: 5 per history sample, so the mean is exact
    assert obs.thrust_history_n.shape == (250,)
    assert obs.thrust_applied_n == pytest.approx(0.4, abs=1e-12)
    assert obs.thrust_history_n[::5] == pytest.approx(SineThrust().thrust_history_n(GAIT)[0])


@pytest.mark.parametrize("changes, field", [
    ({"plant": "lstm"}, "plant"), ({"model": "sub"}, "model"),
    ({"position_noise_m": -0.1}, "position_noise_m"), ({"velocity_noise_m_s": math.nan}, "velocity_noise_m_s"),
    ({"physics_dt_s": 0.0}, "physics_dt_s"), ({"physics_dt_s": -0.002}, "physics_dt_s"),
    ({"sensor_period_s": 0.021}, "sensor_period_s"), ({"sensor_period_s": 0.001}, "sensor_period_s"),
    ({"drag_scale": -1.0}, "drag_scale"), ({"seed": -1}, "seed"),
    ({"initial_position_m": math.inf}, "initial_position_m"),
])
def test_bad_config_raises_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**changes)


def test_bad_env_arguments_raise_before_running():
    with pytest.raises(ValueError, match="forward_model"):
        UUVEnv(EnvConfig(plant="surrogate"))
    with pytest.raises(ValueError, match="rng"):
        UUVEnv(EnvConfig(plant="blade-element"), rng=42)
    env = UUVEnv(EnvConfig(), forward_model=ConstantThrust(0.5))
    with pytest.raises(ValueError, match="flap_freq_hz"):
        env.step([30, 20, 3.0, 0.0])
    with pytest.raises(ValueError, match="opposite signs"):
        env.step([30, -20, 1.0, 0.0])
    assert env.step_count == 0
    with pytest.raises(ValueError, match="non-finite"):
        UUVEnv(EnvConfig(), forward_model=ConstantThrust(math.nan)).step(GAIT)
    with pytest.raises(ValueError, match="range"):
        UUVEnv(EnvConfig(), forward_model=ConstantThrust(50.0)).step(GAIT)


def test_diverged_physics_raises_a_named_error():
    env = UUVEnv(EnvConfig(plant="blade-element"))
    env.physics.model.ptr.actuator_gainprm[0, 0] = 1e12  # absurd servo gain
    env.physics.model.ptr.actuator_biasprm[0, 1] = -1e12
    with pytest.raises(PhysicsDivergedError):
        for _ in range(3):
            env.step(GAIT)


def test_blade_element_zero_gait_gives_zero_surge_force():
    env = UUVEnv(EnvConfig(plant="blade-element"))
    obs = env.step([0.0, 0.0, 1.25, 0.0])
    assert np.all(obs.thrust_history_n == 0.0)
    assert obs.true_position_m == 0.0
    # stroke without pitch: the plate stays level and drag is normal to x (finsim.hydro)
    obs = env.step([40.0, 0.0, 1.25, 0.0])
    assert np.abs(obs.thrust_history_n).max() < 1e-12
    assert obs.true_position_m == 0.0


def test_blade_element_positive_gait_moves_forward_and_matches_the_tank():
    env = UUVEnv(EnvConfig(plant="blade-element"))
    g = np.array([45.0, 30.0, 1.0, 0.0])
    obs = [env.step(g) for _ in range(3)][-1]
    assert obs.thrust_applied_n > 0.3
    assert obs.true_position_m > 0 and obs.true_velocity_m_s > 0
    # The tank's thrust of the motor histories (no servo). The MuJoCo servos round the
    # pitch reversals (rates and accelerations differ from the motor model's), which
    # lowers the thrust: measured 0.817 vs 0.891 N (8 %) here, 2.5 % at (35, 20, 2, 0).
    tank = hydro.thrust_from_histories(DEFAULT_MOTOR.histories(g[None], samples_per_cycle=1000))[0]
    assert 0.85 * tank.mean() < obs.thrust_applied_n < tank.mean()


def test_blade_element_reverse_gait_negates_the_thrust():
    a = UUVEnv(EnvConfig(plant="blade-element")).step([45.0, 30.0, 1.0, 0.0625])
    b = UUVEnv(EnvConfig(plant="blade-element")).step(gait_mod.mirror([45.0, 30.0, 1.0, 0.0625])[0])
    assert b.thrust_history_n == pytest.approx(-a.thrust_history_n, abs=1e-9)
    assert b.true_position_m == pytest.approx(-a.true_position_m, abs=1e-12)


def test_accessors_return_copies_and_target_marker_moves():
    env = UUVEnv(EnvConfig(), forward_model=ConstantThrust(0.5))
    angles = env.physics.fin_angles_rad()
    angles[:] = 99.0
    assert np.all(env.physics.fin_angles_rad() == 0.0)
    env.set_target_m(4.5)
    assert env.physics.target_position_m() == 4.5
    assert env.scene_path == scene_path("surge") and env.scene_path.exists()
    with pytest.raises(ValueError, match="model"):
        scene_path("sub")
    env.reset(position_m=2.0)
    assert env.position_m == 2.0 and env.time_s == 0.0
