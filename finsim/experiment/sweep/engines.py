"""How sweep points run: the run function, local worker processes or a Ray cluster.

Part of the gain sweep (:mod:`finsim.experiment.sweep`): :func:`run_sweep` runs every
point not yet in the results file and appends each row as it finishes.
"""

from __future__ import annotations

import importlib
import math
import os
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from finsim.experiment.sweep.config import AXES, LOSS_KEY, RESULTS_FILE, SweepConfig, point_id
from finsim.experiment.sweep.results import ResultsWriter, read_results
from finsim.progress import progress
from finsim.threads import one_torch_thread

def resolve_function(spec: str) -> Callable[[dict[str, Any]], Mapping[str, Any]]:
    """Import ``"module:function"``.

    Raises:
      ValueError: the module or the attribute does not exist, or is not callable.
    """
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"[run] function = {spec!r}: cannot import {module_name!r}: {exc}") \
            from None
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ValueError(f"[run] function = {spec!r}: {module_name} has no function {attr!r}")
    return fn


def run_point(function: str, point: dict[str, Any]) -> dict[str, Any]:
    """Run one point and return its result row (never raises for a failing run).

    Row: ``id``, ``status`` (``"ok"`` or ``"error"``), the point's parameters, the
    metrics the run function returned (numbers; ``overall_loss`` required), ``run_s``
    (wall time of the run, s) and, for an error, ``error`` (the message).
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    row: dict[str, Any] = {"id": point_id(point), "status": "ok", **point}
    start = time.perf_counter()
    try:
        fn = resolve_function(function)
        metrics = dict(fn(dict(point)))
        if LOSS_KEY not in metrics:
            raise ValueError(f"run function {function!r} returned no {LOSS_KEY!r} "
                             f"(keys: {sorted(metrics)})")
        for k, v in metrics.items():
            if k in row:
                raise ValueError(f"run function {function!r} returned key {k!r}, which is "
                                 "a parameter of the point")
            row[k] = _jsonable(v)
    except Exception as exc:  # noqa: BLE001 - any failure of one run is recorded, not fatal
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc(limit=5)
    row["run_s"] = time.perf_counter() - start
    return row


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None  # JSON has no NaN/inf; a missing value
    return v


def point_config(point: Mapping[str, Any], source: str = "sweep point"):
    """``(ClosedLoopConfig, forward-model name)`` of one point of the default run function.

    The same path the run takes, so :func:`finsim.experiment.sweep.parse_config` can
    check every point before any runs.

    Raises:
      ValueError: a gain, ``w_t`` or ``seed`` of the wrong type, or a ``[run]`` key the
        closed-loop config refuses (named).
    """
    from finsim.checks import check_seed, is_number
    from finsim.experiment.config import config_from_dict

    for k in ("kp", "ki", "kd", "w_t"):
        if not is_number(point[k]):
            raise ValueError(f"{source}: {k} = {point[k]!r}: must be a number")
    options = {k: v for k, v in point.items() if k not in AXES}
    model_name = options.pop("forward_model", "default")
    if not isinstance(model_name, str) or not model_name:
        raise ValueError(f"{source}: [run] forward_model = {model_name!r}: must be a non-empty string")
    pid = options.pop("pid", {})
    if not isinstance(pid, Mapping):
        raise ValueError(f"{source}: [run] pid must be a table, got {pid!r}")
    pid = dict(pid)
    pid.update(kp_n_per_m=float(point["kp"]), ki_n_per_m_s=float(point["ki"]),
               kd_n_s_per_m=float(point["kd"]))
    try:
        config = config_from_dict(
            {**options, "pid": pid, "seed": check_seed(point["seed"], "seed"),
             "searchers": (point["searcher"],), "weights": (float(point["w_t"]),)},
            source=source)
    except ValueError as exc:
        if source in str(exc):
            raise
        raise ValueError(f"{source}: {exc}") from None
    return config, model_name


def closed_loop_point(point: dict[str, Any]) -> dict[str, Any]:
    """The default run function: one closed-loop run of :mod:`finsim.experiment.loop`.

    ``point`` holds ``kp`` (N/m), ``ki`` (N/(m s)), ``kd`` (N s/m), ``searcher``,
    ``w_t``, ``seed`` and the ``[run]`` options, which are keys of the closed-loop
    config (``n_targets``, ``cycles_per_target``, ``plant``, ``position_noise_m``,
    tables ``pid``/``kalman``/``vehicle``; see :func:`finsim.experiment.config.config_from_dict`),
    plus ``forward_model`` (default ``"default"``, the shipped LSTM): any name
    :func:`finsim.surrogate.resolve_forward_model` takes (``"analytic"`` for quick
    screening and tests, ``"module:factory"``, a checkpoint path).
    The gains become ``pid.kp_n_per_m``, ``pid.ki_n_per_m_s`` and ``pid.kd_n_s_per_m``.

    Returns the run's summary as numbers: ``overall_loss``, ``thrust_loss_n``,
    ``kinematic_loss``, ``hold_error_m`` (m), ``max_search_s`` and ``median_search_s``
    (s), ``sim_time_s`` (s), ``physics_steps``, ``wall_time_s`` (s).
    """
    from finsim.experiment.loop import run_closed_loop
    from finsim.surrogate import resolve_forward_model

    config, model_name = point_config(point)
    one_torch_thread()  # the sweep's parallelism is across runs
    model = resolve_forward_model(model_name, "[run] forward_model")
    s = run_closed_loop(config, point["searcher"], float(point["w_t"]), forward_model=model)
    keys = ("overall_loss", "thrust_loss_n", "kinematic_loss", "hold_error_m", "max_search_s",
            "median_search_s", "sim_time_s", "physics_steps", "wall_time_s",
            "final_error_median_m", "final_error_p90_m", "hold_error_median_m", "stall_fraction",
            "unanswered_fraction")
    return {k: getattr(s, k) for k in keys}


def _run_local(function: str, points: Sequence[dict], workers: int) -> Iterable[dict]:
    if workers == 1:
        for p in points:
            yield run_point(function, p)
        return
    import concurrent.futures as cf
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    from finsim.orphans import exit_with_parent

    # initializer: a worker ends once this driver is gone (kill -9 included)
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=exit_with_parent,
                                  initargs=(os.getpid(),))
    try:
        futures = [pool.submit(run_point, function, p) for p in points]
        for fut in cf.as_completed(futures):
            yield fut.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ImportError("--ray-address needs Ray, an optional extra: "
                          "pip install 'finsim[ray]' (or leave out --ray-address to use "
                          "local worker processes)") from None
    return ray


def _run_ray(function: str, points: Sequence[dict], address: str,
             workers: int) -> Iterable[dict]:
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_point)
        pending = [remote.remote(function, p) for p in points]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def run_sweep(config: SweepConfig, out: str | os.PathLike, workers: int = 1,
              ray_address: str | None = None, resume: bool = False,
              show_progress: bool = True) -> list[dict[str, Any]]:
    """Run every point of ``config`` not yet in ``out/results.jsonl``; return all rows.

    Args:
      config: the parsed sweep.
      out: results folder (created).
      workers: local worker processes (>= 1), or the CPUs of a ``local`` Ray.
      ray_address: None for local processes; ``"auto"``, ``"HOST:PORT"`` or
        ``"local"`` for Ray.
      resume: continue a sweep whose results file exists; without it an existing,
        non-empty results file is an error (nothing is overwritten).

    Raises:
      ValueError: bad ``workers``, or results exist and ``resume`` is False.
      SweepFileError: the results file is corrupt (not just a truncated last line).
      ImportError: ``ray_address`` given and Ray is not installed.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: must be an integer >= 1")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = out / RESULTS_FILE
    existing = read_results(results, repair=resume)
    if not resume and results.exists() and results.stat().st_size > 0:
        # Also a file holding only a cut-off first line: appending to it would glue the
        # next row onto the fragment.
        raise ValueError(f"{str(results)!r} already has {len(existing)} complete result(s); "
                         "pass --resume to continue that sweep or choose another --out")
    # One row per id: a results file written by two runs at once (before the folder lock)
    # may hold a point twice; the first row counts, as on resume.
    unique: dict[str, dict[str, Any]] = {}
    for r in existing:
        unique.setdefault(r["id"], r)
    existing = list(unique.values())
    done_ids = set(unique)
    todo = [p for p in config.points if point_id(p) not in done_ids]
    if ray_address is not None:
        rows_iter = _run_ray(config.run_function, todo, ray_address, workers)
    else:
        rows_iter = _run_local(config.run_function, todo, workers)
    bar = progress(total=len(config.points), desc="sweep", unit="run",
                           initial=len(config.points) - len(todo)) if show_progress else None
    new_rows = []
    with ResultsWriter(results) as writer:
        for row in rows_iter:
            writer.write(row)
            new_rows.append(row)
            if bar is not None:
                bar.update(1)
                if row["status"] == "error":
                    bar.write(f"sweep: point {row['id']} failed: {row['error']}")
    if bar is not None:
        bar.close()
    return existing + new_rows
