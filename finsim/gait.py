"""Gait space: the four static kinematics of one flapping cycle.

Step of the data flow: **gait** -> motor histories -> thrust.

A gait is four numbers, always in this column order (arrays of shape ``(n, 4)``):

===  ==================  ======  =======================================================
col  name                unit    meaning
===  ==================  ======  =======================================================
0    ``stroke_amp_deg``  deg     amplitude of the sinusoidal stroke (flapping) angle
1    ``pitch_amp_deg``   deg     amplitude of the square-wave pitch (feathering) command
2    ``flap_freq_hz``    Hz      flapping frequency (cycles per second)
3    ``offset_cycles``   cycle   phase lead of the pitch command over the stroke
===  ==================  ======  =======================================================

Values, bounds and the attainability lines follow Lee et al. (the paper in
``shared/paper``), Table 2 and its Experimental Data section.

Sign convention (a finsim choice, the paper is silent):
  a *positive* gait has ``stroke_amp_deg >= 0`` and ``pitch_amp_deg >= 0`` and
  produces forward thrust. The paper's negative-thrust symmetry maps a gait
  ``(s, p, f, o)`` to its mirror ``(-s, -p, f, -o)``, which produces ``-T``. A gait
  with one amplitude positive and the other negative is not a gait of either half
  and is rejected.

Motor space (finsim's reading of a reversal; the paper is silent, docs/conventions.md):
  the plants realise a reverse gait ``(-s, -p, f, -o)`` as the positive gait
  ``(s, p, f, o)`` with the fin turned about its pitch axis, i.e. with the pitch
  history negated and stroke, frequency and offset kept. That is the *motor command*
  ``(s, -p, f, o)``: stroke amplitude ``>= 0``, signed pitch amplitude, frequency and
  offset as commanded. :func:`to_motor` and :func:`from_motor` convert; in motor
  space the two halves are one connected box (``MOTOR_LOWER..MOTOR_UPPER``) in which
  the sign of the pitch amplitude carries the sign of the thrust, and the kinematic
  loss is measured there, so a reversal costs what the servos actually move (the pitch
  flip ``p + p'``), not a trip through the zero-amplitude corner. Within one half the
  motor-space distance equals the paper's.

Normalised space and kinematic loss (paper Eq. 3):
  each kinematic is divided by an *equivalent step size* ``s_i``; in the normalised
  space the Euclidean distance is the kinematic smoothness loss. The paper leaves
  ``s_i`` to the user. finsim takes ``STEP_SIZES`` = (5 deg, 5 deg, 0.125 Hz,
  0.025 cycles): about half of a grid spacing on each axis (grid spacings are
  ~8-15 deg, 0.25 Hz, 0.0625 cycle), so that the bounds span 11 x 11 x 10 x 7.5
  steps. A typical cycle-to-cycle move of a closed-loop run is then a few steps
  long, the size the paper's Table 3 kinematic losses (~4.7) imply.
"""

from __future__ import annotations

import dataclasses
from typing import Final

import numpy as np
try:  # numpy >= 2
    from numpy._core import umath as _umath
except ImportError:  # numpy 1.26
    from numpy.core import umath as _umath

_clip = _umath.clip  # the ufunc np.clip calls, without np.clip's Python wrapper (same values)

COLUMNS: Final = ("stroke_amp_deg", "pitch_amp_deg", "flap_freq_hz", "offset_cycles")
UNITS: Final = ("deg", "deg", "Hz", "cycle")
N_KINEMATICS: Final = 4

# The paper's experimental grid (Table 2): 6 x 6 x 6 x 4 = 864 gaits.
STROKE_AMPS_DEG: Final = (0.0, 15.0, 25.0, 32.0, 40.0, 55.0)
PITCH_AMPS_DEG: Final = (0.0, 15.0, 25.0, 32.0, 38.0, 55.0)
FLAP_FREQS_HZ: Final = (0.75, 1.0, 1.25, 1.5, 1.75, 2.0)
OFFSETS_CYCLES: Final = (-0.0625, 0.0, 0.0625, 0.125)

# Bounds of the positive half of gait space: the domain of the experimental data.
LOWER: Final = np.array([0.0, 0.0, 0.75, -0.0625])
UPPER: Final = np.array([55.0, 55.0, 2.0, 0.125])

# Bounds of motor space (both halves in one box; see module docstring): stroke >= 0,
# pitch signed, frequency and offset as in the positive half.
MOTOR_LOWER: Final = np.array([LOWER[0], -UPPER[1], LOWER[2], LOWER[3]])
MOTOR_UPPER: Final = UPPER.copy()

# Equivalent step sizes s_i (see module docstring for the choice).
STEP_SIZES: Final = np.array([5.0, 5.0, 0.125, 0.025])

# Attainability lines (paper, Experimental Data): |stroke| <= 97 - 30 ff and
# |pitch| <= 75 - 26 ff, ff in Hz, amplitudes in deg.
STROKE_LINE_DEG: Final = (97.0, 30.0)  # intercept (deg), slope (deg per Hz)
PITCH_LINE_DEG: Final = (75.0, 26.0)

_TOL: Final = 1e-9


@dataclasses.dataclass(frozen=True)
class Gait:
    """One gait with named fields; ``as_array()`` gives the ``(4,)`` row."""

    stroke_amp_deg: float  # stroke amplitude, deg
    pitch_amp_deg: float  # pitch amplitude, deg
    flap_freq_hz: float  # flapping frequency, Hz
    offset_cycles: float  # pitch lead over stroke, cycles

    def as_array(self) -> np.ndarray:
        return np.array(
            [self.stroke_amp_deg, self.pitch_amp_deg, self.flap_freq_hz, self.offset_cycles]
        )

    @classmethod
    def from_array(cls, row) -> "Gait":
        row = as_gaits(row, name="gait")
        if row.shape[0] != 1:
            raise ValueError(f"gait: expected one gait, got {row.shape[0]}")
        return cls(*(float(v) for v in row[0]))


def as_gaits(gaits, name: str = "gaits") -> np.ndarray:
    """Return ``gaits`` as a float ``(n, 4)`` array (a ``(4,)`` row becomes ``(1, 4)``).

    Raises:
      ValueError: wrong shape or a non-finite entry (names the row and column).
    """
    arr = np.asarray(gaits, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != N_KINEMATICS:
        raise ValueError(
            f"{name}: expected shape (n, 4) or (4,) in the column order {COLUMNS}, "
            f"got shape {np.shape(gaits)}"
        )
    bad = ~np.isfinite(arr)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"{name}[{i}]: {COLUMNS[j]} = {arr[i, j]} is not finite")
    return arr


def experimental_grid() -> np.ndarray:
    """The paper's 864 experimental gaits, shape ``(864, 4)``.

    Order: stroke amplitude slowest, then pitch amplitude, frequency, offset fastest.
    """
    mesh = np.meshgrid(STROKE_AMPS_DEG, PITCH_AMPS_DEG, FLAP_FREQS_HZ, OFFSETS_CYCLES, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def attainability_margin(gaits) -> np.ndarray:
    """Distance of each gait inside the attainability lines, shape ``(n, 2)``, deg.

    Column 0 is ``97 - 30 ff - |stroke|``, column 1 ``75 - 26 ff - |pitch|``; a
    gait is attainable where both are >= 0.
    """
    g = as_gaits(gaits)
    ff = g[:, 2]
    stroke_max = STROKE_LINE_DEG[0] - STROKE_LINE_DEG[1] * ff
    pitch_max = PITCH_LINE_DEG[0] - PITCH_LINE_DEG[1] * ff
    return np.stack([stroke_max - np.abs(g[:, 0]), pitch_max - np.abs(g[:, 1])], axis=1)


def is_attainable(gaits) -> np.ndarray:
    """Boolean ``(n,)``: the motors can realise the commanded amplitudes (paper's lines)."""
    return np.all(attainability_margin(gaits) >= -_TOL, axis=1)


def thrust_sign(gaits) -> np.ndarray:
    """``+1`` for gaits of the positive half, ``-1`` for the negative half, shape ``(n,)``.

    A gait with both amplitudes zero counts as positive (it gives no thrust).

    Raises:
      ValueError: a gait with one amplitude positive and the other negative.
    """
    g = as_gaits(gaits)
    neg = (g[:, 0] < 0) | (g[:, 1] < 0)
    mixed = neg & ((g[:, 0] > 0) | (g[:, 1] > 0))
    if mixed.any():
        i = int(np.flatnonzero(mixed)[0])
        raise ValueError(
            f"gaits[{i}]: stroke_amp_deg = {g[i, 0]} and pitch_amp_deg = {g[i, 1]} have "
            "opposite signs; both must be >= 0 (forward thrust) or both <= 0 (reverse)"
        )
    return np.where(neg, -1.0, 1.0)


def mirror(gaits) -> np.ndarray:
    """The symmetric gait: ``(s, p, f, o) -> (-s, -p, f, -o)``; thrust ``T -> -T``."""
    g = as_gaits(gaits).copy()
    g[:, [0, 1, 3]] *= -1.0
    return g


def fold(gaits) -> tuple[np.ndarray, np.ndarray]:
    """Map every gait to the positive half: returns ``(positive_gaits, sign)``.

    The thrust of gait ``i`` is ``sign[i] * T(positive_gaits[i])``.
    """
    g = as_gaits(gaits)
    sign = thrust_sign(g)
    out = g.copy()
    out[sign < 0] = mirror(g[sign < 0])
    return out, sign


_LOWER_TOL: Final = LOWER - _TOL  # (4,) check_gaits' bounds, the tolerance included
_UPPER_TOL: Final = UPPER + _TOL


def check_gaits(gaits, name: str = "gaits", attainable: bool = False) -> np.ndarray:
    """Validate gaits of either half and return them as ``(n, 4)``.

    A gait is valid when its folded (positive) form lies inside ``LOWER..UPPER``,
    and, with ``attainable=True``, also inside the attainability lines.

    Raises:
      ValueError: naming the gait index, the field, its value and the bound.
    """
    g = as_gaits(gaits, name)
    pos, _ = fold(g)
    out = (pos < _LOWER_TOL) | (pos > _UPPER_TOL)  # (n, 4): outside the bounds (NaN: as_gaits raised)
    if out.any():  # the first column with an offender, its first row (the per-column checks' order)
        j = int(np.flatnonzero(out.any(axis=0))[0])
        i = int(np.flatnonzero(out[:, j])[0])
        raise ValueError(
            f"{name}[{i}]: {COLUMNS[j]} = {g[i, j]:g} {UNITS[j]} is outside the gait bounds "
            f"[{LOWER[j]:g}, {UPPER[j]:g}] (for a reverse gait, the mirrored value "
            f"{pos[i, j]:g} must lie there)"
        )
    if attainable:
        margin = attainability_margin(g)
        bad = np.any(margin < -_TOL, axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            ff = g[i, 2]
            raise ValueError(
                f"{name}[{i}]: gait {tuple(np.round(g[i], 4))} is not attainable: needs "
                f"|stroke_amp_deg| <= {STROKE_LINE_DEG[0]:g} - {STROKE_LINE_DEG[1]:g} ff = "
                f"{STROKE_LINE_DEG[0] - STROKE_LINE_DEG[1] * ff:g} and |pitch_amp_deg| <= "
                f"{PITCH_LINE_DEG[0]:g} - {PITCH_LINE_DEG[1]:g} ff = "
                f"{PITCH_LINE_DEG[0] - PITCH_LINE_DEG[1] * ff:g} at ff = {ff:g} Hz"
            )
    return g


def in_domain(gaits) -> np.ndarray:
    """Boolean ``(n,)``: positive-half gait inside the bounds and attainable."""
    g = as_gaits(gaits)
    inside = np.all((g >= LOWER - _TOL) & (g <= UPPER + _TOL), axis=1)
    return inside & is_attainable(g)


def project_to_domain(gaits) -> np.ndarray:
    """Nearest-in-practice positive-half gait inside the bounds and attainability lines.

    Clips to ``LOWER..UPPER`` and then clips each amplitude to its attainability line
    at the (clipped) frequency. This is the projection the searchers use: it keeps
    the frequency and offset and shortens only what the motors cannot reach.
    """
    return _project(as_gaits(gaits), LOWER, UPPER)


def _project(g: np.ndarray, lower, upper) -> np.ndarray:
    """Clip ``g`` ``(n, 4)`` to ``lower..upper``, then each amplitude (its sign kept) to its
    attainability line at the clipped frequency; a new array."""
    g = _clip(g, lower, upper)
    ff = g[:, 2]
    g[:, 0] = np.minimum(g[:, 0], STROKE_LINE_DEG[0] - STROKE_LINE_DEG[1] * ff)
    p_max = PITCH_LINE_DEG[0] - PITCH_LINE_DEG[1] * ff
    g[:, 1] = _clip(g[:, 1], -p_max, p_max)  # = minimum(p, p_max) where p >= 0
    return g


def to_motor(gaits) -> np.ndarray:
    """Motor commands ``(n, 4)`` of gaits of either half: ``(-s, -p, f, -o) -> (s, -p, f, o)``.

    A positive gait is its own motor command. A reverse gait keeps its (negative) pitch
    amplitude and takes the stroke amplitude and offset of its folded form: the fin is
    turned, the stroke servo does what it does for forward thrust.

    Raises:
      ValueError: a gait with amplitudes of opposite signs (:func:`thrust_sign`).
    """
    g = as_gaits(gaits)
    neg = thrust_sign(g) < 0
    m = g.copy()
    m[neg, 0] = -g[neg, 0]
    m[neg, 3] = -g[neg, 3]
    return m + 0.0


def from_motor(motor) -> np.ndarray:
    """Gaits in the paper's notation ``(n, 4)`` from motor commands (inverse of :func:`to_motor`).

    A command with ``pitch < 0`` is the reverse gait ``(-s, p, f, -o)``; ``pitch >= 0``
    is a positive gait (a zero pitch amplitude counts as positive, as in
    :func:`thrust_sign`).

    Raises:
      ValueError: a negative stroke amplitude (motor commands have ``stroke >= 0``).
    """
    m = as_gaits(motor, "motor")
    bad = m[:, 0] < -_TOL
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"motor[{i}]: stroke_amp_deg = {m[i, 0]:g} deg; a motor command has "
                         "stroke_amp_deg >= 0 (the pitch sign carries the thrust sign)")
    neg = m[:, 1] < 0
    g = m.copy()
    g[neg, 0] = -m[neg, 0]
    g[neg, 3] = -m[neg, 3]
    return g + 0.0


def motor_sign(motor) -> np.ndarray:
    """Thrust sign ``(n,)`` of motor commands: ``-1`` where ``pitch < 0``, else ``+1``."""
    m = np.atleast_2d(np.asarray(motor, dtype=float))
    return np.where(m[:, 1] < 0, -1.0, 1.0)


def project_motor(motor) -> np.ndarray:
    """Project motor commands ``(n, 4)`` onto motor space: bounds, then attainability lines.

    The motor-space counterpart of :func:`project_to_domain`: clip to
    ``MOTOR_LOWER..MOTOR_UPPER``, then shorten each amplitude (keeping the pitch sign)
    to its attainability line at the clipped frequency.
    """
    return _project(np.atleast_2d(np.asarray(motor, dtype=float)), MOTOR_LOWER, MOTOR_UPPER)


def to_normalised(gaits, step_sizes=STEP_SIZES) -> np.ndarray:
    """Gaits in step-size units, ``(n, 4)``: ``z_i = x_i / s_i``."""
    return as_gaits(gaits) / np.asarray(step_sizes, dtype=float)


def from_normalised(z, step_sizes=STEP_SIZES) -> np.ndarray:
    """Inverse of :func:`to_normalised`."""
    return np.asarray(z, dtype=float) * np.asarray(step_sizes, dtype=float)


def kinematic_loss(current, proposed, step_sizes=STEP_SIZES) -> np.ndarray:
    """Kinematic smoothness loss (paper Eq. 3), shape ``(n,)``, dimensionless.

    ``L_k = sqrt(sum_i ((y_i - x_i) / s_i)^2)`` between the current gait ``x`` (one
    ``(4,)`` row, broadcast, or ``(n, 4)``) and the proposed gaits ``y`` ``(n, 4)``,
    measured between their motor commands (:func:`to_motor`). Within one half this is
    the paper's distance; across halves it is what the servos move: from ``(s, p, f, o)``
    to the reverse gait ``(-s', -p', f', -o')`` the steps are ``|s - s'|``, ``p + p'``,
    ``|f - f'|`` and ``|o - o'|`` (a pure pitch flip costs ``2 p / s_pitch``).

    Raises:
      ValueError: a gait with amplitudes of opposite signs.
    """
    x = to_motor(as_gaits(current, "current"))
    y = to_motor(as_gaits(proposed, "proposed"))
    d = (y - x) / np.asarray(step_sizes, dtype=float)
    return np.sqrt(np.sum(d * d, axis=1))
