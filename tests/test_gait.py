"""Gait space: grid, bounds, attainability lines, kinematic loss, symmetry."""

import numpy as np
import pytest

from finsim import gait


def test_grid_has_864_unique_gaits_with_the_paper_values():
    g = gait.experimental_grid()
    assert g.shape == (864, 4)
    assert len(np.unique(g, axis=0)) == 864
    assert sorted(set(g[:, 0])) == [0, 15, 25, 32, 40, 55]
    assert sorted(set(g[:, 1])) == [0, 15, 25, 32, 38, 55]
    assert sorted(set(g[:, 2])) == [0.75, 1.0, 1.25, 1.5, 1.75, 2.0]
    assert sorted(set(g[:, 3])) == [-0.0625, 0.0, 0.0625, 0.125]
    # every grid gait lies inside the bounds
    assert np.all(g >= gait.LOWER) and np.all(g <= gait.UPPER)


@pytest.mark.parametrize("ff", [0.75, 1.0, 1.5, 2.0])
def test_attainability_lines(ff):
    s_line, p_line = 97 - 30 * ff, 75 - 26 * ff
    on = np.array([[s_line, 0, ff, 0], [0, p_line, ff, 0], [s_line, p_line, ff, 0.1],
                   [-s_line, -p_line, ff, -0.1]])
    off = np.array([[s_line + 0.01, 0, ff, 0], [0, p_line + 0.01, ff, 0],
                    [-(s_line + 0.01), 0, ff, 0]])
    assert gait.is_attainable(on).all()
    assert not gait.is_attainable(off).any()
    np.testing.assert_allclose(gait.attainability_margin([[s_line - 3, p_line - 2, ff, 0]]),
                               [[3, 2]])


def test_attainable_grid_count():
    g = gait.experimental_grid()
    att = gait.is_attainable(g)
    # count from the lines by hand: per frequency, stroke values <= 97-30ff times pitch
    # values <= 75-26ff, times 4 offsets
    expected = sum(sum(s <= 97 - 30 * f for s in gait.STROKE_AMPS_DEG)
                   * sum(p <= 75 - 26 * f for p in gait.PITCH_AMPS_DEG) * 4
                   for f in gait.FLAP_FREQS_HZ)
    assert att.sum() == expected


def test_kinematic_loss_closed_form_and_symmetry():
    x = np.array([20.0, 10.0, 1.0, 0.0])
    steps = gait.STEP_SIZES
    # moving 3 step sizes along one axis and 4 along another gives a loss of 5
    y = x + np.array([3 * steps[0], 0, 4 * steps[2], 0])
    assert gait.kinematic_loss(x, y)[0] == pytest.approx(5.0, rel=1e-12)
    rng = np.random.default_rng(1)
    a = gait.LOWER + rng.random((20, 4)) * (gait.UPPER - gait.LOWER)
    b = gait.LOWER + rng.random((20, 4)) * (gait.UPPER - gait.LOWER)
    np.testing.assert_allclose(gait.kinematic_loss(a, b), gait.kinematic_loss(b, a), rtol=1e-12)
    np.testing.assert_allclose(gait.kinematic_loss(gait.mirror(a), gait.mirror(b)),
                               gait.kinematic_loss(a, b), rtol=1e-12)
    assert np.all(gait.kinematic_loss(a, a) == 0)
    # the loss is the Euclidean distance in the normalised space
    np.testing.assert_allclose(
        gait.kinematic_loss(a, b),
        np.linalg.norm(gait.to_normalised(a) - gait.to_normalised(b), axis=1), rtol=1e-12)


def test_mirror_and_fold_round_trip():
    g = gait.experimental_grid()
    np.testing.assert_array_equal(gait.mirror(gait.mirror(g)), g)
    m = gait.mirror(g)
    np.testing.assert_array_equal(m[:, 2], g[:, 2])
    np.testing.assert_array_equal(m[:, [0, 1, 3]], -g[:, [0, 1, 3]])
    pos, sign = gait.fold(m)
    nonzero = (g[:, 0] > 0) | (g[:, 1] > 0)
    np.testing.assert_array_equal(pos[nonzero], g[nonzero])
    assert np.all(sign[nonzero] == -1)
    pos2, sign2 = gait.fold(g)
    np.testing.assert_array_equal(pos2, g)
    assert np.all(sign2 == 1)


def test_check_gaits_errors_name_field_and_value():
    with pytest.raises(ValueError, match=r"gaits\[1\]: stroke_amp_deg = 60"):
        gait.check_gaits([[10, 10, 1, 0], [60, 10, 1, 0]])
    with pytest.raises(ValueError, match=r"flap_freq_hz = 2.5"):
        gait.check_gaits([10, 10, 2.5, 0])
    with pytest.raises(ValueError, match=r"offset_cycles = 0.2"):
        gait.check_gaits([10, 10, 1, 0.2])
    with pytest.raises(ValueError, match=r"opposite signs"):
        gait.check_gaits([10, -10, 1, 0])
    with pytest.raises(ValueError, match=r"not attainable"):
        gait.check_gaits([55, 55, 2.0, 0], attainable=True)
    with pytest.raises(ValueError, match=r"pitch_amp_deg = nan is not finite"):
        gait.check_gaits([10, np.nan, 1, 0])
    with pytest.raises(ValueError, match=r"shape"):
        gait.check_gaits(np.zeros((3, 5)))
    # a valid reverse gait passes
    np.testing.assert_array_equal(gait.check_gaits([-10, -10, 1, -0.0625]), [[-10, -10, 1, -0.0625]])


def test_normalised_round_trip_and_projection():
    rng = np.random.default_rng(2)
    a = gait.LOWER + rng.random((50, 4)) * (gait.UPPER - gait.LOWER)
    np.testing.assert_allclose(gait.from_normalised(gait.to_normalised(a)), a, rtol=1e-15)
    p = gait.project_to_domain(a * 1.3)
    assert gait.in_domain(p).all()
    inside = gait.in_domain(a)
    np.testing.assert_array_equal(gait.project_to_domain(a[inside]), a[inside])


def test_motor_space_round_trip_and_reverse_gait_is_a_pitch_flip():
    rng = np.random.default_rng(3)
    pos = gait.LOWER + rng.random((30, 4)) * (gait.UPPER - gait.LOWER)
    both = np.vstack([pos, gait.mirror(pos)])
    m = gait.to_motor(both)
    assert np.all(m[:, 0] >= 0)
    np.testing.assert_array_equal(gait.from_motor(m), both + 0.0)
    # the reverse gait (-s, -p, f, -o) is the command (s, -p, f, o)
    np.testing.assert_array_equal(m[30:, [0, 2, 3]], pos[:, [0, 2, 3]])
    np.testing.assert_array_equal(m[30:, 1], -pos[:, 1])
    np.testing.assert_array_equal(gait.motor_sign(m), np.r_[np.ones(30), -np.where(pos[:, 1] > 0, 1, -1)])
    with pytest.raises(ValueError, match="stroke_amp_deg = -1"):
        gait.from_motor([-1.0, 5.0, 1.0, 0.0])


def test_kinematic_loss_across_halves_is_measured_between_motor_commands():
    x = np.array([[40.0, 30.0, 1.25, 0.0625]])
    y = np.array([[-35.0, -20.0, 1.5, -0.05]])  # reverse gait, command (35, -20, 1.5, 0.05)
    want = np.sqrt((5 / 5.0) ** 2 + (50 / 5.0) ** 2 + (0.25 / 0.125) ** 2 + (0.0125 / 0.025) ** 2)
    assert gait.kinematic_loss(x, y)[0] == pytest.approx(want, rel=1e-12)


def test_project_motor_keeps_pitch_sign_and_reaches_the_lines():
    m = gait.project_motor([[70.0, -70.0, 2.0, 0.3], [10.0, 60.0, 0.5, -1.0]])
    np.testing.assert_allclose(m[0], [97 - 60, -(75 - 52), 2.0, 0.125])
    np.testing.assert_allclose(m[1], [10.0, 55.0, 0.75, -0.0625])
    assert gait.in_domain(gait.fold(gait.from_motor(m))[0]).all()


def test_check_gaits_names_the_first_column_then_row_out_of_bounds():
    """The vectorised bounds check reports what the per-column checks reported: the first
    column (in COLUMNS order) with a gait outside, and its first such gait."""
    import numpy as np
    import pytest

    from finsim import gait as gait_mod

    g = np.tile([20.0, 20.0, 1.2, 0.0], (4, 1))
    g[3, 0] = 60.0  # stroke of gait 3 out
    g[1, 2] = 2.5  # frequency of gait 1 out
    g[2, 0] = 70.0  # stroke of gait 2 out: column 0 comes first, row 2 before row 3
    with pytest.raises(ValueError, match=r"gaits\[2\]: stroke_amp_deg = 70"):
        gait_mod.check_gaits(g)
    g[2, 0] = g[3, 0] = 20.0
    with pytest.raises(ValueError, match=r"gaits\[1\]: flap_freq_hz = 2.5"):
        gait_mod.check_gaits(g)
    g[1, 2] = 1.2
    assert gait_mod.check_gaits(g).shape == (4, 4)
