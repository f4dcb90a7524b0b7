"""Quasi-steady blade-element hydrodynamics of the two rigid rectangular pectoral fins.

Step of the data flow: gait -> motor histories -> **hydrodynamics** -> thrust.

Each fin is a rigid flat rectangular plate (span ``b``, chord ``c``) cut into
``n_strips`` spanwise strips of width ``b / n_strips`` at radii
``r_i = (i + 1/2) b / n_strips`` from the fin root. Frames and signs follow
``docs/conventions.md``: hull x forward, y to port, z up; stroke ``phi`` about the hull
x axis through the fin root, positive tip-up for both fins; pitch ``theta`` about the
fin's own span axis, positive leading edge down; the right fin is the left fin's mirror
image in y. With ``e_s`` the span direction, ``c_hat`` the chord direction (towards
the geometric leading edge) and ``n_hat`` the plate normal, the left fin has::

    e_s   = (0, cos phi, sin phi)
    c_hat = (cos theta,  sin phi sin theta, -cos phi sin theta)
    n_hat = (sin theta, -sin phi cos theta,  cos phi cos theta)

and the right fin the same with the y components negated.

Velocity of a strip (at the pitch axis): ``U = r phi_dot (cos theta n_hat - sin theta
c_hat)``, i.e. chordwise ``U_c = -r phi_dot sin theta`` and normal
``U_n = r phi_dot cos theta``; spanwise flow and the pitching velocity are left out of
the translational term, as in Sane & Dickinson (2001, 2002). The angle of attack is the
unsigned angle between ``U`` and the chord line, ``alpha = atan2(|U_n|, |U_c|)`` in
``[0, 90] deg`` (``90 - |theta|`` for ``|theta| <= 90 deg``). The *flow leading edge* is
the geometric leading edge when ``U_c > 0`` and the trailing edge otherwise.

Force terms per strip (``rho`` water density, ``dr`` strip width), all in the plate's
chord-normal plane:

1. **Translational** lift and drag, ``q = rho |U|^2 / 2``, ``dL = q C_L c dr`` normal to
   ``U`` on the side the normal force pushes, ``dD = q C_D c dr`` opposite ``U``, with the
   Dickinson, Lehmann & Sane (1999) fits for a revolving wing (``alpha`` in deg)::

       C_L = 0.225 + 1.58 sin(2.13 alpha - 7.20),  C_D = 1.92 - 1.55 cos(2.04 alpha - 9.82)

   *finsim choice:* the fit gives ``C_L(0) = 0.027`` and ``C_L(90) = 0.101``, but a
   symmetric flat plate has no lift at 0 and 90 deg. finsim subtracts the straight line
   through the two end residuals, ``C_L* = C_L - ((1 - alpha/90) C_L(0) + (alpha/90)
   C_L(90))``, so lift is zero at both ends and, taken with the side of the plate the
   flow meets, odd in the signed angle. This is what makes zero pitch give exactly zero
   thrust and the fore-aft mirror (below) exact. Drag is even and kept as fitted.
   Acts at the centre of pressure ``x_cp = (0.82 alpha / pi + 0.05) c`` behind the flow
   leading edge (``alpha`` in rad, Dickinson, Lehmann & Sane 1999).
2. **Rotational circulation** (Sane & Dickinson 2002), normal to the plate,
   ``dF_rot = C_rot rho |U| alpha_dot c^2 dr`` with ``C_rot = pi (0.75 - x0_hat)``, where
   ``x0_hat`` is the pitch axis position behind the *flow* leading edge as a fraction of
   chord and ``alpha_dot`` the rate of change of the angle of attack due to the plate's
   rotation; positive ``alpha_dot`` adds to the translational normal force. In the
   fin's variables this is ``dF_rot = -rho C_rot |U| c^2 sign(U_c) theta_dot dr`` along
   ``n_hat``. Acts at mid-chord (finsim choice; the papers give no point of action).
3. **Added mass** (Sane & Dickinson 2001): the 2-D added mass of a flat plate moving
   normal to itself, ``m_a = rho pi c^2 / 4`` per unit span, carried by the plate's
   normal velocity at mid-chord, ``V_n = U_n - theta_dot (x0 - 1/2) c`` (``x0 =
   pitch_axis_chord_frac``, behind the geometric leading edge). The force is minus the
   rate of change of the strip's fluid impulse ``m_a V_n n_hat``::

       dF_am = -m_a dr [dV_n/dt n_hat + V_n (theta_dot c_hat - phi_dot cos theta e_s)]
       dV_n/dt = r (phi_ddot cos theta - phi_dot theta_dot sin theta)
                 - theta_ddot (x0 - 1/2) c

   The normal part is Sane & Dickinson's added-mass force. *finsim choice:* the
   rotation terms of the impulse (``V_n d n_hat / dt``) are kept as well, because
   without them the staircase-tracking stroke (large, spiky ``phi_ddot`` correlated with
   the pitch) produced a spurious mean thrust of up to 0.9 N; with them the added-mass
   force is an exact time derivative of a periodic quantity and has zero mean over a
   steady cycle, as potential flow requires. Acts at mid-chord.

Outputs are summed over strips and over both fins, in the hull frame: force, moment
about the hull origin, and the hydrodynamic power the fins put into the water,
``P = -sum F_strip . v(point of action)`` (>= 0 on average; drag always dissipates).

Symmetries (``tests/test_hydro.py``):

* zero stroke motion gives zero translational and rotational force; zero pitch gives
  exactly zero thrust (only drag, normal to x);
* the pair's y force and roll and yaw moments cancel (mirror fins);
* *fore-aft mirror:* negating the pitch history (angle, rate, acceleration) with the
  stroke unchanged negates the thrust exactly when the pitch axis is at mid-chord
  (``x0 = 0.5``, the default). That is the paper's reading of negative thrust: the fin
  turned 180 deg about its pitch axis so the leading edge faces the motion.
* The *gait* mirror of ``finsim.gait.mirror``, ``(s, p, f, o) -> (-s, -p, f, -o)``, is
  not a physical symmetry of this (or any time-invariant) fin model: the motor
  histories of ``(-s, -p, f, -o)`` are those of ``(s, p, f, -o)`` half a cycle later,
  so it produces the thrust of ``(s, p, f, -o)``. The paper's ``-T`` for reverse gaits
  is an assumption, applied by ``finsim.gait.fold`` and the forward models; a plant
  that must realise a reverse gait flips the fin (negates the pitch history of the
  folded gait), see :func:`reverse_fin_pitch` and ``docs/hydro.md``.

The fin size and placement (``DEFAULT_FIN``) are chosen in ``docs/hydro.md``.
"""

from __future__ import annotations

import dataclasses
from typing import Final, NamedTuple

import numpy as np

from finsim.checks import check_number_fields

# Dickinson, Lehmann & Sane (1999) translational coefficient fits (alpha in deg).
_CL_FIT: Final = (0.225, 1.58, 2.13, -7.20)  # C_L = a + b sin(k alpha + d)
_CD_FIT: Final = (1.92, 1.55, 2.04, -9.82)  # C_D = a - b cos(k alpha + d)
# Dickinson, Lehmann & Sane (1999) centre of pressure: x_cp / c = 0.82 alpha / pi + 0.05.
_CP_FIT: Final = (0.82, 0.05)


@dataclasses.dataclass(frozen=True)
class FinGeometry:
    """One rigid rectangular pectoral fin (the vehicle carries it and its mirror image).

    Raises ``ValueError`` naming the field if a value is out of range.
    """

    span_m: float = 0.14  # fin span, root to tip, m (docs/hydro.md)
    chord_m: float = 0.07  # fin chord, m (aspect ratio 2)
    root_offset_m: float = 0.075  # hull centreline to fin root along y, m (hull radius)
    pitch_axis_chord_frac: float = 0.5  # pitch axis behind the leading edge, fraction of chord
    n_strips: int = 16  # spanwise blade-element strips
    water_density_kg_m3: float = 1000.0  # fresh water, kg/m^3

    def __post_init__(self):
        check_number_fields(self, positive=True, names=("span_m", "chord_m", "water_density_kg_m3"))
        check_number_fields(self, names=("root_offset_m",))
        v = self.pitch_axis_chord_frac
        if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
            raise ValueError(f"FinGeometry.pitch_axis_chord_frac = {v!r}: must be in [0, 1]")
        v = self.n_strips
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"FinGeometry.n_strips = {v!r}: must be an integer >= 1")

    @property
    def area_m2(self) -> float:
        """Plate area of one fin, m^2."""
        return self.span_m * self.chord_m

    def strip_radii_m(self) -> np.ndarray:
        """Strip mid-span radii from the fin root, ``(n_strips,)`` m."""
        return (np.arange(self.n_strips) + 0.5) * (self.span_m / self.n_strips)


DEFAULT_FIN: Final = FinGeometry()


class FinLoads(NamedTuple):
    """Loads of both fins on the hull, hull frame, summed over the pair."""

    force_n: np.ndarray  # (..., 3) N, hull frame; force_n[..., 0] is thrust
    moment_nm: np.ndarray  # (..., 3) N m, about the hull origin
    power_w: np.ndarray  # (...) W, hydrodynamic power the fins put into the water


def lift_coefficient(alpha_rad) -> np.ndarray:
    """Flat-plate translational lift coefficient ``C_L*`` (see module docstring).

    ``alpha_rad`` is the unsigned angle of attack in ``[0, pi/2]``; the DLS (1999) fit
    with the straight line through its end residuals removed, so ``C_L*(0) =
    C_L*(pi/2) = 0``.
    """
    a_deg = np.degrees(alpha_rad)
    a, b, k, d = _CL_FIT

    def raw(x):
        return a + b * np.sin(np.radians(k * x + d))

    r0, r90 = raw(0.0), raw(90.0)
    return raw(a_deg) - ((1.0 - a_deg / 90.0) * r0 + (a_deg / 90.0) * r90)


def drag_coefficient(alpha_rad) -> np.ndarray:
    """Translational drag coefficient ``C_D`` (DLS 1999 fit), alpha unsigned in rad."""
    a_deg = np.degrees(alpha_rad)
    a, b, k, d = _CD_FIT
    return a - b * np.cos(np.radians(k * a_deg + d))


def _fin_frame(phi, theta, side):
    """Unit vectors ``(e_s, c_hat, n_hat)``, each ``(..., 3)``; side +1 left, -1 right."""
    sp, cp = np.sin(phi), np.cos(phi)
    st, ct = np.sin(theta), np.cos(theta)
    zero = np.zeros_like(sp)
    e_s = np.stack([zero, side * cp, sp], axis=-1)
    c_hat = np.stack([ct, side * sp * st, -cp * st], axis=-1)
    n_hat = np.stack([st, -side * sp * ct, cp * ct], axis=-1)
    return e_s, c_hat, n_hat


def _strip_forces(phi_dot, theta, theta_dot, phi_ddot, theta_ddot, fin: FinGeometry):
    """Strip forces of one fin in its own axes (identical for both fins).

    Returns a dict of ``(..., n_strips)`` arrays: ``f_c``, ``f_n``, ``f_s`` the chordwise,
    normal and spanwise force components (N); ``xi_f_n``, ``xi_f_s`` their first moments
    about the pitch axis along the chord (N m, chordwise position towards the geometric
    leading edge); and ``power`` (W) the strip power into the water.
    """
    rho, c = fin.water_density_kg_m3, fin.chord_m
    x0 = fin.pitch_axis_chord_frac
    r = fin.strip_radii_m()  # (N,)
    dr = fin.span_m / fin.n_strips
    phd = phi_dot[..., None]
    thd = theta_dot[..., None]
    st, ct = np.sin(theta[..., None]), np.cos(theta[..., None])
    u_c = -r * phd * st  # (..., N) m/s, chordwise plate velocity (towards the LE)
    u_n = r * phd * ct  # (..., N) m/s, normal plate velocity
    speed = np.hypot(u_c, u_n)
    alpha = np.arctan2(np.abs(u_n), np.abs(u_c))  # unsigned AoA in [0, pi/2]
    q = 0.5 * rho * speed * speed
    lift = q * lift_coefficient(alpha) * c * dr
    drag = q * drag_coefficient(alpha) * c * dr
    safe = np.where(speed > 0, speed, 1.0)
    uc_hat, un_hat = u_c / safe, u_n / safe
    side = -np.sign(u_n * u_c)  # lift on the side the normal force pushes (against u_n)
    # lift along side * (-un_hat, uc_hat); drag along -(uc_hat, un_hat)
    f_c_tr = lift * side * (-un_hat) - drag * uc_hat
    f_n_tr = lift * side * uc_hat - drag * un_hat
    # Centre of pressure behind the flow leading edge, as xi (from the pitch axis, towards
    # the geometric LE).
    x_cp = (_CP_FIT[0] * alpha / np.pi + _CP_FIT[1]) * c
    geometric_le_leads = u_c >= 0
    xi_tr = np.where(geometric_le_leads, x0 * c - x_cp, (x0 - 1.0) * c + x_cp)
    # Rotational circulation force (normal); pitch axis measured from the flow LE.
    x0_flow = np.where(geometric_le_leads, x0, 1.0 - x0)
    c_rot = np.pi * (0.75 - x0_flow)
    f_n_rot = -rho * c_rot * speed * c * c * np.sign(u_c) * thd * dr
    # Added mass: F = -d/dt (m_a V_n n_hat), V_n the normal velocity at mid-chord;
    # d n_hat/dt = theta_dot c_hat - phi_dot cos(theta) e_s.
    m_a = rho * (np.pi * c * c / 4.0) * dr  # kg, added mass of the strip
    xi_mid = (x0 - 0.5) * c
    v_n = u_n - thd * xi_mid
    dvn_dt = r * (phi_ddot[..., None] * ct - phd * thd * st) - theta_ddot[..., None] * xi_mid
    f_n_am = -m_a * dvn_dt
    f_c_am = -m_a * v_n * thd
    f_s_am = m_a * v_n * phd * ct
    f_n_mid = f_n_rot + f_n_am
    # Power into the water: -F . v at each point of action; in fin axes the velocity of
    # the chord point xi is (u_c, u_n - theta_dot xi) plus spanwise xi phi_dot sin(theta).
    power = -(f_c_tr * u_c + f_n_tr * (u_n - thd * xi_tr)
              + f_c_am * u_c + f_n_mid * v_n + f_s_am * xi_mid * phd * st)
    return {
        "f_c": f_c_tr + f_c_am,
        "f_n": f_n_tr + f_n_mid,
        "f_s": f_s_am,
        "xi_f_n": xi_tr * f_n_tr + xi_mid * f_n_mid,
        "xi_f_s": xi_mid * f_s_am,
        "power": power,
    }


def fin_loads(stroke_rad, pitch_rad, stroke_rate_rad_s, pitch_rate_rad_s,
              stroke_acc_rad_s2, pitch_acc_rad_s2, fin: FinGeometry = DEFAULT_FIN) -> FinLoads:
    """Loads of the fin pair on the hull from the fin kinematics.

    Args:
      stroke_rad, pitch_rad: stroke ``phi`` and pitch ``theta`` angles, rad.
      stroke_rate_rad_s, pitch_rate_rad_s: their rates, rad/s.
      stroke_acc_rad_s2, pitch_acc_rad_s2: their accelerations, rad/s^2.
        All six broadcast together to any common shape ``S`` (e.g.
        ``(n_gaits, n_time)``); both fins get the same kinematics (mirrored).
      fin: geometry of one fin.

    Returns:
      :class:`FinLoads` with ``force_n`` and ``moment_nm`` of shape ``S + (3,)`` (hull
      frame, moment about the hull origin) and ``power_w`` of shape ``S``.

    Raises:
      ValueError: a non-finite input (names the argument).
    """
    names = ("stroke_rad", "pitch_rad", "stroke_rate_rad_s", "pitch_rate_rad_s",
             "stroke_acc_rad_s2", "pitch_acc_rad_s2")
    arrays = [np.asarray(v, dtype=float) for v in (stroke_rad, pitch_rad, stroke_rate_rad_s,
                                                   pitch_rate_rad_s, stroke_acc_rad_s2,
                                                   pitch_acc_rad_s2)]
    for name, arr in zip(names, arrays):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"fin_loads: {name} has non-finite values (NaN or inf)")
    phi, theta, phi_d, theta_d, phi_dd, theta_dd = np.broadcast_arrays(*arrays)
    strips = _strip_forces(phi_d, theta, theta_d, phi_dd, theta_dd, fin)
    r = fin.strip_radii_m()
    fc, fn, fs = (strips[k].sum(-1)[..., None] for k in ("f_c", "f_n", "f_s"))
    rfc, rfn = ((r * strips[k]).sum(-1)[..., None] for k in ("f_c", "f_n"))
    xfn, xfs = (strips[k].sum(-1)[..., None] for k in ("xi_f_n", "xi_f_s"))
    power_one = strips["power"].sum(-1)
    force = np.zeros(phi.shape + (3,))
    moment = np.zeros(phi.shape + (3,))
    for side in (1.0, -1.0):
        e_s, c_hat, n_hat = _fin_frame(phi, theta, side)
        f = fc * c_hat + fn * n_hat + fs * e_s
        root = np.array([0.0, side * fin.root_offset_m, 0.0])
        # sum_i (root + r_i e_s + xi_i c_hat) x (f_ci c_hat + f_ni n_hat + f_si e_s); the
        # chordwise force has no chordwise arm (c_hat x c_hat = 0), the spanwise force
        # no spanwise arm.
        m = (np.cross(root, f) + rfc * np.cross(e_s, c_hat) + rfn * np.cross(e_s, n_hat)
             + xfn * np.cross(c_hat, n_hat) + xfs * np.cross(c_hat, e_s))
        force += f
        moment += m
    return FinLoads(force_n=force, moment_nm=moment, power_w=2.0 * power_one)


def thrust_from_histories(histories, fin: FinGeometry = DEFAULT_FIN):
    """Thrust and power of the pair from deg-based motor histories.

    Args:
      histories: :class:`finsim.motor.MotorHistories` (angles deg, rates deg/s,
        accelerations deg/s^2, each ``(n, n_steps)``).
      fin: geometry of one fin.

    Returns:
      ``(thrust_n, power_w)``, each ``(n, n_steps)``: hull-x force (N) and power (W).
    """
    rad = np.pi / 180.0
    loads = fin_loads(histories.stroke_deg * rad, histories.pitch_deg * rad,
                      histories.stroke_rate_deg_s * rad, histories.pitch_rate_deg_s * rad,
                      histories.stroke_acc_deg_s2 * rad, histories.pitch_acc_deg_s2 * rad,
                      fin=fin)
    return loads.force_n[..., 0], loads.power_w


def reverse_fin_pitch(pitch):
    """Pitch history of the fin turned 180 deg about its pitch axis (paper's reverse gaits).

    The paper realises negative thrust by turning the fin so its leading edge faces
    the other way; with a mid-chord pitch axis that is the fore-aft mirror, i.e. the
    pitch angle, rate and acceleration negated with the stroke unchanged. Feeding the
    *folded* (positive) gait's histories with this pitch to :func:`fin_loads` gives
    exactly ``-T`` (``tests/test_hydro.py``). Works on any array (deg or rad).
    """
    return -np.asarray(pitch, dtype=float)
