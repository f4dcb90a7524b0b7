"""Controller-gain sweeps: ``finsim sweep CONFIG.toml``.

Step of the data flow: wraps the whole loop (PID -> inverse model -> vehicle); each
point of a sweep is one closed-loop run (:mod:`finsim.closed_loop`) with its own PID
gains, searcher, thrust weight and seed, scored by its overall loss.

Config (TOML; ``configs/sweep_example.toml`` is a commented example, ``docs/sweep.md``
the reference)::

    [run]                 # passed to every run; part of every point's id
    function = "finsim.sweep:closed_loop_point"   # "module:function", point dict -> metrics
    n_targets = 3         # any other key goes to the run function unchanged

    [grid]                # every combination ...
    kp = [0.5, 1.0]       # proportional gain, N/m
    ki = [0.0]            # integral gain, N/(m s)
    kd = [1.0, 2.0]       # derivative gain, N s/m
    searcher = ["gps"]
    w_t = [0.95]          # thrust weight of the inverse model's loss (w_k = 1 - w_t)
    seed = [0]

    # ... or [random]: n_samples gain triples drawn uniformly (scale = "log":
    # log-uniformly) from kp/ki/kd = [min, max], crossed with the searcher, w_t and
    # seed lists; sampler_seed seeds the draw.

    [plot]                # heatmap axes (default kp x kd)
    x = "kp"
    y = "kd"

Results (``--out DIR``): ``results.jsonl``, one JSON object per finished run, keyed by
``id`` = the first 16 hex digits of the SHA-256 of the point's parameters (gains,
searcher, w_t, seed and the ``[run]`` table) in canonical JSON. Each row is written by
the driver process only, as its run finishes, then flushed and fsynced, so a killed
sweep loses at most the runs in flight. ``--resume`` skips ids already present, so a
resumed sweep has no lost and no duplicated rows; a truncated last line (a kill in the
middle of a write) is cut off and that point runs again. A run that raises is recorded
with ``status = "error"`` and its message and is not retried on resume (a
deterministic failure would only fail again); delete its line to retry it.

At the end: ``summary.csv`` (every gain setting, mean over seeds, best first),
``summary.md`` (the ten best) and ``heatmap.png`` (mean overall loss over two gains,
averaged over everything else; continuous random-search values are binned).

Engines: local worker processes (``concurrent.futures.ProcessPoolExecutor`` with the
``spawn`` start method, one thread per worker; ``--workers 1`` runs in-process), or a
Ray cluster with ``--ray-address`` (``auto``, ``HOST:PORT`` or ``local`` to start a
private local Ray for this sweep). Ray is an optional extra (``pip install
'finsim[ray]'``); each worker must have finsim installed.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib
import itertools
import json
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from finsim import cliutil

RESULTS_FILE = "results.jsonl"
SUMMARY_CSV = "summary.csv"
SUMMARY_MD = "summary.md"
HEATMAP_PNG = "heatmap.png"
CONFIG_COPY = "sweep.toml"
ID_DIGITS = 16

GAINS = ("kp", "ki", "kd")
GAIN_UNITS = {"kp": "N/m", "ki": "N/(m s)", "kd": "N s/m"}
AXES = ("kp", "ki", "kd", "searcher", "w_t", "seed")  # the swept parameters
DEFAULT_RUN_FUNCTION = "finsim.sweep:closed_loop_point"
LOSS_KEY = "overall_loss"
# run options the default run function gets when [run] does not set them: a small run
DEFAULT_RUN_OPTIONS = {"n_targets": 3, "cycles_per_target": 15}


class SweepFileError(ValueError):
    """A results file that cannot be read back (names the file and line)."""


# ------------------------------------------------------------------------ config
@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """A parsed sweep: the points to run and how to run and plot them."""

    points: tuple[dict[str, Any], ...]  # each: the AXES plus the [run] table
    run_function: str  # "module:function"
    plot_x: str  # heatmap x axis, one of GAINS or "w_t"
    plot_y: str  # heatmap y axis
    source: str  # the config file (for messages)


def _float_list(table, key, name, source, minimum=None, maximum=None) -> list[float]:
    values = cliutil.get_list(table, key, name, source=source)
    return [cliutil.get_number({key: v}, key, name, source=source, minimum=minimum,
                               maximum=maximum) for v in values]


def _categorical(table, name, source) -> tuple[list[str], list[float], list[int]]:
    searchers = cliutil.get_list(table, "searcher", name, default=["gps"], source=source)
    for s in searchers:
        cliutil.get_str({"searcher": s}, "searcher", name, source=source)
    w_ts = _float_list(table, "w_t", name, source, 0.0, 1.0) if "w_t" in table else [0.95]
    seeds = cliutil.get_list(table, "seed", name, default=[0], source=source)
    seeds = [cliutil.get_int({"seed": s}, "seed", name, source=source, minimum=0) for s in seeds]
    return searchers, w_ts, seeds


def _random_gains(table, source) -> list[tuple[float, float, float]]:
    name = "random"
    n = cliutil.get_int(table, "n_samples", name, source=source, minimum=1)
    seed = cliutil.get_int(table, "sampler_seed", name, default=0, source=source, minimum=0)
    scale = cliutil.get_str(table, "scale", name, default="linear", source=source,
                            choices=("linear", "log"))
    rng = np.random.default_rng(seed)
    columns = []
    for g in GAINS:
        lo_hi = _float_list(table, g, name, source, minimum=0.0) if g in table else [0.0, 0.0]
        if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
            raise ValueError(f"{source!r} [random]: {g} = {lo_hi!r}: must be [min, max] "
                             "with min <= max")
        lo, hi = lo_hi
        if scale == "log" and lo != hi:
            if lo <= 0:
                raise ValueError(f"{source!r} [random]: {g} = {lo_hi!r}: scale = 'log' needs "
                                 "min > 0 (or min == max for a fixed gain)")
            columns.append(np.exp(rng.uniform(np.log(lo), np.log(hi), n)))
        else:
            columns.append(rng.uniform(lo, hi, n))
    return [tuple(float(c[i]) for c in columns) for i in range(n)]


def parse_config(config: Mapping[str, Any], source: str = "config") -> SweepConfig:
    """Validate a sweep config (the dict of a TOML file) and expand its points.

    Raises:
      ValueError: naming the file, the table, the key, the value and what is allowed.
    """
    cliutil.check_keys(config, ("run", "grid", "random", "plot"), "", source)
    run = cliutil.get_table(config, "run", source)
    function = cliutil.get_str(run, "function", "run", default=DEFAULT_RUN_FUNCTION,
                               source=source)
    if function.count(":") != 1:
        raise ValueError(f"{source!r} [run]: function = {function!r}: must be "
                         "'module:function'")
    options = {k: v for k, v in run.items() if k != "function"}
    if function == DEFAULT_RUN_FUNCTION:
        options = {**DEFAULT_RUN_OPTIONS, **options}
    clash = sorted(set(options) & set(AXES))
    if clash:
        raise ValueError(f"{source!r} [run]: {clash} are swept; set them in [grid] or [random]")

    has_grid, has_random = "grid" in config, "random" in config
    if has_grid == has_random:
        raise ValueError(f"{source!r}: needs exactly one of the tables [grid] or [random]")
    if has_grid:
        grid = cliutil.get_table(config, "grid", source)
        cliutil.check_keys(grid, AXES, "grid", source)
        gain_lists = [_float_list(grid, g, "grid", source, minimum=0.0) if g in grid else [0.0]
                      for g in GAINS]
        gains = list(itertools.product(*gain_lists))
        searchers, w_ts, seeds = _categorical(grid, "grid", source)
    else:
        rand = cliutil.get_table(config, "random", source)
        cliutil.check_keys(rand, AXES + ("n_samples", "sampler_seed", "scale"), "random", source)
        gains = _random_gains(rand, source)
        searchers, w_ts, seeds = _categorical(rand, "random", source)

    points = []
    for (kp, ki, kd), searcher, w_t, seed in itertools.product(gains, searchers, w_ts, seeds):
        points.append({"kp": kp, "ki": ki, "kd": kd, "searcher": searcher, "w_t": w_t,
                       "seed": seed, **options})
    ids = [point_id(p) for p in points]
    if len(set(ids)) != len(ids):  # repeated values in a list: run each point once
        unique = dict(zip(ids, points))
        points = list(unique.values())

    plot = cliutil.get_table(config, "plot", source)
    cliutil.check_keys(plot, ("x", "y"), "plot", source)
    x = cliutil.get_str(plot, "x", "plot", default="kp", source=source, choices=GAINS + ("w_t",))
    y = cliutil.get_str(plot, "y", "plot", default="kd", source=source, choices=GAINS + ("w_t",))
    if x == y:
        raise ValueError(f"{source!r} [plot]: x = y = {x!r}: the heatmap needs two axes")
    return SweepConfig(points=tuple(points), run_function=function, plot_x=x, plot_y=y,
                       source=str(source))


def load_config(path: str | os.PathLike) -> SweepConfig:
    """:func:`parse_config` of a TOML file (errors name the file)."""
    return parse_config(cliutil.load_toml(path), source=str(path))


def point_id(point: Mapping[str, Any]) -> str:
    """Stable id of a point: SHA-256 of its canonical JSON, first 16 hex digits.

    Canonical: keys sorted, gains and ``w_t`` as floats (so ``1`` and ``1.0`` are the
    same point), no whitespace. Independent of dict order, process and machine.
    """
    canon = {}
    for k, v in point.items():
        if k in GAINS or k == "w_t":
            v = float(v)
        canon[k] = v
    text = json.dumps(canon, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:ID_DIGITS]


# ------------------------------------------------------------------- run function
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


def closed_loop_point(point: dict[str, Any]) -> dict[str, Any]:
    """The default run function: one closed-loop run of :mod:`finsim.closed_loop`.

    ``point`` holds ``kp`` (N/m), ``ki`` (N/(m s)), ``kd`` (N s/m), ``searcher``,
    ``w_t``, ``seed`` and the ``[run]`` options, which are keys of the closed-loop
    config (``n_targets``, ``cycles_per_target``, ``plant``, ``position_noise_m``,
    tables ``pid``/``kalman``/``vehicle``; see :func:`finsim.closed_loop.config_from_dict`),
    plus ``forward_model``: ``"default"`` (the shipped LSTM, ``finsim.surrogate``),
    ``"analytic"`` (the toy surface of ``controllers.inverse.analytic``, for quick
    screening and tests) or ``"module:factory"`` (a callable returning a forward model).
    The gains become ``pid.kp_n_per_m``, ``pid.ki_n_per_m_s`` and ``pid.kd_n_s_per_m``.

    Returns the run's summary as numbers: ``overall_loss``, ``thrust_loss_n``,
    ``kinematic_loss``, ``hold_error_m`` (m), ``max_search_s`` and ``median_search_s``
    (s), ``sim_time_s`` (s), ``physics_steps``, ``wall_time_s`` (s).
    """
    from finsim import closed_loop

    options = {k: v for k, v in point.items() if k not in AXES}
    model_name = options.pop("forward_model", "default")
    pid = dict(options.pop("pid", {}))
    pid.update(kp_n_per_m=float(point["kp"]), ki_n_per_m_s=float(point["ki"]),
               kd_n_s_per_m=float(point["kd"]))
    config = closed_loop.config_from_dict(
        {**options, "pid": pid, "seed": int(point["seed"]),
         "searchers": (point["searcher"],), "weights": (float(point["w_t"]),)},
        source="sweep point")
    try:  # one torch thread per run: the sweep's parallelism is across runs
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    s = closed_loop.run_closed_loop(config, point["searcher"], float(point["w_t"]),
                                    forward_model=make_forward_model(model_name))
    keys = ("overall_loss", "thrust_loss_n", "kinematic_loss", "hold_error_m", "max_search_s",
            "median_search_s", "sim_time_s", "physics_steps", "wall_time_s")
    return {k: getattr(s, k) for k in keys}


def make_forward_model(name: str):
    """The forward model ``name`` names: ``"default"``, ``"analytic"`` or ``"module:factory"``.

    ``"default"`` returns None, which :func:`finsim.closed_loop.run_closed_loop` takes as
    the shipped LSTM.

    Raises:
      ValueError: ``name`` is none of these (names the key and what is allowed).
    """
    if not isinstance(name, str):
        raise ValueError(f"[run] forward_model = {name!r}: must be a string")
    if name == "default":
        return None
    if name == "analytic":
        from controllers.inverse.analytic import AnalyticThrustModel

        return AnalyticThrustModel()
    if name.count(":") == 1:
        return resolve_function(name)()
    raise ValueError(f"[run] forward_model = {name!r}: must be 'default', 'analytic' or "
                     "'module:factory'")


# ---------------------------------------------------------------- results file
def read_results(path: str | os.PathLike, repair: bool = False) -> list[dict[str, Any]]:
    """Rows of a results file (``[]`` if it does not exist).

    A last line without its newline is a write cut short by a kill: it is ignored and,
    with ``repair``, cut off the file so that appending starts on a clean line.

    Raises:
      SweepFileError: a complete line that is not a JSON object with an ``id``
        (names the file and the line number).
    """
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1  # everything after the last newline is a partial write
    if end < len(data) and repair:
        with path.open("r+b") as fh:
            fh.truncate(end)
            fh.flush()
            os.fsync(fh.fileno())
    rows = []
    for lineno, line in enumerate(data[:end].splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SweepFileError(f"results file {str(path)!r}, line {lineno}: not valid "
                                 f"JSON ({exc}); delete the line to run that point again") \
                from None
        if not isinstance(row, dict) or not isinstance(row.get("id"), str):
            raise SweepFileError(f"results file {str(path)!r}, line {lineno}: field 'id' "
                                 "is missing or not a string")
        rows.append(row)
    return rows


class ResultsWriter:
    """Appends rows to the results file, one line each, flushed and fsynced."""

    def __init__(self, path: Path):
        self.path = path
        self._fh = path.open("a", encoding="utf-8")

    def write(self, row: Mapping[str, Any]) -> None:
        self._fh.write(json.dumps(row, sort_keys=True, allow_nan=False) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------------- engines
def _run_local(function: str, points: Sequence[dict], workers: int) -> Iterable[dict]:
    if workers == 1:
        for p in points:
            yield run_point(function, p)
        return
    import concurrent.futures as cf
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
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


# ------------------------------------------------------------------------ sweep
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
    done_ids = {r["id"] for r in existing}
    todo = [p for p in config.points if point_id(p) not in done_ids]
    if ray_address is not None:
        rows_iter = _run_ray(config.run_function, todo, ray_address, workers)
    else:
        rows_iter = _run_local(config.run_function, todo, workers)
    bar = cliutil.progress(total=len(config.points), desc="sweep", unit="run",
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


# ---------------------------------------------------------------------- summary
def summarise(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Mean losses per setting (gains, searcher, w_t) over seeds, best (lowest) first.

    Only ``status == "ok"`` rows count. Each entry: kp, ki, kd, searcher, w_t,
    ``n_seeds``, and the mean of every numeric metric (``overall_loss`` first).
    """
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in rows:
        if r.get("status") != "ok" or r.get(LOSS_KEY) is None:
            continue
        key = tuple(r[a] for a in AXES if a != "seed")
        groups.setdefault(key, []).append(r)
    skip = set(AXES) | {"id", "status", "run_s", "error", "traceback"}
    table = []
    for key, members in groups.items():
        entry = dict(zip([a for a in AXES if a != "seed"], key))
        entry["n_seeds"] = len(members)
        metrics = sorted({k for m in members for k, v in m.items()
                          if k not in skip and isinstance(v, (int, float))
                          and not isinstance(v, bool)})
        metrics.sort(key=lambda k: k != LOSS_KEY)
        for k in metrics:
            vals = [m[k] for m in members if isinstance(m.get(k), (int, float))]
            entry[k] = float(np.mean(vals)) if vals else None
        table.append(entry)
    table.sort(key=lambda e: (e[LOSS_KEY], e["kp"], e["ki"], e["kd"], e["searcher"], e["w_t"]))
    return table


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_summary(table: Sequence[Mapping[str, Any]], out: Path, n_best: int = 10) -> str:
    """Write ``summary.csv`` (all) and ``summary.md`` (the best ``n_best``); return the md."""
    import csv

    columns = list(dict.fromkeys(k for e in table for k in e))
    with (out / SUMMARY_CSV).open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for e in table:
            w.writerow(e)
    head = [c for c in columns if c in ("kp", "ki", "kd", "searcher", "w_t", "n_seeds")
            or "loss" in c]
    labels = [f"{c} ({GAIN_UNITS[c]})" if c in GAIN_UNITS else c for c in head]
    lines = [f"Best {min(n_best, len(table))} of {len(table)} settings by mean {LOSS_KEY} "
             "over seeds:", "", "| " + " | ".join(labels) + " |",
             "|" + "---|" * len(head)]
    for e in table[:n_best]:
        lines.append("| " + " | ".join(_fmt(e.get(c)) for c in head) + " |")
    text = "\n".join(lines) + "\n"
    (out / SUMMARY_MD).write_text(text, encoding="utf-8")
    return text


def heatmap_grid(rows: Sequence[Mapping[str, Any]], x: str, y: str, max_levels: int = 12,
                 n_bins: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Mean overall loss over ``x`` and ``y``, averaged over every other parameter.

    Returns ``(x_values, y_values, loss, binned)``: ``loss`` has shape
    ``(len(y_values), len(x_values))`` with NaN where no run landed. An axis with at
    most ``max_levels`` distinct values is used as is; otherwise (random search) it is
    cut into ``n_bins`` equal bins and ``*_values`` are the bin centres.
    """
    ok = [r for r in rows if r.get("status") == "ok" and r.get(LOSS_KEY) is not None]
    if not ok:
        raise ValueError("no successful runs to plot")
    xs = np.array([float(r[x]) for r in ok])
    ys = np.array([float(r[y]) for r in ok])
    loss = np.array([float(r[LOSS_KEY]) for r in ok])
    binned = False

    def axis(v):
        nonlocal binned
        levels = np.unique(v)
        if len(levels) <= max_levels:
            return levels, np.searchsorted(levels, v)
        binned = True
        edges = np.linspace(v.min(), v.max(), n_bins + 1)
        idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, n_bins - 1)
        return 0.5 * (edges[:-1] + edges[1:]), idx

    xv, xi = axis(xs)
    yv, yi = axis(ys)
    total = np.zeros((len(yv), len(xv)))
    count = np.zeros((len(yv), len(xv)))
    np.add.at(total, (yi, xi), loss)
    np.add.at(count, (yi, xi), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        grid = np.where(count > 0, total / count, np.nan)
    return xv, yv, grid, binned


def plot_heatmap(rows, x: str, y: str, path: Path) -> None:
    """Save the heatmap of :func:`heatmap_grid` as a PNG, each cell labelled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xv, yv, grid, binned = heatmap_grid(rows, x, y)
    fig, ax = plt.subplots(figsize=(1.0 + 0.8 * max(len(xv), 3), 1.0 + 0.6 * max(len(yv), 3)),
                           constrained_layout=True)
    im = ax.imshow(grid, origin="lower", cmap="viridis_r", aspect="auto")
    ax.set_xticks(range(len(xv)), [f"{v:.3g}" for v in xv])
    ax.set_yticks(range(len(yv)), [f"{v:.3g}" for v in yv])
    unit = lambda a: f" ({GAIN_UNITS[a]})" if a in GAIN_UNITS else ""  # noqa: E731
    ax.set_xlabel(f"{x}{unit(x)}" + (", bin centre" if binned else ""))
    ax.set_ylabel(f"{y}{unit(y)}" + (", bin centre" if binned else ""))
    finite = grid[np.isfinite(grid)]
    mid = 0.5 * (finite.min() + finite.max()) if finite.size else 0.0
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", fontsize=8,
                        color="white" if grid[i, j] > mid else "black")
    fig.colorbar(im, ax=ax, label=f"mean {LOSS_KEY}")
    ax.set_title(f"{LOSS_KEY} over {x} x {y}\n(mean over the other parameters)", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    cliutil.add_config_argument(parser, positional=True,
                                what="sweep: [run], [grid] or [random], [plot]")
    cliutil.add_out_argument(parser, default="results/sweep",
                             what="folder for results.jsonl, summary.csv/.md and heatmap.png")
    parser.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)),
                        help="runs at a time: local worker processes, or the CPUs of "
                             "--ray-address local (integer >= 1; 1 runs in-process)")
    parser.add_argument("--ray-address", default=None, metavar="ADDR",
                        help="run on a Ray cluster: 'auto', HOST:PORT, or 'local' to start a "
                             "private local Ray (needs the 'ray' extra); default: local "
                             "processes")
    parser.add_argument("--resume", action="store_true",
                        help="continue the sweep in --out, skipping points already in "
                             "results.jsonl")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the number of points and the first few, run nothing")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    out = Path(args.out)
    if args.dry_run:
        print(f"{len(config.points)} point(s), run function {config.run_function}")
        for p in config.points[:5]:
            print(f"  {point_id(p)}  {json.dumps(p, sort_keys=True)}")
        return 0
    try:
        rows = run_sweep(config, out, workers=args.workers, ray_address=args.ray_address,
                         resume=args.resume)
    except ImportError as exc:
        print(f"finsim sweep: {exc}", file=sys.stderr)
        return 3
    out.joinpath(CONFIG_COPY).write_bytes(Path(args.config).read_bytes())
    wanted = {point_id(p) for p in config.points}
    rows = [r for r in rows if r["id"] in wanted]
    n_err = sum(r["status"] != "ok" for r in rows)
    table = summarise(rows)
    if table:
        print(write_summary(table, out))
        plot_heatmap(rows, config.plot_x, config.plot_y, out / HEATMAP_PNG)
    print(f"{len(rows)} run(s) in {out / RESULTS_FILE}" + (f", {n_err} failed" if n_err else "")
          + (f"; heatmap {out / HEATMAP_PNG}" if table else ""))
    return 1 if n_err == len(rows) and rows else 0
