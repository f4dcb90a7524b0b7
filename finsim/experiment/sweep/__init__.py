"""Controller-gain sweeps (``finsim sweep CONFIG.toml``): config, engines, results file, report.

Step of the data flow: wraps the whole loop (PID -> inverse model -> vehicle); each
point of a sweep is one closed-loop run (:mod:`finsim.experiment.loop`) with its own PID
gains, searcher, thrust weight and seed, scored by its overall loss.

Config (TOML; ``configs/sweep_example.toml`` is a commented example, ``docs/sweep.md``
the reference)::

    [run]                 # passed to every run; part of every point's id
    function = "finsim.experiment.sweep.engines:closed_loop_point"  # point dict -> metrics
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

from finsim.experiment.sweep.config import (AXES, CONFIG_COPY, DEFAULT_RUN_FUNCTION, GAINS, HEATMAP_PNG,
                                            RESULTS_FILE, SUMMARY_CSV, SUMMARY_MD, SweepConfig,
                                            load_config, parse_config, point_id)
from finsim.experiment.sweep.engines import closed_loop_point, resolve_function, run_point, run_sweep
from finsim.experiment.sweep.report import heatmap_grid, plot_heatmap, summarise, write_summary
from finsim.experiment.sweep.results import ResultsWriter, SweepFileError, read_results

__all__ = ["AXES", "CONFIG_COPY", "DEFAULT_RUN_FUNCTION", "GAINS", "HEATMAP_PNG", "RESULTS_FILE",
           "SUMMARY_CSV", "SUMMARY_MD", "ResultsWriter", "SweepConfig", "SweepFileError",
           "closed_loop_point", "heatmap_grid", "load_config", "parse_config", "plot_heatmap",
           "point_id", "read_results", "resolve_function", "run_point", "run_sweep", "summarise",
           "write_summary"]
