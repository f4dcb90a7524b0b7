"""Tracking metrics of a closed-loop run: how well the vehicle reached and held its targets.

Step of the data flow: after the loop (rows -> report).

Definitions (finsim's; the paper reports losses, not tracking errors):

* **final-cycle error** of a target: ``|target - position|`` at the start of the last of
  its cycles (the last decision the loop makes for it), m;
* **hold error** of a target: the mean of ``|target - position|`` over its last five
  cycles (all of them when there are fewer), m;
* **stall**: a cycle whose request is large, ``|T_request| >= 0.6 N``, answered by a
  gait whose predicted thrust is small, ``|T_pred| < 0.1 N`` (a searcher that does not
  leave a weak gait); the stall fraction is the share of all cycles that stall;
* **unanswered**: a large request answered by less than 0.1 N *in its direction*
  (``sign(T_request) T_pred < 0.1 N``): the stalls plus the answers of the wrong sign (a
  searcher that keeps a forward gait while the PID asks to brake).

The report quotes the median and the 90th percentile over targets.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Final

import numpy as np

STALL_REQUEST_N: Final = 0.6  # a request at least this large ...
STALL_THRUST_N: Final = 0.1  # ... answered by a predicted thrust below this is a stall
HOLD_CYCLES: Final = 5  # cycles at the end of a target over which the hold error is taken


@dataclasses.dataclass(frozen=True)
class Tracking:
    """Tracking metrics of one run; errors in m, the stall fraction in [0, 1]."""

    final_error_median_m: float
    final_error_p90_m: float
    hold_error_median_m: float
    hold_error_p90_m: float
    stall_fraction: float
    unanswered_fraction: float


def tracking(target_m, position_m, thrust_request_n, thrust_pred_n,
             cycles_per_target: int) -> Tracking:
    """Tracking metrics from a run's per-cycle columns (each ``(n_cycles,)``).

    ``n_cycles`` must be a whole number of targets; an empty run gives NaNs.

    Raises:
      ValueError: columns of different lengths, or not a whole number of targets.
    """
    cols = [np.asarray(c, dtype=float).reshape(-1)
            for c in (target_m, position_m, thrust_request_n, thrust_pred_n)]
    n = len(cols[0])
    if any(len(c) != n for c in cols):
        raise ValueError(f"tracking: columns of different lengths {[len(c) for c in cols]}")
    c = int(cycles_per_target)
    if c < 1 or n % c:
        raise ValueError(f"tracking: {n} cycles are not a whole number of targets of {c} cycles")
    if n == 0:
        nan = math.nan
        return Tracking(nan, nan, nan, nan, nan, nan)
    err = np.abs(cols[0] - cols[1]).reshape(-1, c)  # (targets, cycles)
    final = err[:, -1]
    hold = err[:, -min(HOLD_CYCLES, c):].mean(axis=1)
    big = np.abs(cols[2]) >= STALL_REQUEST_N
    stall = big & (np.abs(cols[3]) < STALL_THRUST_N)
    unanswered = big & (np.sign(cols[2]) * cols[3] < STALL_THRUST_N)
    return Tracking(
        final_error_median_m=float(np.median(final)),
        final_error_p90_m=float(np.percentile(final, 90)),
        hold_error_median_m=float(np.median(hold)),
        hold_error_p90_m=float(np.percentile(hold, 90)),
        stall_fraction=float(np.mean(stall)),
        unanswered_fraction=float(np.mean(unanswered)),
    )
