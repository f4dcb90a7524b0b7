"""Configuration of the closed-loop experiment: :class:`ClosedLoopConfig` and its TOML.

Step of the data flow: none; what the whole loop (:mod:`finsim.experiment.loop`) is
told to do. Frozen, picklable, validated on construction; TOML tables ``[pid]``,
``[kalman]``, ``[vehicle]`` (:func:`config_from_dict`, :func:`load_config`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Final

import numpy as np

from finsim.controllers.estimation import KalmanConfig
from finsim.controllers.inverse import MAX_TARGET_N, SEARCHERS, boolean_options, option_names
from finsim.controllers.inverse.loss import check_reversal
from finsim.controllers.inverse.starts import check_start
from finsim.controllers.pid import PIDConfig
from finsim import gait as gait_mod
from finsim.checks import check_int, check_seed, is_number, load_toml
from finsim.experiment.targets import TARGET_MODES, random_targets_m
from finsim.plant import PLANTS, SurgeParameters, check_whole_steps

DEFAULT_SEARCHERS: Final = ("mc", "hjps", "gps", "map")  # the paper's three and finsim's own
DEFAULT_WEIGHTS: Final = (0.9, 0.95, 1.0)
MAX_TARGETS: Final = 100_000  # targets of one run (paper: 100); a bound on the work and the memory
MAX_CYCLES_PER_TARGET: Final = 10_000  # flapping cycles per target (paper: 15)


def known_searchers() -> tuple[str, ...]:
    """Names ``finsim.controllers.inverse.make_searcher`` accepts."""
    return tuple(SEARCHERS)


# Searcher options whose values are names; the closed loop sets them through its own fields.
_STR_OPTION_KEYS = {"start": "pattern_start", "reversal": "reversal_pricing"}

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
    target_mode: str = "walk"  # "walk" (bounded random walk) | "uniform" (experiment.targets)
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
    vehicle: SurgeParameters = SurgeParameters()  # point-mass plant only
    # Searcher options, ((searcher, option, value), ...), e.g. (("mc", "radius_steps_per_n",
    # 30.0),); TOML: [searcher_options.mc] radius_steps_per_n = 30.0. Numbers, or true /
    # false for the options that take a bool ([searcher_options.gps] speculative_poll =
    # true). Default: none.
    searcher_options: tuple[tuple[str, str, float | bool], ...] = ()
    # How the searchers price a change of thrust sign: "motor" (the pitch flip costs
    # 2 |p| / s_p) or "free-turn" (the paper's symmetry read literally); docs/inverse.md.
    reversal_pricing: str = "motor"
    # Where HJPS and GPS start (their option ``start``): "grid" (finsim's default: the best
    # of the current command, its pitch flip and the paper's grid gaits) or "current"
    # (the paper read as a local search from the current gait); docs/inverse.md.
    pattern_start: str = "grid"

    def __post_init__(self):
        check_seed(self.seed, "ClosedLoopConfig.seed")
        check_int(self.n_targets, "ClosedLoopConfig.n_targets", 1)
        check_int(self.cycles_per_target, "ClosedLoopConfig.cycles_per_target", 1)
        for name, bound in (("n_targets", MAX_TARGETS), ("cycles_per_target", MAX_CYCLES_PER_TARGET)):
            if getattr(self, name) > bound:
                raise ValueError(f"ClosedLoopConfig.{name} = {getattr(self, name)!r}: at most {bound:,} "
                                 f"(experiment.config.MAX_{'TARGETS' if name == 'n_targets' else 'CYCLES_PER_TARGET'})")
        if not isinstance(self.kalman_uses_thrust, (bool, np.bool_)):
            raise ValueError(f"ClosedLoopConfig.kalman_uses_thrust = {self.kalman_uses_thrust!r}: "
                             "must be true or false")
        for name in ("target_min_m", "target_max_m"):
            v = getattr(self, name)
            if not (is_number(v) and math.isfinite(v)):
                raise ValueError(f"ClosedLoopConfig.{name} = {v!r}: must be a finite number (m)")
        if not self.target_min_m <= self.target_max_m:
            raise ValueError(f"ClosedLoopConfig: target_min_m = {self.target_min_m} must be <= "
                             f"target_max_m = {self.target_max_m}")
        if self.target_mode not in TARGET_MODES:
            raise ValueError(f"ClosedLoopConfig.target_mode = {self.target_mode!r}: unknown; "
                             f"choose from {list(TARGET_MODES)}")
        for name in ("target_step_min_m", "target_step_max_m"):
            v = getattr(self, name)
            if not (is_number(v) and math.isfinite(v) and v >= 0):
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
        if isinstance(self.searchers, str) or not isinstance(self.searchers, (tuple, list)) or not self.searchers:
            raise ValueError(f"ClosedLoopConfig.searchers = {self.searchers!r}: must be a "
                             "non-empty tuple of searcher names")
        known = known_searchers()
        for s in self.searchers:
            if s not in known:
                raise ValueError(f"ClosedLoopConfig.searchers: unknown searcher {s!r}; "
                                 f"choose from {list(known)}")
        if not isinstance(self.weights, (tuple, list)) or not self.weights:
            raise ValueError(f"ClosedLoopConfig.weights = {self.weights!r}: must be a non-empty "
                             "tuple of thrust weights w_t in [0, 1]")
        for w in self.weights:
            if not (is_number(w) and 0.0 <= w <= 1.0):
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
        for name in ("output_min_n", "output_max_n"):  # the PID's request goes to the searchers
            v = getattr(self.pid, name)
            if abs(v) > MAX_TARGET_N:
                raise ValueError(f"ClosedLoopConfig: [pid] {name} = {v!r} N is outside the searchers' "
                                 f"range |T| <= {MAX_TARGET_N:g} N (finsim.controllers.inverse.MAX_TARGET_N)")
        if not isinstance(self.kalman, KalmanConfig):
            raise ValueError(f"ClosedLoopConfig.kalman must be a KalmanConfig, got {type(self.kalman).__name__}")
        if not isinstance(self.vehicle, SurgeParameters):
            raise ValueError(f"ClosedLoopConfig.vehicle must be a SurgeParameters, got "
                             f"{type(self.vehicle).__name__}")
        if not (is_number(self.position_noise_m) and math.isfinite(self.position_noise_m)
                and self.position_noise_m >= 0):
            raise ValueError(f"ClosedLoopConfig.position_noise_m = {self.position_noise_m!r}: "
                             "must be a finite number >= 0 (m)")
        for name in ("physics_dt_s", "sensor_period_s"):
            v = getattr(self, name)
            if not (is_number(v) and math.isfinite(v) and v > 0):
                raise ValueError(f"ClosedLoopConfig.{name} = {v!r}: must be a finite number > 0 (s)")
        if self.plant != "point-mass" and self.physics_dt_s > 0.01:
            raise ValueError(f"ClosedLoopConfig.physics_dt_s = {self.physics_dt_s!r} s: the MuJoCo "
                             "plants need <= 0.01 s (the fin servos)")
        check_whole_steps(self.sensor_period_s, self.physics_dt_s, "ClosedLoopConfig")
        try:
            gait_arr = np.asarray(self.initial_gait, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"ClosedLoopConfig.initial_gait = {self.initial_gait!r}: must be 4 "
                             f"numbers ({', '.join(gait_mod.COLUMNS)})") from None
        g = gait_mod.check_gaits(gait_arr, name="ClosedLoopConfig.initial_gait", attainable=True)
        # Every cycle (1 / ff, ff in 0.75..2 Hz) must hold at least one sensor sample.
        if self.sensor_period_s > 1.0 / gait_mod.UPPER[2]:
            raise ValueError(
                f"ClosedLoopConfig.sensor_period_s = {self.sensor_period_s!r} s is longer than "
                f"the shortest flapping cycle ({1.0 / gait_mod.UPPER[2]:g} s at "
                f"{gait_mod.UPPER[2]:g} Hz); the filter needs a sample every cycle"
            )
        object.__setattr__(self, "initial_gait", tuple(float(v) for v in g[0]))
        check_reversal(self.reversal_pricing, "ClosedLoopConfig.reversal_pricing")
        check_start(self.pattern_start, "ClosedLoopConfig.pattern_start")
        opts = []
        for item in self.searchers_options_items():
            if not (isinstance(item, (tuple, list)) and len(item) == 3):
                raise ValueError(f"ClosedLoopConfig.searcher_options: {item!r} is not a "
                                 "(searcher, option, value) triple")
            name, key, value = item
            if key not in option_names(name):  # raises for an unknown searcher
                raise ValueError(f"ClosedLoopConfig.searcher_options: {name}: unknown option "
                                 f"{key!r}; allowed: {', '.join(sorted(option_names(name)))}")
            if key in _STR_OPTION_KEYS:  # string options have config fields of their own
                raise ValueError(f"ClosedLoopConfig.searcher_options: {name}.{key} = {value!r}: "
                                 f"set {_STR_OPTION_KEYS[key]} instead (for every searcher that has it)")
            if key in boolean_options(name):  # True / False (TOML true / false)
                if not isinstance(value, bool):
                    raise ValueError(f"ClosedLoopConfig.searcher_options: {name}.{key} = {value!r}: "
                                     "must be true or false")
                opts.append((str(name), str(key), value))
                continue
            if not (is_number(value) and math.isfinite(value)):
                raise ValueError(f"ClosedLoopConfig.searcher_options: {name}.{key} = {value!r}: "
                                 "must be a finite number")
            opts.append((str(name), str(key), float(value)))
        object.__setattr__(self, "searcher_options", tuple(opts))
        object.__setattr__(self, "searchers", tuple(self.searchers))
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))

    def searchers_options_items(self) -> tuple:
        """``searcher_options`` as a tuple (raises ``ValueError`` if it is not iterable)."""
        if isinstance(self.searcher_options, (str, bytes)) or not hasattr(self.searcher_options, "__iter__"):
            raise ValueError(f"ClosedLoopConfig.searcher_options = {self.searcher_options!r}: must be "
                             "a tuple of (searcher, option, value) triples")
        return tuple(self.searcher_options)

    def options_for(self, searcher: str) -> dict[str, float | bool | str]:
        """The keyword options of ``searcher`` (``make_searcher(searcher, model, **options)``)."""
        opts: dict = {k: v for name, k, v in self.searcher_options if name == searcher}
        if self.reversal_pricing != "motor":
            opts["reversal"] = self.reversal_pricing
        if self.pattern_start != "grid" and "start" in option_names(searcher):
            opts["start"] = self.pattern_start
        return opts

    @property
    def steps_per_sample(self) -> int:
        return int(round(self.sensor_period_s / self.physics_dt_s))

    def targets_m(self) -> np.ndarray:
        """The target positions, m, shape ``(n_targets,)``: same seed, same targets.

        ``target_mode`` chooses the bounded random walk from the start position (0 m)
        or independent uniform draws (:func:`finsim.experiment.targets.random_targets_m`).
        """
        rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(1)[0])
        return random_targets_m(rng, self.n_targets, self.target_min_m, self.target_max_m,
                                mode=self.target_mode, start_m=0.0,
                                step_min_m=self.target_step_min_m,
                                step_max_m=self.target_step_max_m)

    def replace(self, **changes) -> "ClosedLoopConfig":
        return dataclasses.replace(self, **changes)


# TOML: top-level keys of ClosedLoopConfig, plus tables [pid], [kalman], [vehicle].
_TABLES: Final = {"pid": PIDConfig, "kalman": KalmanConfig, "vehicle": SurgeParameters}


def config_from_dict(data: dict[str, Any], source: str | os.PathLike | None = None,
                     base: ClosedLoopConfig | None = None) -> ClosedLoopConfig:
    """Build a config from a dict shaped like the TOML file (unknown keys are errors).

    The TOML layout: the scalar fields of :class:`ClosedLoopConfig` at the top level (or
    under ``[closed_loop]``), and the tables ``[pid]``, ``[kalman]``, ``[vehicle]`` with
    the fields of :class:`PIDConfig`, :class:`KalmanConfig`, :class:`SurgeParameters`.
    Setting ``position_noise_m`` (the plant's sensor) also sets the filter's
    ``[kalman] position_noise_m`` unless that table gives its own.
    """
    where = f"config {str(source)!r}" if source is not None else "config"
    data = dict(data)
    if "closed_loop" in data:
        inner = data.pop("closed_loop")
        if not isinstance(inner, dict):
            raise ValueError(f"{where}: [closed_loop] must be a table")
        both = sorted(set(inner) & set(data))
        if both:
            raise ValueError(f"{where}: {both} set both at the top level and in [closed_loop]; "
                             "set each key once")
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
        elif key == "searcher_options":
            if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
                raise ValueError(f"{where}: searcher_options must be tables "
                                 "[searcher_options.NAME] of option = value")
            changes[key] = tuple((n, k, v) for n, table in value.items() for k, v in table.items())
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
        if is_number(noise) and math.isfinite(noise) and noise >= 0:
            changes["kalman"] = dataclasses.replace(kalman, position_noise_m=max(float(noise), 1e-3))
    return dataclasses.replace(base, **changes)


def load_config(path: str | os.PathLike, base: ClosedLoopConfig | None = None) -> ClosedLoopConfig:
    """Read a TOML config file (see :func:`config_from_dict`)."""
    return config_from_dict(load_toml(path), source=path, base=base)
