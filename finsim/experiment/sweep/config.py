"""Sweep configuration: the TOML file, its points and their ids.

Part of the gain sweep (:mod:`finsim.experiment.sweep`): ``[run]``, ``[grid]`` or
``[random]``, ``[plot]`` -> :class:`SweepConfig` with every point expanded.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from finsim import checks

RESULTS_FILE = "results.jsonl"
SUMMARY_CSV = "summary.csv"
SUMMARY_MD = "summary.md"
HEATMAP_PNG = "heatmap.png"
CONFIG_COPY = "sweep.toml"
ID_DIGITS = 16

GAINS = ("kp", "ki", "kd")
GAIN_UNITS = {"kp": "N/m", "ki": "N/(m s)", "kd": "N s/m"}
AXES = ("kp", "ki", "kd", "searcher", "w_t", "seed")  # the swept parameters
DEFAULT_RUN_FUNCTION = "finsim.experiment.sweep.engines:closed_loop_point"
LOSS_KEY = "overall_loss"
# run options the default run function gets when [run] does not set them: a small run
DEFAULT_RUN_OPTIONS = {"n_targets": 3, "cycles_per_target": 15}


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """A parsed sweep: the points to run and how to run and plot them."""

    points: tuple[dict[str, Any], ...]  # each: the AXES plus the [run] table
    run_function: str  # "module:function"
    plot_x: str  # heatmap x axis, one of GAINS or "w_t"
    plot_y: str  # heatmap y axis
    source: str  # the config file (for messages)
    plot_metric: str = LOSS_KEY  # the metric the heatmap shows (a key of the run's metrics)


def _float_list(table, key, name, source, minimum=None, maximum=None) -> list[float]:
    values = checks.get_list(table, key, name, source=source)
    return [checks.get_number({key: v}, key, name, source=source, minimum=minimum,
                               maximum=maximum) for v in values]


def _categorical(table, name, source) -> tuple[list[str], list[float], list[int]]:
    searchers = checks.get_list(table, "searcher", name, default=["gps"], source=source)
    for s in searchers:
        checks.get_str({"searcher": s}, "searcher", name, source=source)
    w_ts = _float_list(table, "w_t", name, source, 0.0, 1.0) if "w_t" in table else [0.95]
    seeds = checks.get_list(table, "seed", name, default=[0], source=source)
    seeds = [checks.get_int({"seed": s}, "seed", name, source=source, minimum=0) for s in seeds]
    return searchers, w_ts, seeds


def _random_gains(table, source) -> list[tuple[float, float, float]]:
    name = "random"
    n = checks.get_int(table, "n_samples", name, source=source, minimum=1)
    seed = checks.get_int(table, "sampler_seed", name, default=0, source=source, minimum=0)
    scale = checks.get_str(table, "scale", name, default="linear", source=source,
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


def _check_points(points, source) -> None:
    """Every point of the default run function through the closed-loop config, now.

    So a bad ``[run]`` key, an unknown searcher or PID limits outside the searchers'
    range fail at parse time (``finsim sweep`` exits 2 before any point runs), not
    per point at run time. One check per distinct config: cheap, no model is loaded.
    """
    from finsim.experiment.sweep.engines import point_config

    for p in points:
        point_config(p, source=f"{source} (point {point_id(p)})")


def parse_config(config: Mapping[str, Any], source: str = "config") -> SweepConfig:
    """Validate a sweep config (the dict of a TOML file) and expand its points.

    With the default run function every point is checked through the closed-loop
    config here (``[run]`` keys, searcher names, seeds, PID limits).

    Raises:
      ValueError: naming the file, the table, the key, the value and what is allowed.
    """
    checks.check_keys(config, ("run", "grid", "random", "plot"), "", source)
    run = checks.get_table(config, "run", source)
    function = checks.get_str(run, "function", "run", default=DEFAULT_RUN_FUNCTION,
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
        grid = checks.get_table(config, "grid", source)
        checks.check_keys(grid, AXES, "grid", source)
        gain_lists = [_float_list(grid, g, "grid", source, minimum=0.0) if g in grid else [0.0]
                      for g in GAINS]
        gains = list(itertools.product(*gain_lists))
        searchers, w_ts, seeds = _categorical(grid, "grid", source)
    else:
        rand = checks.get_table(config, "random", source)
        checks.check_keys(rand, AXES + ("n_samples", "sampler_seed", "scale"), "random", source)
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

    if function == DEFAULT_RUN_FUNCTION:
        _check_points(points, source)

    plot = checks.get_table(config, "plot", source)
    checks.check_keys(plot, ("x", "y", "metric"), "plot", source)
    x = checks.get_str(plot, "x", "plot", default="kp", source=source, choices=GAINS + ("w_t",))
    y = checks.get_str(plot, "y", "plot", default="kd", source=source, choices=GAINS + ("w_t",))
    if x == y:
        raise ValueError(f"{source!r} [plot]: x = y = {x!r}: the heatmap needs two axes")
    metric = checks.get_str(plot, "metric", "plot", default=LOSS_KEY, source=source)
    return SweepConfig(points=tuple(points), run_function=function, plot_x=x, plot_y=y,
                       source=str(source), plot_metric=metric)


def load_config(path: str | os.PathLike) -> SweepConfig:
    """:func:`parse_config` of a TOML file (errors name the file)."""
    return parse_config(checks.load_toml(path), source=str(path))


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
