"""MuJoCo's OpenGL backend, chosen before anything imports mujoco or dm_control.

Not a step of the data flow. Two entry points:

* :func:`set_default_backend` (for simulation, called at the top of
  :mod:`finsim.plant.mujoco_vehicle`) fills in a headless default quietly;
* :func:`select_backend` (for ``finsim render``) checks that the backend asked for
  can work and says what to install when it cannot (:class:`RenderBackendError`).


Both libraries read ``MUJOCO_GL`` once, at import. Left unset on a machine without a
display, dm_control tries GLFW first and prints X11 errors on every run even when
nothing is rendered. :func:`set_default_backend` fills in a working headless default
instead; a value the user set always wins, and a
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
import sys

GL_BACKENDS = ("osmesa", "egl", "glfw")
OSMESA_HINT = "install Debian's libosmesa6: apt-get install -y libosmesa6 (or use --gl egl)"
EGL_HINT = "install an EGL driver (Debian: apt-get install -y libegl1 libegl-mesa0) or use --gl osmesa"
GLFW_HINT = "--gl glfw needs a display (DISPLAY or WAYLAND_DISPLAY); use --gl osmesa or egl headless"


class RenderBackendError(RuntimeError):
    """No usable OpenGL backend; the message says what to install or choose."""


def default_backend() -> str:
    """``MUJOCO_GL`` if set, else ``glfw`` with a display, else the headless backend the
    machine has: ``osmesa`` when libOSMesa is present, else ``egl`` when libEGL is, else
    ``osmesa`` (whose check then says what to install). The same order as
    :func:`set_default_backend`."""
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    if env in GL_BACKENDS:
        return env
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return "glfw"
    if ctypes.util.find_library("OSMesa") is None and ctypes.util.find_library("EGL") is not None:
        return "egl"
    return "osmesa"


def select_backend(name: str | None = None) -> str:
    """Check that backend ``name`` can work and set ``MUJOCO_GL``/``PYOPENGL_PLATFORM``.

    Must run before ``mujoco`` is imported in this process (dm_control and
    ``mujoco.Renderer`` fix the platform at import).

    Raises:
      ValueError: ``name`` is not one of :data:`GL_BACKENDS`.
      RenderBackendError: its library is missing (the message says what to install),
        or MuJoCo was already imported with another backend.
    """
    name = default_backend() if name is None else name
    if name not in GL_BACKENDS:
        raise ValueError(f"--gl = {name!r}: must be one of {list(GL_BACKENDS)}")
    if name == "osmesa" and ctypes.util.find_library("OSMesa") is None:
        raise RenderBackendError(f"libOSMesa not found: {OSMESA_HINT}")
    if name == "egl" and ctypes.util.find_library("EGL") is None:
        raise RenderBackendError(f"libEGL not found: {EGL_HINT}")
    if name == "glfw" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RenderBackendError(GLFW_HINT)
    loaded = [m for m in ("mujoco", "OpenGL", "dm_control") if m in sys.modules]
    current = os.environ.get("MUJOCO_GL", "").strip().lower()
    if loaded and current != name:
        raise RenderBackendError(
            f"{', '.join(loaded)} already imported with MUJOCO_GL={current or '(unset)'}; the "
            f"GL backend {name!r} must be chosen before: set MUJOCO_GL={name} "
            f"PYOPENGL_PLATFORM={name} in the environment")
    os.environ["MUJOCO_GL"] = name
    if name in ("osmesa", "egl"):
        os.environ["PYOPENGL_PLATFORM"] = name
    return name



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
