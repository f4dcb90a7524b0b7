"""Tune the default PID gains on the point-mass plant with an ideal thrust actuator.

Not part of the data flow: a design script. The actuator is ideal (the gait's thrust
equals the request exactly, at a fixed 1.5 Hz), so the gains are tuned for the
vehicle's dynamics (mass + added mass, drag, sensor noise through the Kalman filter)
rather than for one searcher. Score of a gain triple over the 100-target, 15-cycle
experiment: mean |target - position| over the last 5 cycles of each target (the
"hold error", m) plus 0.5 x the mean overshoot beyond the target (m).

    .venv/bin/python scripts/tune_pid.py [N_TARGETS]   # grid (30 targets), prints the best ten
"""

from __future__ import annotations

import dataclasses
import itertools
import sys

import numpy as np

from finsim.controllers.pid import PIDConfig
from finsim import experiment as cl

FREQ_HZ = 1.5


class IdealForwardModel:
    """Thrust depends on the stroke amplitude only: T = sign * 1.3 N * s / 52 deg."""

    def mean_thrust_n(self, gaits):
        g = np.atleast_2d(np.asarray(gaits, dtype=float))
        return 1.3 * g[:, 0] / 52.0


@dataclasses.dataclass(frozen=True)
class _Result:
    gait: np.ndarray
    thrust_n: float
    thrust_loss_n: float
    kinematic_loss: float
    loss: float
    n_evals: int = 1


class IdealSearcher:
    """Exact inverse of :class:`IdealForwardModel`: the request is met exactly."""

    def search(self, target_thrust_n, current_gait, w_t, w_k, w_e=0.0, rng=None):
        s = 52.0 * float(target_thrust_n) / 1.3
        p = float(np.sign(s)) * min(abs(s), 30.0)
        g = np.array([s, p, FREQ_HZ, 0.0])
        return _Result(gait=g, thrust_n=float(target_thrust_n), thrust_loss_n=0.0,
                       kinematic_loss=0.0, loss=0.0)


def score(config: cl.ClosedLoopConfig) -> tuple[float, float, float]:
    rows = list(cl.iter_closed_loop(config, "gps", 1.0, forward_model=IdealForwardModel(),
                                    searcher_obj=IdealSearcher()))
    n = config.cycles_per_target
    hold, over = [], []
    for t in range(config.n_targets):
        block = rows[t * n:(t + 1) * n]
        target = block[0]["target_m"]
        start = block[0]["position_m"]
        hold += [abs(r["target_m"] - r["position_m"]) for r in block[-5:]]
        sign = np.sign(target - start)
        over.append(max(0.0, max(sign * (r["position_m"] - target) for r in block)))
    h, o = float(np.mean(hold)), float(np.mean(over))
    return h + 0.5 * o, h, o


def main() -> int:
    n_targets = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    base = cl.ClosedLoopConfig(plant="point-mass", searchers=("gps",), weights=(1.0,),
                               n_targets=n_targets,
                               initial_gait=(0.0, 0.0, FREQ_HZ, 0.0))
    results = []
    grid = list(itertools.product([1.0, 2.0, 3.0, 5.0], [0.0, 0.02, 0.1], [3.0, 6.0, 12.0]))
    for kp, ki, kd in grid:
        cfg = dataclasses.replace(base, pid=PIDConfig(kp_n_per_m=kp, ki_n_per_m_s=ki, kd_n_s_per_m=kd))
        results.append((score(cfg), kp, ki, kd))
    results.sort()
    print("| kp (N/m) | ki (N/(m s)) | kd (N s/m) | score (m) | hold error (m) | overshoot (m) |")
    print("|---|---|---|---|---|---|")
    for (s, h, o), kp, ki, kd in results[:10]:
        print(f"| {kp:g} | {ki:g} | {kd:g} | {s:.3f} | {h:.3f} | {o:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
