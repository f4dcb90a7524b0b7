"""The closed loop over every searcher x weight of a config, in worker processes.

Step of the data flow: the whole loop (:mod:`finsim.experiment.loop`), once per
(searcher, ``w_t``) pair; per-run CSVs, then one merged ``closed_loop.csv``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from finsim.experiment.config import ClosedLoopConfig
from finsim.experiment.loop import RunSummary, default_forward_model, run_closed_loop
from finsim.orphans import exit_with_parent
from finsim.progress import progress as progress_bar
from finsim.threads import one_torch_thread

def run_file_name(searcher: str, w_t: float) -> str:
    """Per-run CSV name, e.g. ``closed_loop_gps_wt0.95.csv``."""
    return f"closed_loop_{searcher}_wt{w_t:g}.csv"


def _grid_worker(config: ClosedLoopConfig, searcher: str, w_t: float, csv_path: str,
                 forward_model, queue) -> RunSummary:
    """One run in a worker process: one torch thread, progress through ``queue``."""
    one_torch_thread()
    progress = None
    if queue is not None:
        buffered = [0]

        def progress(n):  # batch the queue traffic: one message per 25 cycles
            buffered[0] += n
            if buffered[0] >= 25:
                queue.put(buffered[0])
                buffered[0] = 0

    summary = run_closed_loop(config, searcher, w_t, csv_path=csv_path,
                              forward_model=forward_model, progress=progress)
    if queue is not None:
        queue.put(summary.n_cycles % 25)
    return summary


def run_grid(config: ClosedLoopConfig, out_dir: str | os.PathLike, workers: int = 1,
             forward_model=None, show_progress: bool = True) -> list[RunSummary]:
    """Every searcher x weight of ``config``; per-run CSVs, then ``closed_loop.csv``.

    Runs go to ``workers`` processes (``concurrent.futures.ProcessPoolExecutor``, one
    torch thread each) when ``workers > 1``. Each run streams its own CSV, so an
    interrupted grid keeps every row it made; the merged ``closed_loop.csv`` is
    written in (searcher, weight) order when all runs are done.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: must be an integer >= 1")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(s, w) for s in config.searchers for w in config.weights]
    n_total = len(jobs) * config.n_targets * config.cycles_per_target
    summaries: dict[tuple[str, float], RunSummary] = {}
    bar = progress_bar(total=n_total, desc="closed loop", unit="cycle") if show_progress else None
    try:
        if workers <= 1:
            if forward_model is None:
                forward_model = default_forward_model()
            for s, w in jobs:
                summaries[(s, w)] = run_closed_loop(
                    config, s, w, csv_path=out / run_file_name(s, w), forward_model=forward_model,
                    progress=None if bar is None else bar.update)
        else:
            import multiprocessing as mp
            import queue as queue_mod
            from concurrent.futures import ProcessPoolExecutor
            from multiprocessing.managers import SyncManager

            ctx = mp.get_context("spawn")
            manager = SyncManager(ctx=ctx)
            manager.start(exit_with_parent, (os.getpid(),))  # the queue's server, too, ends with the driver
            q = manager.Queue()
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                     initializer=exit_with_parent,
                                     initargs=(os.getpid(),)) as pool:
                futs = {pool.submit(_grid_worker, config, s, w, str(out / run_file_name(s, w)),
                                    forward_model, q): (s, w) for s, w in jobs}
                pending = set(futs)
                while pending:
                    try:
                        n = q.get(timeout=0.2)
                        if bar is not None:
                            bar.update(n)
                    except queue_mod.Empty:
                        pass
                    for f in [f for f in pending if f.done()]:
                        pending.discard(f)
                        summaries[futs[f]] = f.result()
            while not q.empty() and bar is not None:
                bar.update(q.get())
            manager.shutdown()
    finally:
        if bar is not None:
            bar.close()
    ordered = [summaries[j] for j in jobs]
    merge_csvs([out / run_file_name(s, w) for s, w in jobs], out / "closed_loop.csv")
    return ordered


def merge_csvs(parts: Sequence[Path], dest: Path) -> None:
    """Concatenate per-run CSVs (one header) into ``dest``."""
    with open(dest, "w", newline="") as fo:
        for i, p in enumerate(parts):
            with open(p, newline="") as fi:
                header = fi.readline()
                if i == 0:
                    fo.write(header)
                for line in fi:
                    fo.write(line)
