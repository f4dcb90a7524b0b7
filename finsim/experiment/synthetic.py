"""The inverse-model benchmark on the paper's synthetic thrust requests (``finsim synthetic``).

Step of the data flow: thrust request -> **inverse model** -> next gait (open loop; no
vehicle). Reproduces the paper's Figure 5 (inverse-model performance on synthetic data).

Requests (paper: 10 sets of 100 requests in 0.2..1.2 N, adjacent differences in
``[0, dT_max]``, ``dT_max = 0.1 .. 1.0`` N). The paper does not say how the steps are
drawn; finsim's choice: the first request is uniform in ``[0.2, 1.2]`` N; each next one
adds a step of magnitude uniform in ``[0, dT_max]`` with a random sign (+ or - equally
likely); a request that would leave the range is reflected at the bound
(``T -> 2 * 1.2 - T`` or ``2 * 0.2 - T``) and then clipped, which keeps the
difference within ``dT_max`` and the requests spread over the whole range. Data set
``k`` uses ``np.random.default_rng([seed, k])``, so every searcher and weight sees the
same requests.

Chain: within a data set each request's current gait is the previous answer. Each
chain starts from ``INITIAL_GAIT`` = (25 deg, 25 deg, 1.25 Hz, 0 cycles), a mid-domain
gait of the paper's grid (the paper does not give its start; a gait at rest has zero
thrust gradient along stroke and pitch and would trap local searches with ``w_k > 0``
for reasons unrelated to the request sequence).

Weights: ``w_t`` in {0.9, 0.95, 1.0}, ``w_k = 1 - w_t``, ``w_e = 0`` (paper).

Outputs in ``--out``: ``synthetic.csv`` (one row per request, appended and flushed as
it goes), ``fig5_synthetic.png`` (thrust loss and kinematic loss against ``dT_max``, a colour
per searcher and a line style per weight: dotted 0.9, dashed 0.95, solid 1.0, as in the
paper), ``summary.csv``; the summary table is printed. ``--config`` takes a TOML file of
defaults for the flags (:mod:`finsim.cli.config`), e.g. ``searchers = ["mc", "gps"]``.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from finsim.checks import check_seed
from finsim import gait as gait_mod
from finsim.progress import progress

REQUEST_MIN_N = 0.2  # paper: requests restricted to 0.2 .. 1.2 N
REQUEST_MAX_N = 1.2
DT_MAX_N = tuple(round(0.1 * k, 1) for k in range(1, 11))  # 0.1 .. 1.0 N
THRUST_WEIGHTS = (0.9, 0.95, 1.0)
INITIAL_GAIT = np.array([25.0, 25.0, 1.25, 0.0])  # see module docstring
LINE_STYLES = {0.9: ":", 0.95: "--", 1.0: "-"}

CSV_COLUMNS = (
    ["dataset", "dT_max_n", "request", "target_n", "searcher", "w_t", "w_k"]
    + list(gait_mod.COLUMNS)
    + ["thrust_n", "thrust_loss_n", "kinematic_loss", "loss", "n_evals", "n_calls", "search_ms"]
)


def synthetic_requests(dt_max_n: float, n_requests: int, rng: np.random.Generator,
                       lo_n: float = REQUEST_MIN_N, hi_n: float = REQUEST_MAX_N) -> np.ndarray:
    """One data set of thrust requests, N, shape ``(n_requests,)`` (see module docstring).

    Raises:
      ValueError: ``dt_max_n`` not in ``(0, hi - lo]`` or ``n_requests < 1``.
    """
    if not (0.0 < float(dt_max_n) <= hi_n - lo_n):
        raise ValueError(f"dt_max_n = {dt_max_n!r} N; allowed 0 < dT_max <= {hi_n - lo_n:g} N")
    check_requests(n_requests)
    out = np.empty(int(n_requests))
    t = rng.uniform(lo_n, hi_n)
    out[0] = t
    for i in range(1, len(out)):
        step = rng.uniform(0.0, dt_max_n) * (1.0 if rng.random() < 0.5 else -1.0)
        t = t + step
        if t > hi_n:
            t = 2 * hi_n - t
        elif t < lo_n:
            t = 2 * lo_n - t
        t = float(np.clip(t, lo_n, hi_n))
        out[i] = t
    return out


MAX_REQUESTS = 100_000  # requests per data set (paper: 100); a bound on the work


def check_requests(n_requests) -> int:
    """``n_requests`` if it is an integer in ``1..MAX_REQUESTS``, else ``ValueError`` naming it."""
    if (isinstance(n_requests, bool) or not isinstance(n_requests, (int, np.integer))
            or not 1 <= n_requests <= MAX_REQUESTS):
        raise ValueError(f"n_requests = {n_requests!r}; expected an integer in 1..{MAX_REQUESTS:,}")
    return int(n_requests)


def datasets(seed: int, n_requests: int = 100) -> list[tuple[float, np.ndarray]]:
    """The 10 data sets ``[(dT_max_n, requests (n,)), ...]``, seeded by ``seed``."""
    return [(dt, synthetic_requests(dt, n_requests, np.random.default_rng([seed, k])))
            for k, dt in enumerate(DT_MAX_N)]


def summarise(rows: list[dict]) -> list[dict]:
    """Per (searcher, w_t): mean thrust / kinematic / overall loss, median and max ms."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["searcher"], r["w_t"]), []).append(r)
    out = []
    for (name, wt), rs in groups.items():
        ms = np.array([r["search_ms"] for r in rs])
        out.append({
            "searcher": name, "w_t": wt, "n": len(rs),
            "thrust_loss_n": float(np.mean([r["thrust_loss_n"] for r in rs])),
            "kinematic_loss": float(np.mean([r["kinematic_loss"] for r in rs])),
            "loss": float(np.mean([r["loss"] for r in rs])),
            "median_ms": float(np.median(ms)), "max_ms": float(np.max(ms)),
            "max_evals": int(max(r["n_evals"] for r in rs)),
        })
    return out


def format_summary(summary: list[dict]) -> str:
    """Markdown table of :func:`summarise` plus the mean over weights per searcher."""
    lines = ["| searcher | w_t | thrust loss (N) | kinematic loss | overall loss | median ms | max ms | max evals |",
             "|---|---|---|---|---|---|---|---|"]
    by_name: dict[str, list[dict]] = {}
    for s in summary:
        by_name.setdefault(s["searcher"], []).append(s)
        lines.append(f"| {s['searcher']} | {s['w_t']:g} | {s['thrust_loss_n']:.4f} | "
                     f"{s['kinematic_loss']:.3f} | {s['loss']:.4f} | {s['median_ms']:.2f} | "
                     f"{s['max_ms']:.2f} | {s['max_evals']} |")
    for name, ss in by_name.items():
        lines.append(f"| **{name}** | mean | {np.mean([s['thrust_loss_n'] for s in ss]):.4f} | "
                     f"{np.mean([s['kinematic_loss'] for s in ss]):.3f} | "
                     f"{np.mean([s['loss'] for s in ss]):.4f} | "
                     f"{np.median([s['median_ms'] for s in ss]):.2f} | "
                     f"{max(s['max_ms'] for s in ss):.2f} | {max(s['max_evals'] for s in ss)} |")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    """The Figure-5 PNG (paper numbering): thrust and kinematic loss per data set vs dT_max."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["searcher"] for r in rows))
    weights = sorted({r["w_t"] for r in rows})
    colours = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(names)}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for name in names:
        for wt in weights:
            sel = [r for r in rows if r["searcher"] == name and r["w_t"] == wt]
            if not sel:
                continue
            dts = sorted({r["dT_max_n"] for r in sel})
            for ax, key in zip(axes, ("thrust_loss_n", "kinematic_loss")):
                y = [np.mean([r[key] for r in sel if r["dT_max_n"] == d]) for d in dts]
                ax.plot(dts, y, LINE_STYLES.get(wt, "-."), color=colours[name],
                        label=f"{name}, w_t={wt:g}")
    axes[0].set_ylabel("mean thrust loss (N)")
    axes[1].set_ylabel("mean kinematic loss (steps)")
    for ax in axes:
        ax.set_xlabel("dT_max (N)")
        ax.grid(alpha=0.3)
    axes[0].set_yscale("symlog", linthresh=1e-3)
    axes[1].legend(fontsize=6, ncol=2, loc="upper left")
    fig.suptitle("Inverse models on synthetic requests (paper Fig. 5) (dotted 0.9, dashed 0.95, solid 1.0)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def run_synthetic(model, names: Sequence[str], weights: Sequence[float], seed: int, n_requests: int,
                  out: str | Path, show_progress: bool = True) -> tuple[list[dict], list[dict]]:
    """Every searcher in ``names`` x weight on the 10 data sets; writes ``synthetic.csv``
    (appended and flushed per data set), ``summary.csv`` and ``fig5_synthetic.png`` to ``out``.

    Args:
      model: the searchers' forward model (``mean_thrust_n(gaits) -> (n,)``).
      names: searcher names (``finsim.controllers.inverse.SEARCHERS``).
      weights: thrust weights ``w_t`` in [0, 1] (``w_k = 1 - w_t``).
      seed: seed of the request sequences and the Monte Carlo samples.
      n_requests: requests per data set.

    Returns:
      the rows (one per request) and :func:`summarise` of them.

    Raises:
      ValueError: a seed or ``n_requests`` that is not an integer in range (named).
    """
    from finsim.controllers.inverse import make_searcher

    check_seed(seed, "seed")
    check_requests(n_requests)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sets = datasets(seed, n_requests)
    total = len(names) * len(weights) * len(sets) * n_requests
    rows: list[dict] = []
    csv_path = out / "synthetic.csv"
    with open(csv_path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        bar = progress(total=total, desc="synthetic", unit="req") if show_progress else None
        for name in names:
            searcher = make_searcher(name, model, seed=seed)
            for wt in weights:
                wk = round(1.0 - wt, 12)
                for k, (dt, reqs) in enumerate(sets):
                    current = INITIAL_GAIT.copy()
                    rng = np.random.default_rng([seed, k, 1])
                    for i, target in enumerate(reqs):
                        t0 = time.perf_counter()
                        res = searcher.search(float(target), current, wt, wk, 0.0, rng=rng)
                        ms = 1e3 * (time.perf_counter() - t0)
                        current = res.gait
                        row = {"dataset": k, "dT_max_n": dt, "request": i,
                               "target_n": float(target), "searcher": name, "w_t": wt, "w_k": wk,
                               **{c: float(v) for c, v in zip(gait_mod.COLUMNS, res.gait)},
                               "thrust_n": res.thrust_n, "thrust_loss_n": res.thrust_loss_n,
                               "kinematic_loss": res.kinematic_loss, "loss": res.loss,
                               "n_evals": res.n_evals, "n_calls": res.n_calls, "search_ms": ms}
                        writer.writerow(row)
                        rows.append(row)
                        if bar is not None:
                            bar.update(1)
                    fh.flush()
        if bar is not None:
            bar.close()
    summary = summarise(rows)
    with open(out / "summary.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(summary[0]))
        w.writeheader()
        w.writerows(summary)
    plot(rows, out / "fig5_synthetic.png")
    return rows, summary
