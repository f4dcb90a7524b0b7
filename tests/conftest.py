"""Test-session setup.

MuJoCo and dm_control pick their OpenGL backend when first imported. Tests import
``finsim.env`` (dm_control) in-process, so the backend is fixed here, before any test
module imports it: OSMesa when Debian's libosmesa6 is present (CI installs it), else
EGL when libEGL is, else left to dm_control. A value the user set wins.
"""

import ctypes.util
import os

if "MUJOCO_GL" not in os.environ:
    if ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
    elif ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
if os.environ.get("MUJOCO_GL") in ("osmesa", "egl"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
