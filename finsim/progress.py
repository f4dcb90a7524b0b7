"""The finsim progress bar (tqdm on stderr), for library functions that report progress.

Not a step of the data flow. Disabled when ``FINSIM_NO_PROGRESS`` is set to a non-empty
value other than ``0``, so logs stay readable.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable


def progress_enabled(no_progress: bool = False) -> bool:
    """Show a progress bar: not ``no_progress`` and ``FINSIM_NO_PROGRESS`` unset or ``0``."""
    return not no_progress and os.environ.get("FINSIM_NO_PROGRESS", "") in ("", "0")


def progress(iterable: Iterable | None = None, total: int | None = None, desc: str = "",
             unit: str = "it", initial: int = 0):
    """The finsim progress bar (tqdm on stderr).

    Disabled when ``FINSIM_NO_PROGRESS`` is set to a non-empty value other than ``0``.
    """
    from tqdm.auto import tqdm

    disable = not progress_enabled()
    return tqdm(iterable, total=total, desc=desc, unit=unit, initial=initial,
                file=sys.stderr, disable=disable, dynamic_ncols=True)
