"""Worst-case search latency: the recorded requests of a closed-loop run, replayed alone.

Step of the data flow: after the loop (rows -> timing report).

The paper's real-time claim is a worst case (0.467 s per call on a Raspberry Pi 4).
A worst case measured while other processes share the cores says more about the
machine's scheduler than about the searcher (one MC call of 12.6 s was seen with two
closed-loop workers and the synthetic benchmark on two cores). So ``finsim reproduce``
keeps its parallel pass for throughput and times the searchers in a second pass, in one
process, one thread, with nothing else of finsim running: every request of a run's CSV
is asked again from the gait the run held at that cycle, with the run's weights, and
each call is timed on its own. The answers are not used (MC's draws differ from the
run's; the gaits are those of the run).
"""

from __future__ import annotations

import csv
import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

GAIT_COLUMNS = ("stroke_amp_deg", "pitch_amp_deg", "flap_freq_hz", "offset_cycles")


@dataclasses.dataclass(frozen=True)
class Latency:
    """Per-call search time of one searcher over replayed requests, s."""

    searcher: str
    n_calls: int
    median_s: float
    p99_s: float
    max_s: float


def read_requests(csv_path: str | Path, initial_gait) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(requests_n (n,), current_gaits (n, 4), w_t (n,))`` of a closed-loop CSV.

    The current gait of row ``k`` is the gait chosen at row ``k - 1`` (``initial_gait``
    for the first row of the file).
    """
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{csv_path}: no rows to replay")
    req = np.array([float(r["thrust_request_n"]) for r in rows])
    chosen = np.array([[float(r[c]) for c in GAIT_COLUMNS] for r in rows])
    current = np.vstack([np.asarray(initial_gait, dtype=float)[None], chosen[:-1]])
    w_t = np.array([float(r["w_t"]) for r in rows])
    return req, current, w_t


def replay(searcher, requests_n, current_gaits, w_t, rng: np.random.Generator,
           progress: Callable[[int], None] | None = None) -> np.ndarray:
    """Time each ``searcher.search`` call on the requests; returns ``(n,)`` seconds.

    One untimed warm-up call first (a lazy thrust map or torch's first call is set-up,
    not a per-cycle cost); the searcher's thrust memo is emptied after it, and then
    filled by the replay itself as in the run.
    """
    searcher.search(float(requests_n[0]), current_gaits[0], float(w_t[0]), 1.0 - float(w_t[0]),
                    rng=np.random.default_rng(0))
    if getattr(searcher, "memo", None) is not None:
        searcher.memo.clear()  # the warm-up's gaits would make the first timed call cheap
    out = np.empty(len(requests_n))
    for k, (t, g, w) in enumerate(zip(requests_n, current_gaits, w_t)):
        t0 = time.perf_counter()
        searcher.search(float(t), g, float(w), 1.0 - float(w), rng=rng)
        out[k] = time.perf_counter() - t0
        if progress is not None:
            progress(1)
    return out


def summarise(name: str, times_s) -> Latency:
    """Median, 99th percentile and maximum of per-call times (s)."""
    t = np.asarray(times_s, dtype=float)
    return Latency(searcher=name, n_calls=len(t), median_s=float(np.median(t)),
                   p99_s=float(np.percentile(t, 99)), max_s=float(np.max(t)))


def markdown(rows: list[Latency], paper_max_s: dict[str, float]) -> str:
    """The latency table beside the paper's worst times (Raspberry Pi 4)."""
    lines = ["| searcher | calls | median (ms) | p99 (ms) | max (ms) | paper max, Pi 4 (ms) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        paper = paper_max_s.get(r.searcher)
        lines.append(f"| {r.searcher} | {r.n_calls} | {1e3 * r.median_s:.2f} | {1e3 * r.p99_s:.2f} "
                     f"| {1e3 * r.max_s:.2f} | {'-' if paper is None else f'{1e3 * paper:.0f}'} |")
    return "\n".join(lines) + "\n"
