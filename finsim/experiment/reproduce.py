"""The main job, ``finsim reproduce --out results``: every table and figure in one folder.

Not a step of the data flow: it runs all of them in order and collects the results.
Figure numbers are the paper's.

1. Virtual tank data (``finsim.tank.default_data``: cached after the first run), its
   mean-thrust figure and Figure 3 (stroke and pitch histories of the motor model).
2. Forward models (``finsim/checkpoints``): the table beside the paper and Figure 4.
3. Synthetic inverse-model benchmark (:func:`finsim.experiment.synthetic.run_synthetic`,
   Figure 5), in this process.
4. Closed loop on the surrogate plant (:func:`finsim.experiment.grid.run_grid`: every
   searcher x weight, Table 3, Figures 6 and 7) on ``workers`` processes.
5. The same closed loop on the blade-element plant (the LSTM searches, the physics
   flies: model mismatch), when the main plant is the surrogate.
6. Sensitivity of the ordering to the Monte Carlo radius (the paper's one unitless
   constant): MC at a third and three times ``radius_steps_per_n``; to the pricing
   of a reversal: the loop again with ``reversal_pricing = "free-turn"``; and to where
   HJPS and GPS start: the loop again with ``pattern_start = "current"`` (the paper
   read as a local search from the current gait, ``docs/inverse.md``).
7. Latency: the recorded requests of step 4 replayed per searcher in this process, one
   thread, nothing else of finsim running (:mod:`finsim.experiment.latency`): the
   worst-case times of the report. The parallel passes report throughput only.
8. ``summary.md``: the command, versions and git commit, the wall time of each part and
   every table.

Never more processes than ``workers`` at a time (step 3 and 7 run alone). ``--quick``
shrinks every part for a smoke test.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from finsim.experiment import latency as latency_mod
from finsim.experiment.config import ClosedLoopConfig
from finsim.experiment.grid import run_file_name, run_grid
from finsim.experiment.report import PAPER_TABLE3, per_weight_markdown, table3, table3_markdown, write_outputs
from finsim.progress import progress

MC_RADIUS_FACTORS = (1.0 / 3.0, 3.0)  # step 6: MC radius x these, beside the default


def _csv_markdown(path: Path) -> str:
    """A small CSV as a markdown table (the synthetic benchmark's summary.csv)."""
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
    return "\n".join(lines) + ("\n\nFiles: `synthetic/synthetic.csv`, `synthetic/summary.csv`, "
                               "`synthetic/fig5_synthetic.png`.")


def provenance(command: str) -> str:
    """The command, the versions of finsim and its main libraries, and the git commit."""
    import mujoco
    import numpy
    import torch

    import finsim

    commit = "unknown (not a git checkout)"
    try:
        top = Path(__file__).resolve().parents[2]
        r = subprocess.run(["git", "-C", str(top), "rev-parse", "HEAD"], capture_output=True,
                           text=True, timeout=10, check=False)
        if r.returncode == 0 and r.stdout.strip():
            dirty = subprocess.run(["git", "-C", str(top), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=10, check=False).stdout.strip()
            commit = r.stdout.strip() + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    version = getattr(finsim, "__version__", "unknown")
    return (f"Command: `{command}`\n\n"
            f"Versions: finsim {version}, mujoco {mujoco.__version__}, torch {torch.__version__}, "
            f"numpy {numpy.__version__}, Python {sys.version.split()[0]}\n\n"
            f"Commit: {commit}\n")


def _make_searcher(name: str, model, options: dict):
    from finsim.controllers.inverse import make_searcher

    return make_searcher(name, model, **options)


def _mc_radius_default() -> float:
    """The Monte Carlo searcher's default radius per newton, steps/N."""
    import inspect

    from finsim.controllers.inverse.monte_carlo import MonteCarloSearcher

    return float(inspect.signature(MonteCarloSearcher.__init__).parameters["radius_steps_per_n"].default)


def _stage(log: Callable[[str], None], k: int, n: int, what: str) -> None:
    log(f"[{k}/{n}] {what}")


def _ordering(summaries) -> str:
    t = table3(summaries)
    names = [n for n in ("mc", "hjps", "gps") if n in t]
    order = sorted(names, key=lambda n: t[n]["overall_loss"])
    return " < ".join(f"{n.upper()} {t[n]['overall_loss']:.3f}" for n in order)


def reproduce(config: ClosedLoopConfig, out: str | os.PathLike, workers: int, n_requests: int,
              quick: bool = False, out_label: str | os.PathLike | None = None,
              log: Callable[[str], None] | None = None, command: str | None = None) -> dict:
    """Every part (see the module docstring) into folder ``out``; ``config`` is the
    closed loop's (its seed seeds every part), ``n_requests`` the synthetic set size.
    ``log`` gets one line per stage (default: stderr).

    Returns the run-time table (``timing_md``), ``physics_steps``,
    ``closed_loop_wall_s``, ``sim_time_s`` and ``summary_path``.
    """
    if log is None:
        def log(msg: str) -> None:
            print(msg, file=sys.stderr, flush=True)
    out_label = out if out_label is None else out_label
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    sections: list[str] = []
    t_all = time.perf_counter()
    second_plant = "blade-element" if config.plant == "surrogate" else None
    mc_sweep = "mc" in config.searchers and not quick
    free_turn = not quick and config.reversal_pricing == "motor"
    local = tuple(n for n in ("hjps", "gps") if n in config.searchers)
    local_start = not quick and config.pattern_start == "grid" and bool(local)
    n_stages = 5 + (second_plant is not None) + mc_sweep + free_turn + local_start

    # 1. Tank data and Figure 3.
    from finsim import tank as tank_mod
    from finsim.experiment.figures import plot_figure3

    k = 1
    _stage(log, k, n_stages, "virtual tank data (cached after the first run), Figure 3")
    t0 = time.perf_counter()
    tank = tank_mod.default_data(seed=config.seed, progress=True)
    tank_mod.plot_mean_thrust(tank, out / "tank_mean_thrust.png")
    plot_figure3(out / "fig3_stroke_pitch.png")
    timings["tank data (cached) + figures"] = time.perf_counter() - t0
    sections.append(f"## Virtual tank\n\n{tank.n_gaits} gaits, seed {tank.seed} "
                    f"(`{tank_mod.default_path(config.seed)}`); figures `tank_mean_thrust.png`, "
                    "`fig3_stroke_pitch.png` (paper Figure 3).\n")

    # 2. Forward models and Figure 4.
    from finsim import surrogate
    from finsim.surrogate import evaluate as ev

    k += 1
    _stage(log, k, n_stages, "forward models: table beside the paper, Figure 4")
    t0 = time.perf_counter()
    try:
        result = ev.evaluate(tank, progress=True, train_missing=False)
        table = ev.format_table(result)
        ev.plot_histories(tank, result["holdout_models"]["LSTM holdout"], out / "fig4_lstm_thrust.png")
        sections.append("## Forward models (paper Table: mean average-thrust error)\n\n" + table
                        + "\n\nFigure `fig4_lstm_thrust.png` (paper Figure 4).\n")
    except FileNotFoundError as exc:  # a holdout checkpoint not shipped: say so, go on
        sections.append("## Forward models\n\nNot evaluated here: " + str(exc)
                        + " (run `finsim evaluate`, which trains it).\n")
    (out / "forward_models.md").write_text(sections[-1])
    timings["forward-model table"] = time.perf_counter() - t0

    # 3. Synthetic benchmark (Figure 5), alone in this process.
    from finsim.experiment.synthetic import run_synthetic

    k += 1
    _stage(log, k, n_stages, f"synthetic benchmark (Figure 5): {len(config.searchers)} searchers "
           f"x {len(config.weights)} weights x 10 sets x {n_requests} requests")
    t0 = time.perf_counter()
    model = surrogate.resolve_forward_model("default")
    # The paper's searchers and finsim's own; the SciPy/pymoo peers are left to
    # `finsim synthetic` (they take most of its run time; docs/results.md).
    run_synthetic(model, config.searchers, config.weights, config.seed, n_requests, out / "synthetic")
    timings["synthetic benchmark"] = time.perf_counter() - t0
    sections.append("## Synthetic benchmark (paper Figure 5)\n\n"
                    + _csv_markdown(out / "synthetic" / "summary.csv") + "\n")

    # 4. Closed loop, the main plant.
    k += 1
    _stage(log, k, n_stages, f"closed loop, {config.plant} plant (Table 3, Figures 6 and 7), "
           f"{workers} worker(s)")
    t0 = time.perf_counter()
    forward_model = model if workers <= 1 else None
    summaries = run_grid(config, out / "closed_loop", workers=workers, forward_model=forward_model)
    md = write_outputs(config, summaries, out / "closed_loop")
    wall_cl = time.perf_counter() - t0
    timings[f"closed loop, {config.plant} plant ({workers} workers)"] = wall_cl
    steps = sum(r.physics_steps for r in summaries)
    sim = sum(r.sim_time_s for r in summaries)
    sections.append(md.replace("## Closed loop", "## Closed loop (paper Table 3, Figures 6 and 7)", 1)
                    + f"\nThroughput on {workers} worker(s): {steps:,} physics steps, "
                      f"{sim:,.0f} s simulated in {wall_cl:.1f} s wall: "
                      f"{steps / wall_cl:,.0f} physics steps/s, real-time factor {sim / wall_cl:.1f}. "
                      "Times per call in these tables were measured beside the other worker; "
                      "the latency section below is the one to read for worst cases.\n")

    # 5. The same loop on the blade-element plant.
    if second_plant is not None:
        k += 1
        _stage(log, k, n_stages, f"closed loop, {second_plant} plant (model mismatch)")
        t0 = time.perf_counter()
        cfg2 = dataclasses.replace(config, plant=second_plant)
        s2 = run_grid(cfg2, out / "closed_loop_blade_element", workers=workers,
                      forward_model=forward_model)
        md2 = write_outputs(cfg2, s2, out / "closed_loop_blade_element")
        timings[f"closed loop, {second_plant} plant ({workers} workers)"] = time.perf_counter() - t0
        sections.append(md2.replace("## Closed loop", "## Closed loop on the blade-element plant "
                                    "(the LSTM searches, the physics flies)", 1))

    # 6. MC radius sensitivity.
    if mc_sweep:
        k += 1
        _stage(log, k, n_stages, "Monte Carlo radius sensitivity (x1/3, x3)")
        t0 = time.perf_counter()
        lines = ["| MC radius (steps per N) | MC overall loss | ordering of the paper's searchers "
                 "(overall loss, mean over weights) |", "|---|---|---|"]
        base = table3(summaries)
        r0 = _mc_radius_default()
        lines.append(f"| {r0:.3g} (default) | {base['mc']['overall_loss']:.3f} | {_ordering(summaries)} |")
        for f in MC_RADIUS_FACTORS:
            r = r0 * f
            cfg3 = dataclasses.replace(config, searchers=("mc",),
                                       searcher_options=(("mc", "radius_steps_per_n", r),))
            folder = out / f"closed_loop_mc_radius_{r:.3g}"
            s3 = run_grid(cfg3, folder, workers=workers, forward_model=forward_model)
            others = [s for s in summaries if s.searcher != "mc"]
            lines.append(f"| {r:.3g} | {table3(s3)['mc']['overall_loss']:.3f} | "
                         f"{_ordering(list(s3) + others)} |")
        timings["MC radius sensitivity"] = time.perf_counter() - t0
        sections.append("## Sensitivity to the Monte Carlo radius\n\nMC rerun with the radius per "
                        "newton of thrust gap at a third and three times the default; HJPS and "
                        "GPS as in Table 3.\n\n" + "\n".join(lines) + "\n")

    # 6b. The paper's symmetry read literally: the fin turns round for free.
    if free_turn:
        k += 1
        _stage(log, k, n_stages, "closed loop, free fin turn (reversal pricing 'free-turn')")
        t0 = time.perf_counter()
        cfg4 = dataclasses.replace(config, reversal_pricing="free-turn")
        s4 = run_grid(cfg4, out / "closed_loop_free_turn", workers=workers, forward_model=forward_model)
        timings["closed loop, free fin turn"] = time.perf_counter() - t0
        sections.append("## Sensitivity to the reversal pricing: the fin turns for free\n\n"
                        "The same closed loop with `reversal_pricing = \"free-turn\"`: a change of "
                        "thrust sign costs no kinematic loss for the fin's turn, as the paper's "
                        "symmetry implies if read literally (finsim's default prices the pitch "
                        "flip, docs/inverse.md). Files in `closed_loop_free_turn/`.\n\n"
                        + table3_markdown(s4) + "\n\nOrdering of the paper's searchers: "
                        + _ordering(s4) + ".\n")

    # 6c. HJPS and GPS as purely local searches from the current gait.
    if local_start:
        k += 1
        _stage(log, k, n_stages, "closed loop, HJPS and GPS from the current gait (pattern_start 'current')")
        t0 = time.perf_counter()
        cfg5 = dataclasses.replace(config, searchers=local, pattern_start="current")
        s5 = run_grid(cfg5, out / "closed_loop_local_start", workers=workers, forward_model=forward_model)
        timings["closed loop, local start"] = time.perf_counter() - t0
        others = [s for s in summaries if s.searcher not in local]
        sections.append("## Sensitivity to the start of the pattern searches\n\n"
                        "HJPS and GPS again with `pattern_start = \"current\"`: Algorithm 1's "
                        "initial solution is the current command (its pitch flip on a reversal "
                        "where that is cheaper), without the experimental grid among the "
                        "candidates (finsim's default, docs/inverse.md). MC and MAP as in "
                        "Table 3. Files in `closed_loop_local_start/`.\n\n"
                        + table3_markdown(s5) + "\n\n" + per_weight_markdown(s5) + "\n\nOrdering of the paper's searchers: "
                        + _ordering(list(s5) + others) + ".\n")

    # 7. Latency, alone.
    k += 1
    _stage(log, k, n_stages, "latency: recorded requests replayed per searcher, alone, one thread")
    t0 = time.perf_counter()
    lat_rows = []
    recorded = {(name, w): latency_mod.read_requests(out / "closed_loop" / run_file_name(name, w),
                                                     config.initial_gait)
                for name in config.searchers for w in config.weights}
    bar = progress(total=sum(len(v[0]) for v in recorded.values()), desc="latency", unit="call")
    for name in config.searchers:
        searcher = _make_searcher(name, model, config.options_for(name))
        times = [latency_mod.replay(searcher, *recorded[(name, w)], np.random.default_rng(config.seed),
                                    progress=bar.update)
                 for w in config.weights]
        lat_rows.append(latency_mod.summarise(name, np.concatenate(times)))
    bar.close()
    timings["latency replay"] = time.perf_counter() - t0
    paper_max = {n: v["max_time_s"] for n, v in PAPER_TABLE3.items()}
    sections.append("## Search latency (worst case, one process alone, one thread)\n\n"
                    "Every request of the closed-loop runs above (all weights), asked again from "
                    "the gait the run held, timed call by call with no other finsim process "
                    "running.\n\n" + latency_mod.markdown(lat_rows, paper_max))

    total = time.perf_counter() - t_all
    timing_md = "\n".join(["## Run time", "", "| part | wall time (s) |", "|---|---|"]
                          + [f"| {name} | {v:.1f} |" for name, v in timings.items()]
                          + [f"| **total** | {total:.1f} |", ""])
    if command is None:
        command = "finsim reproduce --out " + str(out_label) + (" --quick" if quick else "")
    head = (f"# finsim reproduction\n\n{provenance(command)}\n"
            f"Seed {config.seed}, plant {config.plant}, {config.n_targets} targets "
            f"({config.target_mode}) x {config.cycles_per_target} cycles, searchers "
            f"{', '.join(config.searchers)}, w_t {', '.join(f'{w:g}' for w in config.weights)}.\n")
    (out / "summary.md").write_text("\n".join([head, timing_md] + sections))
    return {"timing_md": timing_md, "physics_steps": steps, "closed_loop_wall_s": wall_cl,
            "sim_time_s": sim, "summary_path": out / "summary.md", "latency": lat_rows}
