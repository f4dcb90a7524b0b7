"""Target positions of the closed-loop experiment.

Step of the data flow: the experiment's input, before the loop (target -> PID).

The paper runs "100 random targets in 0..10 m", 15 flapping cycles each, and says the
experiment "uses small positional changes to simulate the start and stop conditions".
Two readings are offered (``ClosedLoopConfig.target_mode``):

* ``"walk"`` (default, finsim's reading of "small positional changes"): a bounded
  random walk. The walk starts at the vehicle's start position; each step has a size
  drawn uniformly in ``[step_min_m, step_max_m]`` and a random sign; a step that would
  leave ``[low_m, high_m]`` is taken in the other direction, so every step size stays
  exactly as drawn and every target lies in the range.
* ``"uniform"``: independent targets uniform in ``[low_m, high_m]`` (finsim's earlier
  reading; mean jump one third of the range, 3.3 m for 0..10 m).

Why the walk's default bound of 1 m (``docs/results.md`` has the arithmetic in full):
the MuJoCo vehicle's effective surge mass is m = 7.73 kg (hull, fins, added mass) and
its drag ``0.05 v + 1.767 v|v|`` N; at the paper's thrust limit F = 1.2 N the terminal
speed is 0.81 m/s. A rest-to-rest move of d metres at +-F (full thrust, then full
reverse thrust) takes at least 5.1 s for d = 1 m and 7.2 s for d = 2 m (numerically,
with the drag; ``2 sqrt(d m / F)`` without it, the same to 1 %). 15 cycles last 7.5 s
at 2 Hz and 10 s at 1.5 Hz (the frequencies of the strong gaits), and a PID that
requests one thrust per cycle needs some of that to settle: a 1 m step can be finished
and held within a target's 15 cycles, a 2 m step only just, and the 3.3 m mean jump of
independent targets cannot. The lower bound of 0.25 m keeps every target a real start
and stop (2.5 s at the limit).
"""

from __future__ import annotations

from typing import Final

import numpy as np

TARGET_MODES: Final = ("walk", "uniform")


def random_targets_m(rng: np.random.Generator, n_targets: int, low_m: float, high_m: float,
                     mode: str = "walk", start_m: float = 0.0, step_min_m: float = 0.25,
                     step_max_m: float = 1.0) -> np.ndarray:
    """Target positions, m, shape ``(n_targets,)``.

    Args:
      rng: the generator (same state, same targets).
      n_targets: number of targets, >= 1.
      low_m, high_m: the range, m; ``high_m - low_m >= 2 step_max_m`` for ``"walk"``
        (so that the other direction of a step is always inside).
      mode: ``"walk"`` or ``"uniform"`` (module docstring).
      start_m: start of the walk (the vehicle's start position), m, inside the range.
      step_min_m, step_max_m: bounds of a walk step's size, m, ``0 <= min <= max``.

    Raises:
      ValueError: naming the argument, its value and what is allowed.
    """
    if mode not in TARGET_MODES:
        raise ValueError(f"target_mode = {mode!r}: unknown; choose from {list(TARGET_MODES)}")
    if not low_m <= high_m:
        raise ValueError(f"target range [{low_m}, {high_m}] m: low must be <= high")
    if mode == "uniform":
        return rng.uniform(low_m, high_m, n_targets)
    if not 0.0 <= step_min_m <= step_max_m:
        raise ValueError(f"target steps [{step_min_m}, {step_max_m}] m: need 0 <= min <= max")
    if high_m - low_m < 2.0 * step_max_m:
        raise ValueError(f"target range [{low_m}, {high_m}] m is narrower than twice "
                         f"target_step_max_m = {step_max_m} m; a walk step could leave it")
    if not low_m <= start_m <= high_m:
        raise ValueError(f"walk start {start_m} m is outside the target range [{low_m}, {high_m}] m")
    size = rng.uniform(step_min_m, step_max_m, n_targets)
    sign = np.where(rng.random(n_targets) < 0.5, -1.0, 1.0)
    out = np.empty(n_targets)
    x = float(start_m)
    for i in range(n_targets):
        step = sign[i] * size[i]
        if not low_m <= x + step <= high_m:
            step = -step
        x += step
        out[i] = x
    return out
