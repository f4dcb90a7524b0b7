"""State estimation: a constant-velocity Kalman filter on the surge position sensor.

Step of the data flow: sensors -> **estimator** -> PID.

The paper's PID acts on the vehicle position; it does not say how the position is
measured or filtered. finsim's vehicle has a noisy position sensor sampled at a fixed
rate (several samples per flapping cycle), and this filter (``filterpy.kalman``, after
Bar-Shalom, Li and Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, 2001, sec. 6.3: the discretised continuous white-noise acceleration
model) estimates position and velocity from those samples for the PID.

Model, state ``x = [position_m, velocity_m_s]``, one step of ``dt`` s between samples:

* ``x_k+1 = F x_k + B u_k + w_k``, ``F = [[1, dt], [0, 1]]``, ``B = [[dt^2/2], [dt]]``,
  ``u`` an optional known acceleration (m/s^2, e.g. applied thrust minus modelled drag
  over the effective mass);
* ``w`` white with ``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``, ``q`` the spectral
  density of the unmodelled acceleration (m^2/s^3), ``accel_noise_psd_m2_s3``;
* ``z_k = H x_k + v_k``, ``H = [1, 0]``, ``R = sigma^2`` with ``sigma`` the sensor's
  noise standard deviation, ``position_noise_m``.

The filter runs at the sensor rate over the samples of each cycle
(:meth:`PositionKalman.update_samples`, or :meth:`PositionKalman.update_samples_with_thrust`
where the input is the applied thrust minus the drag at the current velocity estimate:
the closed loop's path). With ``q`` fixed and a fixed sample period the
gain converges to the steady-state gain of the discrete algebraic Riccati equation
(tested against ``scipy.linalg.solve_discrete_are``); with ``q = 0`` the estimate is the
least-squares straight-line fit of the samples (tested).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from filterpy.kalman import KalmanFilter
from finsim.checks import check_number_fields

try:  # the optional per-cycle loop in C (controllers/_kalman.c): the same statements
    from finsim.controllers import _kalman
except ImportError:  # not built (no C compiler at install): the Python path runs instead
    _kalman = None
_KERNEL_AGREES: bool | None = None  # the kernel's F P F' checked against numpy's, on first use


@dataclasses.dataclass(frozen=True)
class KalmanConfig:
    """Noise model and start of the position/velocity Kalman filter (SI).

    Raises:
      ValueError: a negative or non-finite noise or initial standard deviation, or a
        zero sensor noise (the update would divide by zero).
    """

    position_noise_m: float = 0.02  # sensor noise standard deviation (R = sigma^2), m
    accel_noise_psd_m2_s3: float = 0.01  # spectral density q of unmodelled acceleration, m^2/s^3
    initial_position_std_m: float = 0.1  # prior standard deviation of the position, m
    initial_velocity_std_m_s: float = 0.1  # prior standard deviation of the velocity, m/s

    def __post_init__(self):
        check_number_fields(self)
        if self.position_noise_m <= 0:
            raise ValueError(
                f"KalmanConfig.position_noise_m = {self.position_noise_m!r}: must be > 0 "
                "(the filter needs a non-singular sensor covariance)"
            )


def transition(dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(F (2, 2), B (2, 1))`` of the constant-velocity model over ``dt_s`` seconds."""
    F = np.array([[1.0, dt_s], [0.0, 1.0]])
    B = np.array([[0.5 * dt_s * dt_s], [dt_s]])
    return F, B


def process_noise(dt_s: float, accel_noise_psd_m2_s3: float) -> np.ndarray:
    """``Q (2, 2)``: the continuous white-noise acceleration model discretised over ``dt_s``."""
    q = accel_noise_psd_m2_s3
    return q * np.array([[dt_s**3 / 3.0, dt_s**2 / 2.0], [dt_s**2 / 2.0, dt_s]])


def steady_state_gain(dt_s: float, config: KalmanConfig) -> np.ndarray:
    """Steady-state Kalman gain ``K (2, 1)`` from the discrete Riccati equation.

    ``P`` (the prior covariance) solves ``P = F P F' - F P H' (H P H' + R)^-1 H P F' + Q``
    and ``K = P H' (H P H' + R)^-1``. Needs ``accel_noise_psd_m2_s3 > 0``.
    """
    import scipy.linalg

    if config.accel_noise_psd_m2_s3 <= 0:
        raise ValueError("steady_state_gain: accel_noise_psd_m2_s3 must be > 0 for a steady state")
    F, _ = transition(dt_s)
    H = np.array([[1.0, 0.0]])
    R = np.array([[config.position_noise_m**2]])
    Q = process_noise(dt_s, config.accel_noise_psd_m2_s3)
    P = scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)
    return P @ H.T @ np.linalg.inv(H @ P @ H.T + R)


class PositionKalman:
    """Constant-velocity Kalman filter over position samples (``filterpy.kalman.KalmanFilter``).

    Use :meth:`reset` with the first reading, then :meth:`update_samples` with each
    cycle's sample times and readings; :attr:`position_m` and :attr:`velocity_m_s` are
    the estimate at the last sample time, :meth:`predict_to` extrapolates it.
    """

    def __init__(self, config: KalmanConfig | None = None):
        self.config = KalmanConfig() if config is None else config
        if not isinstance(self.config, KalmanConfig):
            raise ValueError(
                f"PositionKalman: config must be a KalmanConfig, got {type(self.config).__name__}"
            )
        self._kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
        self._kf.H = np.array([[1.0, 0.0]])
        self._kf.R = np.array([[self.config.position_noise_m**2]])
        self._r = float(self._kf.R[0, 0])  # R, m^2
        # the estimate between syncs of self._kf (see the kf property): x as two floats
        # (m, m/s), P (2, 2), the last gain (2 floats), innovation (m) and its variance
        self._x = (0.0, 0.0)
        self._P = np.zeros((2, 2))
        self._k = self._y = self._s = None
        self._synced = False
        self.time_s = 0.0
        # True / False: the C loop / the Python path of update_samples_with_thrust (tests
        # compare); "unchecked": the C loop without the first-use agreement check (that check)
        self.use_kernel: bool | str = True
        self._models: dict[float, tuple] = {}
        self.reset(0.0, 0.0)

    def reset(self, position_m: float, time_s: float, velocity_m_s: float = 0.0) -> None:
        """Start at ``position_m`` (m), ``velocity_m_s`` at ``time_s`` with the prior covariance."""
        c = self.config
        self._x = (float(position_m), float(velocity_m_s))
        self._P = np.diag([c.initial_position_std_m**2, c.initial_velocity_std_m_s**2])
        self._synced = False
        self.time_s = float(time_s)

    def _model(self, dt_s: float):
        """``(F, B, Q, (dt, B[0], B[1]))`` over ``dt_s``, kept per interval (the sensor's is one or two values)."""
        m = self._models.get(dt_s)
        if m is None:
            if len(self._models) > 64:
                self._models.clear()
            F, B = transition(dt_s)
            m = self._models[dt_s] = (F, B, process_noise(dt_s, self.config.accel_noise_psd_m2_s3),
                                      (float(F[0, 1]), float(B[0, 0]), float(B[1, 0])))
        return m

    # The predict and update below are filterpy's ``KalmanFilter.predict(u, B, F, Q)`` and
    # ``update(z)`` (filterpy 1.4.5), so the estimates are bit-identical to filterpy's own
    # methods (tests/test_estimation.py), without its per-call bookkeeping (prior/posterior
    # copies, a deepcopy of z, likelihood resets): the closed loop calls them once per
    # position sample, ~30 times a cycle. The state and the update run in Python floats:
    # with H = [1, 0] and F = [[1, dt], [0, 1]] every entry of filterpy's matrix products
    # is a single product, a product plus an exact term (a factor 1 or 0), or
    # ``x0 + dt x1``; written out they round as numpy's products do (OpenBLAS computes a
    # 2 x 2 entry as the first product, then a fused multiply-add of the second, which
    # for these entries is the plain sum; the tests compare the bits with filterpy's).
    # The products where that fused multiply-add does round differently (``F P F'``)
    # stay numpy calls on the same operands.
    def _predict(self, dt_s: float, accel_m_s2: float) -> None:
        if dt_s <= 0:
            return
        F, B, Q, (dt, b0, b1) = self._model(dt_s)
        # x = F x + B u: (1 x0 + dt x1, 0 x0 + 1 x1) + (b0 u, b1 u)
        x0, x1 = self._x
        u = float(accel_m_s2)
        self._x = ((x0 + dt * x1) + b0 * u, x1 + b1 * u)
        P = np.dot(np.dot(F, self._P), F.T)
        alpha_sq = self._kf._alpha_sq
        if alpha_sq != 1.0:  # filterpy's fading memory (1: none); x * 1.0 is x
            P = alpha_sq * P
        self._P = P + Q
        self._synced = False

    def _update(self, z_m: float) -> None:
        r = self._r
        (p00, p01), (p10, p11) = self._P.tolist()
        x0, x1 = self._x
        y = z_m - x0  # z - H x
        S = p00 + r  # H P H' + R
        inv_s = 1.0 / S  # numpy's inverse of a 1 x 1 matrix
        k0, k1 = p00 * inv_s, p10 * inv_s  # K = P H' S^-1
        self._x = (x0 + k0 * y, x1 + k1 * y)
        # P = (I - K H) P (I - K H)' + K R K', I - K H = [[a, 0], [b, 1]]
        a, b = 1.0 - k0, -k1
        a00, a01 = a * p00, a * p01
        a10, a11 = b * p00 + p10, b * p01 + p11
        kr0, kr1 = k0 * r, k1 * r
        self._P = np.array([[a00 * a + kr0 * k0, (a00 * b + a01) + kr0 * k1],
                            [a10 * a + kr1 * k0, (a10 * b + a11) + kr1 * k1]])
        self._k, self._y, self._s = (k0, k1), y, S
        self._synced = False

    @property
    def kf(self) -> KalmanFilter:
        """The ``filterpy.kalman.KalmanFilter`` holding the estimate (``x``, ``P``, ``K``, ``y``, ``S``).

        A snapshot to read: the filter keeps its state in floats between reads and writes
        it here when read, so assignments to this object's ``x``, ``P`` or ``R`` do not
        reach the filter (set the state with :meth:`reset`, the noise with
        :class:`KalmanConfig`).
        """
        kf = self._kf
        if not self._synced:
            kf.x = np.array([[self._x[0]], [self._x[1]]])
            kf.P = self._P.copy()
            if self._k is not None:
                kf.K = np.array([[self._k[0]], [self._k[1]]])
                kf.y = np.array([[self._y]])
                kf.S = np.array([[self._s]])
            self._synced = True
        return kf

    def update_sample(self, time_s: float, position_m: float, accel_m_s2: float = 0.0) -> None:
        """Predict to one sample time (s) and update with its reading (m).

        The same checks and arithmetic as :meth:`update_samples` with one sample, without
        building arrays, for a caller that gets its samples one at a time (the closed loop
        and the suite pass a cycle's samples to :meth:`update_samples_with_thrust`).

        Raises:
          ValueError: a non-finite time, reading or acceleration, or a time before the filter's.
        """
        tk, zk, ak = float(time_s), float(position_m), float(accel_m_s2)
        if not (math.isfinite(tk) and math.isfinite(zk) and math.isfinite(ak)):
            raise ValueError("PositionKalman.update_sample: time, reading and acceleration must be finite")
        if tk < self.time_s - 1e-12:
            raise ValueError(f"PositionKalman.update_sample: sample times must increase from the filter "
                             f"time {self.time_s:g} s; got {tk}")
        self._predict(tk - self.time_s, ak)
        self._update(zk)
        self.time_s = tk

    def update_samples(self, times_s, positions_m, accel_m_s2=0.0) -> None:
        """Predict to each sample time and update with its reading.

        Args:
          times_s: sample times, s, shape ``(k,)``, increasing and after the last one.
          positions_m: sensor readings, m, shape ``(k,)``.
          accel_m_s2: known acceleration over each interval ending at a sample, m/s^2,
            a scalar or shape ``(k,)``.

        Raises:
          ValueError: mismatched shapes, non-finite readings or times going backwards.
        """
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        z = np.atleast_1d(np.asarray(positions_m, dtype=float))
        a = np.broadcast_to(np.asarray(accel_m_s2, dtype=float), t.shape)
        if t.shape != z.shape or t.ndim != 1:
            raise ValueError(
                f"PositionKalman.update_samples: times_s {t.shape} and positions_m {z.shape} "
                "must be 1-D of the same length"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(z)) and np.all(np.isfinite(a))):
            raise ValueError("PositionKalman.update_samples: times, readings and accelerations must be finite")
        if t.size and (t[0] < self.time_s - 1e-12 or np.any(np.diff(t) < 0)):
            raise ValueError(
                f"PositionKalman.update_samples: sample times must increase from the filter time "
                f"{self.time_s:g} s; got {t[:3]}..."
            )
        for tk, zk, ak in zip(t.tolist(), z.tolist(), a.tolist()):
            self._predict(tk - self.time_s, ak)
            self._update(zk)
            self.time_s = tk

    def update_samples_with_thrust(self, times_s, positions_m, thrust_n: float, mass_kg: float,
                                   drag_linear_n_s_m: float, drag_quadratic_n_s2_m2: float) -> None:
        """:meth:`update_sample` for each sample, the input from the current velocity estimate.

        Per sample, before its predict: ``accel = (T - (c1 v + c2 v |v|)) / m`` with ``v``
        the filter's velocity (``SurgeParameters.acceleration_m_s2``'s arithmetic), the
        closed loop's estimator input (applied thrust minus modelled drag). With the
        optional kernel ``finsim.controllers._kalman`` the cycle runs in C, the same
        statements (bit-identical, tests/test_estimation.py).

        Args:
          times_s: sample times, s, ``(k,)``, increasing from the filter time.
          positions_m: readings, m, ``(k,)``.
          thrust_n: applied thrust over the cycle, N; ``mass_kg`` effective mass, kg;
            ``drag_linear_n_s_m`` (N s/m) and ``drag_quadratic_n_s2_m2`` (N s^2/m^2): ``c1``, ``c2``.

        Raises:
          ValueError: mismatched shapes, a non-finite input, or times going backwards.
        """
        t = np.ascontiguousarray(times_s, dtype=np.float64).reshape(-1)
        z = np.ascontiguousarray(positions_m, dtype=np.float64).reshape(-1)
        drive = (float(thrust_n), float(mass_kg), float(drag_linear_n_s_m), float(drag_quadratic_n_s2_m2))
        if t.shape != z.shape:
            raise ValueError(f"PositionKalman.update_samples_with_thrust: times_s {t.shape} and "
                             f"positions_m {z.shape} must be 1-D of the same length")
        if not (np.isfinite(t).all() and np.isfinite(z).all() and all(map(math.isfinite, drive))):
            raise ValueError("PositionKalman.update_samples_with_thrust: times, readings, thrust and "
                             "vehicle parameters must be finite")
        if t.size and (t[0] < self.time_s - 1e-12 or np.any(t[1:] < t[:-1] - 1e-12)):
            raise ValueError(f"PositionKalman.update_samples_with_thrust: sample times must increase "
                             f"from the filter time {self.time_s:g} s; got {t[:3]}...")
        thrust, mass, c1, c2 = drive
        if t.size and self._kernel_usable():
            state = np.array([*self._x, *self._P.ravel().tolist(), self.time_s])
            gains = np.empty(4)
            _kalman.cycle(state, t, z, t.size, self._r, self.config.accel_noise_psd_m2_s3,
                          thrust, mass, c1, c2, gains)
            self._x = (float(state[0]), float(state[1]))
            self._P = state[2:6].reshape(2, 2).copy()
            self.time_s = float(state[6])
            self._k, self._y, self._s = (float(gains[0]), float(gains[1])), float(gains[2]), float(gains[3])
            self._synced = False
            return
        for tk, zk in zip(t.tolist(), z.tolist()):
            v = self._x[1]
            accel = (thrust - (c1 * v + c2 * v * abs(v))) / mass
            self._predict(tk - self.time_s, accel)
            self._update(zk)
            self.time_s = tk

    def _kernel_usable(self) -> bool:
        """The C loop is built, the filter has no fading memory, and its F P F' agrees with numpy's."""
        global _KERNEL_AGREES
        if _kalman is None or not self.use_kernel or self._kf._alpha_sq != 1.0:
            return False
        if self.use_kernel == "unchecked":
            return True
        if _KERNEL_AGREES is None:
            _KERNEL_AGREES = _kernel_agrees()
        return _KERNEL_AGREES

    def predict_to(self, time_s: float, accel_m_s2: float = 0.0) -> None:
        """Advance the estimate (without a measurement) to ``time_s``."""
        self._predict(float(time_s) - self.time_s, accel_m_s2)
        self.time_s = max(self.time_s, float(time_s))

    @property
    def position_m(self) -> float:
        """Estimated position, m."""
        return self._x[0]

    @property
    def velocity_m_s(self) -> float:
        """Estimated velocity, m/s."""
        return self._x[1]

    @property
    def gain(self) -> np.ndarray:
        """The last update's Kalman gain ``K (2, 1)``."""
        return np.array(self.kf.K, dtype=float).reshape(2, 1)

    @property
    def covariance(self) -> np.ndarray:
        """Posterior covariance ``P (2, 2)`` (m^2, m^2/s, m^2/s^2)."""
        return np.array(self._P, dtype=float)


def _kernel_agrees() -> bool:
    """Whether the C loop gives numpy's bits on this machine (its F P F' follows OpenBLAS's
    order of a 2 x 2 product; another BLAS may round differently): a few cycles of fixed
    samples through both paths, compared bit for bit."""
    rng = np.random.default_rng(20261216)
    times = np.cumsum(rng.uniform(0.002, 0.05, 64))
    readings = rng.normal(0.0, 0.3, 64)
    out = []
    for use in ("unchecked", False):  # the C loop itself (not this check again), then Python
        kf = PositionKalman(KalmanConfig(position_noise_m=0.03, accel_noise_psd_m2_s3=0.2))
        kf.reset(0.1, 0.0, velocity_m_s=0.05)
        kf.use_kernel = use
        for i in range(0, 64, 16):
            kf.update_samples_with_thrust(times[i:i + 16], readings[i:i + 16], 0.4, 7.7, 0.05, 1.767)
        out.append((kf._x, kf._P.tobytes(), kf._k, kf._y, kf._s))
    return out[0] == out[1]
