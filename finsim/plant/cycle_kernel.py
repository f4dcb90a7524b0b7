"""The optional compiled cycle kernel of the MuJoCo plant (``finsim/plant/_cycle.c``).

Step of the data flow: plant (one flapping cycle of physics steps without Python per
step). :mod:`finsim.plant.mujoco_vehicle` uses it when :func:`cycle_kernel_available`
and runs the same statements in Python otherwise.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

try:  # the optional cycle kernel (finsim/plant/_cycle.c): same statements, no Python per step
    from finsim.plant import _cycle
except ImportError:  # not built (no C compiler at install): the Python loops run instead
    _cycle = None

_MJ_STEP_ADDRESS: int | None = None


def cycle_kernel_available() -> bool:
    """True when the compiled cycle kernel and ``mj_step``'s address in libmujoco are there.

    The kernel (``finsim/plant/_cycle.c``) runs a cycle's physics steps in C with the
    statements of the Python loop in :meth:`finsim.plant.mujoco_vehicle.UUVEnv._run`, in the
    same order and float64 arithmetic, so both give bit-identical trajectories
    (``tests/test_plant_cycle_kernel.py``).
    """
    global _MJ_STEP_ADDRESS
    if _cycle is None:
        return False
    if _MJ_STEP_ADDRESS is None:
        import ctypes

        libs = sorted(Path(mujoco.__file__).parent.glob("libmujoco*"))
        if not libs:
            return False
        try:  # the library the bindings already loaded: dlopen returns the same handle
            _MJ_STEP_ADDRESS = int(ctypes.cast(ctypes.CDLL(str(libs[0])).mj_step, ctypes.c_void_p).value)
        except (OSError, AttributeError):
            return False
    return True


def kernel():
    """The compiled module (only after :func:`cycle_kernel_available` returned True)."""
    return _cycle


def mj_step_address() -> int:
    """``mj_step``'s address in the loaded libmujoco (after :func:`cycle_kernel_available`)."""
    assert _MJ_STEP_ADDRESS is not None, "cycle_kernel_available() must be True first"
    return _MJ_STEP_ADDRESS
