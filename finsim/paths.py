"""Where finsim keeps its files.

* ``PACKAGE_DIR / "checkpoints"``: the shipped forward-model checkpoints.
* ``cache_dir()``: generated data (the virtual tank file), ``$FINSIM_CACHE`` or
  ``~/.cache/finsim``; generated once and reused when its seed and version match.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_DIR = PACKAGE_DIR.parent
MJCF_DIR = REPO_DIR / "models" / "mjcf"
CHECKPOINT_DIR = PACKAGE_DIR / "checkpoints"


def cache_dir() -> Path:
    d = Path(os.environ.get("FINSIM_CACHE", Path.home() / ".cache" / "finsim"))
    d.mkdir(parents=True, exist_ok=True)
    return d
