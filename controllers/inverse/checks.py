"""The checks of an inverse search's inputs, and the error a broken forward model raises.

Step of the data flow: thrust request -> **inverse model** (the Objective's validation,
:mod:`finsim.controllers.inverse.loss`). Each check names the field, its value and what is
allowed (``ValueError``); the command line reports those as user errors, exit 2.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np

from finsim import gait as gait_mod

REVERSAL_PRICINGS: Final = ("motor", "free-turn")  # how L_k prices a change of thrust sign
MAX_TARGET_N: Final = 5.0  # |target| above this is a ValueError (LSTM range is ~1.3 N)


class ForwardModelError(ValueError):
    """A forward model returned a non-finite thrust or power inside an inverse search.

    Raised by :class:`Objective` where the model's outputs arrive, naming the model's type
    and the first gaits whose outputs were NaN or infinite, so a searcher never ranks NaN
    losses silently and never blames the gait. A ``ValueError``: the command line reports
    it as a user error (a broken checkpoint or model factory), exit 2.
    """


def non_finite_error(forward_model, name: str, gaits: np.ndarray, out: np.ndarray,
                     where: str = "") -> ForwardModelError:
    """The :class:`ForwardModelError` for non-finite outputs ``out`` ``(k,)`` of ``gaits`` ``(k, 4)``.

    Names the model's type and method ``name``, how many of the ``k`` values are NaN or
    infinite, ``where`` they were asked (e.g. ``" of the thrust map"``) and the first three
    gaits with their values.
    """
    bad = np.flatnonzero(~np.isfinite(out))
    shown = "; ".join(f"{np.array2string(gaits[i], precision=4)} -> {out[i]}" for i in bad[:3])
    return ForwardModelError(
        f"forward model {type(forward_model).__name__}.{name} returned {len(bad)} non-finite "
        f"value(s) for {len(out)} gait(s){where} ({', '.join(gait_mod.COLUMNS)}): "
        f"{shown}{' ...' if len(bad) > 3 else ''}")


def check_target(target_thrust_n) -> float:
    """Validate a thrust request; returns it as float.

    Raises:
      ValueError: not a finite number, or ``|target| > MAX_TARGET_N``.
    """
    if isinstance(target_thrust_n, (bool, np.bool_, str, bytes)):
        raise ValueError(f"target_thrust_n = {target_thrust_n!r} is not a number; expected a thrust in N")
    try:
        t = float(target_thrust_n)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"target_thrust_n = {target_thrust_n!r} is not a number") from exc
    if not math.isfinite(t):
        raise ValueError(f"target_thrust_n = {t} is not finite; expected a thrust in N")
    if abs(t) > MAX_TARGET_N:
        raise ValueError(
            f"target_thrust_n = {t:g} N is out of range; allowed |T| <= {MAX_TARGET_N:g} N"
        )
    return t


def check_choice(value, choices, name: str) -> str:
    """Validate ``value`` as one of ``choices`` (a tuple of str); returns it.

    Raises:
      ValueError: naming ``name``, the value and the choices.
    """
    if value not in choices:
        raise ValueError(f"{name} = {value!r}: unknown; choose from {list(choices)}")
    return value


def check_reversal(reversal, name: str = "reversal") -> str:
    """Validate a reversal pricing (``REVERSAL_PRICINGS``); returns it (``ValueError`` if not)."""
    return check_choice(reversal, REVERSAL_PRICINGS, name)


def check_weights(w_t, w_k, w_e) -> tuple[float, float, float]:
    """Validate the loss weights (finite, >= 0, not all zero).

    Raises:
      ValueError: naming the weight and its value.
    """
    out = []
    for name, w in (("w_t", w_t), ("w_k", w_k), ("w_e", w_e)):
        if isinstance(w, (bool, np.bool_, str, bytes)):
            raise ValueError(f"{name} = {w!r} is not a number")
        try:
            v = float(w)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} = {w!r} is not a number") from exc
        if not math.isfinite(v) or v < 0.0:
            raise ValueError(f"{name} = {v} is not allowed; weights must be finite and >= 0")
        out.append(v)
    if sum(out) == 0.0:
        raise ValueError("w_t, w_k and w_e are all 0; at least one weight must be > 0")
    return out[0], out[1], out[2]


def check_current_gait(current_gait) -> np.ndarray:
    """Validate the current gait: one finite ``(4,)`` row of either half; returns ``(4,)``.

    Raises:
      ValueError: wrong shape, non-finite entry, or amplitudes of opposite signs.
    """
    if type(current_gait) is np.ndarray and current_gait.shape == (4,) and current_gait.dtype == np.float64:
        s, p, f, o = current_gait.tolist()  # the common case, checked in floats (same outcome)
        if (math.isfinite(s + p + f + o) and f > 0.0
                and not ((s < 0 or p < 0) and (s > 0 or p > 0))):
            return current_gait.copy()
    g = gait_mod.as_gaits(current_gait, name="current_gait")
    if g.shape[0] != 1:
        raise ValueError(f"current_gait: expected one gait of shape (4,), got {g.shape[0]} gaits")
    if g[0, 2] <= 0.0:
        raise ValueError(f"current_gait: flap_freq_hz = {g[0, 2]:g} Hz must be > 0")
    gait_mod.thrust_sign(g)  # raises on mixed-sign amplitudes
    return g[0].copy()


def has_power(forward_model) -> bool:
    """Whether ``forward_model`` predicts power (``mean_power_w``, and ``has_power`` if given)."""
    if not callable(getattr(forward_model, "mean_power_w", None)):
        return False
    return bool(getattr(forward_model, "has_power", True))
