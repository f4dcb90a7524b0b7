"""The closed-loop experiment: PID position control over 100 random targets.

Step of the data flow: the whole loop, once per flapping cycle:
noisy position samples -> Kalman filter (:mod:`controllers.estimation`) -> PID
(:mod:`controllers.pid`) -> thrust request -> inverse search (:mod:`controllers.inverse`)
from the current gait -> plant step with the new gait (one flapping cycle).

The paper (Results, Figure 5, Table 3) runs a PID on the vehicle's position over 100
random targets in 0..10 m, 15 flapping cycles each (1500 thrust requests), thrust
requests in -1.2..1.2 N, for each searcher and weight ``w_t`` in {0.9, 0.95, 1.0}
(``w_k = 1 - w_t``). finsim runs the same loop with physics in it.

Plants (``plant``):

* ``surrogate``: the MuJoCo vehicle (:mod:`finsim.env`), thrust = the forward model's
  thrust history of the gait, applied on the hull (the paper's plant);
* ``blade-element``: the MuJoCo vehicle with the blade-element forces of the fins'
  actual motion (the truth the surrogate approximates: model mismatch);
* ``point-mass``: no MuJoCo; a surge point mass (mass + added mass, linear + quadratic
  drag) driven by the forward model's thrust history, integrated at the physics step.
  Fast, and the ideal plant the tests use.

Choices where the paper is silent:

* **Targets** are drawn once from the seed (``np.random.default_rng(seed)``, uniform in
  ``[target_min_m, target_max_m]``) and are the same for every searcher and weight,
  so the runs see comparable requests; sensor noise and the Monte Carlo draws use
  independent streams spawned from the same seed (``np.random.SeedSequence``).
* **Start**: vehicle at rest at 0 m, current gait ``initial_gait`` = (15 deg, 15 deg,
  1.25 Hz, 0 cycle): the paper's smallest non-zero amplitudes, mid-frequency, a
  small thrust. Not the zero gait (0, 0, f, o): thrust grows like stroke x pitch, so
  there a pattern poll that moves one coordinate sees no change and the pattern
  searchers stay put (observed).
* **Timing of a row**: row ``k`` is the decision at the start of cycle ``k``:
  ``time_s``, ``position_m`` (true) and ``estimate_m`` are at that instant;
  ``thrust_request_n`` is the PID output, ``thrust_pred_n`` the forward model's mean
  thrust of the chosen gait, ``thrust_applied_n`` the mean thrust the plant then
  applied over cycle ``k``.
* **Estimator input**: the Kalman filter uses the known applied thrust minus the
  vehicle's modelled drag at the current velocity estimate, over the effective mass,
  as its control input (``kalman_uses_thrust``).
* **Losses** in the summary are the searcher's: ``L_t = |request - predicted|``,
  ``L_k`` from the current gait, overall ``w_t L_t + w_k L_k``, averaged over the 1500
  requests; Table 3 then averages over the weights and takes the worst time per call.

Library use (the sweep calls this): :func:`run_closed_loop(config, searcher, w_t)`
streams rows to a CSV (flushed row by row) and returns a :class:`RunSummary`;
:func:`iter_closed_loop` yields the rows. :class:`ClosedLoopConfig` is a frozen,
picklable dataclass validated on construction.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from controllers.estimation import KalmanConfig, PositionKalman
from controllers.pid import PID, PIDConfig
from finsim import gait as gait_mod
from finsim.checks import check_number_fields
from finsim.targets import TARGET_MODES, random_targets_m

CSV_COLUMNS: Final = (
    "cycle", "time_s", "target_m", "position_m", "estimate_m", "thrust_request_n",
    "thrust_pred_n", "thrust_applied_n", "stroke_amp_deg", "pitch_amp_deg", "flap_freq_hz",
    "offset_cycles", "thrust_loss_n", "kinematic_loss", "search_ms", "searcher", "w_t", "plant",
)
PLANTS: Final = ("surrogate", "blade-element", "point-mass")
DEFAULT_SEARCHERS: Final = ("mc", "hjps", "gps", "map")  # the paper's three and finsim's own
DEFAULT_WEIGHTS: Final = (0.9, 0.95, 1.0)

# The paper's Table 3 (Raspberry Pi 4): per searcher, averaged over the three weights.
PAPER_TABLE3: Final = {
    "mc": {"thrust_loss_n": 0.219, "kinematic_loss": 4.693, "overall_loss": 0.484, "max_time_s": 0.300},
    "hjps": {"thrust_loss_n": 0.224, "kinematic_loss": 4.747, "overall_loss": 0.469, "max_time_s": 0.393},
    "gps": {"thrust_loss_n": 0.157, "kinematic_loss": 4.940, "overall_loss": 0.435, "max_time_s": 0.467},
}


def known_searchers() -> tuple[str, ...]:
    """Names ``controllers.inverse.make_searcher`` accepts."""
    try:
        import controllers.inverse as inv
    except ImportError:
        return DEFAULT_SEARCHERS
    return tuple(getattr(inv, "SEARCHERS", DEFAULT_SEARCHERS))


# ---------------------------------------------------------------------------- config
@dataclasses.dataclass(frozen=True)
class PointMassVehicle:
    """Surge dynamics of the point-mass plant: ``m_eff dv/dt = T - c1 v - c2 v |v|``.

    The defaults are those of the MuJoCo vehicle (``finsim.env.UUVEnv().surge_parameters()``:
    hull + fins + surge added mass, the MJCF hull drag); ``tests/test_closed_loop.py``
    checks that they still agree.
    """

    effective_mass_kg: float = 7.7283  # hull + fins + surge added mass, kg
    drag_linear_n_s_m: float = 0.05  # linear drag coefficient c1, N/(m/s)
    drag_quadratic_n_s2_m2: float = 1.767  # quadratic drag coefficient c2, N/(m/s)^2

    def __post_init__(self):
        check_number_fields(self)
        if self.effective_mass_kg <= 0:
            raise ValueError(f"PointMassVehicle.effective_mass_kg = {self.effective_mass_kg!r}: must be > 0")

    def drag_n(self, velocity_m_s):
        """Drag force (N, opposing the motion) at ``velocity_m_s``."""
        v = velocity_m_s
        return self.drag_linear_n_s_m * v + self.drag_quadratic_n_s2_m2 * v * np.abs(v)


@dataclasses.dataclass(frozen=True)
class ClosedLoopConfig:
    """Everything one closed-loop experiment needs; frozen, picklable, validated.

    Raises:
      ValueError: naming the field, its value and what is allowed (unknown searcher or
        plant, bad gains or noise, a sensor period that is not a whole number of
        physics steps, ...). Validation happens here, before anything runs.
    """

    seed: int = 0  # seed of the targets, the sensor noise and the searchers' draws
    n_targets: int = 100  # number of random targets (paper: 100)
    cycles_per_target: int = 15  # flapping cycles spent on each target (paper: 15)
    target_min_m: float = 0.0  # lower end of the target range, m (paper: 0)
    target_max_m: float = 10.0  # upper end of the target range, m (paper: 10)
    target_mode: str = "walk"  # "walk" (bounded random walk) | "uniform" (finsim.targets)
    target_step_min_m: float = 0.25  # smallest walk step between targets, m
    target_step_max_m: float = 1.0  # largest walk step between targets, m
    searchers: tuple[str, ...] = DEFAULT_SEARCHERS  # inverse searchers to run
    weights: tuple[float, ...] = DEFAULT_WEIGHTS  # thrust weights w_t (w_k = 1 - w_t)
    plant: str = "surrogate"  # surrogate | blade-element | point-mass
    pid: PIDConfig = PIDConfig()  # position PID gains and limits
    kalman: KalmanConfig = KalmanConfig()  # estimator noise model
    position_noise_m: float = 0.02  # std of the plant's position sensor noise, m
    sensor_period_s: float = 0.02  # position sensor sample period, s (whole physics steps)
    physics_dt_s: float = 0.002  # physics time step, s
    kalman_uses_thrust: bool = True  # feed (thrust - drag) / mass to the filter as input
    initial_gait: tuple[float, float, float, float] = (15.0, 15.0, 1.25, 0.0)  # start gait
    vehicle: PointMassVehicle = PointMassVehicle()  # point-mass plant only

    def __post_init__(self):
        _check_int(self.seed, "seed", 0)
        _check_int(self.n_targets, "n_targets", 1)
        _check_int(self.cycles_per_target, "cycles_per_target", 1)
        for name in ("target_min_m", "target_max_m"):
            v = getattr(self, name)
            if not (_is_number(v) and math.isfinite(v)):
                raise ValueError(f"ClosedLoopConfig.{name} = {v!r}: must be a finite number (m)")
        if not self.target_min_m <= self.target_max_m:
            raise ValueError(f"ClosedLoopConfig: target_min_m = {self.target_min_m} must be <= "
                             f"target_max_m = {self.target_max_m}")
        if self.target_mode not in TARGET_MODES:
            raise ValueError(f"ClosedLoopConfig.target_mode = {self.target_mode!r}: unknown; "
                             f"choose from {list(TARGET_MODES)}")
        for name in ("target_step_min_m", "target_step_max_m"):
            v = getattr(self, name)
            if not (_is_number(v) and math.isfinite(v) and v >= 0):
                raise ValueError(f"ClosedLoopConfig.{name} = {v!r}: must be a finite number >= 0 (m)")
        if self.target_mode == "walk":
            if self.target_step_min_m > self.target_step_max_m:
                raise ValueError(f"ClosedLoopConfig: target_step_min_m = {self.target_step_min_m} "
                                 f"must be <= target_step_max_m = {self.target_step_max_m}")
            if self.target_max_m - self.target_min_m < 2 * self.target_step_max_m:
                raise ValueError(
                    f"ClosedLoopConfig: the target range [{self.target_min_m}, {self.target_max_m}] m "
                    f"is narrower than twice target_step_max_m = {self.target_step_max_m} m "
                    "(a walk step could leave it); widen the range or use target_mode = \"uniform\"")
            if not self.target_min_m <= 0.0 <= self.target_max_m:
                raise ValueError(
                    f"ClosedLoopConfig: the walk starts at the vehicle's start, 0 m, which is "
                    f"outside the target range [{self.target_min_m}, {self.target_max_m}] m")
        if isinstance(self.searchers, str) or not self.searchers:
            raise ValueError(f"ClosedLoopConfig.searchers = {self.searchers!r}: must be a "
                             "non-empty tuple of searcher names")
        known = known_searchers()
        for s in self.searchers:
            if s not in known:
                raise ValueError(f"ClosedLoopConfig.searchers: unknown searcher {s!r}; "
                                 f"choose from {list(known)}")
        if isinstance(self.weights, (int, float)) or not self.weights:
            raise ValueError(f"ClosedLoopConfig.weights = {self.weights!r}: must be a non-empty "
                             "tuple of thrust weights w_t in [0, 1]")
        for w in self.weights:
            if not (_is_number(w) and 0.0 <= w <= 1.0):
                raise ValueError(f"ClosedLoopConfig.weights: w_t = {w!r} must be a number in [0, 1]")
        # Each (searcher, w_t) run writes its own CSV, named with f"{w_t:g}": repeated
        # names would make two runs write (or overwrite) one file.
        if len(set(self.searchers)) != len(self.searchers):
            raise ValueError(f"ClosedLoopConfig.searchers = {self.searchers!r}: a searcher is "
                             "listed twice; list each once")
        labels = [f"{w:g}" for w in self.weights]
        if len(set(labels)) != len(labels):
            raise ValueError(f"ClosedLoopConfig.weights = {self.weights!r}: two weights are equal "
                             f"to 6 significant digits ({labels}); list each w_t once")
        if self.plant not in PLANTS:
            raise ValueError(f"ClosedLoopConfig.plant = {self.plant!r}: unknown plant; "
                             f"choose from {list(PLANTS)}")
        if not isinstance(self.pid, PIDConfig):
            raise ValueError(f"ClosedLoopConfig.pid must be a PIDConfig, got {type(self.pid).__name__}")
        if not isinstance(self.kalman, KalmanConfig):
            raise ValueError(f"ClosedLoopConfig.kalman must be a KalmanConfig, got {type(self.kalman).__name__}")
        if not isinstance(self.vehicle, PointMassVehicle):
            raise ValueError(f"ClosedLoopConfig.vehicle must be a PointMassVehicle, got "
                             f"{type(self.vehicle).__name__}")
        if not (_is_number(self.position_noise_m) and math.isfinite(self.position_noise_m)
                and self.position_noise_m >= 0):
            raise ValueError(f"ClosedLoopConfig.position_noise_m = {self.position_noise_m!r}: "
                             "must be a finite number >= 0 (m)")
        for name in ("physics_dt_s", "sensor_period_s"):
            v = getattr(self, name)
            if not (_is_number(v) and math.isfinite(v) and v > 0):
                raise ValueError(f"ClosedLoopConfig.{name} = {v!r}: must be a finite number > 0 (s)")
        if self.plant != "point-mass" and self.physics_dt_s > 0.01:
            raise ValueError(f"ClosedLoopConfig.physics_dt_s = {self.physics_dt_s!r} s: the MuJoCo "
                             "plants need <= 0.01 s (the fin servos)")
        ratio = self.sensor_period_s / self.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(
                f"ClosedLoopConfig.sensor_period_s = {self.sensor_period_s!r} s is not a whole "
                f"number of physics steps of physics_dt_s = {self.physics_dt_s!r} s "
                f"(ratio {ratio:.6g}); choose a multiple of the physics step"
            )
        g = gait_mod.check_gaits(np.asarray(self.initial_gait, dtype=float),
                                 name="ClosedLoopConfig.initial_gait", attainable=True)
        # Every cycle (1 / ff, ff in 0.75..2 Hz) must hold at least one sensor sample.
        if self.sensor_period_s > 1.0 / gait_mod.UPPER[2]:
            raise ValueError(
                f"ClosedLoopConfig.sensor_period_s = {self.sensor_period_s!r} s is longer than "
                f"the shortest flapping cycle ({1.0 / gait_mod.UPPER[2]:g} s at "
                f"{gait_mod.UPPER[2]:g} Hz); the filter needs a sample every cycle"
            )
        object.__setattr__(self, "initial_gait", tuple(float(v) for v in g[0]))
        object.__setattr__(self, "searchers", tuple(self.searchers))
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))

    @property
    def steps_per_sample(self) -> int:
        return int(round(self.sensor_period_s / self.physics_dt_s))

    def targets_m(self) -> np.ndarray:
        """The target positions, m, shape ``(n_targets,)``: same seed, same targets.

        ``target_mode`` chooses the bounded random walk from the start position (0 m)
        or independent uniform draws (:func:`finsim.targets.random_targets_m`).
        """
        rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(1)[0])
        return random_targets_m(rng, self.n_targets, self.target_min_m, self.target_max_m,
                                mode=self.target_mode, start_m=0.0,
                                step_min_m=self.target_step_min_m,
                                step_max_m=self.target_step_max_m)

    def replace(self, **changes) -> "ClosedLoopConfig":
        return dataclasses.replace(self, **changes)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_int(v, name, minimum):
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ValueError(f"ClosedLoopConfig.{name} = {v!r}: must be an integer >= {minimum}")


# TOML: top-level keys of ClosedLoopConfig, plus tables [pid], [kalman], [vehicle].
_TABLES: Final = {"pid": PIDConfig, "kalman": KalmanConfig, "vehicle": PointMassVehicle}


def config_from_dict(data: dict[str, Any], source: str | os.PathLike | None = None,
                     base: ClosedLoopConfig | None = None) -> ClosedLoopConfig:
    """Build a config from a dict shaped like the TOML file (unknown keys are errors).

    The TOML layout: the scalar fields of :class:`ClosedLoopConfig` at the top level (or
    under ``[closed_loop]``), and the tables ``[pid]``, ``[kalman]``, ``[vehicle]`` with
    the fields of :class:`PIDConfig`, :class:`KalmanConfig`, :class:`PointMassVehicle`.
    Setting ``position_noise_m`` (the plant's sensor) also sets the filter's
    ``[kalman] position_noise_m`` unless that table gives its own.
    """
    where = f"config {str(source)!r}" if source is not None else "config"
    data = dict(data)
    if "closed_loop" in data:
        inner = data.pop("closed_loop")
        if not isinstance(inner, dict):
            raise ValueError(f"{where}: [closed_loop] must be a table")
        data.update(inner)
    base = ClosedLoopConfig() if base is None else base
    changes: dict[str, Any] = {}
    scalar = {f.name for f in dataclasses.fields(ClosedLoopConfig)} - set(_TABLES)
    for key, value in data.items():
        if key in _TABLES:
            cls = _TABLES[key]
            if not isinstance(value, dict):
                raise ValueError(f"{where}: {key} must be a table [{key}]")
            allowed = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(value) - allowed)
            if unknown:
                raise ValueError(f"{where}: [{key}] unknown key(s) {unknown}; allowed: {sorted(allowed)}")
            changes[key] = dataclasses.replace(getattr(base, key), **value)
        elif key in scalar:
            if key in ("searchers", "weights", "initial_gait") and isinstance(value, list):
                value = tuple(value)
            changes[key] = value
        else:
            raise ValueError(f"{where}: unknown key {key!r}; allowed: "
                             f"{sorted(scalar | set(_TABLES) | {'closed_loop'})}")
    noise_table = data.get("kalman") or {}
    if "position_noise_m" in changes and "position_noise_m" not in noise_table:
        # The filter's sensor noise follows the plant's unless [kalman] sets its own (a
        # deliberate mismatch); the filter needs R > 0, so a noise-free sensor gets 1 mm.
        kalman = changes.get("kalman", base.kalman)
        noise = changes["position_noise_m"]
        if _is_number(noise) and math.isfinite(noise) and noise >= 0:
            changes["kalman"] = dataclasses.replace(kalman, position_noise_m=max(float(noise), 1e-3))
    return dataclasses.replace(base, **changes)


def load_config(path: str | os.PathLike, base: ClosedLoopConfig | None = None) -> ClosedLoopConfig:
    """Read a TOML config file (see :func:`config_from_dict`)."""
    from finsim.cliutil import load_toml

    return config_from_dict(load_toml(path), source=path, base=base)


# ----------------------------------------------------------------------------- plants
@dataclasses.dataclass(frozen=True)
class CycleOutcome:
    """What a plant reports after one flapping cycle."""

    time_s: float  # time at the end of the cycle, s
    position_m: float  # true surge position at the end, m
    velocity_m_s: float  # true surge velocity at the end, m/s
    sample_times_s: np.ndarray  # (k,) sensor sample times within the cycle, s
    sample_positions_m: np.ndarray  # (k,) noisy position readings, m
    thrust_applied_n: float  # mean thrust applied on the hull over the cycle, N
    n_physics_steps: int  # physics steps taken in the cycle


class PointMassPlant:
    """Surge point mass driven by the forward model's thrust history (``point-mass``).

    Each cycle of a gait with frequency ``ff`` lasts ``round(1 / (ff dt))`` physics steps
    of ``dt = physics_dt_s``; the thrust at each step is the gait's 50-sample thrust
    history (``forward_model.thrust_history_n``), linearly interpolated in phase, or its
    mean when the model has no history. Semi-implicit Euler. The position sensor reads
    every ``steps_per_sample`` steps (on the global step count) with Gaussian noise.
    """

    def __init__(self, forward_model, vehicle: PointMassVehicle, physics_dt_s: float,
                 steps_per_sample: int, position_noise_m: float, rng: np.random.Generator):
        self.forward_model = forward_model
        self.vehicle = vehicle
        self.dt = float(physics_dt_s)
        self.steps_per_sample = int(steps_per_sample)
        self.noise = float(position_noise_m)
        self.rng = rng
        self.reset()

    def surge_parameters(self) -> PointMassVehicle:
        return self.vehicle

    def reset(self) -> None:
        self.step_count = 0
        self.position_m = 0.0
        self.velocity_m_s = 0.0

    @property
    def time_s(self) -> float:
        return self.step_count * self.dt

    def read_position_m(self) -> float:
        return self.position_m + self.noise * float(self.rng.standard_normal())

    def step(self, gait) -> CycleOutcome:
        g = np.asarray(gait, dtype=float).reshape(1, 4)
        n = max(1, int(round(1.0 / (g[0, 2] * self.dt))))
        if hasattr(self.forward_model, "thrust_history_n"):
            hist = np.asarray(self.forward_model.thrust_history_n(g), dtype=float)[0]
            m = hist.size
            phase = np.arange(n) / n * m
            thrust = np.interp(phase, np.arange(m + 1), np.append(hist, hist[0]))
        else:
            thrust = np.full(n, float(self.forward_model.mean_thrust_n(g)[0]))
        m_eff = self.vehicle.effective_mass_kg
        c1, c2 = self.vehicle.drag_linear_n_s_m, self.vehicle.drag_quadratic_n_s2_m2
        x, v, dt = self.position_m, self.velocity_m_s, self.dt
        times, reads = [], []
        k0 = self.step_count
        noise = self.noise * self.rng.standard_normal(n // self.steps_per_sample + 2)
        j = 0
        for i in range(n):
            v += (thrust[i] - c1 * v - c2 * v * abs(v)) / m_eff * dt
            x += v * dt
            if (k0 + i + 1) % self.steps_per_sample == 0:
                times.append((k0 + i + 1) * dt)
                reads.append(x + noise[j])
                j += 1
        if not (math.isfinite(x) and math.isfinite(v)):
            raise FloatingPointError(f"PointMassPlant: state diverged (x = {x}, v = {v})")
        self.position_m, self.velocity_m_s = x, v
        self.step_count += n
        return CycleOutcome(time_s=self.time_s, position_m=x, velocity_m_s=v,
                            sample_times_s=np.array(times), sample_positions_m=np.array(reads),
                            thrust_applied_n=float(thrust.mean()), n_physics_steps=n)


def make_plant(config: ClosedLoopConfig, forward_model, rng: np.random.Generator):
    """The plant named by ``config.plant`` (see the module docstring)."""
    if config.plant == "point-mass":
        return PointMassPlant(forward_model, config.vehicle, config.physics_dt_s,
                              config.steps_per_sample, config.position_noise_m, rng)
    from finsim.env import EnvConfig, UUVEnv

    env_config = EnvConfig(plant=config.plant, physics_dt_s=config.physics_dt_s,
                           sensor_period_s=config.sensor_period_s,
                           position_noise_m=config.position_noise_m, seed=config.seed)
    return UUVEnv(env_config, forward_model=forward_model, rng=rng)


# ------------------------------------------------------------------------------- loop
@dataclasses.dataclass(frozen=True)
class RunSummary:
    """Summary of one closed-loop run (one searcher, one weight)."""

    searcher: str
    w_t: float
    plant: str
    n_cycles: int
    thrust_loss_n: float  # mean |request - predicted|, N
    kinematic_loss: float  # mean L_k
    overall_loss: float  # mean w_t L_t + w_k L_k
    max_search_s: float  # worst time per inverse call, s
    median_search_s: float  # median time per inverse call, s
    hold_error_m: float  # mean |target - position| over the last 5 cycles of each target, m
    sim_time_s: float  # simulated time, s
    wall_time_s: float  # wall-clock time of the run, s
    physics_steps: int  # physics steps taken
    csv_path: str | None = None

    @property
    def physics_steps_per_s(self) -> float:
        return self.physics_steps / self.wall_time_s if self.wall_time_s > 0 else math.nan

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.nan


def _default_forward_model():
    from finsim import surrogate

    return surrogate.load_default()


def _make_searcher(name: str, forward_model):
    from controllers.inverse import make_searcher

    return make_searcher(name, forward_model)


def iter_closed_loop(config: ClosedLoopConfig, searcher: str, w_t: float, forward_model=None,
                     plant=None, searcher_obj=None, stats: dict | None = None) -> Iterator[dict]:
    """Run one closed loop (one searcher, one ``w_t``) and yield one row per cycle.

    Args:
      config: the experiment; ``searcher`` must be in ``config.searchers`` or known.
      w_t: thrust weight; ``w_k = 1 - w_t``.
      forward_model: the searchers' forward model (default ``finsim.surrogate.load_default()``).
      plant: a plant object (default :func:`make_plant`); tests pass their own.
      searcher_obj: a searcher object with ``.search(...)`` (default ``make_searcher``).
      stats: if given, filled with ``physics_steps`` and ``sim_time_s`` as the run goes.

    Yields:
      dicts with the keys :data:`CSV_COLUMNS`.
    """
    if searcher not in known_searchers() and searcher_obj is None:
        raise ValueError(f"searcher {searcher!r}: unknown; choose from {list(known_searchers())}")
    if not (_is_number(w_t) and 0.0 <= w_t <= 1.0):
        raise ValueError(f"w_t = {w_t!r}: must be a number in [0, 1]")
    w_t = float(w_t)
    w_k = 1.0 - w_t
    seeds = np.random.SeedSequence(config.seed).spawn(3)  # targets, sensor, searcher
    sensor_rng = np.random.default_rng(seeds[1])
    search_rng = np.random.default_rng(seeds[2])
    if forward_model is None:
        forward_model = _default_forward_model()
    if plant is None:
        plant = make_plant(config, forward_model, sensor_rng)
    if searcher_obj is None:
        searcher_obj = _make_searcher(searcher, forward_model)
    # One untimed warm-up call (its own rng): lazy set-up of a searcher (a thrust map,
    # torch's first call) is not a per-cycle cost and must not count as a search time.
    searcher_obj.search(0.5, np.asarray(config.initial_gait, dtype=float), w_t, w_k,
                        rng=np.random.default_rng(0))
    targets = config.targets_m()
    pid = PID(config.pid)
    kf = PositionKalman(config.kalman)
    kf.reset(plant.read_position_m(), plant.time_s)
    vehicle = plant.surge_parameters()  # effective mass and drag, for the estimator's input
    m_eff = vehicle.effective_mass_kg
    gait = np.asarray(config.initial_gait, dtype=float)
    dt_prev = 1.0 / gait[2]
    thrust_applied = 0.0
    stats = {} if stats is None else stats
    stats.update(physics_steps=0, sim_time_s=0.0)
    n_cycles = config.n_targets * config.cycles_per_target
    for k in range(n_cycles):
        target = float(targets[k // config.cycles_per_target])
        t_now = plant.time_s
        kf.predict_to(t_now)
        est_x, est_v = kf.position_m, kf.velocity_m_s
        request = pid.update(target, est_x, dt_prev, velocity_m_s=est_v)
        t0 = time.perf_counter()
        res = searcher_obj.search(request, gait, w_t, w_k, rng=search_rng)
        search_s = time.perf_counter() - t0
        new_gait = np.asarray(res.gait, dtype=float).reshape(4)
        row = {
            "cycle": k, "time_s": float(t_now), "target_m": target,
            "position_m": float(plant.position_m), "estimate_m": est_x, "thrust_request_n": request, "thrust_pred_n": float(res.thrust_n),
            "thrust_applied_n": math.nan,
            "stroke_amp_deg": float(new_gait[0]), "pitch_amp_deg": float(new_gait[1]),
            "flap_freq_hz": float(new_gait[2]), "offset_cycles": float(new_gait[3]),
            "thrust_loss_n": float(res.thrust_loss_n), "kinematic_loss": float(res.kinematic_loss),
            "search_ms": 1e3 * search_s, "searcher": searcher, "w_t": w_t, "plant": config.plant,
        }
        out = plant.step(new_gait)
        thrust_applied = out.thrust_applied_n
        row["thrust_applied_n"] = float(thrust_applied)
        # Estimator: the cycle's samples, with the known thrust minus modelled drag as input.
        for ts, zs in zip(out.sample_times_s, out.sample_positions_m):
            if config.kalman_uses_thrust:
                acc = (thrust_applied - float(vehicle.drag_n(kf.velocity_m_s))) / m_eff
            else:
                acc = 0.0
            kf.update_samples([ts], [zs], accel_m_s2=acc)
        dt_prev = out.time_s - t_now
        gait = new_gait
        stats["physics_steps"] += out.n_physics_steps
        stats["sim_time_s"] = out.time_s
        yield row


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))  # round-trips exactly: same seed, same bytes
    if isinstance(v, np.integer):
        return str(int(v))
    return str(v)


def run_closed_loop(config: ClosedLoopConfig, searcher: str, w_t: float,
                    csv_path: str | os.PathLike | None = None, forward_model=None, plant=None,
                    searcher_obj=None, progress: Callable[[int], Any] | None = None,
                    write_header: bool = True) -> RunSummary:
    """Run one closed loop, stream its rows to ``csv_path`` (flushed per row), summarise.

    ``progress(n)`` is called after each cycle with 1 (e.g. a tqdm ``update``).
    Rows are appended when ``write_header`` is False (to share one file).
    """
    t_start = time.perf_counter()
    stats: dict = {}
    lt, lk, ms, hold = [], [], [], []
    fh = None
    writer = None
    if csv_path is not None:
        Path(csv_path).parent.mkdir(parents=True, exist_ok=True)
        fh = open(csv_path, "w" if write_header else "a", newline="")
        writer = csv.writer(fh)
        if write_header:
            writer.writerow(CSV_COLUMNS)
            fh.flush()
    try:
        for row in iter_closed_loop(config, searcher, w_t, forward_model=forward_model,
                                    plant=plant, searcher_obj=searcher_obj, stats=stats):
            if writer is not None:
                writer.writerow([_fmt(row[c]) for c in CSV_COLUMNS])
                fh.flush()
            lt.append(row["thrust_loss_n"])
            lk.append(row["kinematic_loss"])
            ms.append(row["search_ms"])
            if row["cycle"] % config.cycles_per_target >= config.cycles_per_target - 5:
                hold.append(abs(row["target_m"] - row["position_m"]))
            if progress is not None:
                progress(1)
    finally:
        if fh is not None:
            fh.close()
    wall = time.perf_counter() - t_start
    lt_a, lk_a = np.array(lt), np.array(lk)
    w_t = float(w_t)
    return RunSummary(
        searcher=searcher, w_t=w_t, plant=config.plant, n_cycles=len(lt),
        thrust_loss_n=float(lt_a.mean()), kinematic_loss=float(lk_a.mean()),
        overall_loss=float(np.mean(w_t * lt_a + (1.0 - w_t) * lk_a)),
        max_search_s=float(np.max(ms)) / 1e3, median_search_s=float(np.median(ms)) / 1e3,
        hold_error_m=float(np.mean(hold)) if hold else math.nan,
        sim_time_s=float(stats.get("sim_time_s", 0.0)), wall_time_s=wall,
        physics_steps=int(stats.get("physics_steps", 0)),
        csv_path=None if csv_path is None else str(csv_path),
    )


# ------------------------------------------------------------------------------ grid
def run_file_name(searcher: str, w_t: float) -> str:
    """Per-run CSV name, e.g. ``closed_loop_gps_wt0.95.csv``."""
    return f"closed_loop_{searcher}_wt{w_t:g}.csv"


def _grid_worker(config: ClosedLoopConfig, searcher: str, w_t: float, csv_path: str,
                 forward_model, queue) -> RunSummary:
    """One run in a worker process: one torch thread, progress through ``queue``."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    progress = None
    if queue is not None:
        buffered = [0]

        def progress(n):  # batch the queue traffic: one message per 25 cycles
            buffered[0] += n
            if buffered[0] >= 25:
                queue.put(buffered[0])
                buffered[0] = 0

    summary = run_closed_loop(config, searcher, w_t, csv_path=csv_path,
                              forward_model=forward_model, progress=progress)
    if queue is not None:
        queue.put(summary.n_cycles % 25)
    return summary


def run_grid(config: ClosedLoopConfig, out_dir: str | os.PathLike, workers: int = 1,
             forward_model=None, show_progress: bool = True) -> list[RunSummary]:
    """Every searcher x weight of ``config``; per-run CSVs, then ``closed_loop.csv``.

    Runs go to ``workers`` processes (``concurrent.futures.ProcessPoolExecutor``, one
    torch thread each) when ``workers > 1``. Each run streams its own CSV, so an
    interrupted grid keeps every row it made; the merged ``closed_loop.csv`` is
    written in (searcher, weight) order when all runs are done.
    """
    from finsim.cliutil import progress as progress_bar

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(s, w) for s in config.searchers for w in config.weights]
    n_total = len(jobs) * config.n_targets * config.cycles_per_target
    summaries: dict[tuple[str, float], RunSummary] = {}
    bar = progress_bar(total=n_total, desc="closed loop", unit="cycle") if show_progress else None
    try:
        if workers <= 1:
            if forward_model is None:
                forward_model = _default_forward_model()
            for s, w in jobs:
                summaries[(s, w)] = run_closed_loop(
                    config, s, w, csv_path=out / run_file_name(s, w), forward_model=forward_model,
                    progress=None if bar is None else bar.update)
        else:
            import multiprocessing as mp
            import queue as queue_mod
            from concurrent.futures import ProcessPoolExecutor

            ctx = mp.get_context("spawn")
            manager = ctx.Manager()
            q = manager.Queue()
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futs = {pool.submit(_grid_worker, config, s, w, str(out / run_file_name(s, w)),
                                    forward_model, q): (s, w) for s, w in jobs}
                pending = set(futs)
                while pending:
                    try:
                        n = q.get(timeout=0.2)
                        if bar is not None:
                            bar.update(n)
                    except queue_mod.Empty:
                        pass
                    for f in [f for f in pending if f.done()]:
                        pending.discard(f)
                        summaries[futs[f]] = f.result()
            while not q.empty() and bar is not None:
                bar.update(q.get())
            manager.shutdown()
    finally:
        if bar is not None:
            bar.close()
    ordered = [summaries[j] for j in jobs]
    merge_csvs([out / run_file_name(s, w) for s, w in jobs], out / "closed_loop.csv")
    return ordered


def merge_csvs(parts: Sequence[Path], dest: Path) -> None:
    """Concatenate per-run CSVs (one header) into ``dest``."""
    with open(dest, "w", newline="") as fo:
        for i, p in enumerate(parts):
            with open(p, newline="") as fi:
                header = fi.readline()
                if i == 0:
                    fo.write(header)
                for line in fi:
                    fo.write(line)


# ----------------------------------------------------------------------------- tables
def table3(summaries: Sequence[RunSummary]) -> dict[str, dict[str, float]]:
    """Per searcher: losses averaged over its weights, worst time per call (paper Table 3)."""
    out: dict[str, dict[str, float]] = {}
    for s in dict.fromkeys(r.searcher for r in summaries):
        rs = [r for r in summaries if r.searcher == s]
        out[s] = {
            "thrust_loss_n": float(np.mean([r.thrust_loss_n for r in rs])),
            "kinematic_loss": float(np.mean([r.kinematic_loss for r in rs])),
            "overall_loss": float(np.mean([r.overall_loss for r in rs])),
            "max_time_s": float(np.max([r.max_search_s for r in rs])),
            "hold_error_m": float(np.mean([r.hold_error_m for r in rs])),
        }
    return out


def table3_markdown(summaries: Sequence[RunSummary]) -> str:
    """Table 3 beside the paper's numbers (paper value in parentheses, Raspberry Pi 4 times)."""
    t = table3(summaries)
    names = list(t)
    rows = [("Thrust loss (N)", "thrust_loss_n", "{:.3f}"),
            ("Kinematic loss", "kinematic_loss", "{:.3f}"),
            ("Overall loss", "overall_loss", "{:.3f}"),
            ("Maximum time (s)", "max_time_s", "{:.4f}"),
            ("Hold error (m)", "hold_error_m", "{:.3f}")]
    lines = ["| | " + " | ".join(n.upper() for n in names) + " |",
             "|---|" + "---|" * len(names)]
    for label, key, fmt in rows:
        cells = []
        for n in names:
            cell = fmt.format(t[n][key])
            paper = PAPER_TABLE3.get(n, {}).get(key)
            if paper is not None:
                cell += f" ({paper:.3f})"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def per_weight_markdown(summaries: Sequence[RunSummary]) -> str:
    """One row per run: losses, times, hold error, physics throughput."""
    lines = ["| searcher | w_t | thrust loss (N) | kinematic loss | overall loss | median time (ms) "
             "| max time (ms) | hold error (m) | physics steps/s | real-time factor |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in summaries:
        lines.append(f"| {r.searcher} | {r.w_t:g} | {r.thrust_loss_n:.3f} | {r.kinematic_loss:.3f} | "
                     f"{r.overall_loss:.3f} | {1e3 * r.median_search_s:.2f} | {1e3 * r.max_search_s:.2f} | "
                     f"{r.hold_error_m:.3f} | {r.physics_steps_per_s:,.0f} | {r.real_time_factor:.1f} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- figures
def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols: dict[str, np.ndarray] = {}
    for c in CSV_COLUMNS:
        vals = [r[c] for r in rows]
        cols[c] = np.array(vals) if c in ("searcher", "plant") else np.array(vals, dtype=float)
    return cols


def plot_figure5(csv_path: Path, png_path: Path, n_targets_shown: int = 6,
                 cycles_per_target: int = 15) -> None:
    """Position and target (left), thrust request and applied thrust (right) over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = _read_csv(Path(csv_path))
    n = min(len(d["cycle"]), n_targets_shown * cycles_per_target)
    t = d["time_s"][:n]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
    a.step(t, d["target_m"][:n], where="post", color="k", lw=1, label="target")
    a.plot(t, d["position_m"][:n], label="position")
    a.plot(t, d["estimate_m"][:n], ".", ms=3, label="Kalman estimate")
    a.set_xlabel("time (s)")
    a.set_ylabel("position (m)")
    a.legend(fontsize=8)
    b.step(t, d["thrust_request_n"][:n], where="post", label="PID request")
    b.step(t, d["thrust_applied_n"][:n], where="post", alpha=0.7, label="applied (cycle mean)")
    b.set_xlabel("time (s)")
    b.set_ylabel("thrust (N)")
    b.legend(fontsize=8)
    title = f"{d['searcher'][0]}, w_t = {d['w_t'][0]:g}, plant {d['plant'][0]}"
    fig.suptitle(f"Closed loop (paper Fig. 5): {title}", fontsize=10)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def plot_figure6(summaries: Sequence[RunSummary], png_path: Path) -> None:
    """Thrust loss (left) and kinematic loss (right) per weight for each searcher."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for s in dict.fromkeys(r.searcher for r in summaries):
        rs = sorted((r for r in summaries if r.searcher == s), key=lambda r: r.w_t)
        w = [r.w_t for r in rs]
        a.plot(w, [r.thrust_loss_n for r in rs], "o-", label=s)
        b.plot(w, [r.kinematic_loss for r in rs], "o-", label=s)
    a.set_xlabel("thrust weight w_t")
    a.set_ylabel("mean thrust loss (N)")
    b.set_xlabel("thrust weight w_t")
    b.set_ylabel("mean kinematic loss")
    a.legend(fontsize=8)
    fig.suptitle("Inverse models on the closed-loop requests (paper Fig. 6)", fontsize=10)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def write_outputs(config: ClosedLoopConfig, summaries: Sequence[RunSummary], out_dir: Path,
                  sample: tuple[str, float] | None = None) -> str:
    """Figures 5 and 6 and ``closed_loop_summary.md``; returns the markdown."""
    out_dir = Path(out_dir)
    if sample is None:
        s = "gps" if "gps" in config.searchers else config.searchers[0]
        w = 0.95 if 0.95 in config.weights else config.weights[0]
        sample = (s, w)
    plot_figure5(out_dir / run_file_name(*sample), out_dir / "closed_loop_fig5.png",
                 cycles_per_target=config.cycles_per_target)
    plot_figure6(summaries, out_dir / "closed_loop_fig6.png")
    steps = sum(r.physics_steps for r in summaries)
    wall = sum(r.wall_time_s for r in summaries)
    sim = sum(r.sim_time_s for r in summaries)
    md = "\n".join([
        f"## Closed loop ({config.n_targets} targets x {config.cycles_per_target} cycles, "
        f"plant {config.plant}, seed {config.seed})",
        "",
        "Table 3 (finsim, paper in parentheses; the paper's times are on a Raspberry Pi 4):",
        "",
        table3_markdown(summaries),
        "",
        "Per run:",
        "",
        per_weight_markdown(summaries),
        "",
        f"Physics: {steps:,} steps in {wall:.1f} s of run time (summed over runs): "
        f"{steps / wall:,.0f} physics steps/s, real-time factor {sim / wall:.1f} "
        "(simulated s per wall s, searcher time included).",
        "",
        "Figures: closed_loop_fig5.png (position, thrust request), closed_loop_fig6.png "
        "(losses per weight).",
        "",
    ])
    (out_dir / "closed_loop_summary.md").write_text(md)
    return md


# -------------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    from finsim import cliutil

    cliutil.add_seed_argument(parser, what="the targets, the sensor noise and the searchers")
    cliutil.add_out_argument(parser, "results/closed_loop", what="output folder for CSVs, table, PNGs")
    cliutil.add_config_argument(parser, what="closed-loop settings ([pid], [kalman], [vehicle] tables)")
    parser.add_argument("--searchers", default=None,
                        help="comma-separated searcher names (default: mc,hjps,gps)")
    parser.add_argument("--weights", default=None,
                        help="comma-separated thrust weights w_t in [0, 1], dimensionless (w_k = 1 - w_t)")
    parser.add_argument("--plant", default=None, choices=PLANTS,
                        help="plant: MuJoCo with surrogate thrust, MuJoCo with blade-element "
                             "forces, or a point mass (default: surrogate)")
    parser.add_argument("--targets", type=int, default=None, help="number of random targets (paper: 100)")
    parser.add_argument("--cycles-per-target", type=int, default=None,
                        help="flapping cycles per target (paper: 15)")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                        help="worker processes for the searcher x weight runs")


def config_from_args(args: argparse.Namespace) -> ClosedLoopConfig:
    """``--config`` first, then the flags given on the command line."""
    base = ClosedLoopConfig(searchers=DEFAULT_SEARCHERS) if args.config is None else load_config(args.config)
    changes: dict[str, Any] = {}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.searchers is not None:
        changes["searchers"] = tuple(s.strip() for s in args.searchers.split(",") if s.strip())
    if args.weights is not None:
        try:
            changes["weights"] = tuple(float(w) for w in args.weights.split(",") if w.strip())
        except ValueError:
            raise ValueError(f"--weights {args.weights!r}: must be comma-separated numbers in [0, 1]") from None
    if args.plant is not None:
        changes["plant"] = args.plant
    if args.targets is not None:
        changes["n_targets"] = args.targets
    if args.cycles_per_target is not None:
        changes["cycles_per_target"] = args.cycles_per_target
    return dataclasses.replace(base, **changes)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)  # validated before anything runs
    out = Path(args.out)
    if args.workers < 1:
        raise ValueError(f"--workers = {args.workers}: must be >= 1")
    import torch

    torch.set_num_threads(1)  # a shared CPU makes multi-threaded small batches 5-20x slower
    t0 = time.perf_counter()
    summaries = run_grid(config, out, workers=args.workers)
    md = write_outputs(config, summaries, out)
    wall = time.perf_counter() - t0
    print(md)
    steps = sum(r.physics_steps for r in summaries)
    sim = sum(r.sim_time_s for r in summaries)
    print(f"closed loop: {len(summaries)} runs, {steps:,} physics steps, {sim:.0f} s simulated, "
          f"{wall:.1f} s wall with {args.workers} worker(s): {steps / wall:,.0f} physics steps/s, "
          f"real-time factor {sim / wall:.1f}")
    print(f"wrote {out / 'closed_loop.csv'}, {out / 'closed_loop_summary.md'}, "
          f"{out / 'closed_loop_fig5.png'}, {out / 'closed_loop_fig6.png'}")
    return 0


# ------------------------------------------------------------------------------ sweep
def summary_dict(summary: RunSummary) -> dict[str, Any]:
    """A run summary as plain numbers and strings (JSON-friendly), with throughput."""
    d = dataclasses.asdict(summary)
    d["physics_steps_per_s"] = summary.physics_steps_per_s
    d["real_time_factor"] = summary.real_time_factor
    return d


def sweep_point(point: dict[str, Any]) -> dict[str, Any]:
    """One closed-loop run for ``finsim sweep``: a point dict -> its summary dict.

    ``point`` keys: ``kp``, ``ki``, ``kd`` (PID gains, N/m, N/(m s), N s/m; default the
    shipped gains), ``searcher``, ``w_t``, ``seed``, and optionally any scalar field of
    :class:`ClosedLoopConfig` (``n_targets``, ``cycles_per_target``, ``plant``,
    ``position_noise_m``, ...) and ``csv_path`` (stream the rows there). Unknown keys
    raise ``ValueError``.
    """
    p = dict(point)
    gains = {}
    for key, field in (("kp", "kp_n_per_m"), ("ki", "ki_n_per_m_s"), ("kd", "kd_n_s_per_m")):
        if key in p:
            gains[field] = p.pop(key)
    searcher = p.pop("searcher", "gps")
    w_t = p.pop("w_t", 0.95)
    csv_path = p.pop("csv_path", None)
    if "weights" not in p:
        p["weights"] = (w_t,)
    p["searchers"] = (searcher,)
    base = ClosedLoopConfig(searchers=(searcher,), weights=(w_t,))
    if gains:
        p["pid"] = {**dataclasses.asdict(base.pid), **gains}
    config = config_from_dict(p, source="sweep point", base=base)
    return summary_dict(run_closed_loop(config, searcher, w_t, csv_path=csv_path))
