"""torch's CPU thread count, set in one place.

Not a step of the data flow. A shared CPU makes multi-threaded small batches 5-20x
slower (docs/benchmarks.md), so the experiments run one torch thread per process;
:func:`torch_threads` sets another count for a block and puts the old one back.
"""

from __future__ import annotations

import contextlib


def set_torch_threads(n: int) -> None:
    """``torch.set_num_threads(n)``; nothing when torch is not installed."""
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(int(n))


def one_torch_thread() -> None:
    """One torch thread in this process (one core per process, as onboard)."""
    set_torch_threads(1)


@contextlib.contextmanager
def torch_threads(n: int | None):
    """Run a block with ``n`` torch threads (None or 0: leave the count alone)."""
    import torch

    prev = torch.get_num_threads()
    if n:
        torch.set_num_threads(int(n))
    try:
        yield
    finally:
        if n:
            torch.set_num_threads(prev)
