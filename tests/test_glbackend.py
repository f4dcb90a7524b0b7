"""finsim.glbackend: a headless default for MUJOCO_GL that never overrides the user."""

import ctypes.util

from finsim import glbackend


def _clean(monkeypatch):
    for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(k, raising=False)


def test_headless_default_follows_the_libraries_present(monkeypatch):
    _clean(monkeypatch)
    got = glbackend.set_default_backend()
    expected = ("osmesa" if ctypes.util.find_library("OSMesa")
                else "egl" if ctypes.util.find_library("EGL") else "disable")
    assert got == expected
    if expected != "disable":
        import os
        assert os.environ["PYOPENGL_PLATFORM"] == expected


def test_no_library_means_rendering_disabled(monkeypatch):
    _clean(monkeypatch)
    monkeypatch.setattr(glbackend.ctypes.util, "find_library", lambda name: None)
    assert glbackend.set_default_backend() == "disable"


def test_user_choice_and_display_are_left_alone(monkeypatch):
    _clean(monkeypatch)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    assert glbackend.set_default_backend() == "egl"
    _clean(monkeypatch)
    monkeypatch.setenv("DISPLAY", ":0")
    assert glbackend.set_default_backend() is None


def test_importing_the_suite_without_a_display_prints_no_glfw_error():
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "PYOPENGL_PLATFORM")}
    r = subprocess.run([sys.executable, "-c", "import finsim.suite, finsim.gym"], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "GLFW" not in r.stderr
