"""The MuJoCo vehicle in the loop: one gait per flapping cycle.

Step of the data flow: thrust -> **vehicle** -> sensors. The environment takes the
gait the inverse model chose, drives the fins' position servos with its motor
histories (:mod:`finsim.motor`), applies the thrust of one of two plants on the hull,
advances the physics by one flapping cycle and returns what the sensors saw.

Model files: ``models/mjcf/scene.xml`` (surge only, the paper's plant, default) or
``models/mjcf/scene_free.xml`` (six degrees of freedom); see ``models/mjcf/README.md``
for every mass, size and gain. :func:`scene_path` gives the path.

Plants (``EnvConfig.plant``):

* ``surrogate`` (the paper's): the forward model's thrust history of the gait
  (``forward_model.thrust_history_n(gait) -> (1, 50)`` at phases ``j / 50``), linearly
  interpolated (periodically) to the physics steps at phases ``k / n``, applied half at
  each named thrust site (``thrust_left``, ``thrust_right``) through site-transmission
  motor actuators along hull x.
* ``blade-element`` (the truth the surrogate approximates): :func:`finsim.hydro.fin_loads`
  of the fins' actual joint angles, rates and accelerations at every physics step,
  applied as a wrench on the hull body (hull frame rotated to world, moment about the
  hull origin, which is the hull's centre of mass).

How one cycle maps to physics steps (a finsim choice): the timestep ``physics_dt_s`` is
fixed; a gait of frequency ``ff`` lasts ``n = round(1 / (ff dt))`` steps, and the motor
histories are sampled at phases ``k / n``, so each cycle is a whole gait cycle of
duration ``n dt`` (the flapping frequency realised is ``1 / (n dt)``, within ``dt ff / 2``
relative of ``ff``: 0.2 % at 2 Hz and 2 ms). The position sensor reads every
``sensor_period_s`` on the global step count (after step ``i`` when ``i`` is a multiple of
``sensor_period_s / dt``); a sensor period that is not a whole number of steps is a
``ValueError`` at construction (:mod:`finsim.plant.base`, shared with the point-mass plant).

Fin servos: MuJoCo position actuators (``kp``, ``kv`` in the MJCF) lag a moving
reference by ``tau = kv / kp`` to first order; the environment feeds each actuator the
history read ``tau`` ahead (``ctrl(t) = q_ref(t + tau)``, within the same gait's
periodic history), which cancels that lag and leaves the inertial error ``q_ddot / w^2``
(``tests/test_mujoco_vehicle.py`` bounds it).

Blade-element kinematics (a finsim choice, exact for the surge-only model): the fin
joints are dynamically decoupled from the hull's surge (zero cross terms in the mass
matrix, fin centres of mass on their hinge axes, ``tests/test_mjcf.py``) and their servos
see only their own state, so their motion over a cycle does not depend on the hull loads.
Each cycle is therefore run twice from the same state: a first pass records the fins'
angles and rates at every step and their realised accelerations ``(qvel_{k+1} - qvel_k)
/ dt`` (MuJoCo's ``qacc`` is not the step's velocity change under the implicit servo
damping, and the added-mass force averages to zero only with the realised one), :func:`finsim.hydro.fin_loads`
evaluates them in one vectorised call, and the second pass applies the loads. Running
the hydrodynamics per step in Python would cost about 0.7 ms a step. Both passes run
their steps in the optional C kernel ``finsim/plant/_cycle.c`` when it is built (the same
statements as the Python loops, bit-identical; ``tests/test_plant_cycle_kernel.py``), so
a cycle costs one Python call rather than one per physics step. For the free model
the first pass neglects the (small) effect of the hull attitude on the stiff fin servos.
The hydrodynamic model takes one fin's kinematics for both (mirror) fins; the
environment uses the mean of the left and right joints (equal by symmetry). Reverse
gaits (negative amplitudes) are realised as in ``finsim.hydro``: the motors run the
folded (positive) gait and the pitch history is negated (the fin turned about its pitch
axis), which gives ``-T`` in the blade-element plant; the surrogate plant gets the same
fin motion and the forward model's thrust of the reverse gait.

Hull drag (both plants): linear ``c1 v`` as the surge joint's damping (MuJoCo,
implicit) and quadratic ``c2 v |v|`` applied per step from the current velocity
(``hull_drag_quadratic_n_s2_m2`` in the MJCF); ``EnvConfig.drag_scale`` multiplies both.
Effective surge mass: hull + fins + surge added mass (armature), read from the mass
matrix (:meth:`UUVPhysics.effective_surge_mass_kg`).

Action (one gait, ``finsim.gait`` column order; either half of gait space):

=====  ==================  =======  ======  =====
index  name                min      max     unit
=====  ==================  =======  ======  =====
0      stroke_amp_deg      -55      55      deg
1      pitch_amp_deg       -55      55      deg
2      flap_freq_hz        0.75     2.0     Hz
3      offset_cycles       -0.125   0.125   cycle
=====  ==================  =======  ======  =====

(the positive half has offsets in -0.0625..0.125, the reverse half the mirror
-0.125..0.0625; both amplitudes share a sign; :func:`finsim.gait.check_gaits`).

Observation (:class:`finsim.plant.base.CycleObservation`; :meth:`CycleObservation.as_vector` gives the
fixed-size part in this order):

=====  ====================  ======  =====  =====  ==========================================
index  name                  min     max    unit   meaning
=====  ====================  ======  =====  =====  ==========================================
0      position_m            -inf    inf    m      surge position at the end of the cycle + noise
1      velocity_m_s          -inf    inf    m/s    surge velocity at the end + noise
2      thrust_applied_n      -inf    inf    N      mean hull-x thrust applied over the cycle
3      stroke_left_rad       -1.571  1.571  rad    fin joint angles at the end of the cycle
4      pitch_left_rad        -1.571  1.571  rad
5      stroke_right_rad      -1.571  1.571  rad
6      pitch_right_rad       -1.571  1.571  rad
=====  ====================  ======  =====  =====  ==========================================

plus variable-length arrays: ``sample_times_s`` and ``sample_positions_m`` (k,) (the
noisy position sensor within the cycle, for the Kalman filter), ``thrust_history_n``
(n,) (applied thrust at each physics step) and the true state (``true_position_m``,
``true_velocity_m_s``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Final

from finsim.glbackend import set_default_backend

set_default_backend()  # before mujoco and dm_control read MUJOCO_GL

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mujoco as dm_mujoco  # noqa: E402

from finsim import gait as gait_mod
from finsim import motor as motor_mod
from finsim.checks import check_int, check_number_fields
from finsim.checks import is_number as _is_number
from finsim.paths import MJCF_DIR
from finsim.plant.base import (CycleObservation, PositionSensor, SurgeParameters, check_whole_steps,
                               steps_per_cycle, thrust_at_steps_n)

from finsim.plant.cycle_kernel import cycle_kernel_available, kernel, mj_step_address

PLANTS: Final = ("surrogate", "blade-element")
MODELS: Final = {"surge": "scene.xml", "free": "scene_free.xml"}
FIN_JOINTS: Final = ("stroke_left", "pitch_left", "stroke_right", "pitch_right")
FIN_ACTUATORS: Final = FIN_JOINTS  # position actuators share the joints' names
THRUST_ACTUATORS: Final = ("thrust_left", "thrust_right")
SURGE_JOINT: Final = "hull_surge"
HULL_BODY: Final = "hull"
TARGET_BODY: Final = "target"
NEUTRAL_KEY: Final = "neutral"
OBS_NAMES: Final = ("position_m", "velocity_m_s", "thrust_applied_n", "stroke_left_rad",
                    "pitch_left_rad", "stroke_right_rad", "pitch_right_rad")


class PhysicsDivergedError(RuntimeError):
    """The simulation produced a non-finite state or a MuJoCo warning."""


def scene_path(model: str = "surge") -> Path:
    """Path of the MJCF scene of ``model`` (``"surge"`` or ``"free"``)."""
    if model not in MODELS:
        raise ValueError(f"model = {model!r}: unknown vehicle model; choose from {list(MODELS)}")
    return MJCF_DIR / MODELS[model]


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Configuration of :class:`UUVEnv`; frozen and validated on construction.

    Raises:
      ValueError: naming the field, its value and what is allowed.
    """

    plant: str = "surrogate"  # thrust source: "surrogate" (forward model) | "blade-element"
    model: str = "surge"  # vehicle: "surge" (slide along x, paper) | "free" (6 DOF)
    physics_dt_s: float = 0.002  # physics timestep, s (> 0, <= 0.01 for the fin servos)
    sensor_period_s: float = 0.02  # position sensor period, s (a whole number of steps)
    position_noise_m: float = 0.0  # std of the position sensor's Gaussian noise, m (>= 0)
    velocity_noise_m_s: float = 0.0  # std of the velocity observation's noise, m/s (>= 0)
    drag_scale: float = 1.0  # multiplier on the MJCF hull drag (1 = as documented, 0 = none)
    initial_position_m: float = 0.0  # hull surge position at reset, m
    seed: int = 0  # seed of the sensor noise when no np.random.Generator is passed
    record_fin_history: bool = False  # also return the fin angles at every step (n, 4)

    def __post_init__(self):
        if self.plant not in PLANTS:
            raise ValueError(f"EnvConfig.plant = {self.plant!r}: unknown plant; choose from {list(PLANTS)}")
        if self.model not in MODELS:
            raise ValueError(f"EnvConfig.model = {self.model!r}: unknown vehicle model; "
                             f"choose from {list(MODELS)}")
        for name, hi in (("physics_dt_s", 0.01), ("sensor_period_s", math.inf)):
            v = getattr(self, name)
            if not (_is_number(v) and math.isfinite(v) and 0 < v <= hi):
                raise ValueError(f"EnvConfig.{name} = {v!r}: must be a finite number in (0, {hi:g}] s")
        check_whole_steps(self.sensor_period_s, self.physics_dt_s, "EnvConfig")
        check_number_fields(self, names=("position_noise_m", "velocity_noise_m_s", "drag_scale"))
        if not (_is_number(self.initial_position_m) and math.isfinite(self.initial_position_m)):
            raise ValueError(f"EnvConfig.initial_position_m = {self.initial_position_m!r}: "
                             "must be a finite number (m)")
        check_int(self.seed, "EnvConfig.seed", 0, allow_numpy=True)
        if not isinstance(self.record_fin_history, bool):
            raise ValueError(f"EnvConfig.record_fin_history = {self.record_fin_history!r}: must be a bool")

    @property
    def steps_per_sample(self) -> int:
        """Physics steps per position-sensor sample."""
        return int(round(self.sensor_period_s / self.physics_dt_s))

    def steps_per_cycle(self, flap_freq_hz: float) -> int:
        """Physics steps of one cycle at ``flap_freq_hz``: ``round(1 / (ff dt))``, >= 1."""
        return steps_per_cycle(flap_freq_hz, self.physics_dt_s)


class UUVPhysics(dm_mujoco.Physics):
    """dm_control ``Physics`` of the finsim vehicle, with named accessors.

    Every accessor returns a copy (a float or a new array), never a view into MuJoCo's
    buffers. Works for the surge-only and the free model (both name the surge joint
    ``hull_surge``).
    """

    def hull_position_m(self) -> float:
        """Surge position (the ``hull_surge`` joint), m."""
        return float(self.named.data.qpos[SURGE_JOINT][0])

    def hull_velocity_m_s(self) -> float:
        """Surge velocity, m/s."""
        return float(self.named.data.qvel[SURGE_JOINT][0])

    def hull_xpos_m(self) -> np.ndarray:
        """Hull origin in the world, ``(3,)`` m."""
        return np.array(self.named.data.xpos[HULL_BODY], dtype=float)

    def hull_quat(self) -> np.ndarray:
        """Hull attitude quaternion (w, x, y, z), ``(4,)``."""
        return np.array(self.named.data.xquat[HULL_BODY], dtype=float)

    def fin_angles_rad(self) -> np.ndarray:
        """Fin joint angles ``(4,)`` rad: stroke_left, pitch_left, stroke_right, pitch_right."""
        return np.array([self.named.data.qpos[j][0] for j in FIN_JOINTS], dtype=float)

    def fin_rates_rad_s(self) -> np.ndarray:
        """Fin joint rates ``(4,)`` rad/s, same order as :meth:`fin_angles_rad`."""
        return np.array([self.named.data.qvel[j][0] for j in FIN_JOINTS], dtype=float)

    def thrust_site_forces_n(self) -> np.ndarray:
        """Forces of the two thrust-site actuators ``(2,)`` N (left, right), along hull x."""
        return np.array([self.named.data.actuator_force[a] for a in THRUST_ACTUATORS], dtype=float)

    def effective_surge_mass_kg(self) -> float:
        """Surge diagonal of the joint-space mass matrix (hull + fins + added mass), kg."""
        m, d = self.model.ptr, self.data.ptr
        mass = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, mass)
        return float(mass[self._surge_dof(), self._surge_dof()])

    def hull_drag_linear_n_s_m(self) -> float:
        """Linear hull drag ``c1`` (the surge joint's damping), N/(m/s)."""
        return float(self.model.ptr.dof_damping[self._surge_dof()])

    def hull_drag_quadratic_n_s2_m2(self) -> float:
        """Quadratic hull drag ``c2`` from the MJCF custom numeric, N/(m/s)^2."""
        return float(self.model.ptr.numeric("hull_drag_quadratic_n_s2_m2").data[0])

    def warning_count(self) -> int:
        """Total number of MuJoCo warnings raised since the last reset."""
        return int(np.sum(self.data.ptr.warning.number))  # one array read (iterating costs ~70 us)

    def set_target_m(self, position_m: float, height_m: float = 0.0) -> None:
        """Move the target marker (mocap body ``target``) to ``(position_m, 0, height_m)``."""
        if not (_is_number(position_m) and math.isfinite(position_m)):
            raise ValueError(f"target position_m = {position_m!r}: must be a finite number (m)")
        body = self.model.ptr.body(TARGET_BODY)
        mocap = int(body.mocapid[0])
        if mocap < 0:
            raise ValueError(f"body {TARGET_BODY!r} is not a mocap body in this model")
        self.data.ptr.mocap_pos[mocap] = (float(position_m), 0.0, float(height_m))

    def target_position_m(self) -> float:
        body = self.model.ptr.body(TARGET_BODY)
        return float(self.data.ptr.mocap_pos[int(body.mocapid[0]), 0])

    def _surge_dof(self) -> int:
        return int(self.model.ptr.joint(SURGE_JOINT).dofadr[0])


def _one_gait(gait) -> np.ndarray:
    """One gait inside the gait bounds as ``(1, 4)`` (``ValueError`` naming field and bound)."""
    g = gait_mod.check_gaits(gait, name="gait")
    if g.shape[0] != 1:
        raise ValueError(f"gait: expected one gait (4,), got {g.shape[0]}")
    return g


_PHYSICS_TEMPLATES: dict[str, "UUVPhysics"] = {}  # scene file -> its compiled physics, never stepped


def load_physics(path) -> "UUVPhysics":
    """A fresh :class:`UUVPhysics` of the scene file ``path`` (model and data its own).

    The scene is parsed and compiled once per process (~25 ms); later calls copy that
    untouched template (``Physics.copy(share_model=False)``: ``mj_copyModel`` and
    ``mj_copyData``, ~5 ms), which gives the same model and data as a new parse. Each
    experiment run builds its plant, so the parse counted in every run's wall time.
    """
    key = str(Path(path).resolve())
    template = _PHYSICS_TEMPLATES.get(key)
    if template is None:
        template = _PHYSICS_TEMPLATES[key] = UUVPhysics.from_xml_path(key)
    return template.copy(share_model=False)


class UUVEnv:
    """Flapping-fin UUV in MuJoCo; :meth:`step` takes one gait and runs one cycle.

    See the module docstring for the action and observation tables, the plants and
    how a cycle maps to physics steps.

    Args:
      config: :class:`EnvConfig`.
      forward_model: for the ``surrogate`` plant, an object with
        ``thrust_history_n(gaits (n, 4)) -> (n, 50)`` N (``finsim.forward``).
      rng: ``np.random.Generator`` of the sensor noise (default: from ``config.seed``).
      motor: the motor model whose histories the fin servos follow.

    Raises:
      ValueError: bad configuration or forward model (before anything runs).
    """

    def __init__(self, config: EnvConfig = EnvConfig(), forward_model=None,
                 rng: np.random.Generator | None = None,
                 motor: motor_mod.MotorModel = motor_mod.DEFAULT_MOTOR):
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        if config.plant == "surrogate":
            if forward_model is None or not callable(getattr(forward_model, "thrust_history_n", None)):
                raise ValueError("plant 'surrogate' needs a forward_model with "
                                 "thrust_history_n(gaits) -> (n, 50) N; got "
                                 f"{type(forward_model).__name__}")
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.config = config
        self.forward_model = forward_model
        self.motor = motor
        self.rng = rng if rng is not None else np.random.default_rng(config.seed)
        self.sensor = PositionSensor(config.physics_dt_s, config.steps_per_sample,
                                     config.position_noise_m)
        self.physics = load_physics(scene_path(config.model))
        m = self.physics.model.ptr
        m.opt.timestep = config.physics_dt_s
        self._m, self._d = m, self.physics.data.ptr
        self._iv = int(m.joint(SURGE_JOINT).dofadr[0])
        self._iq = int(m.joint(SURGE_JOINT).qposadr[0])
        m.dof_damping[self._iv] *= config.drag_scale
        self._c2 = self.physics.hull_drag_quadratic_n_s2_m2() * config.drag_scale
        self._hull = int(m.body(HULL_BODY).id)
        self._key = int(m.key(NEUTRAL_KEY).id)
        qadr = [int(m.joint(j).qposadr[0]) for j in FIN_JOINTS]
        vadr = [int(m.joint(j).dofadr[0]) for j in FIN_JOINTS]
        if qadr != list(range(qadr[0], qadr[0] + 4)) or vadr != list(range(vadr[0], vadr[0] + 4)):
            raise ValueError(f"{scene_path(config.model)}: fin joints {FIN_JOINTS} must be "
                             "consecutive in qpos and qvel")
        self._fq = slice(qadr[0], qadr[0] + 4)
        self._fv = slice(vadr[0], vadr[0] + 4)
        acts = [int(m.actuator(a).id) for a in FIN_ACTUATORS + THRUST_ACTUATORS]
        if acts != list(range(6)) or m.nu != 6:
            raise ValueError(f"{scene_path(config.model)}: actuators must be {FIN_ACTUATORS + THRUST_ACTUATORS} "
                             "in this order")
        # Servo read-ahead tau = kv / kp per fin actuator, s (see module docstring).
        kp = m.actuator_gainprm[:4, 0]
        kv = -m.actuator_biasprm[:4, 2]
        self.servo_lead_s = np.asarray(kv / kp, dtype=float)  # (4,)
        if np.ptp(self.servo_lead_s) > 0.05 * np.mean(self.servo_lead_s):
            raise ValueError(f"{scene_path(config.model)}: fin servos' kv / kp = "
                             f"{np.round(self.servo_lead_s, 5)} s differ by more than 5 %; "
                             "the environment uses one read-ahead for all four")
        self._thrust_limit_n = float(np.min(np.abs(m.actuator_ctrlrange[4:6])))
        self._is_free = config.model != "surge"
        # Run cycles in the C kernel when it is built (bit-identical to the Python loops,
        # which stay for the free model's blade-element wrench, rotated per step); a
        # test sets this False to compare both paths.
        self.cycle_kernel = cycle_kernel_available()
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self, position_m: float | None = None) -> None:
        """Neutral keyframe, hull at ``position_m`` (default ``config.initial_position_m``), at rest."""
        x0 = self.config.initial_position_m if position_m is None else position_m
        if not (_is_number(x0) and math.isfinite(x0)):
            raise ValueError(f"reset position_m = {x0!r}: must be a finite number (m)")
        mujoco.mj_resetDataKeyframe(self._m, self._d, self._key)
        self._d.qpos[self._iq] = float(x0)
        mujoco.mj_forward(self._m, self._d)
        self.step_count = 0
        self._warnings = self.physics.warning_count()

    @property
    def time_s(self) -> float:
        """Simulated time since reset, s (``step_count * physics_dt_s``)."""
        return self.step_count * self.config.physics_dt_s

    @property
    def position_m(self) -> float:
        """True surge position, m."""
        return self.physics.hull_position_m()

    @property
    def velocity_m_s(self) -> float:
        """True surge velocity, m/s."""
        return self.physics.hull_velocity_m_s()

    def read_position_m(self) -> float:
        """One noisy position-sensor reading now, m (draws from ``rng``)."""
        return self.sensor.reading_m(self.position_m, self.rng)

    def surge_parameters(self) -> SurgeParameters:
        """Effective mass and drag coefficients as simulated (for estimators and checks)."""
        return SurgeParameters(self.physics.effective_surge_mass_kg(),
                               self.physics.hull_drag_linear_n_s_m(), self._c2)

    @property
    def scene_path(self) -> Path:
        return scene_path(self.config.model)

    def set_target_m(self, position_m: float) -> None:
        """Move the target marker for rendering (no effect on the dynamics)."""
        self.physics.set_target_m(position_m)

    # ------------------------------------------------------------------ cycle
    def fin_commands_rad(self, gait) -> np.ndarray:
        """Servo commands of one cycle of ``gait``: ``(n, 4)`` rad, with the read-ahead.

        Columns stroke_left, pitch_left, stroke_right, pitch_right; row ``k`` is the
        command at step ``k`` (the history at time ``k dt + tau``).
        """
        return self._fin_commands(_one_gait(gait))

    def _fin_commands(self, g: np.ndarray) -> np.ndarray:
        """:meth:`fin_commands_rad` of an already validated ``(1, 4)`` gait."""
        pos, sign = gait_mod.fold(g)
        n = self.config.steps_per_cycle(g[0, 2])
        period_s = n * self.config.physics_dt_s
        # One read-ahead for all four servos: their kv / kp agree within 5 % (checked in
        # __init__; equal by design: equal critical damping and bandwidth, models/mjcf/README.md).
        tau = float(np.mean(self.servo_lead_s))
        stroke_deg, pitch_deg = self.motor.angles_deg(pos, samples_per_cycle=n, start_cycle=tau / period_s)
        stroke = np.radians(stroke_deg[0])
        pitch = sign[0] * np.radians(pitch_deg[0])  # reverse gait: fin turned about pitch axis
        out = np.stack([stroke, pitch, stroke, pitch], axis=1)
        return out

    def step(self, gait) -> CycleObservation:
        """Run one flapping cycle of ``gait`` ``(4,)``; returns the cycle's observation.

        Raises:
          ValueError: the gait is outside the gait bounds, or a surrogate thrust sample
            exceeds the thrust actuators' range.
          PhysicsDivergedError: non-finite state or a MuJoCo warning during the cycle.
        """
        cfg = self.config
        g = _one_gait(gait)
        fins = self._fin_commands(g)  # (n, 4)
        n = fins.shape[0]
        table = np.zeros((n, 6))
        table[:, :4] = fins
        if cfg.plant == "surrogate":
            hist = np.asarray(self.forward_model.thrust_history_n(g), dtype=float)
            if hist.ndim != 2 or hist.shape[0] != 1 or hist.shape[1] < 1:
                raise ValueError(f"forward_model.thrust_history_n returned shape {hist.shape}; "
                                 "expected (1, m) N")
            h = hist[0]
            if not np.all(np.isfinite(h)):
                raise ValueError("forward_model.thrust_history_n returned non-finite thrust")
            thrust = thrust_at_steps_n(h, n)  # (n,) N
            if np.max(np.abs(thrust)) / 2 > self._thrust_limit_n:
                raise ValueError(f"surrogate thrust {np.max(np.abs(thrust)):.3g} N exceeds the "
                                 f"thrust sites' range (2 x {self._thrust_limit_n:g} N)")
            table[:, 4] = table[:, 5] = thrust / 2
            fin_hist = self._run(table, wrench=None)
        else:
            thrust, wrench = self._blade_element_loads(table)
            fin_hist = self._run(table, wrench=wrench)
        self._check()
        return self._observe(n, thrust, fin_hist)

    def _run(self, table: np.ndarray, wrench: np.ndarray | None):
        """Step the physics over ``table`` (``(n, 6)`` ctrl); returns the fin history or None.

        ``wrench`` ``(n, 6)``: hull-frame force and moment applied to the hull per step.
        With the cycle kernel built (:func:`cycle_kernel_available`) the loop runs in C,
        statement for statement the Python loop below (bit-identical); the Python loop
        stays for the free model's blade-element wrench (rotated to world per step) and
        for installs without a C compiler. It touches only preallocated arrays.
        """
        m, d = self._m, self._d
        ctrl, qvel, qpos = d.ctrl, d.qvel, d.qpos
        qfrc, xfrc = d.qfrc_applied, d.xfrc_applied
        iv, c2, hull = self._iv, self._c2, self._hull
        n = table.shape[0]
        record = self.config.record_fin_history
        fin_hist = np.empty((n, 4)) if record else None
        self._pos_hist = pos = np.empty(n)
        fq = self._fq
        free = self._is_free
        if self.cycle_kernel and not (free and wrench is not None):
            tab = np.ascontiguousarray(table, dtype=float)
            wr = None if wrench is None else np.ascontiguousarray(wrench, dtype=float)
            fin_buf = fin_hist if record else np.empty(0)
            kernel().run_cycle(mj_step_address(), m._address, d._address, ctrl.ctypes.data,
                             qpos.ctypes.data, qvel.ctypes.data, qfrc.ctypes.data, xfrc.ctypes.data,
                             tab, tab if wr is None else wr, pos, fin_buf, n, m.nu, iv, self._iq,
                             hull, float(c2), fq.start, wr is not None, bool(record))
            qfrc[iv] = 0.0
            xfrc[hull] = 0.0
            self.step_count += n
            return fin_hist
        step = mujoco.mj_step
        for k in range(n):
            ctrl[:] = table[k]
            v = qvel[iv]
            qfrc[iv] = -c2 * v * abs(v)
            if wrench is not None:
                if free:
                    rot = d.xmat[hull].reshape(3, 3)
                    xfrc[hull, :3] = rot @ wrench[k, :3]
                    xfrc[hull, 3:] = rot @ wrench[k, 3:]
                else:
                    xfrc[hull] = wrench[k]
            step(m, d)
            pos[k] = qpos[self._iq]
            if record:
                fin_hist[k] = qpos[fq]
        qfrc[iv] = 0.0
        xfrc[hull] = 0.0
        self.step_count += n
        return fin_hist

    def _blade_element_loads(self, table: np.ndarray):
        """First pass: the fins' kinematics over the cycle; returns thrust (n,), wrench (n, 6)."""
        from finsim import hydro

        m, d = self._m, self._d
        n = table.shape[0]
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        ctrl, qpos, qvel = d.ctrl, d.qpos, d.qvel
        fq, fv = self._fq, self._fv
        q = np.empty((n, 4))
        qd = np.empty((n, 4))
        qdd = np.empty((n, 4))
        qd_end = np.empty(4)
        if self.cycle_kernel:
            kernel().run_record(mj_step_address(), m._address, d._address, ctrl.ctypes.data,
                              qpos.ctypes.data, qvel.ctypes.data, np.ascontiguousarray(table, dtype=float),
                              q, qd, n, m.nu, fq.start, fv.start)
        else:
            step = mujoco.mj_step
            for k in range(n):
                ctrl[:] = table[k]
                q[k] = qpos[fq]
                qd[k] = qvel[fv]
                step(m, d)
        qd_end[:] = qvel[fv]
        # Realised acceleration over step k, (qvel_{k+1} - qvel_k) / dt: with the implicit
        # servo damping MuJoCo's qacc is not the velocity change of the step, and only
        # the realised one keeps the added-mass force's cycle mean at zero.
        qdd[:-1] = np.diff(qd, axis=0)
        qdd[-1] = qd_end - qd[-1]
        qdd /= m.opt.timestep
        self._check(where="blade-element first pass")
        mujoco.mj_setState(m, d, state, spec)
        mujoco.mj_forward(m, d)
        # Mirror fins: the model takes one fin's kinematics for both; mean of left and right.
        stroke = 0.5 * (q[:, 0] + q[:, 2])
        pitch = 0.5 * (q[:, 1] + q[:, 3])
        loads = hydro.fin_loads(stroke, pitch, 0.5 * (qd[:, 0] + qd[:, 2]), 0.5 * (qd[:, 1] + qd[:, 3]),
                                0.5 * (qdd[:, 0] + qdd[:, 2]), 0.5 * (qdd[:, 1] + qdd[:, 3]))
        wrench = np.concatenate([loads.force_n, loads.moment_nm], axis=1)  # (n, 6) hull frame
        return loads.force_n[:, 0].copy(), wrench

    def _check(self, where: str = "cycle") -> None:
        d = self._d
        warnings = self.physics.warning_count()
        if warnings != self._warnings:
            names = [mujoco.mjtWarning(i).name for i, w in enumerate(d.warning) if w.number > 0]
            self._warnings = warnings
            raise PhysicsDivergedError(f"MuJoCo warning during the {where} at t = {d.time:.4f} s: "
                                       f"{names}")
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise PhysicsDivergedError(f"non-finite state after the {where} at t = {d.time:.4f} s")

    def _observe(self, n: int, thrust: np.ndarray, fin_hist) -> CycleObservation:
        cfg = self.config
        k0 = self.step_count - n
        hit = self.sensor.sample_mask(k0, n)
        times = self.sensor.sample_times_s(k0, hit)
        true_samples = self._pos_hist[hit]
        # k sample draws, then one each for the end-of-cycle position and velocity
        noise = self.rng.standard_normal(true_samples.size + 2)
        x, v = self.position_m, self.velocity_m_s
        return CycleObservation(
            time_s=self.time_s,
            position_m=x + cfg.position_noise_m * float(noise[-2]),
            velocity_m_s=v + cfg.velocity_noise_m_s * float(noise[-1]),
            true_position_m=x, true_velocity_m_s=v,
            sample_times_s=times,
            sample_positions_m=self.sensor.readings_m(true_samples, noise[:-2]),
            thrust_applied_n=float(np.mean(thrust)),
            thrust_history_n=np.asarray(thrust, dtype=float).copy(),
            fin_angles_rad=self.physics.fin_angles_rad(),
            n_physics_steps=n,
            cycle_duration_s=n * cfg.physics_dt_s,
            fin_history_rad=fin_hist,
        )
