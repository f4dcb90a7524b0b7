"""Motor model: tracking, saturation, lookup table, offset as a time shift, periodicity."""

import numpy as np
import pytest

from finsim import motor

M = motor.DEFAULT_MOTOR


def test_slow_small_command_is_tracked():
    g = np.array([[15.0, 15.0, 0.75, 0.0]])
    amp = M.achieved_amplitude_deg(g)[0]
    np.testing.assert_allclose(amp, [15.0, 15.0], rtol=0.01)
    sub = motor.SUBSTEPS_PER_SETPOINT
    spc = motor.SETPOINTS_PER_CYCLE * sub
    # Stroke: steps of at most 15 sin(22.5 deg) = 5.7 deg are reached well inside one
    # hold, so the history equals the staircase at the end of every hold.
    cmd = motor.stroke_commands_deg([15.0])
    x, _ = motor.simulate_servo(cmd, [0.75], motor.STROKE_LIMITS, samples_per_cycle=spc)
    np.testing.assert_allclose(np.roll(x[0, ::sub], -1), cmd[0], atol=1e-9)
    # Pitch: a 30 deg reversal at 180 deg/s takes 0.17 s = 2 holds at 0.75 Hz (plus the
    # acceleration phases), so the set point is reached by the end of the second hold.
    cmd = motor.pitch_commands_deg([15.0])
    x, _ = motor.simulate_servo(cmd, [0.75], motor.PITCH_LIMITS, samples_per_cycle=spc)
    ends = np.roll(x[0, ::sub], -1)  # state at the end of each hold
    reversal = np.flatnonzero(cmd[0] != np.roll(cmd[0], 1))  # holds where the command flips
    assert len(reversal) == 2
    settled = np.ones(16, bool)
    settled[reversal] = False
    settled[(reversal + 1) % 16] = False
    np.testing.assert_allclose(ends[settled], cmd[0, settled], atol=1e-9)
    assert np.all(np.abs(ends[reversal]) < 15.0)  # still on the way after one hold


def test_fast_large_command_saturates():
    g = np.array([[55.0, 55.0, 2.0, 0.0]])
    amp = M.achieved_amplitude_deg(g)[0]
    assert amp[0] < 0.9 * 55 and amp[1] < 0.9 * 55
    # the velocity limit holds
    h = M.histories(g, samples_per_cycle=256)
    assert np.abs(h.stroke_rate_deg_s).max() <= motor.STROKE_LIMITS.max_vel_deg_s + 1e-9
    assert np.abs(h.pitch_rate_deg_s).max() <= motor.PITCH_LIMITS.max_vel_deg_s + 1e-9


def test_lookup_table_matches_direct_simulation():
    # On the table's nodes (integer amplitude, frequency on the 0.025 Hz grid) the
    # interpolation returns the simulation itself.
    g = np.array([[40.0, 38.0, 1.5, 0.0], [17.0, 23.0, 0.775, 0.0]])
    h = M.histories(g, samples_per_cycle=motor.TABLE_PHASES)
    xs, _ = motor.simulate_servo(motor.stroke_commands_deg(g[:, 0]), g[:, 2], motor.STROKE_LIMITS)
    xp, _ = motor.simulate_servo(motor.pitch_commands_deg(g[:, 1]), g[:, 2], motor.PITCH_LIMITS)
    np.testing.assert_allclose(h.stroke_deg, xs, atol=1e-9)
    np.testing.assert_allclose(h.pitch_deg, xp, atol=1e-9)
    # Between nodes the servo's transitions are not linear in amplitude or frequency
    # (acceleration-limited moves last ~sqrt(step)), so bilinear interpolation errs
    # during a transition. Measured over 400 random gaits: max 0.99 deg (stroke),
    # 0.78 deg (pitch), per-gait mean at most 0.27 deg. NOTE: motor.py's docstring
    # claims 0.1 deg; that holds at the nodes only (reported to the lead).
    rng = np.random.default_rng(0)
    n = 8
    sa, pa, ff = rng.uniform(0, 60, n), rng.uniform(0, 60, n), rng.uniform(0.75, 2.0, n)
    g = np.stack([sa, pa, ff, np.zeros(n)], axis=1)
    h = M.histories(g, samples_per_cycle=motor.TABLE_PHASES)
    xs, _ = motor.simulate_servo(motor.stroke_commands_deg(sa), ff, motor.STROKE_LIMITS)
    xp, _ = motor.simulate_servo(motor.pitch_commands_deg(pa), ff, motor.PITCH_LIMITS)
    for got, ref in ((h.stroke_deg, xs), (h.pitch_deg, xp)):
        assert np.abs(got - ref).mean(axis=1).max() < 0.3
        assert np.abs(got - ref).max() < 1.5


def test_pitch_offset_is_a_time_shift():
    g0 = np.array([[32.0, 25.0, 1.25, 0.0]])
    for o in (-0.0625, 0.03, 0.125):
        g = g0.copy()
        g[0, 3] = o
        h = M.histories(g, samples_per_cycle=64)
        h0 = M.histories(g0, samples_per_cycle=64, start_cycle=o)
        np.testing.assert_allclose(h.pitch_deg, h0.pitch_deg, atol=1e-12)
        # the stroke does not move with the offset
        np.testing.assert_allclose(h.stroke_deg, M.histories(g0, samples_per_cycle=64).stroke_deg)


def test_histories_are_periodic_and_rates_consistent():
    g = np.array([[40.0, 32.0, 1.5, 0.0625], [15.0, 55.0, 0.75, 0.0]])
    h = M.histories(g, samples_per_cycle=256, n_cycles=2)
    np.testing.assert_allclose(h.stroke_deg[:, :256], h.stroke_deg[:, 256:], atol=1e-12)
    np.testing.assert_allclose(h.pitch_deg[:, :256], h.pitch_deg[:, 256:], atol=1e-12)
    # the direct simulation is periodic after the warm-up too
    x, _ = motor.simulate_servo(motor.stroke_commands_deg([40.0]), [1.5], motor.STROKE_LIMITS,
                                n_cycles=2)
    np.testing.assert_allclose(x[:, :256], x[:, 256:], atol=1e-6)
    # mean of the rate over a cycle vanishes; the integral of the rate is the angle change
    dt = h.time_s[:, 1] - h.time_s[:, 0]
    dx = np.cumsum(h.stroke_rate_deg_s[:, :256], axis=1) * dt[:, None]
    assert np.abs(dx[:, -1]).max() < 1e-6 * 256 * 320


def test_negative_amplitude_flips_history_and_bad_input_errors():
    g = np.array([[25.0, 15.0, 1.0, 0.0]])
    h = M.histories(g)
    hm = M.histories(g * [-1, -1, 1, 1])
    np.testing.assert_allclose(hm.stroke_deg, -h.stroke_deg)
    np.testing.assert_allclose(hm.pitch_deg, -h.pitch_deg)
    with pytest.raises(ValueError, match="flap_freq_hz = 3"):
        M.histories([[10, 10, 3.0, 0]])
    with pytest.raises(ValueError, match="max_vel_deg_s"):
        motor.ServoLimits(max_vel_deg_s=-1.0, max_acc_deg_s2=1.0)


def test_public_table_is_what_histories_interpolate():
    tab = motor.DEFAULT_MOTOR.table("stroke")
    i, j = 30, 20  # a grid point: amplitude 30 deg, frequency 0.5 + 20 * 0.025 Hz
    g = np.array([[tab.amps_deg[i], 10.0, tab.freqs_hz[j], 0.0]])
    h = motor.DEFAULT_MOTOR.histories(g, samples_per_cycle=motor.TABLE_PHASES)
    np.testing.assert_allclose(h.stroke_deg[0], tab.angle_deg[i, j], rtol=0, atol=1e-9)
    assert not tab.angle_deg.flags.writeable
    with pytest.raises(ValueError, match="'stroke' or 'pitch'"):
        motor.DEFAULT_MOTOR.table("roll")


def _interp_rows_reference(table, amp_deg, ff_hz, phase_cycles, field):
    """The table interpolation written with take_along_axis over the corner rows (the old path)."""
    from finsim.motor import TABLE_AMP_STEP_DEG, TABLE_FREQ_STEP_HZ, TABLE_PHASES

    amps, freqs, t = table[0], table[1], table[field]
    a = np.abs(amp_deg)
    ia = np.clip((a - amps[0]) / TABLE_AMP_STEP_DEG, 0, len(amps) - 1 - 1e-9)
    jf = np.clip((ff_hz - freqs[0]) / TABLE_FREQ_STEP_HZ, 0, len(freqs) - 1 - 1e-9)
    i0, j0 = ia.astype(int), jf.astype(int)
    wa, wf = (ia - i0)[:, None], (jf - j0)[:, None]
    p = (np.asarray(phase_cycles) % 1.0) * TABLE_PHASES
    k0 = p.astype(int) % TABLE_PHASES
    k1 = (k0 + 1) % TABLE_PHASES
    wp = p - np.floor(p)
    sign = np.where(np.asarray(amp_deg) < 0, -1.0, 1.0)[:, None]

    def corner(ii, jj):
        rows = t[ii, jj]
        return np.take_along_axis(rows, k0, 1) * (1 - wp) + np.take_along_axis(rows, k1, 1) * wp

    return sign * ((1 - wa) * ((1 - wf) * corner(i0, j0) + wf * corner(i0, j0 + 1))
                   + wa * ((1 - wf) * corner(i0 + 1, j0) + wf * corner(i0 + 1, j0 + 1)))


@pytest.mark.parametrize("kernel", [True, False])
def test_table_interpolation_gather_is_bit_identical_to_the_row_path(kernel, monkeypatch):
    """Both paths of _interp (the C kernel finsim._motor_table when built, and numpy's
    flat gather) against the take_along_axis row path, over phases of several cycles."""
    from finsim import motor

    if kernel and motor._motor_table is None:
        pytest.skip("the motor-table kernel finsim._motor_table is not built")
    monkeypatch.setattr(motor, "_use_kernel", kernel)
    rng = np.random.default_rng(5)
    amp = rng.uniform(-40, 40, 200)
    ff = rng.uniform(0.5, 2.0, 200)
    phase = rng.uniform(-1.0, 3.0, (200, 61))
    tab = motor._table(motor.DEFAULT_MOTOR.stroke, "stroke")
    got = motor._interp(tab, amp, ff, phase)
    for field, out in zip((2, 3, 4), got):
        np.testing.assert_array_equal(out, _interp_rows_reference(tab, amp, ff, phase, field))
