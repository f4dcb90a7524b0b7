"""The sweep's report: ``summary.csv``, ``summary.md`` and the loss heatmap.

Part of the gain sweep (:mod:`finsim.experiment.sweep`); reads the results rows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from finsim.experiment.sweep.config import AXES, GAIN_UNITS, LOSS_KEY, SUMMARY_CSV, SUMMARY_MD

def summarise(rows: Sequence[Mapping[str, Any]], metric: str = LOSS_KEY) -> list[dict[str, Any]]:
    """Mean metrics per setting (gains, searcher, w_t) over seeds, ranked by ``metric``.

    Only ``status == "ok"`` rows with a value of ``metric`` count. Each entry: kp, ki, kd,
    searcher, w_t, ``n_seeds``, and the mean of every numeric metric (``metric`` first,
    then ``overall_loss``). Lowest ``metric`` first: the sweep's metrics are losses,
    errors and stall fractions, where lower is better (the config's ``[plot] metric``,
    default ``overall_loss``).
    """
    def number(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    ok = [r for r in rows if r.get("status") == "ok"]
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in ok:
        if number(r.get(metric)):
            groups.setdefault(tuple(r[a] for a in AXES if a != "seed"), []).append(r)
    if ok and not groups:
        known = sorted({k for r in ok for k, v in r.items() if number(v) and k not in AXES})
        raise ValueError(f"[plot] metric = {metric!r}: no successful run has a number for it; "
                         f"the runs have {', '.join(known)}")
    skip = (set(AXES) | {"id", "status", "run_s", "error", "traceback"}) - {metric}
    table = []
    for key, members in groups.items():
        entry = dict(zip([a for a in AXES if a != "seed"], key))
        entry["n_seeds"] = len(members)
        metrics = sorted({k for m in members for k, v in m.items()
                          if k not in skip and isinstance(v, (int, float))
                          and not isinstance(v, bool)})
        metrics.sort(key=lambda k: (k != metric, k != LOSS_KEY))
        for k in metrics:
            vals = [m[k] for m in members if isinstance(m.get(k), (int, float))]
            entry[k] = float(np.mean(vals)) if vals else None
        table.append(entry)
    table.sort(key=lambda e: (e[metric], e["kp"], e["ki"], e["kd"], e["searcher"], e["w_t"]))
    return table


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_summary(table: Sequence[Mapping[str, Any]], out: Path, n_best: int = 10,
                  metric: str = LOSS_KEY) -> str:
    """Write ``summary.csv`` (all) and ``summary.md`` (the best ``n_best``); return the md.

    ``table`` as :func:`summarise` ranked it, by ``metric`` (named in the md's heading and
    always one of its columns).
    """
    import csv

    columns = list(dict.fromkeys(k for e in table for k in e))
    with (out / SUMMARY_CSV).open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for e in table:
            w.writerow(e)
    head = [c for c in columns if c in ("kp", "ki", "kd", "searcher", "w_t", "n_seeds")
            or "loss" in c or c == metric]
    labels = [f"{c} ({GAIN_UNITS[c]})" if c in GAIN_UNITS else c for c in head]
    lines = [f"Best {min(n_best, len(table))} of {len(table)} settings by mean {metric} "
             "over seeds:", "", "| " + " | ".join(labels) + " |",
             "|" + "---|" * len(head)]
    for e in table[:n_best]:
        lines.append("| " + " | ".join(_fmt(e.get(c)) for c in head) + " |")
    text = "\n".join(lines) + "\n"
    (out / SUMMARY_MD).write_text(text, encoding="utf-8")
    return text


def heatmap_grid(rows: Sequence[Mapping[str, Any]], x: str, y: str, max_levels: int = 12,
                 n_bins: int = 8, metric: str = LOSS_KEY) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Mean ``metric`` (default the overall loss) over ``x`` and ``y``, averaged over the rest.

    Returns ``(x_values, y_values, loss, binned)``: ``loss`` has shape
    ``(len(y_values), len(x_values))`` with NaN where no run landed. An axis with at
    most ``max_levels`` distinct values is used as is; otherwise (random search) it is
    cut into ``n_bins`` equal bins and ``*_values`` are the bin centres.
    """
    ok = [r for r in rows if r.get("status") == "ok" and r.get(metric) is not None]
    if not ok:
        raise ValueError(f"no successful runs with metric {metric!r} to plot")
    xs = np.array([float(r[x]) for r in ok])
    ys = np.array([float(r[y]) for r in ok])
    loss = np.array([float(r[metric]) for r in ok])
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


def plot_heatmap(rows, x: str, y: str, path: Path, metric: str = LOSS_KEY) -> None:
    """Save the heatmap of :func:`heatmap_grid` as a PNG, each cell labelled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xv, yv, grid, binned = heatmap_grid(rows, x, y, metric=metric)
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
    fig.colorbar(im, ax=ax, label=f"mean {metric}")
    ax.set_title(f"{metric} over {x} x {y}\n(mean over the other parameters)", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
