"""The experiments: the closed loop, the synthetic inverse benchmark, the sweep, the reproduction.

Step of the data flow: the whole loop (noisy position -> Kalman filter -> PID -> thrust
request -> inverse model -> next gait -> plant), and the open-loop benchmark of the
inverse model alone.

* :mod:`.config`: :class:`ClosedLoopConfig` and its TOML;
* :mod:`.loop`: one closed-loop run (:func:`iter_closed_loop`, :func:`run_closed_loop`);
* :mod:`.grid`: every searcher x weight in worker processes (:func:`run_grid`);
* :mod:`.report`: Table 3 and Figures 6 and 7 (:func:`write_outputs`);
* :mod:`.synthetic`, :mod:`.sweep`, :mod:`.reproduce`: the other jobs.

The closed loop's public names are re-exported here.
"""

from __future__ import annotations

from finsim.experiment.config import (DEFAULT_SEARCHERS, DEFAULT_WEIGHTS, ClosedLoopConfig,
                                      config_from_dict, known_searchers, load_config)
from finsim.experiment.grid import merge_csvs, run_file_name, run_grid
from finsim.experiment.loop import CSV_COLUMNS, RunSummary, iter_closed_loop, make_plant, run_closed_loop
from finsim.experiment.report import (PAPER_TABLE3, per_weight_markdown, plot_figure6, plot_figure7,
                                      table3, table3_markdown, write_outputs)

__all__ = ["CSV_COLUMNS", "DEFAULT_SEARCHERS", "DEFAULT_WEIGHTS", "PAPER_TABLE3", "ClosedLoopConfig",
           "RunSummary", "config_from_dict", "iter_closed_loop", "known_searchers", "load_config",
           "make_plant", "merge_csvs", "per_weight_markdown", "plot_figure6", "plot_figure7",
           "run_closed_loop", "run_file_name", "run_grid", "table3", "table3_markdown", "write_outputs"]
