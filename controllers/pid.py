"""PID position controller: position error (m) -> thrust request (N).

Step of the data flow: estimator -> **PID** -> thrust request -> inverse model.

The paper (Results, "PID controller for vehicle position") closes the loop with a PID
on the vehicle's surge position whose output, a thrust request limited to
``-1.2 .. 1.2 N``, goes to the inverse model once per flapping cycle. It gives no gains,
no anti-windup scheme and no derivative filter; finsim's choices:

* **Sample period.** One update per flapping cycle; the cycle length ``dt_s = 1 / ff``
  follows the gait frequency, so it is passed to every :meth:`PID.update`.
* **Derivative on measurement.** The derivative term is ``-kd * d(position)/dt``, not
  ``kd * d(error)/dt``, so a step in the target does not kick the output. When the
  caller has a velocity estimate (the Kalman filter's, :mod:`finsim.controllers.estimation`)
  it passes it and the PID uses it; otherwise it differences the position and
  smooths the difference with a first-order low-pass of time constant
  ``derivative_tau_s``.
* **Anti-windup: conditional integration (clamping).** The integral of the error is
  frozen during an update where the unclamped output is saturated *and* the error
  would push it further into saturation; and the integral term ``ki * I`` itself is
  kept inside the output limits. So the integrator never holds more than the actuator
  can deliver, and it recovers at once when the error changes sign (tested in
  ``tests/test_pid.py``). Clamping was chosen over back-calculation because it needs
  no extra tracking gain to tune. In addition the error is integrated only within
  ``integral_zone_m`` of the target (default 0.2 m): the approach to a new target
  (metres away, a few cycles unsaturated) otherwise charges the integrator and leaves
  a slowly creeping offset after arrival; within the zone the integral still removes
  the offset of a constant disturbance (a current, a thrust bias of the plant).
* **Default gains** (:data:`DEFAULT_GAINS`) were chosen for the MuJoCo vehicle with
  ``finsim sweep configs/pid_tune.toml``: ``kp`` in 1..8 N/m x ``kd`` in 2..15 N s/m,
  ``ki = 0.2 N/(m s)`` (zone 0.2 m), surrogate plant, 20 walk targets x 15 cycles,
  seeds 0-2, finsim's own searcher ``map`` at ``w_t = 0.95`` (it does not stall, so
  the score measures the controller, not a searcher's local minimum), scored by the
  hold error (mean ``|target - position|`` over the last five cycles of each target).
  ``kp = 5 N/m``, ``kd = 10 N s/m`` holds to 0.022 m (the sensor noise is 0.02 m), within
  10 % of the best cell (0.020 m at ``kp = 8``, ``kd = 15``) at lower gains, so gentler
  requests; the earlier point-mass choice (3, 6) held to 0.038 m. The heatmap is
  ``docs/img/pid_tune_heatmap.png`` (``docs/results.md``). ``ki`` and its zone were picked
  on the ideal-actuator step of ``tests/test_pid.py`` (error < 1 mm after 80 cycles
  without disturbance, and with a 0.1 N disturbance). Large moves saturate at
  +-1.2 N, as the paper describes ("for intermediary movement, the UUV thrust is held
  constant at the maximum or minimum value"); the gains decide how the vehicle arrives
  and holds.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Final

from finsim.checks import check_number_fields


@dataclasses.dataclass(frozen=True)
class PIDConfig:
    """Gains and limits of the position PID (all SI).

    Raises:
      ValueError: a gain or time constant that is negative or not finite, or limits
        that are not finite or not ordered ``output_min_n < output_max_n``.
    """

    kp_n_per_m: float = 5.0  # proportional gain, N of thrust per m of position error
    ki_n_per_m_s: float = 0.2  # integral gain, N per (m s) of integrated error
    kd_n_s_per_m: float = 10.0  # derivative gain, N per (m/s) of vehicle velocity
    output_min_n: float = -1.2  # lower thrust-request limit, N (paper: -1.2 N)
    output_max_n: float = 1.2  # upper thrust-request limit, N (paper: +1.2 N)
    derivative_tau_s: float = 0.5  # low-pass time constant of the differenced position, s
    # (used only when no velocity estimate is passed to update)
    integral_zone_m: float = 0.2  # integrate only while |error| <= this, m (inf: always)

    def __post_init__(self):
        check_number_fields(self, names=("kp_n_per_m", "ki_n_per_m_s", "kd_n_s_per_m", "derivative_tau_s"))
        z = self.integral_zone_m
        if not (isinstance(z, (int, float)) and not isinstance(z, bool) and not math.isnan(z) and z > 0):
            raise ValueError(f"PIDConfig.integral_zone_m = {z!r}: must be a number > 0 (m) or inf")
        for name in ("output_min_n", "output_max_n"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise ValueError(f"PIDConfig.{name} = {v!r}: must be a finite number (N)")
        if not self.output_min_n < self.output_max_n:
            raise ValueError(
                f"PIDConfig: output_min_n = {self.output_min_n!r} must be below "
                f"output_max_n = {self.output_max_n!r}"
            )


DEFAULT_GAINS: Final = PIDConfig()


@dataclasses.dataclass(frozen=True)
class PIDTerms:
    """One update's output and its parts (N), for logging and tests."""

    output_n: float  # clamped thrust request, N
    unclamped_n: float  # p + i + d before the limits, N
    p_n: float  # proportional term, N
    i_n: float  # integral term ki * I, N
    d_n: float  # derivative term -kd * velocity, N
    saturated: bool  # output was clamped


class PID:
    """Discrete PID on position with output limits and clamping anti-windup.

    ``update(target_m, position_m, dt_s, velocity_m_s=None) -> thrust request (N)``;
    see the module docstring for the scheme. ``integral_m_s`` is the integrated
    error (m s).
    """

    def __init__(self, config: PIDConfig = DEFAULT_GAINS):
        if not isinstance(config, PIDConfig):
            raise ValueError(f"PID: config must be a PIDConfig, got {type(config).__name__}")
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the integral and the derivative memory."""
        self.integral_m_s = 0.0
        self._last_position_m: float | None = None
        self._velocity_filt_m_s = 0.0
        self.last: PIDTerms | None = None

    def update(self, target_m: float, position_m: float, dt_s: float,
               velocity_m_s: float | None = None) -> float:
        """One controller step; returns the thrust request in N (within the limits).

        Args:
          target_m: target position, m.
          position_m: measured or estimated position, m.
          dt_s: time since the previous update (the cycle length), s, > 0.
          velocity_m_s: velocity estimate, m/s; when ``None`` the PID differences
            ``position_m`` and low-passes it (zero on the first call).

        Raises:
          ValueError: a non-finite input or ``dt_s <= 0``.
        """
        for name, v in (("target_m", target_m), ("position_m", position_m), ("dt_s", dt_s)):
            if not math.isfinite(v):
                raise ValueError(f"PID.update: {name} = {v!r} is not finite")
        if dt_s <= 0:
            raise ValueError(f"PID.update: dt_s = {dt_s!r} must be > 0 (the cycle length, s)")
        c = self.config
        if velocity_m_s is None:
            if self._last_position_m is None:
                raw = 0.0
            else:
                raw = (position_m - self._last_position_m) / dt_s
            alpha = dt_s / (c.derivative_tau_s + dt_s)
            self._velocity_filt_m_s += alpha * (raw - self._velocity_filt_m_s)
            velocity_m_s = self._velocity_filt_m_s
        elif not math.isfinite(velocity_m_s):
            raise ValueError(f"PID.update: velocity_m_s = {velocity_m_s!r} is not finite")
        self._last_position_m = position_m

        error_m = target_m - position_m
        p = c.kp_n_per_m * error_m
        d = -c.kd_n_s_per_m * velocity_m_s
        # Conditional integration: tentatively integrate, keep it unless the output is
        # saturated and the error pushes further into saturation.
        trial = self.integral_m_s + error_m * dt_s
        i_trial = self._clamp_integral(trial)
        u_trial = p + c.ki_n_per_m_s * i_trial + d
        pushes_high = u_trial > c.output_max_n and error_m > 0
        pushes_low = u_trial < c.output_min_n and error_m < 0
        in_zone = abs(error_m) <= c.integral_zone_m
        if in_zone and not (pushes_high or pushes_low):
            self.integral_m_s = i_trial
        i = c.ki_n_per_m_s * self.integral_m_s
        u = p + i + d
        out = min(max(u, c.output_min_n), c.output_max_n)
        self.last = PIDTerms(output_n=out, unclamped_n=u, p_n=p, i_n=i, d_n=d,
                             saturated=out != u)
        return out

    def _clamp_integral(self, integral_m_s: float) -> float:
        """Keep ``ki * I`` inside the output limits."""
        ki = self.config.ki_n_per_m_s
        if ki == 0:
            return integral_m_s
        lo = self.config.output_min_n / ki
        hi = self.config.output_max_n / ki
        return min(max(integral_m_s, lo), hi)
