"""Training sets for the forward models, built from virtual (or real) tank data.

Step of the data flow: tank data -> **datasets** -> surrogate training.

A tank data object (:class:`finsim.tank.TankData`, or anything with the same fields)
has ``gaits`` ``(n_gaits, 4)`` and ``stroke_deg``, ``pitch_deg``, ``thrust_n`` each
``(n_gaits, n_cycles, 50)``: the measured angle and thrust histories of every cycle,
sampled at phases ``j / 50``.

Choices (the paper is silent; see ``docs/surrogate.md``):
  * LSTM input histories (``inputs``):

    - ``"tank"`` (default): the tank's measured (noisy) angle histories, each cycle one
      sample with its own thrust history (5 samples per gait).
    - ``"motor"``: the motor model's histories (:data:`finsim.motor.DEFAULT_MOTOR`),
      as the paper did ("the input stroke and pitch time histories for LSTM training
      and evaluation were generated based on the motor dynamics"), with the
      cycle-mean thrust history as the target (one sample per gait; with identical
      inputs for the 5 cycles this has the same expected gradient as 5 samples).

    At inference the histories always come from the motor model. On the default
    virtual tank (seed 0, same settings otherwise) ``"tank"`` interpolated better:
    holdout error 0.0247 N against 0.0308 N for ``"motor"`` (``docs/surrogate.md``);
    the measurement noise acts as input augmentation and there are 5x more steps.
  * z-scores use the training gaits only; a feature with zero spread (possible in a
    tiny test set) keeps a standard deviation of 1 so the transform stays defined.
  * targets are z-scored as well (one scale for both models' learning rates).
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Final

import numpy as np

from finsim import gait as gait_mod
from finsim.forward import HISTORY_SAMPLES
from finsim.motor import DEFAULT_MOTOR, MotorModel

INPUT_SOURCES: Final = ("motor", "tank")

# The paper's holdout experiment (Forward Model Performance): every gait with any of
# these values is held out. (column index, value, label)
HOLDOUT_RULES: Final = (
    (2, 1.25, "flap_freq_hz = 1.25"),
    (3, 0.0, "offset_cycles = 0"),
    (0, 25.0, "stroke_amp_deg = 25"),
    (1, 25.0, "pitch_amp_deg = 25"),
)
_MATCH_TOL: Final = 1e-9


SURROGATE_FIELDS: Final = ("gaits", "stroke_deg", "pitch_deg", "thrust_n")


def tank_hash(tank) -> str:
    """sha256 hex digest of the arrays the surrogates learn from.

    Covers ``gaits``, ``stroke_deg``, ``pitch_deg`` and ``thrust_n`` (names, shapes and
    little-endian float64 bytes), not the tank's other fields: a change in, say,
    ``power_w`` or the metadata leaves a checkpoint's data hash valid, because the
    model never saw them. (The tank's own ``sha256()`` covers all arrays; checkpoints
    store it as ``data.tank_sha256`` for information.)
    """
    h = hashlib.sha256(b"finsim-surrogate-data-v1")
    for name in SURROGATE_FIELDS:
        a = np.ascontiguousarray(np.asarray(getattr(tank, name), dtype="<f8"))
        h.update(f"{name}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def full_tank_hash(tank) -> str | None:
    """The tank object's own hash (its ``sha256()``), or None without one."""
    own = getattr(tank, "sha256", None)
    return str(own()) if callable(own) else None


def check_tank(tank) -> None:
    """Check the fields and shapes the surrogates need.

    Raises:
      ValueError: naming the missing field or the shape that is wrong.
    """
    for name in ("gaits", "stroke_deg", "pitch_deg", "thrust_n"):
        if not hasattr(tank, name):
            raise ValueError(f"tank data: missing field {name!r}")
    g = gait_mod.as_gaits(tank.gaits, "tank data gaits")
    for name in ("stroke_deg", "pitch_deg", "thrust_n"):
        a = np.asarray(getattr(tank, name))
        if a.ndim != 3 or a.shape[0] != len(g) or a.shape[2] != HISTORY_SAMPLES:
            raise ValueError(f"tank data {name}: expected shape ({len(g)}, n_cycles, "
                             f"{HISTORY_SAMPLES}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"tank data {name}: contains non-finite values")


def mean_thrust_n(tank) -> np.ndarray:
    """Measured average thrust of each gait over all its cycles, N, ``(n_gaits,)``."""
    return np.asarray(tank.thrust_n, dtype=float).mean(axis=(1, 2))


def holdout_masks(gaits) -> dict[str, np.ndarray]:
    """The paper's holdout subsets: label -> boolean ``(n,)``, plus ``"all held out"``."""
    g = gait_mod.as_gaits(gaits)
    out = {label: np.abs(g[:, col] - value) < _MATCH_TOL for col, value, label in HOLDOUT_RULES}
    out["all held out"] = np.any(np.stack(list(out.values())), axis=0)
    return out


def holdout_mask(gaits) -> np.ndarray:
    """Boolean ``(n,)``: the gait is in the paper's holdout set."""
    return holdout_masks(gaits)["all held out"]


@dataclasses.dataclass(frozen=True)
class ZScore:
    """Per-feature z-score ``z = (x - mean) / std`` of inputs and of the target."""

    input_mean: np.ndarray  # (n_features,), feature units (deg, Hz, cycles)
    input_std: np.ndarray  # (n_features,), same units, > 0
    target_mean: float  # N
    target_std: float  # N, > 0

    @classmethod
    def fit(cls, x: np.ndarray, y: np.ndarray) -> "ZScore":
        """Statistics of inputs ``x`` ``(..., n_features)`` and targets ``y`` (any shape)."""
        x = np.asarray(x, float).reshape(-1, np.shape(x)[-1])
        y = np.asarray(y, float)
        sd = x.std(axis=0)
        ysd = float(y.std())
        return cls(x.mean(axis=0), np.where(sd > 0, sd, 1.0), float(y.mean()), ysd if ysd > 0 else 1.0)

    def inputs(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, float) - self.input_mean) / self.input_std

    def targets(self, y: np.ndarray) -> np.ndarray:
        return (np.asarray(y, float) - self.target_mean) / self.target_std

    def thrust_n(self, z: np.ndarray) -> np.ndarray:
        """Back from z-score units to newtons."""
        return np.asarray(z, float) * self.target_std + self.target_mean

    def to_dict(self) -> dict:
        import torch

        return {"input_mean": torch.tensor(self.input_mean, dtype=torch.float64),
                "input_std": torch.tensor(self.input_std, dtype=torch.float64),
                "target_mean": float(self.target_mean), "target_std": float(self.target_std)}

    @classmethod
    def from_dict(cls, d: dict, n_features: int) -> "ZScore":
        """Rebuild from a checkpoint's ``normalisation`` dict.

        Raises:
          ValueError: a missing key, a wrong length or a non-positive std (named).
        """
        for key in ("input_mean", "input_std", "target_mean", "target_std"):
            if key not in d:
                raise ValueError(f"normalisation: missing key {key!r}")
        arrays = {}
        for key in ("input_mean", "input_std"):
            try:
                arrays[key] = np.asarray(d[key], dtype=float).reshape(-1)
            except (TypeError, ValueError, OverflowError):
                raise ValueError(f"normalisation.{key} = {d[key]!r}: expected {n_features} finite "
                                 "numbers") from None
        mean, std = arrays["input_mean"], arrays["input_std"]
        for key, a in (("input_mean", mean), ("input_std", std)):
            if a.shape != (n_features,) or not np.all(np.isfinite(a)):
                raise ValueError(f"normalisation.{key}: expected {n_features} finite values, got {a}")
        target = {}
        for key in ("target_mean", "target_std"):
            try:
                if isinstance(d[key], (bool, str, bytes)):
                    raise TypeError(key)
                target[key] = float(d[key])
            except (TypeError, ValueError, OverflowError):
                raise ValueError(f"normalisation.{key} = {d[key]!r}: not a number") from None
            if not np.isfinite(target[key]):
                raise ValueError(f"normalisation.{key} = {target[key]}: must be finite")
        tsd = target["target_std"]
        if np.any(std <= 0) or not tsd > 0:
            raise ValueError(f"normalisation: standard deviations must be > 0, got input_std = {std}, "
                             f"target_std = {tsd}")
        return cls(mean, std, target["target_mean"], tsd)


def lstm_features(gaits, stroke_deg, pitch_deg) -> np.ndarray:
    """Raw per-step LSTM features ``(n, steps, 6)``: the 4 static kinematics, stroke, pitch."""
    g = gait_mod.as_gaits(gaits)
    s = np.asarray(stroke_deg, float)
    p = np.asarray(pitch_deg, float)
    static = np.broadcast_to(g[:, None, :], (len(g), s.shape[1], 4))
    return np.concatenate([static, s[..., None], p[..., None]], axis=2)


def motor_angles_deg(gaits, motor: MotorModel = DEFAULT_MOTOR) -> tuple[np.ndarray, np.ndarray]:
    """Stroke and pitch histories ``(n, 50)`` deg from the motor model (the inference inputs)."""
    h = motor.histories(gaits, samples_per_cycle=HISTORY_SAMPLES)
    return h.stroke_deg, h.pitch_deg


def lstm_dataset(tank, index=None, inputs: str = "tank",
                 motor: MotorModel = DEFAULT_MOTOR) -> tuple[np.ndarray, np.ndarray]:
    """Raw LSTM samples of the gaits ``index`` (default all).

    Returns:
      ``(x, y)``: features ``(m, 50, 6)`` and thrust histories ``(m, 50)`` N, with
      ``m = len(index)`` for ``inputs="motor"`` (cycle-mean target) or
      ``len(index) * n_cycles`` for ``inputs="tank"`` (one sample per cycle).

    Raises:
      ValueError: ``inputs`` not in ``INPUT_SOURCES``.
    """
    if inputs not in INPUT_SOURCES:
        raise ValueError(f"inputs = {inputs!r}: must be one of {INPUT_SOURCES}")
    idx = np.arange(len(tank.gaits)) if index is None else np.asarray(index)
    g = np.asarray(tank.gaits, float)[idx]
    thrust = np.asarray(tank.thrust_n, float)[idx]  # (m, cycles, 50)
    if inputs == "motor":
        s, p = motor_angles_deg(g, motor)
        return lstm_features(g, s, p), thrust.mean(axis=1)
    n_cycles = thrust.shape[1]
    s = np.asarray(tank.stroke_deg, float)[idx].reshape(-1, HISTORY_SAMPLES)
    p = np.asarray(tank.pitch_deg, float)[idx].reshape(-1, HISTORY_SAMPLES)
    return lstm_features(np.repeat(g, n_cycles, axis=0), s, p), thrust.reshape(-1, HISTORY_SAMPLES)


def dnn_dataset(tank, index=None) -> tuple[np.ndarray, np.ndarray]:
    """Raw DNN samples: static kinematics ``(m, 4)`` and mean thrust ``(m,)`` N."""
    idx = np.arange(len(tank.gaits)) if index is None else np.asarray(index)
    return np.asarray(tank.gaits, float)[idx], mean_thrust_n(tank)[idx]


@dataclasses.dataclass(frozen=True)
class SyntheticTank:
    """A small TankData-like object for tests and examples (not physics).

    Same fields as :class:`finsim.tank.TankData` that the surrogates use; thrust is
    the made-up smooth law of :func:`synthetic_tank`.
    """

    gaits: np.ndarray  # (n_gaits, 4)
    stroke_deg: np.ndarray  # (n_gaits, n_cycles, 50)
    pitch_deg: np.ndarray  # (n_gaits, n_cycles, 50)
    thrust_n: np.ndarray  # (n_gaits, n_cycles, 50)


def synthetic_tank(gaits, n_cycles: int = 2, noise_n: float = 0.005,
                   rng: np.random.Generator | None = None) -> SyntheticTank:
    """Synthetic tank data over ``gaits`` ``(n, 4)`` (positive half).

    Angles are the motor model's histories (plus 0.2 deg noise on the measured
    copies); thrust is ``-1e-4 N s / deg^2 * stroke_rate_deg_s * pitch_deg`` plus
    Gaussian noise of ``noise_n`` N: positive when the pitch opposes the stroke rate,
    as in :mod:`finsim.motor`'s convention.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    g = gait_mod.as_gaits(gaits)
    h = DEFAULT_MOTOR.histories(g, samples_per_cycle=HISTORY_SAMPLES)
    thrust = -1e-4 * h.stroke_rate_deg_s * h.pitch_deg  # (n, 50)
    shape = (len(g), n_cycles, HISTORY_SAMPLES)

    def rep(a):
        return np.broadcast_to(a[:, None, :], shape)

    return SyntheticTank(
        gaits=g,
        stroke_deg=rep(h.stroke_deg) + 0.2 * rng.standard_normal(shape),
        pitch_deg=rep(h.pitch_deg) + 0.2 * rng.standard_normal(shape),
        thrust_n=rep(thrust) + noise_n * rng.standard_normal(shape),
    )
