"""The ``uuv`` domain: the MuJoCo flapping-fin vehicle as dm_control suite tasks.

Step of the data flow: the whole loop seen from a policy. The policy replaces the
PID and the inverse model (``reach``) or only the PID (``thrust``); the environment
runs the plant (:class:`finsim.plant.mujoco_vehicle.UUVEnv`, surrogate or
blade-element thrust), the position sensor and the Kalman filter
(:mod:`finsim.controllers.estimation`), and scores the vehicle's distance to a target.

The model file is ``models/mjcf/scene.xml`` (shipped as package data,
:func:`finsim.plant.mujoco_vehicle.scene_path`); :func:`get_model_and_assets` returns it
as dm_control suite domains do.

**One control step is one flapping cycle** (a finsim choice): a gait only means
something over a whole cycle, and its duration is ``round(1 / (ff dt))`` physics steps,
so it varies with the gait's frequency. :class:`CyclePhysics` therefore runs a whole
cycle in ``step()``, the environment is built with ``n_sub_steps=1``, and the episode
length is counted in cycles (``episode_cycles``); the episode ends as at a time limit
(``StepType.LAST`` with discount 1), never by a terminal state.

Actions (``reach``: one gait in motor space, :mod:`finsim.gait`):

=====  =====================  =======  ======  =====
index  name                   min      max     unit
=====  =====================  =======  ======  =====
0      stroke_amp_deg         0        55      deg
1      pitch_amp_deg (signed) -55      55      deg
2      flap_freq_hz           0.75     2.0     Hz
3      offset_cycles          -0.0625  0.125   cycle
=====  =====================  =======  ======  =====

The box is ``finsim.gait.MOTOR_LOWER..MOTOR_UPPER``: the sign of the pitch amplitude is
the sign of the thrust. Every action in the box is run: it is projected onto the
attainability lines (:func:`finsim.gait.project_motor`) and converted to the paper's
notation (:func:`finsim.gait.from_motor`), so the plant only sees valid gaits; the
observation ``gait`` is the command actually run.

Actions (``thrust``: a thrust request, the PID's output; the inverse model inside the
environment, ``searcher`` at weight ``w_t``, picks the next gait from the current one):

=====  ==================  =====  =====  =====
index  name                min    max    unit
=====  ==================  =====  =====  =====
0      thrust_request_n    -1.2   1.2    N
=====  ==================  =====  =====  =====

Observations (an ``OrderedDict`` of float64 arrays; units in the names):

======================  =====  ==========================================================
name                    shape  meaning
======================  =====  ==========================================================
position_m              (1,)   surge position at the end of the cycle, sensor noise added
velocity_m_s            (1,)   surge velocity at the end of the cycle, noise added
estimate_position_m     (1,)   Kalman estimate of the position
estimate_velocity_m_s   (1,)   Kalman estimate of the velocity
target_m                (1,)   target surge position
gait_motor              (4,)   the gait run in the last cycle, motor space (deg, deg, Hz, cycle)
thrust_n                (1,)   mean hull-x thrust applied over the last cycle
======================  =====  ==========================================================

Reward (reach and hold): ``dm_control.utils.rewards.tolerance`` of the true distance to
the target, 1 within ``hold_radius_m`` and a Gaussian fall-off to 0.1 at
``reward_margin_m`` beyond it; one reward per cycle, so holding the target scores every
cycle. The target is drawn at each episode start, uniform in ``target_range_m``, from the
task's random state; the sensor noise comes from a generator seeded from the same state,
so a seed fixes the episode.
"""

from __future__ import annotations

import collections
import dataclasses
import math

from finsim.glbackend import set_default_backend

set_default_backend()  # before dm_control reads MUJOCO_GL: no GLFW errors without a display

import numpy as np  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import base  # noqa: E402
from dm_control.utils import rewards  # noqa: E402
from dm_env import specs  # noqa: E402

from finsim import gait as gait_mod
from finsim.checks import check_int, check_number_fields
from finsim.controllers.estimation import KalmanConfig, PositionKalman
from finsim.plant import mujoco_vehicle as mv

DOMAIN = "uuv"
TASKS = ("reach", "thrust")
INITIAL_GAIT = (15.0, 15.0, 1.25, 0.0)  # the closed loop's start gait (finsim.experiment.config)
MAX_THRUST_N = 1.2  # thrust-request limit of the thrust task, N (the paper's PID range)
OBSERVATIONS = collections.OrderedDict([
    ("position_m", 1), ("velocity_m_s", 1), ("estimate_position_m", 1),
    ("estimate_velocity_m_s", 1), ("target_m", 1), ("gait_motor", 4), ("thrust_n", 1)])


def get_model_and_assets():
    """The domain's MJCF (``scene.xml``) as a string and its assets ``{file name: bytes}``."""
    scene = mv.scene_path("surge")
    assets = {p.name: p.read_bytes() for p in scene.parent.glob("*.xml") if p != scene}
    return scene.read_text(), assets


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """Configuration of the ``uuv`` tasks (``task_kwargs`` of :func:`finsim.suite.load`).

    Raises:
      ValueError: naming the field, its value and what is allowed.
    """

    episode_cycles: int = 40  # flapping cycles per episode (>= 1)
    target_range_m: tuple[float, float] = (-2.0, 2.0)  # targets drawn uniform in it, m
    hold_radius_m: float = 0.1  # reward 1 within this distance of the target, m (> 0)
    reward_margin_m: float = 1.0  # distance beyond the radius where the reward is 0.1, m (> 0)
    plant: str = "surrogate"  # thrust source: "surrogate" (shipped LSTM) | "blade-element"
    physics_dt_s: float = 0.002  # physics timestep, s
    sensor_period_s: float = 0.02  # position sensor period, s (a whole number of steps)
    position_noise_m: float = 0.02  # sensor noise std, m (> 0: the Kalman filter's R)
    velocity_noise_m_s: float = 0.0  # noise std of the velocity observation, m/s
    searcher: str = "gps"  # thrust task: inverse model (finsim.controllers.inverse.SEARCHERS)
    w_t: float = 0.95  # thrust task: weight of the thrust loss (w_k = 1 - w_t), in [0, 1]

    def __post_init__(self):
        check_int(self.episode_cycles, "TaskConfig.episode_cycles", 1)
        lo_hi = self.target_range_m
        if not (isinstance(lo_hi, (tuple, list)) and len(lo_hi) == 2
                and all(isinstance(v, (int, float)) and math.isfinite(v) for v in lo_hi)
                and lo_hi[0] <= lo_hi[1]):
            raise ValueError(f"TaskConfig.target_range_m = {lo_hi!r}: must be (low, high) finite m "
                             "with low <= high")
        check_number_fields(self, names=("velocity_noise_m_s",))
        check_number_fields(self, positive=True, names=("hold_radius_m", "reward_margin_m",
                                                        "position_noise_m"))
        if self.plant not in mv.PLANTS:
            raise ValueError(f"TaskConfig.plant = {self.plant!r}: choose from {list(mv.PLANTS)}")
        if not (isinstance(self.w_t, (int, float)) and 0.0 <= self.w_t <= 1.0):
            raise ValueError(f"TaskConfig.w_t = {self.w_t!r}: must be a number in [0, 1]")
        from finsim.controllers.inverse import SEARCHERS
        if self.searcher not in SEARCHERS:
            raise ValueError(f"TaskConfig.searcher = {self.searcher!r}: choose from {list(SEARCHERS)}")


class CyclePhysics(mv.UUVPhysics):
    """The plant's physics, where :meth:`step` runs one flapping cycle of the set gait.

    It shares the ``MjModel``/``MjData`` of a :class:`~finsim.plant.mujoco_vehicle.UUVEnv`
    (``plant``), which owns the servo, thrust and sensor logic; the named accessors of
    :class:`~finsim.plant.mujoco_vehicle.UUVPhysics` read the same state.
    """

    plant: mv.UUVEnv
    gait: np.ndarray  # (4,) the gait of the next cycle, paper notation
    last: object  # the CycleObservation of the last cycle, or None

    @classmethod
    def from_plant(cls, plant: mv.UUVEnv) -> "CyclePhysics":
        physics = cls(plant.physics.data)
        physics.plant = plant
        physics.gait = np.asarray(INITIAL_GAIT, dtype=float)
        physics.last = None
        return physics

    def step(self, nstep: int = 1) -> None:
        """Run ``nstep`` flapping cycles of :attr:`gait` (``PhysicsDivergedError`` on divergence)."""
        for _ in range(nstep):
            self.last = self.plant.step(self.gait)


class _UUVTask(base.Task):
    """Shared episode logic of the ``uuv`` tasks: target, Kalman filter, reward, length."""

    def __init__(self, config: TaskConfig, random=None):
        super().__init__(random=random)
        self.config = config
        self._kf = PositionKalman(KalmanConfig(position_noise_m=config.position_noise_m))
        self._cycles = 0
        self._target_m = 0.0
        self._first_reading_m = 0.0
        self._gait = np.asarray(INITIAL_GAIT, dtype=float)

    def initialize_episode(self, physics: CyclePhysics):
        plant = physics.plant
        plant.rng = np.random.default_rng(int(self.random.randint(2 ** 31 - 1)))
        lo, hi = self.config.target_range_m
        self._target_m = float(self.random.uniform(lo, hi))
        plant.reset(0.0)
        physics.set_target_m(self._target_m)
        physics.last = None
        self._gait = np.asarray(INITIAL_GAIT, dtype=float)
        physics.gait = self._gait
        self._cycles = 0
        self._first_reading_m = plant.read_position_m()
        self._kf.reset(self._first_reading_m, plant.time_s)
        # (not base.Task.initialize_episode: its after_step would count a cycle not run)

    def _run_gait(self, gait, physics: CyclePhysics) -> None:
        self._kf.predict_to(physics.plant.time_s)
        self._gait = gait
        physics.gait = gait

    def after_step(self, physics: CyclePhysics):
        out = physics.last
        vehicle = physics.plant.surge_parameters()
        # the closed loop's estimator input: applied thrust minus modelled drag, per sample
        self._kf.update_samples_with_thrust(out.sample_times_s, out.sample_positions_m,
                                            out.thrust_applied_n, vehicle.effective_mass_kg,
                                            vehicle.drag_linear_n_s_m, vehicle.drag_quadratic_n_s2_m2)
        self._cycles += 1

    def get_observation(self, physics: CyclePhysics):
        out = physics.last
        if out is None:  # episode start: the sensor's reading now, at rest, no thrust yet
            pos, vel, thrust = self._first_reading_m, physics.hull_velocity_m_s(), 0.0
        else:
            pos, vel, thrust = out.position_m, out.velocity_m_s, out.thrust_applied_n
        values = {"position_m": pos, "velocity_m_s": vel,
                  "estimate_position_m": self._kf.position_m,
                  "estimate_velocity_m_s": self._kf.velocity_m_s,
                  "target_m": self._target_m, "gait_motor": gait_mod.to_motor(self._gait)[0],
                  "thrust_n": thrust}
        return collections.OrderedDict(
            (k, np.array(values[k], dtype=np.float64).reshape(n)) for k, n in OBSERVATIONS.items())

    def observation_spec(self, physics):
        return collections.OrderedDict(
            (k, specs.Array((n,), np.float64, name=k)) for k, n in OBSERVATIONS.items())

    def get_reward(self, physics: CyclePhysics) -> float:
        distance = abs(physics.hull_position_m() - self._target_m)
        return float(rewards.tolerance(distance, bounds=(0.0, self.config.hold_radius_m),
                                       margin=self.config.reward_margin_m, sigmoid="gaussian"))

    def get_termination(self, physics):
        # The episode ends after episode_cycles cycles as at a time limit: discount 1.
        return 1.0 if self._cycles >= self.config.episode_cycles else None


class Reach(_UUVTask):
    """``reach``: the action is the next gait (motor space); see the module docstring."""

    def action_spec(self, physics):
        return specs.BoundedArray((4,), np.float64, gait_mod.MOTOR_LOWER.copy(),
                                  gait_mod.MOTOR_UPPER.copy(), name="gait_motor")

    def before_step(self, action, physics: CyclePhysics):
        motor = gait_mod.project_motor(np.asarray(action, dtype=np.float64).reshape(1, 4))
        self._run_gait(gait_mod.from_motor(motor)[0], physics)


class Thrust(_UUVTask):
    """``thrust``: the action is a thrust request; the inverse model picks the gait."""

    def __init__(self, config: TaskConfig, forward_model, random=None):
        super().__init__(config, random=random)
        from finsim.controllers.inverse import make_searcher
        self._searcher = make_searcher(config.searcher, forward_model)
        self.last_search = None  # the SearchResult of the last step

    def action_spec(self, physics):
        return specs.BoundedArray((1,), np.float64, -MAX_THRUST_N, MAX_THRUST_N,
                                  name="thrust_request_n")

    def before_step(self, action, physics: CyclePhysics):
        request = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0],
                                -MAX_THRUST_N, MAX_THRUST_N))
        rng = np.random.default_rng(int(self.random.randint(2 ** 31 - 1)))
        self.last_search = self._searcher.search(request, self._gait, self.config.w_t,
                                                 1.0 - self.config.w_t, rng=rng)
        self._run_gait(np.asarray(self.last_search.gait, dtype=float).reshape(4), physics)


def _make(task_cls, task_kwargs, environment_kwargs):
    task_kwargs = dict(task_kwargs or {})
    random = task_kwargs.pop("random", None)
    forward_model = task_kwargs.pop("forward_model", None)
    config = TaskConfig(**task_kwargs)
    if forward_model is None:
        from finsim.surrogate import resolve_forward_model
        forward_model = resolve_forward_model("default")
    env_config = mv.EnvConfig(plant=config.plant, physics_dt_s=config.physics_dt_s,
                              sensor_period_s=config.sensor_period_s,
                              position_noise_m=config.position_noise_m,
                              velocity_noise_m_s=config.velocity_noise_m_s)
    plant = mv.UUVEnv(env_config, forward_model=forward_model)
    physics = CyclePhysics.from_plant(plant)
    if task_cls is Thrust:
        task = Thrust(config, forward_model, random=random)
    else:
        task = task_cls(config, random=random)
    environment_kwargs = dict(environment_kwargs or {})
    for bad in ("n_sub_steps", "control_timestep", "time_limit"):
        if bad in environment_kwargs:
            raise ValueError(f"environment_kwargs[{bad!r}]: the uuv domain steps one flapping "
                             "cycle per control step; set task_kwargs['episode_cycles'] instead")
    return control.Environment(physics, task, n_sub_steps=1, **environment_kwargs)


def reach(task_kwargs=None, environment_kwargs=None) -> control.Environment:
    """The ``reach`` task: gait actions. ``task_kwargs``: :class:`TaskConfig` fields, plus
    ``random`` (seed or ``np.random.RandomState``) and ``forward_model`` (default: the
    shipped LSTM)."""
    return _make(Reach, task_kwargs, environment_kwargs)


def thrust(task_kwargs=None, environment_kwargs=None) -> control.Environment:
    """The ``thrust`` task: thrust-request actions, the inverse model inside. Arguments as
    :func:`reach`."""
    return _make(Thrust, task_kwargs, environment_kwargs)
