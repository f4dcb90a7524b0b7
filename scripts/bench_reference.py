"""Shared by the benchmark scripts: the same-run reference and the machine's load.

Reference: a plain ``torch.nn.LSTM(6, 100)`` forward at batch 50 (time-major ``(50, 50,
6)``), one torch thread, timed ``repeats`` times; the median and p99 in ms. A figure
quoted beside it can be compared across machines and loads as a ratio to it.
"""

from __future__ import annotations

import os
import time

import finsim  # noqa: F401  (first: pins the native thread pools before numpy loads them)
import numpy as np


def lstm_reference_ms(repeats: int = 200) -> tuple[float, float]:
    """(median, p99) ms of ``nn.LSTM(6, 100)`` at batch 50, one thread (the caller pins it)."""
    import torch

    lstm = torch.nn.LSTM(6, 100).eval()
    x = torch.randn(50, 50, 6)
    ts = []
    with torch.inference_mode():
        lstm(x)
        for _ in range(repeats):
            t0 = time.perf_counter()
            lstm(x)
            ts.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(ts)), float(np.percentile(ts, 99))


def load_average() -> str:
    """The 1, 5 and 15 min load averages, as ``"0.21 0.30 0.45"``."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def stats_ms(times_ms) -> tuple[float, float, float]:
    """(median, p99, max) of a list of times in ms."""
    a = np.asarray(times_ms, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 99)), float(np.max(a))
