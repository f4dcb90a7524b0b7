"""Blade-element hydrodynamics: closed forms, symmetries, scaling."""

import numpy as np
import pytest

from finsim import gait, hydro, motor

RAD = np.pi / 180.0
FIN = hydro.DEFAULT_FIN


def _motor_args(gaits, spc=100):
    h = motor.DEFAULT_MOTOR.histories(gaits, samples_per_cycle=spc)
    return [h.stroke_deg * RAD, h.pitch_deg * RAD, h.stroke_rate_deg_s * RAD,
            h.pitch_rate_deg_s * RAD, h.stroke_acc_deg_s2 * RAD, h.pitch_acc_deg_s2 * RAD]


def _ideal(stroke_amp_rad, pitch_amp_rad, ff_hz, phase_lead, n=400):
    """Sinusoidal stroke and pitch (pitch -pa on the rising stroke), exact derivatives."""
    t = np.arange(n) / (n * ff_hz)
    w = 2 * np.pi * ff_hz
    ph = w * t
    ps = ph + 2 * np.pi * phase_lead
    return [stroke_amp_rad * np.sin(ph), -pitch_amp_rad * np.cos(ps),
            stroke_amp_rad * w * np.cos(ph), pitch_amp_rad * w * np.sin(ps),
            -stroke_amp_rad * w * w * np.sin(ph), pitch_amp_rad * w * w * np.cos(ps)]


def test_zero_motion_and_zero_stroke_give_zero_force():
    z = np.zeros(10)
    loads = hydro.fin_loads(z, z, z, z, z, z)
    assert np.all(loads.force_n == 0) and np.all(loads.moment_nm == 0) and np.all(loads.power_w == 0)
    # zero-amplitude gait through the motor model
    T, P = hydro.thrust_from_histories(motor.DEFAULT_MOTOR.histories([[0, 0, 1.5, 0]]))
    assert np.all(T == 0) and np.all(P == 0)
    # pitching without stroke about the mid-chord: no translational, rotational or
    # added-mass force (V_n = 0 at mid-chord)
    a = _ideal(0.0, 0.5, 1.0, 0.0)
    loads = hydro.fin_loads(*a)
    assert np.abs(loads.force_n).max() < 1e-12


def test_zero_pitch_gives_exactly_zero_thrust():
    g = np.array([[s, 0.0, f, o] for s in (15, 40, 55) for f in (0.75, 1.5) for o in (0, 0.125)])
    # 256 samples per cycle (the motor table's resolution) resolve the servo's short
    # acceleration phases; coarser sampling aliases the reversible added-mass power.
    T, P = hydro.thrust_from_histories(motor.DEFAULT_MOTOR.histories(g, samples_per_cycle=256))
    assert np.all(T == 0)
    assert np.all(P.mean(axis=1) > 0)


def test_pure_stroke_force_and_power_closed_form():
    # theta = 0: the plate moves face-on (alpha = 90 deg, no lift); drag
    # q C_D(90) c dr opposes the motion; added mass -m_a r phi_ddot along the normal.
    a = _ideal(0.6, 0.0, 1.2, 0.0)
    phi, phi_d, phi_dd = a[0], a[2], a[4]
    loads = hydro.fin_loads(*a)
    r = FIN.strip_radii_m()
    dr = FIN.span_m / FIN.n_strips
    rho, c = FIN.water_density_kg_m3, FIN.chord_m
    cd90 = 1.92 - 1.55 * np.cos(np.radians(2.04 * 90 - 9.82))
    assert float(hydro.drag_coefficient(np.pi / 2)) == pytest.approx(cd90, rel=1e-12)
    m_a = rho * np.pi * c * c / 4 * dr
    # normal force of one fin (left): drag + added mass, along n = (0, -sin phi, cos phi)
    f_n = (-0.5 * rho * cd90 * c * dr * np.sum(r * r) * phi_d * np.abs(phi_d)
           - m_a * np.sum(r) * phi_dd)
    # spanwise part of the impulse rate: -m_a V_n d n/dt = m_a r phi_dot^2 along e_s
    f_s = m_a * np.sum(r) * phi_d ** 2
    np.testing.assert_allclose(loads.force_n[:, 2], 2 * (f_n * np.cos(phi) + f_s * np.sin(phi)),
                               rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(loads.force_n[:, 0], 0.0, atol=1e-15)
    power = 2 * (0.5 * rho * cd90 * c * dr * np.sum(r ** 3) * np.abs(phi_d) ** 3
                 + m_a * np.sum(r * r) * phi_dd * phi_d)
    np.testing.assert_allclose(loads.power_w, power, rtol=1e-10, atol=1e-12)


def test_added_mass_pure_pitching_closed_form():
    # Pitch axis at the quarter chord: the mid-chord moves, V_n = -theta_dot xi,
    # xi = (x0 - 1/2) c, and F = -d/dt(m_a V_n n) = m_a xi (theta_ddot n + theta_dot^2 c_hat).
    # The normal part is Sane & Dickinson's (2001) -rho pi c^3 R theta_ddot / 16 term.
    fin = hydro.FinGeometry(pitch_axis_chord_frac=0.25)
    a = _ideal(0.0, 0.7, 1.3, 0.0)
    th, thd, thdd = a[1], a[3], a[5]
    loads = hydro.fin_loads(*a, fin=fin)
    rho, c, b = fin.water_density_kg_m3, fin.chord_m, fin.span_m
    m_a = rho * np.pi * c * c / 4 * b
    xi = (0.25 - 0.5) * c
    n = np.stack([np.sin(th), np.cos(th)], 1)  # (x, z) of the normal at phi = 0
    ch = np.stack([np.cos(th), -np.sin(th)], 1)  # (x, z) of the chord direction
    f = 2 * m_a * xi * (thdd[:, None] * n + (thd ** 2)[:, None] * ch)
    np.testing.assert_allclose(loads.force_n[:, [0, 2]], f, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(loads.force_n[:, 1], 0.0, atol=1e-15)
    # normal component: Sane & Dickinson's form for the pair
    f_normal = np.sum(loads.force_n[:, [0, 2]] * n, axis=1)
    np.testing.assert_allclose(f_normal, -2 * rho * np.pi * c ** 3 * b * thdd / 16, rtol=1e-10)
    # a periodic motion gets no mean added-mass force (time derivative of a periodic impulse)
    assert np.abs(loads.force_n.mean(axis=0)).max() < 1e-10 * np.abs(loads.force_n).max()


def test_fore_aft_mirror_negates_thrust_exactly():
    """Negated pitch history = fin turned 180 deg about a mid-chord axis -> exactly -T.

    This is the physical content of the paper's negative-thrust symmetry (its reverse
    gaits need the fin turned); see ``hydro.reverse_fin_pitch``.
    """
    rng = np.random.default_rng(3)
    g = gait.experimental_grid()
    g = g[gait.is_attainable(g) & (g[:, 0] > 0) & (g[:, 1] > 0)]
    g = g[rng.choice(len(g), 12, replace=False)]
    a = _motor_args(g)
    loads = hydro.fin_loads(*a)
    m = list(a)
    for k in (1, 3, 5):
        m[k] = hydro.reverse_fin_pitch(a[k])
    mirrored = hydro.fin_loads(*m)
    t, tm = loads.force_n[..., 0].mean(1), mirrored.force_n[..., 0].mean(1)
    np.testing.assert_allclose(tm, -t, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(mirrored.force_n[..., 2], loads.force_n[..., 2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mirrored.power_w, loads.power_w, rtol=1e-9, atol=1e-12)
    assert np.abs(t).min() > 1e-3  # the test is not about zeros


def test_gait_mirror_is_the_negated_offset_half_a_cycle_later():
    """finsim.gait.mirror (-s, -p, f, -o) is not a physical symmetry of the fin.

    The motor histories of the mirror gait are those of (s, p, f, -o) shifted by half a
    cycle, so the fins produce the thrust of (s, p, f, -o); the paper's -T is an
    assumption applied by the forward models (finsim.gait.fold), see docs/hydro.md.
    """
    g = np.array([[40.0, 32.0, 1.25, 0.0625], [25.0, 15.0, 1.5, 0.125], [32.0, 25.0, 1.0, 0.0]])
    t_mirror = hydro.thrust_from_histories(motor.DEFAULT_MOTOR.histories(gait.mirror(g), 128))[0]
    g_neg_offset = g * [1, 1, 1, -1]
    t_neg = hydro.thrust_from_histories(motor.DEFAULT_MOTOR.histories(g_neg_offset, 128))[0]
    np.testing.assert_allclose(t_mirror, np.roll(t_neg, -64, axis=1), rtol=1e-9, atol=1e-12)


def test_mean_thrust_scales_as_ff_squared():
    # With the kinematics fixed as functions of phase, every force term is quadratic in
    # the time scale (U^2, U theta_dot, accelerations), so the exponent is 2 up to
    # rounding. Ideal sinusoids are used: the motor's saturation changes the shape with ff.
    freqs = np.array([0.75, 1.0, 1.5, 2.0])
    means = np.array([hydro.fin_loads(*_ideal(0.6, 0.5, f, 0.05)).force_n[:, 0].mean()
                      for f in freqs])
    assert means.min() > 0
    slope = np.polyfit(np.log(freqs), np.log(means), 1)[0]
    assert slope == pytest.approx(2.0, abs=1e-9)


def test_pair_cancels_lateral_force_and_roll_yaw_moments():
    rng = np.random.default_rng(4)
    a = [rng.uniform(-1, 1, 50) * s for s in (0.8, 0.8, 6, 6, 200, 200)]
    loads = hydro.fin_loads(*a, fin=hydro.FinGeometry(pitch_axis_chord_frac=0.3))
    scale = np.abs(loads.force_n).max()
    assert scale > 0.1
    assert np.abs(loads.force_n[:, 1]).max() <= 1e-12 * scale
    assert np.abs(loads.moment_nm[:, [0, 2]]).max() <= 1e-12 * scale
    assert np.abs(loads.moment_nm[:, 1]).max() > 1e-3  # pitching moment survives


def test_grid_thrust_range_and_sign():
    g = gait.experimental_grid()
    T, P = hydro.thrust_from_histories(motor.DEFAULT_MOTOR.histories(g, samples_per_cycle=100))
    mt = T.mean(1)
    att = gait.is_attainable(g)
    assert 1.3 <= mt[att].max() < 3.0  # the sizing requirement (docs/hydro.md)
    assert np.all(P.mean(1) >= -1e-12)  # the fins put energy into the water
    moderate = att & (g[:, 0] >= 25) & (g[:, 1] >= 15) & (g[:, 1] <= 38) & (g[:, 3] >= 0)
    assert np.all(mt[moderate] > 0)


def test_inputs_validated():
    with pytest.raises(ValueError, match="pitch_rate_rad_s"):
        hydro.fin_loads(0, 0, 0, np.nan, 0, 0)
    with pytest.raises(ValueError, match="FinGeometry.chord_m"):
        hydro.FinGeometry(chord_m=0)
    with pytest.raises(ValueError, match="pitch_axis_chord_frac"):
        hydro.FinGeometry(pitch_axis_chord_frac=1.5)
    with pytest.raises(ValueError, match="n_strips"):
        hydro.FinGeometry(n_strips=0)
    # lift coefficient: zero at 0 and 90 deg, positive between
    cl = hydro.lift_coefficient(np.radians([0.0, 45.0, 90.0]))
    assert abs(cl[0]) < 1e-12 and abs(cl[2]) < 1e-12 and cl[1] > 1.5
