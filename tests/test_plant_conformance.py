"""One set of invariants run over every plant (as dm_control's suite_test runs over every domain).

Each plant is built the way the closed loop builds it (``finsim.experiment.make_plant``)
from the names in ``finsim.plant.PLANTS``; the MuJoCo plants skip cleanly without
dm_control.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from finsim import experiment
from finsim.forward import SymmetricForwardModel
from finsim.plant import PLANTS, CycleObservation, Plant, PointMassPlant, SurgeParameters, steps_per_cycle

GAITS = np.array([[35.0, 20.0, 2.0, 0.0], [25.0, 25.0, 1.25, 0.05], [-30.0, -30.0, 1.0, 0.0]])


class RippleThrust(SymmetricForwardModel):
    """Test forward model: 0.4 N mean with a ripple, the same for every positive gait."""

    def _positive_thrust_history_n(self, g):
        j = np.arange(50)
        return np.broadcast_to(0.4 + 0.2 * np.sin(2 * np.pi * j / 50), (len(g), 50)).copy()


def make(name: str, seed: int = 0, noise_m: float = 0.02) -> Plant:
    if name != "point-mass":
        pytest.importorskip("dm_control", reason="the MuJoCo plants need dm_control")
    config = experiment.ClosedLoopConfig(plant=name, searchers=("gps",), weights=(1.0,),
                                         position_noise_m=noise_m)
    return experiment.make_plant(config, RippleThrust(), np.random.default_rng(seed))


def run(plant: Plant) -> list[CycleObservation]:
    return [plant.step(g) for g in GAITS]


@pytest.mark.parametrize("name", PLANTS)
def test_follows_the_protocol_and_starts_at_rest(name):
    plant = make(name)
    assert isinstance(plant, Plant)
    plant.reset()
    assert plant.time_s == 0.0 and plant.position_m == pytest.approx(0.0, abs=1e-12)
    assert isinstance(plant.surge_parameters(), SurgeParameters)


@pytest.mark.parametrize("name", PLANTS)
def test_a_cycle_is_whole_physics_steps_with_sensor_samples_on_the_clock(name):
    plant = make(name)
    dt, period = 0.002, 0.02  # the closed-loop defaults
    t_prev = plant.time_s
    for g, obs in zip(GAITS, run(plant)):
        n = steps_per_cycle(g[2], dt)
        assert obs.n_physics_steps == n and obs.thrust_history_n.shape == (n,)
        assert obs.time_s == pytest.approx(t_prev + n * dt)
        assert obs.cycle_duration_s == pytest.approx(n * dt)
        ts = obs.sample_times_s
        assert ts.shape == obs.sample_positions_m.shape and len(ts) >= math.floor(n * dt / period)
        assert np.all((ts > t_prev - 1e-12) & (ts <= obs.time_s + 1e-12))
        assert np.allclose(ts / period, np.round(ts / period))
        assert obs.thrust_applied_n == pytest.approx(float(np.mean(obs.thrust_history_n)))
        assert np.all(np.isfinite(obs.as_vector())) and obs.as_vector().shape == (7,)
        t_prev = obs.time_s
    assert plant.time_s == pytest.approx(t_prev)


@pytest.mark.parametrize("name", PLANTS)
def test_same_seed_same_trajectory(name):
    a, b, c = run(make(name, seed=3)), run(make(name, seed=3)), run(make(name, seed=4))
    for oa, ob in zip(a, b):
        assert oa.true_position_m == ob.true_position_m
        np.testing.assert_array_equal(oa.sample_positions_m, ob.sample_positions_m)
    assert any(not np.array_equal(oa.sample_positions_m, oc.sample_positions_m) for oa, oc in zip(a, c))


@pytest.mark.parametrize("name", PLANTS)
def test_noise_free_sensor_reads_the_true_position_at_the_end_of_a_sampled_cycle(name):
    plant = make(name, noise_m=0.0)
    for obs in run(plant):
        if len(obs.sample_times_s) and obs.sample_times_s[-1] == pytest.approx(obs.time_s):
            assert obs.sample_positions_m[-1] == pytest.approx(obs.true_position_m, abs=1e-12)


@pytest.mark.parametrize("name", PLANTS)
def test_forward_thrust_moves_the_vehicle_forward(name):
    plant = make(name)
    for _ in range(3):
        obs = plant.step(GAITS[0])
    assert obs.thrust_applied_n > 0 and obs.true_velocity_m_s > 0 and obs.true_position_m > 0


def test_point_mass_terminal_speed_closed_form():
    # Constant thrust 1 N (mean of a flat history), drag c1 v + c2 v^2 = T at terminal speed.
    class Flat(SymmetricForwardModel):
        def _positive_thrust_history_n(self, g):
            return np.ones((len(g), 50))

    veh = SurgeParameters()
    plant = PointMassPlant(Flat(), veh, 0.002, 10, 0.0, np.random.default_rng(0))
    for _ in range(60):
        out = plant.step(np.array([30.0, 30.0, 1.0, 0.0]))
    c1, c2 = veh.drag_linear_n_s_m, veh.drag_quadratic_n_s2_m2
    v_term = (-c1 + math.sqrt(c1 * c1 + 4 * c2 * 1.0)) / (2 * c2)
    assert out.velocity_m_s == pytest.approx(v_term, rel=1e-6)
    assert veh.terminal_speed_m_s(1.0) == pytest.approx(v_term, rel=1e-12)


def test_point_mass_vehicle_matches_the_mujoco_vehicle():
    env_mod = pytest.importorskip("finsim.plant.mujoco_vehicle")
    sp = env_mod.UUVEnv(env_mod.EnvConfig(plant="blade-element")).surge_parameters()
    veh = SurgeParameters()
    assert veh.effective_mass_kg == pytest.approx(sp.effective_mass_kg, rel=1e-3)
    assert veh.drag_linear_n_s_m == pytest.approx(sp.drag_linear_n_s_m, rel=1e-3)
    assert veh.drag_quadratic_n_s2_m2 == pytest.approx(sp.drag_quadratic_n_s2_m2, rel=1e-3)


def test_estimator_acceleration_is_the_drag_law_bit_for_bit():
    """acceleration_m_s2 (scalar arithmetic) = (T - drag_n(v)) / m_eff (numpy's), same bits."""
    import numpy as np

    from finsim.plant.base import SurgeParameters

    rng = np.random.default_rng(2)
    for p in (SurgeParameters(), SurgeParameters(np.float64(5.3), 0.2, np.float64(0.9))):
        for v, t in zip(np.concatenate([rng.normal(0, 0.5, 300), [0.0, -0.0]]), rng.normal(0, 1, 302)):
            want = (float(t) - float(p.drag_n(float(v)))) / p.effective_mass_kg
            assert p.acceleration_m_s2(float(t), float(v)) == want
