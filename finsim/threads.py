"""Thread pools (torch, OpenMP, BLAS), set in one place.

Not a step of the data flow. A shared CPU makes multi-threaded small batches 5-20x
slower (docs/benchmarks.md), so the experiments run one torch thread per process;
:func:`torch_threads` sets another count for a block and puts the old one back.

:func:`pin_native_pools` (called by ``finsim/__init__.py``, before numpy or torch can be
imported through finsim) pins the native pools that read their size from the
environment when they load: OpenBLAS (numpy's), MKL and OpenMP (torch's) to one
thread, and OpenMP's idle threads to sleep rather than spin (``OMP_WAIT_POLICY=PASSIVE``;
onnxruntime's own spinning is off in ``finsim.surrogate.infer``). Why: with the two
cores shared by a few processes, pools of two spinning threads per process took cores
from each other and the closed loop ran 5-8x slower instead of 2-3x (issue 13). Every
variable the user has set wins (``os.environ.setdefault``): that is how to ask for more
threads, e.g. ``OMP_NUM_THREADS=2 finsim train``. A process that imported numpy before
finsim keeps the pools numpy started with.
"""

from __future__ import annotations

import contextlib
import os

# Environment variables read by the native thread pools at load time, and their pinned value.
NATIVE_POOL_ENV = {
    "OMP_NUM_THREADS": "1",  # OpenMP (torch's intra-op pool, libgomp / libiomp)
    "OPENBLAS_NUM_THREADS": "1",  # numpy's OpenBLAS
    "MKL_NUM_THREADS": "1",  # torch's MKL
    "OMP_WAIT_POLICY": "PASSIVE",  # idle OpenMP threads sleep instead of spinning
}


def pin_native_pools() -> dict[str, str]:
    """Set every :data:`NATIVE_POOL_ENV` variable the user has not set; returns the values in force."""
    for name, value in NATIVE_POOL_ENV.items():
        os.environ.setdefault(name, value)
    return {name: os.environ[name] for name in NATIVE_POOL_ENV}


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
    """Run a block with ``n`` torch threads (None or 0, or the count already set: leave it alone)."""
    import torch

    prev = torch.get_num_threads()
    change = bool(n) and int(n) != prev
    if change:
        torch.set_num_threads(int(n))
    try:
        yield
    finally:
        if change:
            torch.set_num_threads(prev)
