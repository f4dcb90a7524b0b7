"""Worker processes that exit when their driver dies.

Not a step of the data flow. The closed-loop grid (:mod:`finsim.experiment.grid`) and
the gain sweep (:mod:`finsim.experiment.sweep.engines`) run their points in ``spawn``
worker processes of 350-640 MB each. If the driver is killed (``kill -9``, the OOM
killer) nothing tells them, and they would run on and even finish their CSVs.

:func:`exit_with_parent` is the pool initializer of those workers: a daemon thread polls
``os.getppid()`` and ends the process (``os._exit``, no clean-up that could block) once
the parent it was started by is gone (the worker is re-parented, so its parent pid
changes). A poll rather than Linux's ``PR_SET_PDEATHSIG``: that signal fires when the
*thread* that started the worker ends, which for a pool is not the driver's death.
"""

from __future__ import annotations

import os
import threading
from typing import Final

POLL_S: Final = 0.5  # how often a worker looks at its parent pid, s
EXIT_CODE: Final = 70  # exit status of a worker whose driver died (EX_SOFTWARE)


def _watch(parent_pid: int, poll_s: float) -> None:
    stop = threading.Event()
    while not stop.wait(poll_s):
        if os.getppid() != parent_pid:
            os._exit(EXIT_CODE)


def exit_with_parent(parent_pid: int | None = None, poll_s: float = POLL_S) -> None:
    """Start the watchdog thread that ends this process once its parent has died.

    Call it first thing in a worker process (a ``ProcessPoolExecutor`` ``initializer``
    with ``initargs=(os.getpid(),)``, a ``SyncManager.start`` initializer).
    ``parent_pid``: the driver's pid (default: the current parent); a worker whose
    parent is already another process exits at once. Idempotent per process.
    """
    global _started
    if _started:
        return
    _started = True
    parent_pid = os.getppid() if parent_pid is None else int(parent_pid)
    if os.getppid() != parent_pid:
        os._exit(EXIT_CODE)
    threading.Thread(target=_watch, args=(parent_pid, float(poll_s)),
                     name="finsim-exit-with-parent", daemon=True).start()


_started = False
