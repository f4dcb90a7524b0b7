"""The main job, ``finsim reproduce --out results``: every table and figure in one folder.

Not a step of the data flow: it runs all of them in order and collects the results.

1. The virtual tank data (``finsim.tank.default_data``: cached after the first run) and
   its mean-thrust figure.
2. The shipped forward models (``finsim/checkpoints``) and the forward-model table beside
   the paper (``finsim.surrogate.evaluate.evaluate``) with the Figure-4 PNG.
3. The synthetic inverse-model benchmark (``finsim synthetic``: CSV, summary, Figure 3).
4. The closed-loop experiment (:func:`finsim.experiment.grid.run_grid`: every searcher x the three
   weights on the surrogate plant, Table 3, Figures 5 and 6), on ``--workers`` processes
   with one torch thread each.
5. ``summary.md``: every table, the wall time of each part, the closed loop's physics
   steps per second and real-time factor.

``--quick`` shrinks every part (2 targets x 3 cycles, 5 synthetic requests per set, two
searchers, one weight) for a smoke test; the sizes can also be set one by one.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from finsim.experiment.config import ClosedLoopConfig
from finsim.experiment.grid import run_grid
from finsim.experiment.report import write_outputs


def _csv_markdown(path: Path) -> str:
    """A small CSV as a markdown table (the synthetic benchmark's summary.csv)."""
    import csv

    if not path.exists():
        return f"(no `{path.name}` written)"
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return f"(`{path.name}` is empty)"

    def cell(v: str) -> str:
        try:
            f = float(v)
        except ValueError:
            return v
        return v if f.is_integer() else f"{f:.4g}"

    lines = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows[1:]]
    return "\n".join(lines) + f"\n\nFiles: `synthetic/synthetic.csv`, `synthetic/{path.name}`, `synthetic/synthetic.png`."


def _write(path: Path, text: str) -> None:
    path.write_text(text)


def reproduce(config: ClosedLoopConfig, out: str | os.PathLike, workers: int, n_requests: int,
              quick: bool = False, out_label: str | os.PathLike | None = None) -> dict:
    """Every part (see the module docstring) into folder ``out``; ``config`` is the
    closed loop's (its seed seeds every part), ``n_requests`` the synthetic set size.

    Returns the run-time table (``timing_md``), ``physics_steps``,
    ``closed_loop_wall_s``, ``sim_time_s`` and ``summary_path``.
    """
    out_label = out if out_label is None else out_label
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    sections: list[str] = []
    t_all = time.perf_counter()

    # 1. Tank data.
    from finsim import tank as tank_mod

    t0 = time.perf_counter()
    tank = tank_mod.default_data(seed=config.seed, progress=True)
    tank_mod.plot_mean_thrust(tank, out / "tank_mean_thrust.png")
    timings["tank data (cached) + figure"] = time.perf_counter() - t0
    sections.append(f"## Virtual tank\n\n{tank.n_gaits} gaits, seed {tank.seed} "
                    f"(`{tank_mod.default_path(config.seed)}`); figure `tank_mean_thrust.png`.\n")

    # 2. Forward models and their table.
    from finsim import surrogate
    from finsim.surrogate import evaluate as ev

    t0 = time.perf_counter()
    try:
        result = ev.evaluate(tank, progress=True, train_missing=False)
        table = ev.format_table(result)
        ev.plot_histories(tank, result["holdout_models"]["LSTM holdout"], out / "forward_fig4.png")
        sections.append("## Forward models (paper Table: mean average-thrust error)\n\n" + table
                        + "\n\nFigure `forward_fig4.png`.\n")
    except FileNotFoundError as exc:  # a holdout checkpoint not shipped: say so, go on
        sections.append("## Forward models\n\nNot evaluated here: " + str(exc)
                        + " (run `finsim evaluate`, which trains it).\n")
    _write(out / "forward_models.md", sections[-1])
    timings["forward-model table"] = time.perf_counter() - t0

    # 3. Synthetic benchmark: `finsim synthetic` in a child process, alongside the
    # closed loop (the two together keep both cores busy).
    import subprocess
    import sys

    t_syn = time.perf_counter()
    syn_argv = [sys.executable, "-m", "finsim.cli", "synthetic", "--out", str(out / "synthetic"),
                "--seed", str(config.seed), "--n-requests", str(n_requests),
                # The paper's searchers and finsim's own; the SciPy/pymoo peers are left
                # to `finsim synthetic` (they take most of its run time; docs/results.md).
                "--searchers", ",".join(config.searchers)]
    if quick:
        syn_argv += ["--weights", "1.0"]
    syn_log = open(out / "synthetic.log", "w")
    syn_proc = subprocess.Popen(syn_argv, stdout=syn_log, stderr=subprocess.STDOUT,
                                env={**os.environ, "FINSIM_NO_PROGRESS": "1"})

    # 4. Closed loop.
    t0 = time.perf_counter()
    forward_model = surrogate.resolve_forward_model("default") if workers <= 1 else None
    summaries = run_grid(config, out / "closed_loop", workers=workers,
                            forward_model=forward_model)
    md = write_outputs(config, summaries, out / "closed_loop")
    wall_cl = time.perf_counter() - t0
    timings["closed loop"] = wall_cl
    steps = sum(r.physics_steps for r in summaries)
    sim = sum(r.sim_time_s for r in summaries)
    sections.append(md.replace("## Closed loop", "## Closed loop (paper Table 3, Figures 5 and 6)", 1)
                    + f"\nWhole closed loop on {workers} worker(s): {steps:,} physics steps, "
                      f"{sim:,.0f} s simulated in {wall_cl:.1f} s wall: "
                      f"{steps / wall_cl:,.0f} physics steps/s, real-time factor {sim / wall_cl:.1f}.\n")

    syn_code = syn_proc.wait()
    syn_log.close()
    timings["synthetic benchmark (concurrent with the closed loop)"] = time.perf_counter() - t_syn
    if syn_code != 0:
        raise ValueError(f"finsim synthetic failed (exit {syn_code}); see {out / 'synthetic.log'}")
    sections.insert(-1, "## Synthetic benchmark (paper Figure 3)\n\n"
                    + _csv_markdown(out / "synthetic" / "summary.csv") + "\n")

    total = time.perf_counter() - t_all
    timing_md = "\n".join(["## Run time", "", "| part | wall time (s) |", "|---|---|"]
                          + [f"| {k} | {v:.1f} |" for k, v in timings.items()]
                          + [f"| **total** | {total:.1f} |", ""])
    cmd = "finsim reproduce --out " + str(out_label) + (" --quick" if quick else "")
    head = (f"# finsim reproduction\n\nMade by `{cmd}` (seed {config.seed}, plant {config.plant}, "
            f"{config.n_targets} targets x {config.cycles_per_target} cycles, searchers "
            f"{', '.join(config.searchers)}, w_t {', '.join(f'{w:g}' for w in config.weights)}).\n")
    _write(out / "summary.md", "\n".join([head, timing_md] + sections))
    return {"timing_md": timing_md, "physics_steps": steps, "closed_loop_wall_s": wall_cl,
            "sim_time_s": sim, "summary_path": out / "summary.md"}
