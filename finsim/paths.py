"""Where finsim keeps its files.

* ``PACKAGE_DIR / "checkpoints"``: the shipped forward-model checkpoints.
* ``MJCF_DIR``: the MJCF models. A wheel ships the repository's ``models/mjcf/`` as
  package data ``finsim/models/mjcf`` (read through :mod:`importlib.resources`); a source
  checkout or an editable install reads the repository's folder.
* ``cache_dir()``: generated data (the virtual tank file), ``$FINSIM_CACHE`` or
  ``~/.cache/finsim``; generated once and reused when its seed and version match.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_DIR = PACKAGE_DIR.parent


def _mjcf_dir() -> Path:
    # MuJoCo opens the scene and its <include>s by file name, so the models must be a real
    # folder: a wheel unpacks into one (package data), a source checkout has the repository's.
    shipped = importlib.resources.files("finsim") / "models" / "mjcf"
    if shipped.is_dir():
        return Path(str(shipped))
    return REPO_DIR / "models" / "mjcf"


MJCF_DIR = _mjcf_dir()
CHECKPOINT_DIR = PACKAGE_DIR / "checkpoints"


def cache_dir() -> Path:
    d = Path(os.environ.get("FINSIM_CACHE", Path.home() / ".cache" / "finsim"))
    d.mkdir(parents=True, exist_ok=True)
    return d
