"""Pick MuJoCo's OpenGL backend before anything imports mujoco or dm_control.

Both read ``MUJOCO_GL`` once, at import. Left unset on a machine without a display,
dm_control tries GLFW first and prints X11 errors on every run even when nothing is
rendered. :func:`set_default_backend` (called at the top of :mod:`finsim.env`) fills
in a working headless default instead; a value the user set always wins, and a
machine with a display keeps dm_control's own choice (GLFW):

* Debian's OSMesa (``libosmesa6``) when present: ``MUJOCO_GL=osmesa``;
* else Mesa's EGL when present: ``MUJOCO_GL=egl``;
* else ``MUJOCO_GL=disable`` (simulation works; ``finsim render`` then says what to
  install).

``PYOPENGL_PLATFORM`` follows ``osmesa`` and ``egl``, as PyOpenGL needs.
"""

from __future__ import annotations

import ctypes.util
import os


def set_default_backend() -> str | None:
    """Set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) if unset; returns the value in force."""
    if "MUJOCO_GL" not in os.environ and not (os.environ.get("DISPLAY")
                                              or os.environ.get("WAYLAND_DISPLAY")):
        if ctypes.util.find_library("OSMesa"):
            os.environ["MUJOCO_GL"] = "osmesa"
        elif ctypes.util.find_library("EGL"):
            os.environ["MUJOCO_GL"] = "egl"
        else:
            os.environ["MUJOCO_GL"] = "disable"
    backend = os.environ.get("MUJOCO_GL")
    if backend in ("osmesa", "egl"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend
