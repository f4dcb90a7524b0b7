"""finsim: MuJoCo physics-in-the-loop simulator for a two-fin flapping-fin UUV.

Data flows one way, one module per step:
gait (:mod:`finsim.gait`) -> motor histories (:mod:`finsim.motor`) -> hydrodynamics
(:mod:`finsim.hydro`, :mod:`finsim.tank`) or surrogate (:mod:`finsim.surrogate`) ->
thrust -> plant (:mod:`finsim.plant`: the MuJoCo vehicle or a point mass) -> sensors ->
estimator and PID (:mod:`finsim.controllers`) -> thrust request -> inverse model
(:mod:`finsim.controllers.inverse`) -> next gait.

The experiments that run the loop are :mod:`finsim.experiment`; the ``finsim`` command is
:mod:`finsim.cli`. ``docs/architecture.md`` lists every module and what it may import.
"""

import importlib.abc
import importlib.util
import sys
from pathlib import Path

__version__ = "0.1.0"  # the one version source (pyproject.toml reads it: dynamic = ["version"])

# The repository keeps the controllers at its top level (controllers/, the project's
# layout); an installed finsim ships them as finsim.controllers (pyproject.toml's
# package-dir), and so does an editable install. A source checkout run with
# PYTHONPATH=<repo> has neither: this finder maps finsim.controllers onto the top-level
# folder, and only in a source checkout: the folder beside the package, no controllers
# inside it (an installed finsim has finsim/controllers), and the checkout's
# pyproject.toml beside both (so a foreign top-level ``controllers`` package in
# site-packages is never taken for ours).
_PACKAGE_DIR = Path(__file__).resolve().parent
_SOURCE_CONTROLLERS = _PACKAGE_DIR.parent / "controllers"


def _is_source_checkout() -> bool:
    """True when this finsim runs from its repository (``<repo>/finsim``, ``<repo>/controllers``)."""
    if (_PACKAGE_DIR / "controllers").exists() or not (_SOURCE_CONTROLLERS / "__init__.py").is_file():
        return False
    try:
        text = (_PACKAGE_DIR.parent / "pyproject.toml").read_text(encoding="utf-8")
    except OSError:
        return False
    return 'name = "finsim"' in text


class _SourceTreeFinder(importlib.abc.MetaPathFinder):
    """Finds ``finsim.controllers`` (and below) in a source checkout's ``controllers/``."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "finsim.controllers":
            return None  # its submodules are found through its __path__
        return importlib.util.spec_from_file_location(
            fullname, _SOURCE_CONTROLLERS / "__init__.py",
            submodule_search_locations=[str(_SOURCE_CONTROLLERS)])


if _is_source_checkout() and not any(isinstance(f, _SourceTreeFinder) for f in sys.meta_path):
    # First, before an editable install's finder: a second checkout of the same project
    # (a git worktree) run with PYTHONPATH=<it> must import its own controllers, not the
    # ones of the checkout the virtual environment was installed from.
    sys.meta_path.insert(0, _SourceTreeFinder())

from finsim.threads import pin_native_pools as _pin_native_pools  # noqa: E402

_pin_native_pools()  # one thread per native pool unless the environment asks (finsim/threads.py)
