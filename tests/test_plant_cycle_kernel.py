"""The MuJoCo plant's C cycle kernel against its Python loops: bit-identical trajectories.

``finsim/plant/_cycle.c`` runs the statements of ``UUVEnv._run`` (servo targets, thrust
controls, per-step quadratic hull drag, the blade-element wrench) and of the
blade-element first pass in C. The arithmetic is the same, so every observation, the
recorded fin history and the final MuJoCo state must be equal bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from finsim import gait as gait_mod
from finsim import motor as motor_mod
from finsim.plant import mujoco_vehicle as mv

needs_kernel = pytest.mark.skipif(not mv.cycle_kernel_available(),
                                  reason="cycle kernel finsim/plant/_cycle.c not built (no C compiler)")


class WavyThrust:
    """Stand-in forward model: a signed mean plus a sine over the cycle, N."""

    def thrust_history_n(self, gaits):
        g = np.atleast_2d(gaits)
        phase = np.arange(50) / 50
        return 0.3 * np.sign(g[:, :1]) + 0.2 * np.sin(2 * np.pi * phase)[None]


def _run(plant: str, model: str, kernel: bool, gaits: np.ndarray):
    env = mv.UUVEnv(mv.EnvConfig(plant=plant, model=model, record_fin_history=True,
                                 position_noise_m=0.01),
                    forward_model=WavyThrust(), rng=np.random.default_rng(3))
    env.cycle_kernel = kernel
    obs = [env.step(g) for g in gaits]
    return obs, env._d.qpos.copy(), env._d.qvel.copy(), env._d.time


@needs_kernel
@pytest.mark.parametrize("model", ["surge", "free"])
@pytest.mark.parametrize("plant", ["surrogate", "blade-element"])
def test_kernel_is_bit_identical_to_python_loop(plant, model):
    rng = np.random.default_rng(11)
    gaits = gait_mod.project_to_domain(rng.uniform(gait_mod.LOWER, gait_mod.UPPER, size=(12, 4)))
    ref, q_ref, v_ref, t_ref = _run(plant, model, False, gaits)
    new, q_new, v_new, t_new = _run(plant, model, True, gaits)
    for a, b in zip(ref, new):
        np.testing.assert_array_equal(a.as_vector(), b.as_vector())
        np.testing.assert_array_equal(a.sample_positions_m, b.sample_positions_m)
        np.testing.assert_array_equal(a.thrust_history_n, b.thrust_history_n)
        np.testing.assert_array_equal(a.fin_history_rad, b.fin_history_rad)
    np.testing.assert_array_equal(q_ref, q_new)
    np.testing.assert_array_equal(v_ref, v_new)
    assert t_ref == t_new


def test_angles_deg_equal_histories():
    rng = np.random.default_rng(5)
    gaits = gait_mod.project_to_domain(rng.uniform(gait_mod.LOWER, gait_mod.UPPER, size=(20, 4)))
    pos, _ = gait_mod.fold(gaits)
    motor = motor_mod.DEFAULT_MOTOR
    for n, start in ((50, 0.0), (333, 0.0123)):
        h = motor.histories(pos, samples_per_cycle=n, n_cycles=1, start_cycle=start)
        s, p = motor.angles_deg(pos, samples_per_cycle=n, start_cycle=start)
        np.testing.assert_array_equal(s, h.stroke_deg)
        np.testing.assert_array_equal(p, h.pitch_deg)


def test_warning_count_counts():
    env = mv.UUVEnv(mv.EnvConfig(plant="blade-element"))
    assert env.physics.warning_count() == 0
    env._d.warning[0].number = 2
    env._d.warning[3].number = 1
    assert env.physics.warning_count() == 3


@pytest.mark.parametrize("model", ["surge", "free"])
@pytest.mark.parametrize("plant", ["surrogate", "blade-element"])
def test_plant_from_the_physics_template_steps_as_from_a_fresh_parse(plant, model, monkeypatch):
    """load_physics copies one parsed template per scene: the same cycles as a new parse,
    and a plant's changes (timestep, drag scale, stepping) never reach the template."""
    rng = np.random.default_rng(12)
    gaits = gait_mod.project_to_domain(rng.uniform(gait_mod.LOWER, gait_mod.UPPER, size=(6, 4)))
    mv._PHYSICS_TEMPLATES.clear()
    first = _run(plant, model, mv.cycle_kernel_available(), gaits)  # parses, then copies
    second = _run(plant, model, mv.cycle_kernel_available(), gaits)  # copies the template
    monkeypatch.setattr(mv, "load_physics", lambda path: mv.UUVPhysics.from_xml_path(str(path)))
    fresh = _run(plant, model, mv.cycle_kernel_available(), gaits)
    for other in (first, second):
        for a, b in zip(fresh[0], other[0]):
            np.testing.assert_array_equal(a.as_vector(), b.as_vector())
            np.testing.assert_array_equal(a.sample_positions_m, b.sample_positions_m)
            np.testing.assert_array_equal(a.fin_history_rad, b.fin_history_rad)
        np.testing.assert_array_equal(fresh[1], other[1])
        np.testing.assert_array_equal(fresh[2], other[2])
    template = next(iter(mv._PHYSICS_TEMPLATES.values()))
    assert template.data.time == 0.0
