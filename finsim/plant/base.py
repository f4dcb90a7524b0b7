"""What every plant shares: the protocol, the observation, the surge law and the sensor.

Step of the data flow: thrust -> **vehicle** -> sensors. A plant takes one gait per
flapping cycle, applies its thrust to the vehicle for that cycle and reports what the
sensors saw as a :class:`CycleObservation`. The plants are
:class:`finsim.plant.mujoco_vehicle.UUVEnv` (MuJoCo, surrogate or blade-element
thrust) and :class:`finsim.plant.point_mass.PointMassPlant` (a surge point mass);
``tests/test_plant_conformance.py`` runs the same invariants over both.

How one cycle maps to physics steps (a finsim choice, the same in every plant): the
timestep ``physics_dt_s`` is fixed; a gait of frequency ``ff`` lasts
``n = round(1 / (ff dt))`` steps (:func:`steps_per_cycle`). The position sensor
(:class:`PositionSensor`) reads every ``sensor_period_s`` on the global step count
(after step ``i`` when ``i`` is a multiple of ``sensor_period_s / dt``); a sensor
period that is not a whole number of steps is a ``ValueError`` at construction
(:func:`check_whole_steps`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol, runtime_checkable

import numpy as np

from finsim.checks import check_number_fields

_RATIO_TOL = 1e-9


# ---------------------------------------------------------------------- observation
@dataclasses.dataclass(frozen=True)
class CycleObservation:
    """What the sensors and the plant report after one flapping cycle.

    Field shapes: ``n`` physics steps in the cycle, ``k`` sensor samples.
    """

    time_s: float  # time at the end of the cycle, s
    position_m: float  # surge position at the end of the cycle as observed (+ noise), m
    velocity_m_s: float  # surge velocity at the end of the cycle as observed (+ noise), m/s
    true_position_m: float  # exact surge position at the end, m
    true_velocity_m_s: float  # exact surge velocity at the end, m/s
    sample_times_s: np.ndarray  # (k,) times of the position sensor samples, s
    sample_positions_m: np.ndarray  # (k,) noisy position sensor readings, m
    thrust_applied_n: float  # mean hull-x thrust applied over the cycle, N
    thrust_history_n: np.ndarray  # (n,) hull-x thrust applied at each physics step, N
    fin_angles_rad: np.ndarray  # (4,) stroke_l, pitch_l, stroke_r, pitch_r at the end, rad
    n_physics_steps: int  # physics steps in the cycle
    cycle_duration_s: float  # n_physics_steps * physics_dt_s, s
    fin_history_rad: np.ndarray | None = None  # (n, 4) fin angles after each step, or None

    def as_vector(self) -> np.ndarray:
        """The fixed-size observation ``(7,)``: position, velocity, thrust, four fin angles."""
        return np.concatenate([[self.position_m, self.velocity_m_s, self.thrust_applied_n],
                               self.fin_angles_rad])


# ---------------------------------------------------------------------- surge law
@dataclasses.dataclass(frozen=True)
class SurgeParameters:
    """The vehicle's surge dynamics ``m_eff dv/dt = T - c1 v - c2 v |v|``.

    The defaults are those of the MuJoCo vehicle (``UUVEnv().surge_parameters()``:
    hull + fins + surge added mass, the MJCF hull drag); the point-mass plant uses them
    and ``tests/test_plant_conformance.py`` checks that the two still agree.

    Raises:
      ValueError: a field is not a finite number ``>= 0``, or the mass is not ``> 0``.
    """

    effective_mass_kg: float = 7.7283  # hull + fins + surge added mass, kg
    drag_linear_n_s_m: float = 0.05  # linear drag coefficient c1, N/(m/s)
    drag_quadratic_n_s2_m2: float = 1.767  # quadratic drag coefficient c2, N/(m/s)^2

    def __post_init__(self):
        check_number_fields(self)
        if self.effective_mass_kg <= 0:
            raise ValueError(f"SurgeParameters.effective_mass_kg = {self.effective_mass_kg!r}: must be > 0")

    def drag_n(self, velocity_m_s):
        """Drag force (N, opposing the motion) at ``velocity_m_s``."""
        v = velocity_m_s
        return self.drag_linear_n_s_m * v + self.drag_quadratic_n_s2_m2 * v * np.abs(v)

    def acceleration_m_s2(self, thrust_n: float, velocity_m_s: float) -> float:
        """``(T - drag(v)) / m_eff``, m/s^2: the estimator's input model.

        :meth:`drag_n`'s arithmetic on one float (numpy's scalar operations cost more than
        the arithmetic). The closed loop's and the dm_control suite's filter apply the same
        law per sample inside ``PositionKalman.update_samples_with_thrust`` (same bits,
        tests/test_estimation.py).
        """
        v = float(velocity_m_s)
        drag_n = self.drag_linear_n_s_m * v + self.drag_quadratic_n_s2_m2 * v * abs(v)
        return (thrust_n - drag_n) / self.effective_mass_kg

    def terminal_speed_m_s(self, thrust_n: float) -> float:
        """Speed where ``c1 v + c2 v^2 = T`` for ``T >= 0`` (closed form), m/s."""
        c1, c2, t = self.drag_linear_n_s_m, self.drag_quadratic_n_s2_m2, float(thrust_n)
        if c2 == 0:
            return t / c1 if c1 > 0 else math.inf
        return (-c1 + math.sqrt(c1 * c1 + 4.0 * c2 * t)) / (2.0 * c2)


# ---------------------------------------------------------------------- clock
def steps_per_cycle(flap_freq_hz: float, physics_dt_s: float) -> int:
    """Physics steps of one cycle at ``flap_freq_hz``: ``round(1 / (ff dt))``, >= 1."""
    return max(1, int(round(1.0 / (float(flap_freq_hz) * physics_dt_s))))


def check_whole_steps(sensor_period_s: float, physics_dt_s: float, owner: str) -> int:
    """Physics steps per sensor sample; ``ValueError`` naming ``owner`` unless whole and >= 1."""
    ratio = sensor_period_s / physics_dt_s
    if abs(ratio - round(ratio)) > _RATIO_TOL * max(1.0, ratio) or round(ratio) < 1:
        raise ValueError(
            f"{owner}.sensor_period_s = {sensor_period_s!r} s is not a whole number "
            f"of physics steps of physics_dt_s = {physics_dt_s!r} s (ratio {ratio:.6g}); "
            "choose a multiple of the physics step")
    return int(round(ratio))


def thrust_at_steps_n(history_n: np.ndarray, n: int) -> np.ndarray:
    """A periodic thrust history ``(m,)`` at phases ``j / m``, interpolated to ``(n,)`` steps
    at phases ``k / n`` (linear, wrapping from the last sample to the first), N."""
    m = history_n.size
    phase = np.arange(n) / n * m
    return np.interp(phase, np.arange(m + 1), np.append(history_n, history_n[0]))


@dataclasses.dataclass(frozen=True)
class PositionSensor:
    """The surge position sensor: a sample every ``steps_per_sample`` physics steps, with
    Gaussian noise of std ``position_noise_m``; the same clock and noise in every plant."""

    physics_dt_s: float  # physics time step, s
    steps_per_sample: int  # physics steps per sample (whole, >= 1)
    position_noise_m: float  # std of the reading's noise, m

    def sample_mask(self, first_step: int, n: int) -> np.ndarray:
        """``(n,)`` bool: the steps ``first_step + i`` after which the sensor reads."""
        return (first_step + np.arange(n) + 1) % self.steps_per_sample == 0

    def sample_times_s(self, first_step: int, mask: np.ndarray) -> np.ndarray:
        """``(k,)`` times of the samples of :meth:`sample_mask`, s."""
        return (first_step + np.flatnonzero(mask) + 1) * self.physics_dt_s

    def reading_m(self, true_m: float, rng: np.random.Generator) -> float:
        """One noisy reading of ``true_m`` now (one draw from ``rng``), m."""
        return true_m + self.position_noise_m * float(rng.standard_normal())

    def readings_m(self, true_m: np.ndarray, standard_normal: np.ndarray) -> np.ndarray:
        """Noisy readings of ``true_m`` with the draws ``standard_normal`` (same shape), m."""
        return true_m + self.position_noise_m * standard_normal


# ---------------------------------------------------------------------- protocol
@runtime_checkable
class Plant(Protocol):
    """What the closed loop needs from a plant (one gait per flapping cycle).

    Every plant is seeded by the ``np.random.Generator`` it is given, raises a named
    error on a diverged state and accepts either half of gait space.
    """

    def reset(self) -> None:
        """Back to rest at the start position, time 0."""

    @property
    def time_s(self) -> float:
        """Simulated time since reset, s."""

    @property
    def position_m(self) -> float:
        """True surge position, m."""

    def read_position_m(self) -> float:
        """One noisy position-sensor reading now, m."""

    def step(self, gait) -> CycleObservation:
        """Run one flapping cycle of ``gait`` ``(4,)``."""

    def surge_parameters(self) -> SurgeParameters:
        """Effective mass and drag as simulated (for estimators and checks)."""
