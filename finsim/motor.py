"""Motor model: a commanded gait becomes stroke and pitch angle histories.

Step of the data flow: gait -> **motor histories** -> hydrodynamics or surrogate.

The paper (Experimental Data section) commands each fin motor with 16 set points per
flapping cycle: a sinusoidal stroke and a pitch that switches between ``-pa`` and
``+pa``; the motors track the set points within a maximum velocity and acceleration.
finsim's version, with the choices the paper leaves open:

Commands (cycle phase ``psi = t * ff``, set point ``k = 0..15`` held over
``psi in [k/16, (k+1)/16)``):
  * stroke: ``sa * sin(2 pi k / 16)``;
  * pitch: ``-pa`` while the commanded stroke rises (``psi`` in ``[-1/4, 1/4)``) and
    ``+pa`` while it falls, so at offset 0 the pitch command reverses at the stroke
    extremes; a positive offset ``o`` advances the whole pitch schedule by ``o``
    cycles (pitch leads). The pitch history is then an exact time shift of the
    offset-0 history, continuous in ``o`` (offsets that are not multiples of 1/16 are
    meaningful).
  * signs: a negative amplitude flips that axis' history (the mirror gait).

Servo (both axes alike, own limits): time-optimal approach to the held set point
under ``|v| <= max_vel`` and ``|a| <= max_acc`` (decelerate when the remaining error
needs it), integrated at 16 substeps per set point. Histories are the periodic steady
state (after ``WARMUP_CYCLES``).

Speed: the response to a command depends on (|amplitude|, ff) only (plus the shift
for the pitch offset), so :class:`MotorModel` tabulates it once over a grid of
amplitudes and frequencies and interpolates (bilinear in amplitude and frequency,
linear in phase). At the table's grid points it equals the direct simulation
(:func:`simulate_servo`); between them, over 400 random gaits, the worst error was
about 1 deg and the per-gait mean error at most 0.3 deg, where the servo's
saturation makes the response kink (``tests/test_motor.py`` checks these bounds).

Fitted limits (``scripts/fit_motor.py``, table in ``docs/motor.md``): chosen so that
the achieved amplitude falls below 95 % of the command close to the paper's
attainability lines (stroke <= 97 - 30 ff, pitch <= 75 - 26 ff).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Final

import numpy as np

from finsim import gait as gait_mod
from finsim.checks import check_number_fields

SETPOINTS_PER_CYCLE: Final = 16
SUBSTEPS_PER_SETPOINT: Final = 16
WARMUP_CYCLES: Final = 3
TABLE_PHASES: Final = 256  # phase samples per cycle in the lookup table
TABLE_AMP_STEP_DEG: Final = 1.0
TABLE_AMP_MAX_DEG: Final = 80.0
TABLE_FREQ_STEP_HZ: Final = 0.025
TABLE_FREQ_RANGE_HZ: Final = (0.5, 2.25)


@dataclasses.dataclass(frozen=True)
class ServoLimits:
    """Rate limits of one motor axis."""

    max_vel_deg_s: float  # maximum angular speed, deg/s
    max_acc_deg_s2: float  # maximum angular acceleration, deg/s^2

    def __post_init__(self):
        check_number_fields(self, positive=True)


# Fitted by scripts/fit_motor.py (see docs/motor.md for the fit table).
STROKE_LIMITS: Final = ServoLimits(max_vel_deg_s=320.0, max_acc_deg_s2=20000.0)
PITCH_LIMITS: Final = ServoLimits(max_vel_deg_s=180.0, max_acc_deg_s2=40000.0)


@dataclasses.dataclass(frozen=True)
class MotorHistories:
    """Angle histories of the fin motors, each ``(n, n_steps)``.

    ``time_s`` is ``(n, n_steps)`` too (the gaits may differ in frequency).
    """

    time_s: np.ndarray
    stroke_deg: np.ndarray
    pitch_deg: np.ndarray
    stroke_rate_deg_s: np.ndarray
    pitch_rate_deg_s: np.ndarray
    stroke_acc_deg_s2: np.ndarray
    pitch_acc_deg_s2: np.ndarray


def stroke_commands_deg(stroke_amp_deg) -> np.ndarray:
    """Stroke set points, ``(n, 16)`` deg, for amplitudes ``(n,)``."""
    k = np.arange(SETPOINTS_PER_CYCLE)
    return np.asarray(stroke_amp_deg, float)[:, None] * np.sin(2 * np.pi * k / SETPOINTS_PER_CYCLE)


def pitch_commands_deg(pitch_amp_deg) -> np.ndarray:
    """Pitch set points at offset 0, ``(n, 16)`` deg: ``-pa`` on the rising stroke."""
    k = np.arange(SETPOINTS_PER_CYCLE)
    psi = (k / SETPOINTS_PER_CYCLE + 0.25) % 1.0  # shifted so the rising stroke is [0, 0.5)
    wave = np.where(psi < 0.5, -1.0, 1.0)
    return np.asarray(pitch_amp_deg, float)[:, None] * wave


def simulate_servo(commands_deg, flap_freq_hz, limits: ServoLimits, n_cycles: int = 1,
                   samples_per_cycle: int = TABLE_PHASES, warmup_cycles: int = WARMUP_CYCLES):
    """Direct simulation of one servo axis following a periodic set-point schedule.

    Args:
      commands_deg: ``(n, 16)`` set points of one cycle, deg.
      flap_freq_hz: ``(n,)`` cycle frequencies, Hz.
      limits: the axis' velocity and acceleration limits.
      n_cycles: steady-state cycles to return.
      samples_per_cycle: output samples per cycle; must divide
        ``16 * SUBSTEPS_PER_SETPOINT`` or be a multiple of it.

    Returns:
      ``(angle_deg, rate_deg_s)``, each ``(n, n_cycles * samples_per_cycle)``, sampled
      at phases ``j / samples_per_cycle``.
    """
    cmd = np.asarray(commands_deg, float)
    ff = np.asarray(flap_freq_hz, float)
    n = cmd.shape[0]
    steps_per_cycle = SETPOINTS_PER_CYCLE * SUBSTEPS_PER_SETPOINT
    if steps_per_cycle % samples_per_cycle and samples_per_cycle % steps_per_cycle:
        raise ValueError(
            f"samples_per_cycle = {samples_per_cycle}: must divide or be a multiple of {steps_per_cycle}")
    sub = max(1, samples_per_cycle // steps_per_cycle)
    n_steps = steps_per_cycle * sub
    dt = 1.0 / (ff * n_steps)  # (n,) s
    vmax, amax = limits.max_vel_deg_s, limits.max_acc_deg_s2
    x = cmd[:, 0].copy()
    v = np.zeros(n)
    keep = max(1, n_steps // samples_per_cycle)
    out_x = np.empty((n, n_cycles * samples_per_cycle))
    out_v = np.empty_like(out_x)
    total = (warmup_cycles + n_cycles) * n_steps
    record_from = warmup_cycles * n_steps
    per_setpoint = n_steps // SETPOINTS_PER_CYCLE
    for step in range(total):
        i = step - record_from
        if i >= 0 and i % keep == 0:
            out_x[:, i // keep] = x
            out_v[:, i // keep] = v
        target = cmd[:, (step // per_setpoint) % SETPOINTS_PER_CYCLE]
        err = target - x
        # Speed that still allows stopping at the target, capped by max_vel and by
        # the remaining error per step (no overshoot within one step).
        # Braking speed of the discrete update: v^2 = 2 a (|e| - v dt).
        e = np.abs(err)
        v_brake = -amax * dt + np.sqrt((amax * dt) ** 2 + 2 * amax * e)
        v_des = np.sign(err) * np.minimum(np.minimum(vmax, v_brake), e / dt)
        v = np.clip(v_des, v - amax * dt, v + amax * dt)
        x = x + v * dt
    return out_x, out_v


@dataclasses.dataclass(frozen=True, eq=False)
class MotorTable:
    """The steady-state servo response of one axis, tabulated (read-only arrays).

    ``angle_deg[i, j, k]`` is the angle for amplitude ``amps_deg[i]`` and frequency
    ``freqs_hz[j]`` at phase ``k / TABLE_PHASES``; ``rate_deg_s`` and ``acc_deg_s2``
    the rate and acceleration there. :meth:`MotorModel.histories` interpolates it
    (bilinear in amplitude and frequency, linear periodic in phase); the grid steps
    are :data:`TABLE_AMP_STEP_DEG` and :data:`TABLE_FREQ_STEP_HZ`.
    """

    amps_deg: np.ndarray  # (n_amps,) command amplitudes, deg
    freqs_hz: np.ndarray  # (n_freqs,) flapping frequencies, Hz
    angle_deg: np.ndarray  # (n_amps, n_freqs, TABLE_PHASES) angle, deg
    rate_deg_s: np.ndarray  # (n_amps, n_freqs, TABLE_PHASES) rate, deg/s
    acc_deg_s2: np.ndarray  # (n_amps, n_freqs, TABLE_PHASES) acceleration, deg/s^2


@dataclasses.dataclass(frozen=True)
class MotorModel:
    """The two fin motors of the vehicle; both fins receive the same commands.

    Use :meth:`histories` for angle, rate and acceleration histories of gaits at any
    sampling. Amplitudes outside ``[-80, 80]`` deg or frequencies outside
    ``[0.5, 2.25]`` Hz are outside the table and raise ``ValueError``.
    """

    stroke: ServoLimits = STROKE_LIMITS
    pitch: ServoLimits = PITCH_LIMITS

    def histories(self, gaits, samples_per_cycle: int = 50, n_cycles: int = 1,
                  start_cycle: float = 0.0) -> MotorHistories:
        """Steady-state motor histories of ``gaits`` (``(n, 4)``).

        Samples are at phases ``start_cycle + j / samples_per_cycle`` for
        ``j = 0 .. n_cycles * samples_per_cycle - 1`` (phase in cycles, 0 = stroke
        command crossing zero upward).
        """
        g = gait_mod.as_gaits(gaits)
        ff = g[:, 2]
        lo, hi = TABLE_FREQ_RANGE_HZ
        if np.any((ff < lo) | (ff > hi)):
            i = int(np.flatnonzero((ff < lo) | (ff > hi))[0])
            raise ValueError(f"gaits[{i}]: flap_freq_hz = {ff[i]:g} outside the motor table [{lo}, {hi}] Hz")
        for j in (0, 1):
            if np.any(np.abs(g[:, j]) > TABLE_AMP_MAX_DEG):
                i = int(np.flatnonzero(np.abs(g[:, j]) > TABLE_AMP_MAX_DEG)[0])
                raise ValueError(f"gaits[{i}]: {gait_mod.COLUMNS[j]} = {g[i, j]:g} outside the "
                                 f"motor table [-{TABLE_AMP_MAX_DEG:g}, {TABLE_AMP_MAX_DEG:g}] deg")
        m = n_cycles * samples_per_cycle
        phase = start_cycle + np.arange(m) / samples_per_cycle  # (m,) cycles
        s_tab = _table(self.stroke, "stroke")
        p_tab = _table(self.pitch, "pitch")
        s_x, s_v, s_a = _interp(s_tab, g[:, 0], ff, np.broadcast_to(phase, (len(g), m)))
        p_x, p_v, p_a = _interp(p_tab, g[:, 1], ff, phase[None, :] + g[:, 3:4])
        return MotorHistories(
            time_s=phase[None, :] / ff[:, None],
            stroke_deg=s_x, pitch_deg=p_x,
            stroke_rate_deg_s=s_v, pitch_rate_deg_s=p_v,
            stroke_acc_deg_s2=s_a, pitch_acc_deg_s2=p_a,
        )

    def angles_deg(self, gaits, samples_per_cycle: int = 50,
                   start_cycle: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Stroke and pitch angles ``(n, samples_per_cycle)`` deg of one cycle: :meth:`histories`' values.

        The same interpolation as :meth:`histories` (bit-identical angles) without the rates
        and accelerations, for callers that need only the angles (the MuJoCo plant's servo
        targets, once per cycle). Gaits must be inside the motor table (unchecked here).
        """
        g = gait_mod.as_gaits(gaits)
        ff = g[:, 2]
        phase = start_cycle + np.arange(samples_per_cycle) / samples_per_cycle  # (m,) cycles
        s_x, = _interp(_table(self.stroke, "stroke"), g[:, 0], ff,
                       np.broadcast_to(phase, (len(g), samples_per_cycle)), fields=(2,))
        p_x, = _interp(_table(self.pitch, "pitch"), g[:, 1], ff, phase[None, :] + g[:, 3:4], fields=(2,))
        return s_x, p_x

    def table(self, axis: str) -> MotorTable:
        """The lookup table of ``axis`` (``"stroke"`` or ``"pitch"``), built once per limits."""
        if axis not in ("stroke", "pitch"):
            raise ValueError(f"axis = {axis!r}: must be 'stroke' or 'pitch'")
        return MotorTable(*_table(self.stroke if axis == "stroke" else self.pitch, axis))

    def achieved_amplitude_deg(self, gaits) -> np.ndarray:
        """Half the peak-to-peak stroke and pitch angle in steady state, ``(n, 2)`` deg."""
        h = self.histories(gaits, samples_per_cycle=TABLE_PHASES)
        return np.stack([np.ptp(h.stroke_deg, axis=1), np.ptp(h.pitch_deg, axis=1)], axis=1) / 2


@functools.lru_cache(maxsize=8)
def _table(limits: ServoLimits, axis: str):
    """Tabulated unit... response of one axis: (amps, freqs, x, v, a) arrays.

    ``x[i, j, :]`` is the steady-state angle (deg) for amplitude ``amps[i]`` and
    frequency ``freqs[j]`` at phases ``k / TABLE_PHASES``; ``v`` the rate (deg/s) and
    ``a`` the acceleration (deg/s^2, periodic central difference of ``v``).
    """
    amps = np.arange(0.0, TABLE_AMP_MAX_DEG + 0.5 * TABLE_AMP_STEP_DEG, TABLE_AMP_STEP_DEG)
    lo, hi = TABLE_FREQ_RANGE_HZ
    freqs = np.arange(lo, hi + 0.5 * TABLE_FREQ_STEP_HZ, TABLE_FREQ_STEP_HZ)
    A, F = np.meshgrid(amps, freqs, indexing="ij")
    a_flat, f_flat = A.ravel(), F.ravel()
    cmd = stroke_commands_deg(a_flat) if axis == "stroke" else pitch_commands_deg(a_flat)
    x, v = simulate_servo(cmd, f_flat, limits, n_cycles=1, samples_per_cycle=TABLE_PHASES)
    dphase = 1.0 / TABLE_PHASES
    acc = (np.roll(v, -1, axis=1) - np.roll(v, 1, axis=1)) / (2 * dphase / f_flat[:, None])
    shape = (len(amps), len(freqs), TABLE_PHASES)
    out = (amps, freqs, x.reshape(shape), v.reshape(shape), acc.reshape(shape))
    for arr in out:  # shared through the cache and MotorModel.table: nobody may write
        arr.flags.writeable = False
    return out


def _interp(table, amp_deg, ff_hz, phase_cycles, fields: tuple[int, ...] = (2, 3, 4)):
    """Bilinear in (|amp|, ff), linear periodic in phase; sign of ``amp`` flips the output.

    ``fields`` picks the tabulated quantities, indices into ``table`` (2 angle, 3 rate,
    4 acceleration); one output per field, each computed the same way whatever the others.
    ``phase_cycles`` ``(n, m)``; with the optional kernel ``finsim._motor_table`` built,
    the per-sample part runs in C (the same statements, bit-identical).
    """
    amps, freqs = table[0], table[1]
    a = np.abs(amp_deg)
    ia = np.clip((a - amps[0]) / TABLE_AMP_STEP_DEG, 0, len(amps) - 1 - 1e-9)
    jf = np.clip((ff_hz - freqs[0]) / TABLE_FREQ_STEP_HZ, 0, len(freqs) - 1 - 1e-9)
    i0, j0 = ia.astype(int), jf.astype(int)
    wa, wf = (ia - i0)[:, None], (jf - j0)[:, None]
    sign = np.where(np.asarray(amp_deg) < 0, -1.0, 1.0)[:, None]
    if _motor_table is not None and _use_kernel and np.ndim(phase_cycles) == 2:  # the same statements in C
        ph = np.ascontiguousarray(phase_cycles, dtype=np.float64)
        cell = (np.ascontiguousarray(i0, dtype=np.int64), np.ascontiguousarray(j0, dtype=np.int64),
                np.ascontiguousarray(wa[:, 0]), np.ascontiguousarray(wf[:, 0]), np.ascontiguousarray(sign[:, 0]))
        outs = []
        for f in fields:
            out = np.empty(ph.shape)
            _motor_table.interp(np.ascontiguousarray(table[f], dtype=np.float64), len(freqs), TABLE_PHASES,
                                *cell, ph, ph.shape[1], out)
            outs.append(out)
        return tuple(outs)
    p = (np.asarray(phase_cycles) % 1.0) * TABLE_PHASES
    k0 = p.astype(int) % TABLE_PHASES
    k1 = (k0 + 1) % TABLE_PHASES
    wp = p - np.floor(p)
    wq = 1 - wp
    n_f = len(freqs)
    outs = []
    for t in (table[f] for f in fields):
        flat_t = np.ascontiguousarray(t).reshape(-1)  # (amps * freqs * TABLE_PHASES,), a view

        def corner(ii, jj):
            # t[ii[r], jj[r], k[r, s]] by one flat gather: the values take_along_axis of
            # the rows t[ii, jj] gives, without building the rows or its index arrays
            row0 = ((ii * n_f + jj) * TABLE_PHASES)[:, None]
            return flat_t[row0 + k0] * wq + flat_t[row0 + k1] * wp
        val = ((1 - wa) * ((1 - wf) * corner(i0, j0) + wf * corner(i0, j0 + 1))
               + wa * ((1 - wf) * corner(i0 + 1, j0) + wf * corner(i0 + 1, j0 + 1)))
        outs.append(sign * val)
    return tuple(outs)


try:  # the optional phase-interpolation kernel (finsim/_motor_table.c): same values, no temporaries
    from finsim import _motor_table
except ImportError:  # not built (no C compiler at install): the numpy statements run instead
    _motor_table = None
_use_kernel = True  # False: the numpy path (tests compare both)

DEFAULT_MOTOR: Final = MotorModel()
