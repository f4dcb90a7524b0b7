"""The point-mass plant: a surge point mass driven by the forward model's thrust.

Step of the data flow: thrust -> **vehicle** -> sensors, without MuJoCo: mass + added
mass, linear + quadratic drag (:class:`finsim.plant.base.SurgeParameters`), integrated
at the physics step. Fast, and the ideal plant the tests use (``point-mass`` in the
closed loop).
"""

from __future__ import annotations

import math

import numpy as np

from finsim.plant.base import (CycleObservation, PositionSensor, SurgeParameters, steps_per_cycle,
                               thrust_at_steps_n)


class PointMassPlant:
    """Surge point mass driven by the forward model's thrust history (``point-mass``).

    Each cycle of a gait with frequency ``ff`` lasts ``round(1 / (ff dt))`` physics steps
    of ``dt = physics_dt_s``; the thrust at each step is the gait's 50-sample thrust
    history (``forward_model.thrust_history_n``), linearly interpolated in phase, or its
    mean when the model has no history. Semi-implicit Euler. The position sensor reads
    every ``steps_per_sample`` steps (on the global step count) with Gaussian noise.

    Noise stream: each cycle draws ``n // steps_per_sample + 2`` standard normals and
    uses the first ``k`` for its ``k`` samples; the end-of-cycle ``position_m`` and
    ``velocity_m_s`` of the observation are the exact state (seeded runs keep their
    numbers with this layout). There are no fins: ``fin_angles_rad`` is zeros.

    Raises:
      FloatingPointError: the state became non-finite during a cycle.
    """

    def __init__(self, forward_model, vehicle: SurgeParameters, physics_dt_s: float,
                 steps_per_sample: int, position_noise_m: float, rng: np.random.Generator):
        self.forward_model = forward_model
        self.vehicle = vehicle
        self.dt = float(physics_dt_s)
        self.sensor = PositionSensor(self.dt, int(steps_per_sample), float(position_noise_m))
        self.rng = rng
        self.reset()

    def surge_parameters(self) -> SurgeParameters:
        return self.vehicle

    def reset(self) -> None:
        self.step_count = 0
        self.position_m = 0.0
        self.velocity_m_s = 0.0

    @property
    def time_s(self) -> float:
        return self.step_count * self.dt

    def read_position_m(self) -> float:
        return self.sensor.reading_m(self.position_m, self.rng)

    def step(self, gait) -> CycleObservation:
        g = np.asarray(gait, dtype=float).reshape(1, 4)
        n = steps_per_cycle(g[0, 2], self.dt)
        if hasattr(self.forward_model, "thrust_history_n"):
            thrust = thrust_at_steps_n(np.asarray(self.forward_model.thrust_history_n(g), dtype=float)[0], n)
        else:
            thrust = np.full(n, float(self.forward_model.mean_thrust_n(g)[0]))
        v_ = self.vehicle
        m_eff, c1, c2 = v_.effective_mass_kg, v_.drag_linear_n_s_m, v_.drag_quadratic_n_s2_m2
        x, v, dt = self.position_m, self.velocity_m_s, self.dt
        k0 = self.step_count
        noise = self.rng.standard_normal(n // self.sensor.steps_per_sample + 2)
        pos = np.empty(n)
        for i in range(n):
            # SurgeParameters' law, inlined: this loop runs once per physics step
            v += (thrust[i] - c1 * v - c2 * v * abs(v)) / m_eff * dt
            x += v * dt
            pos[i] = x
        if not (math.isfinite(x) and math.isfinite(v)):
            raise FloatingPointError(f"PointMassPlant: state diverged (x = {x}, v = {v})")
        self.position_m, self.velocity_m_s = x, v
        self.step_count += n
        hit = self.sensor.sample_mask(k0, n)
        k = int(hit.sum())
        return CycleObservation(
            time_s=self.time_s, position_m=x, velocity_m_s=v, true_position_m=x, true_velocity_m_s=v,
            sample_times_s=self.sensor.sample_times_s(k0, hit),
            sample_positions_m=self.sensor.readings_m(pos[hit], noise[:k]),
            thrust_applied_n=float(thrust.mean()), thrust_history_n=thrust,
            fin_angles_rad=np.zeros(4), n_physics_steps=n, cycle_duration_s=n * dt)
