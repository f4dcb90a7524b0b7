"""Tests of finsim.render: GL backend selection, replay, overlay, and an offscreen clip.

The GL tests run the renderer in a subprocess: MuJoCo fixes its GL platform when it is
first imported, and other test modules may already have imported it in this process.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from finsim import glbackend, render


def available_backend() -> str | None:
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    if ctypes.util.find_library("EGL"):
        return "egl"
    return None


GL = available_backend()
needs_gl = pytest.mark.skipif(GL is None, reason="no OpenGL backend: install Debian's "
                                                  "libosmesa6 (or an EGL driver)")


def red_pixels(img: np.ndarray) -> int:
    """Pixels of the target marker's red (the scene's 'marker' material)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return int(np.sum((r > 150) & (g < 90) & (b < 90)))


# ------------------------------------------------------------------ GL backend
@pytest.fixture(autouse=True)
def restore_gl_env(monkeypatch):
    """select_backend writes MUJOCO_GL/PYOPENGL_PLATFORM: restore them after each test."""
    for var in ("MUJOCO_GL", "PYOPENGL_PLATFORM"):
        if var in os.environ:
            monkeypatch.setenv(var, os.environ[var])
        else:
            monkeypatch.delenv(var, raising=False)


def test_missing_osmesa_names_the_package(monkeypatch):
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    with pytest.raises(glbackend.RenderBackendError,
                       match=r"apt-get install -y libosmesa6 \(or use --gl egl\)"):
        glbackend.select_backend("osmesa")


def test_cli_without_osmesa_prints_the_hint_and_fails(monkeypatch, capsys, tmp_path):
    from finsim import cli

    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    code = cli.main(["render", "--gl", "osmesa", "--out", str(tmp_path / "x.mp4")])
    assert code != 0
    err = capsys.readouterr().err
    assert "install Debian's libosmesa6: apt-get install -y libosmesa6 (or use --gl egl)" in err
    assert "Traceback" not in err
    assert not (tmp_path / "x.mp4").exists()


def test_backend_must_be_chosen_before_mujoco_is_imported(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", object())  # as if already imported
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: "lib" + name + ".so")
    with pytest.raises(glbackend.RenderBackendError, match="already imported with MUJOCO_GL=egl"):
        glbackend.select_backend("osmesa")
    assert glbackend.select_backend("egl") == "egl"  # the one already in use is fine


def test_select_backend_sets_the_environment(monkeypatch):
    for m in ("mujoco", "OpenGL", "dm_control"):
        monkeypatch.delitem(sys.modules, m, raising=False)
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: "lib" + name + ".so")
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert glbackend.default_backend() == "osmesa"  # headless default
    assert glbackend.select_backend(None) == "osmesa"
    assert os.environ["MUJOCO_GL"] == os.environ["PYOPENGL_PLATFORM"] == "osmesa"
    with pytest.raises(ValueError, match="--gl = 'vulkan'"):
        glbackend.select_backend("vulkan")
    with pytest.raises(glbackend.RenderBackendError, match="needs a display"):
        glbackend.select_backend("glfw")


@pytest.mark.parametrize("w, h", [(641, 360), (640, 8), (640.0, 360)])
def test_frame_size_must_be_even_integers(w, h):
    with pytest.raises(ValueError, match="must be an even integer"):
        render.check_size(w, h)


# ---------------------------------------------------------------------- replay
def constant_acceleration_recording(a=0.3, v0=0.2, x0=1.0, periods=(0.8, 0.5, 0.6)):
    t = np.concatenate([[0.0], np.cumsum(periods)])
    n = len(periods)
    return render.Recording(
        boundary_time_s=t, boundary_position_m=x0 + v0 * t + 0.5 * a * t**2,
        boundary_velocity_m_s=v0 + a * t,
        gaits=np.tile([40.0, 30.0, 1.25, 0.0], (n, 1)), target_m=np.full(n, 5.0),
        thrust_request_n=np.full(n, 1.0), thrust_applied_n=np.full(n, 0.9),
        target_range_m=(0.0, 10.0))


def test_hull_replay_is_exact_for_constant_acceleration():
    a, v0, x0 = 0.3, 0.2, 1.0
    rec = constant_acceleration_recording(a, v0, x0)
    t = np.linspace(0, rec.duration_s, 97)
    np.testing.assert_allclose(rec.hull_position_m(t), x0 + v0 * t + 0.5 * a * t**2,
                               rtol=0, atol=1e-12)


def test_fins_follow_the_motor_model_over_a_cycle():
    from finsim.motor import MotorModel

    rec = constant_acceleration_recording(periods=(0.8,))
    times = np.linspace(0, 0.8, 65)[:-1]
    states = render.frame_states(rec, times)
    stroke = np.array([s.fin_angles_rad[0] for s in states])
    pitch = np.array([s.fin_angles_rad[1] for s in states])
    assert all(s.fin_angles_rad[0] == s.fin_angles_rad[2] for s in states)  # mirror fins
    h = MotorModel().histories(rec.gaits[:1], samples_per_cycle=64)
    np.testing.assert_allclose(np.degrees(stroke), h.stroke_deg[0], atol=1e-9)
    np.testing.assert_allclose(np.degrees(pitch), h.pitch_deg[0], atol=1e-9)
    # the fins flap: a full stroke of nearly +-40 deg, and the pitch switches sign
    assert np.degrees(stroke.max()) > 35 and np.degrees(stroke.min()) < -35
    assert pitch.max() > 0 > pitch.min()


# --------------------------------------------------------------------- overlay
def test_overlay_marks_target_and_hull_on_the_track_bar():
    h, w = 120, 200
    frame = np.full((h, w, 3), 60, dtype=np.uint8)
    st = render.FrameState(time_s=1.5, hull_position_m=2.0, fin_angles_rad=(0, 0, 0, 0),
                           target_m=7.5, thrust_request_n=1.2, thrust_applied_n=1.1,
                           gait=(40, 30, 1.5, 0.0))
    out = render.draw_overlay(frame, st, (0.0, 10.0))
    assert out.shape == frame.shape and out.dtype == np.uint8
    assert not np.array_equal(out[:20, :100], frame[:20, :100])  # text box drawn
    y = h - max(6, h // 18)
    r = max(2, h // 60)
    x0, x1 = int(0.05 * w), int(0.95 * w)
    xt = int(round(x0 + 0.75 * (x1 - x0)))
    xh = int(round(x0 + 0.2 * (x1 - x0)))
    assert tuple(out[y - r - 1, xt]) == render.MARKER_RGB
    assert tuple(out[y, xh]) == render.HULL_RGB
    assert np.array_equal(out[h // 2, w // 2], frame[h // 2, w // 2])  # scene untouched


# ------------------------------------------------------------------ GL, offscreen
def run_py(code: str, timeout=240) -> subprocess.CompletedProcess:
    env = dict(os.environ, FINSIM_NO_PROGRESS="1")
    env.pop("MUJOCO_GL", None)
    env.pop("PYOPENGL_PLATFORM", None)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.render
@needs_gl
def test_target_marker_is_drawn_where_the_target_is(tmp_path):
    out = tmp_path / "frames.npz"
    proc = run_py(f"""
        import numpy as np
        from finsim import glbackend, render
        glbackend.select_backend({GL!r})
        def state(target):
            return render.FrameState(0.5, 0.0, (0.5, -0.4, 0.5, -0.4), target, 1.0, 1.0,
                                     (40, 30, 1.5, 0.0))
        with render.SceneRenderer(160, 90, "side", 256) as r:
            near = r.render(state(0.4))
            far = r.render(state(9.0))
            flap = r.render(render.FrameState(0.5, 0.0, (-0.5, 0.4, -0.5, 0.4), 9.0, 1.0, 1.0,
                                              (40, 30, 1.5, 0.0)))
        np.savez({str(out)!r}, near=near, far=far, flap=flap)
    """)
    assert proc.returncode == 0, proc.stderr
    with np.load(out, allow_pickle=False) as f:
        near, far, flap = f["near"], f["far"], f["flap"]
    assert near.shape == (90, 160, 3)
    assert near.std() > 10 and far.std() > 10  # not blank
    assert red_pixels(near) > 20  # the marker beside the hull is in view
    assert red_pixels(far) < red_pixels(near) // 10  # and gone when the target is 9 m away
    moved = np.any(np.abs(flap.astype(int) - far.astype(int)) > 30, axis=2)
    assert 10 < moved.sum() < moved.size // 4  # the fins (only) moved


@pytest.mark.render
@needs_gl
def test_render_cli_writes_a_decodable_mp4(tmp_path):
    mp4 = tmp_path / "clip.mp4"
    png = tmp_path / "still.png"
    proc = run_py(f"""
        import sys
        from finsim import cli
        sys.exit(cli.main(["render", "--out", {str(mp4)!r}, "--gl", {GL!r},
                           "--plant", "point-mass", "--forward-model", "analytic",
                           "--seconds", "1.2", "--fps", "5", "--width", "96", "--height", "64",
                           "--shadow-size", "256", "--still", {str(png)!r}]))
    """)
    assert proc.returncode == 0, proc.stderr
    assert "6 frames, 96x64 px" in proc.stdout
    meta, frames = render.read_mp4(mp4)
    assert tuple(meta["size"]) == (96, 64)
    assert len(frames) == 6  # 1.2 s at 5 fps
    for fr in frames:
        assert fr.shape == (64, 96, 3) and fr.std() > 10  # not blank
    from PIL import Image

    still = np.asarray(Image.open(png).convert("RGB"))
    assert still.shape == (64, 96, 3)
    # the still is frame 3 (0.6 s) of the clip, before lossy compression
    err = np.abs(still.astype(float) - frames[3].astype(float)).mean()
    others = min(np.abs(still.astype(float) - frames[i].astype(float)).mean()
                 for i in (0, 5))
    assert err < others and err < 12
    assert red_pixels(still) > 0  # the target mark on the track bar


def test_bad_flags_fail_before_anything_runs(tmp_path, capsys):
    from finsim import cli

    code = cli.main(["render", "--out", str(tmp_path / "x.mp4"), "--width", "101"])
    assert code == 2
    assert "--width = 101" in capsys.readouterr().err
    code = cli.main(["render", "--out", str(tmp_path / "x.mp4"), "--fps", "0"])
    assert code == 2
    assert not (tmp_path / "x.mp4").exists()


def test_reverse_gait_runs_the_folded_gait_with_pitch_negated():
    """As finsim.plant.mujoco_vehicle does: the motors run (s, p, f, o) and the pitch history is negated."""
    fwd = constant_acceleration_recording(periods=(0.8,))
    rev = dataclasses.replace(fwd, gaits=np.array([[-40.0, -30.0, 1.25, -0.0]]))
    times = np.linspace(0, 0.8, 9)[:-1]
    for a, b in zip(render.frame_states(fwd, times), render.frame_states(rev, times)):
        assert b.fin_angles_rad[0] == a.fin_angles_rad[0]
        assert b.fin_angles_rad[1] == -a.fin_angles_rad[1]


@needs_gl
def test_recording_of_the_mujoco_plant_matches_the_closed_loop_rows(tmp_path):
    """record_run on the MuJoCo surrogate plant: boundaries are the rows' states.

    In a subprocess: finsim.plant.mujoco_vehicle imports dm_control, which sets up its GL platform at
    import, as finsim render does after select_backend.
    """
    pytest.importorskip("dm_control", reason="dm_control is not installed")
    out = tmp_path / "rec.npz"
    proc = run_py(f"""
        import numpy as np
        from finsim import glbackend, render
        glbackend.select_backend({GL!r})
        from finsim import experiment as closed_loop, surrogate
        config = closed_loop.ClosedLoopConfig(n_targets=1, cycles_per_target=2, seed=4,
                                              searchers=("gps",), weights=(0.95,))
        model = surrogate.load_default()
        rec = render.record_run(config, "gps", 0.95, seconds=1e3, forward_model=model,
                                show_progress=False)
        rows = list(closed_loop.iter_closed_loop(config, "gps", 0.95, forward_model=model))
        np.savez({str(out)!r}, t=rec.boundary_time_s, x=rec.boundary_position_m,
                 v=rec.boundary_velocity_m_s, gaits=rec.gaits, applied=rec.thrust_applied_n,
                 row_t=[r["time_s"] for r in rows], row_x=[r["position_m"] for r in rows],
                 row_s=[r["stroke_amp_deg"] for r in rows],
                 row_applied=[r["thrust_applied_n"] for r in rows])
    """)
    assert proc.returncode == 0, proc.stderr
    with np.load(out, allow_pickle=False) as f:
        d = {k: f[k] for k in f.files}
    assert len(d["gaits"]) == len(d["row_t"]) == 2
    np.testing.assert_array_equal(d["t"][:-1], d["row_t"])
    np.testing.assert_array_equal(d["x"][:-1], d["row_x"])
    np.testing.assert_array_equal(d["gaits"][:, 0], d["row_s"])
    np.testing.assert_array_equal(d["applied"], d["row_applied"])
    rec = render.Recording(d["t"], d["x"], d["v"], d["gaits"], np.zeros(2), np.zeros(2),
                           d["applied"], (0.0, 10.0))
    # the Hermite replay passes through the recorded states
    np.testing.assert_allclose(rec.hull_position_m(d["t"][:-1]), d["x"][:-1], atol=1e-12)
