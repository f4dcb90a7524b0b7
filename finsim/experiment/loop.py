"""The closed-loop experiment: PID position control over 100 random targets.

Step of the data flow: the whole loop, once per flapping cycle:
noisy position samples -> Kalman filter (:mod:`finsim.controllers.estimation`) -> PID
(:mod:`finsim.controllers.pid`) -> thrust request -> inverse search (:mod:`finsim.controllers.inverse`)
from the current gait -> plant step with the new gait (one flapping cycle).

The paper (Results, Figure 5, Table 3) runs a PID on the vehicle's position over 100
random targets in 0..10 m, 15 flapping cycles each (1500 thrust requests), thrust
requests in -1.2..1.2 N, for each searcher and weight ``w_t`` in {0.9, 0.95, 1.0}
(``w_k = 1 - w_t``). finsim runs the same loop with physics in it.

Plants (``plant``):

* ``surrogate``: the MuJoCo vehicle (:mod:`finsim.plant.mujoco_vehicle`), thrust = the forward model's
  thrust history of the gait, applied on the hull (the paper's plant);
* ``blade-element``: the MuJoCo vehicle with the blade-element forces of the fins'
  actual motion (the truth the surrogate approximates: model mismatch);
* ``point-mass`` (:mod:`finsim.plant.point_mass`): no MuJoCo; a surge point mass (mass + added mass, linear + quadratic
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
:func:`iter_closed_loop` yields the rows. The configuration is
:class:`finsim.experiment.config.ClosedLoopConfig`; the searcher x weight grid is
:mod:`finsim.experiment.grid`, Table 3 and the figures :mod:`finsim.experiment.report`.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Final

import numpy as np

from finsim.controllers.estimation import PositionKalman
from finsim.controllers.pid import PID
from finsim.checks import is_number
from finsim.experiment.config import ClosedLoopConfig, known_searchers
from finsim.experiment.tracking import tracking

CSV_COLUMNS: Final = (
    "cycle", "time_s", "target_m", "position_m", "estimate_m", "thrust_request_n",
    "thrust_pred_n", "thrust_applied_n", "stroke_amp_deg", "pitch_amp_deg", "flap_freq_hz",
    "offset_cycles", "thrust_loss_n", "kinematic_loss", "search_ms", "searcher", "w_t", "plant",
)


def make_plant(config: ClosedLoopConfig, forward_model, rng: np.random.Generator):
    """The plant named by ``config.plant`` (see the module docstring), seeded by ``rng``."""
    if config.plant == "point-mass":
        from finsim.plant import PointMassPlant

        return PointMassPlant(forward_model, config.vehicle, config.physics_dt_s,
                              config.steps_per_sample, config.position_noise_m, rng)
    from finsim.plant.mujoco_vehicle import EnvConfig, UUVEnv

    env_config = EnvConfig(plant=config.plant, physics_dt_s=config.physics_dt_s,
                           sensor_period_s=config.sensor_period_s,
                           position_noise_m=config.position_noise_m, seed=config.seed)
    return UUVEnv(env_config, forward_model=forward_model, rng=rng)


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
    # Tracking (finsim.experiment.tracking), over the run's whole targets:
    final_error_median_m: float = math.nan  # median |target - position| at each target's last cycle, m
    final_error_p90_m: float = math.nan  # its 90th percentile over targets, m
    hold_error_median_m: float = math.nan  # median over targets of the last-5-cycle mean error, m
    stall_fraction: float = math.nan  # share of cycles with |request| >= 0.6 N and |pred| < 0.1 N
    unanswered_fraction: float = math.nan  # ... and sign(request) pred < 0.1 N (stall or wrong sign)

    @property
    def physics_steps_per_s(self) -> float:
        return self.physics_steps / self.wall_time_s if self.wall_time_s > 0 else math.nan

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.nan


def default_forward_model():
    """The searchers' forward model when none is given: the shipped LSTM."""
    from finsim.surrogate import resolve_forward_model

    return resolve_forward_model("default")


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
    if not (is_number(w_t) and 0.0 <= w_t <= 1.0):
        raise ValueError(f"w_t = {w_t!r}: must be a number in [0, 1]")
    w_t = float(w_t)
    w_k = 1.0 - w_t
    seeds = np.random.SeedSequence(config.seed).spawn(3)  # targets, sensor, searcher
    sensor_rng = np.random.default_rng(seeds[1])
    search_rng = np.random.default_rng(seeds[2])
    if forward_model is None:
        forward_model = default_forward_model()
    if plant is None:
        plant = make_plant(config, forward_model, sensor_rng)
    if searcher_obj is None:
        from finsim.controllers.inverse import make_searcher

        searcher_obj = make_searcher(searcher, forward_model, **config.options_for(searcher))
    # One untimed warm-up call (its own rng): lazy set-up of a searcher (a thrust map,
    # torch's first call) is not a per-cycle cost and must not count as a search time.
    searcher_obj.search(0.5, np.asarray(config.initial_gait, dtype=float), w_t, w_k,
                        rng=np.random.default_rng(0))
    targets = config.targets_m()
    pid = PID(config.pid)
    kf = PositionKalman(config.kalman)
    kf.reset(plant.read_position_m(), plant.time_s)
    vehicle = plant.surge_parameters()  # effective mass and drag, for the estimator's input
    gait = np.asarray(config.initial_gait, dtype=float)
    dt_prev = 1.0 / gait[2]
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
        # Estimator: the cycle's samples, with the known thrust minus modelled drag as input
        # (per sample from the current velocity estimate: vehicle.acceleration_m_s2's law).
        if config.kalman_uses_thrust:
            kf.update_samples_with_thrust(out.sample_times_s, out.sample_positions_m, thrust_applied,
                                          vehicle.effective_mass_kg, vehicle.drag_linear_n_s_m,
                                          vehicle.drag_quadratic_n_s2_m2)
        else:
            kf.update_samples(out.sample_times_s, out.sample_positions_m, 0.0)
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
    track: dict[str, list[float]] = {k: [] for k in ("target_m", "position_m", "thrust_request_n",
                                                      "thrust_pred_n")}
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
            for k, v in track.items():
                v.append(row[k])
            if progress is not None:
                progress(1)
    except BaseException:
        # a run that fails before its first cycle (a bad searcher option, a broken model)
        # leaves no header-only file behind; an interrupted run keeps the cycles it wrote
        if fh is not None and write_header and not lt:
            fh.close()
            Path(csv_path).unlink(missing_ok=True)
        raise
    finally:
        if fh is not None:
            fh.close()
    wall = time.perf_counter() - t_start
    lt_a, lk_a = np.array(lt), np.array(lk)
    w_t = float(w_t)
    c = config.cycles_per_target
    whole = (len(lt) // c) * c  # an interrupted run: its whole targets only
    tr = tracking(*(np.asarray(track[k][:whole]) for k in
                    ("target_m", "position_m", "thrust_request_n", "thrust_pred_n")), c)
    return RunSummary(
        searcher=searcher, w_t=w_t, plant=config.plant, n_cycles=len(lt),
        thrust_loss_n=float(lt_a.mean()), kinematic_loss=float(lk_a.mean()),
        overall_loss=float(np.mean(w_t * lt_a + (1.0 - w_t) * lk_a)),
        max_search_s=float(np.max(ms)) / 1e3, median_search_s=float(np.median(ms)) / 1e3,
        hold_error_m=float(np.mean(hold)) if hold else math.nan,
        sim_time_s=float(stats.get("sim_time_s", 0.0)), wall_time_s=wall,
        physics_steps=int(stats.get("physics_steps", 0)),
        csv_path=None if csv_path is None else str(csv_path),
        final_error_median_m=tr.final_error_median_m, final_error_p90_m=tr.final_error_p90_m,
        hold_error_median_m=tr.hold_error_median_m, stall_fraction=tr.stall_fraction,
        unanswered_fraction=tr.unanswered_fraction,
    )
