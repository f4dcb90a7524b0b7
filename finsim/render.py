"""Headless video of a closed-loop run: ``finsim render --out run.mp4``.

Step of the data flow: after the loop; it watches the vehicle (hull position from the
plant, fin angles from the motor model) and draws it with MuJoCo's offscreen renderer.

How a clip is made:

1. **Run**: a short closed loop (:func:`finsim.experiment.loop.iter_closed_loop`, a few
   targets, ``--seed``) on the chosen plant, stopped once ``--seconds`` of simulated
   time are covered. A thin wrapper around the plant records, per flapping cycle, the
   gait and the hull's position and velocity at both ends of the cycle, and the
   target, thrust request and applied thrust.
2. **Replay**: each frame at time ``t`` sets the scene's ``qpos``: the hull's surge
   position by cubic Hermite interpolation between the recorded cycle ends (position
   and velocity at both ends, so it is exact for constant acceleration and within a
   millimetre for the hull's smooth motion), and the four fin joints to the motor
   model's steady-state histories of that cycle's gait at the cycle's phase
   (:meth:`finsim.motor.MotorModel.histories`: the histories the fin actuators
   follow; a reverse gait runs its folded positive gait with the pitch negated, as
   :meth:`finsim.plant.mujoco_vehicle.UUVEnv.fin_commands_rad` does). Replaying rather than rendering inside the physics loop keeps the video
   independent of the plant (the point-mass plant has no MuJoCo model at all) and
   lets the frame rate differ from the control and physics rates.
3. **Draw**: ``mujoco.Renderer`` on ``models/mjcf/scene.xml`` (shadow map lowered to
   ``--shadow-size``, default 1024 px, for speed; the scene's fog on; geoms drawn in
   their material's colour); the target marker (a mocap body)
   is placed at the target, 0.35 m to starboard of the hull's track so that it does
   not vanish inside the hull once reached; an overlay (Pillow) writes time, target,
   position, thrust request and applied thrust, the gait, and a track bar with the
   hull and the target, so the target stays marked when it is out of the camera's view.
4. **Encode**: H.264 MP4 (yuv420p) through imageio-ffmpeg's bundled ffmpeg; width
   and height must be even.

GL backend (``--gl``): MuJoCo picks its OpenGL platform when ``mujoco`` is first
imported, from ``MUJOCO_GL`` (PyOpenGL from ``PYOPENGL_PLATFORM``). This module
imports nothing MuJoCo-related at import time; :func:`finsim.glbackend.select_backend` checks the
library and sets both variables before the first import (and refuses if MuJoCo is
already loaded with another backend). Default: ``MUJOCO_GL`` if set, else ``glfw``
when a display is present, else ``osmesa`` (Debian's ``libosmesa6``; software, works
everywhere). ``egl`` uses a GPU where there is one (Mesa's software EGL also works;
it is not reliably faster than OSMesa, docs/benchmarks.md).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from finsim.glbackend import EGL_HINT, OSMESA_HINT, RenderBackendError
from finsim.progress import progress

CAMERAS = ("side", "top", "chase")
TARGET_OFFSET_Y_M = -0.35  # the marker sits this far to starboard of the hull's track, m
HULL_JOINT = "hull_surge"
FIN_JOINTS = ("stroke_left", "pitch_left", "stroke_right", "pitch_right")
MARKER_RGB = (230, 26, 26)  # the target's colour in the overlay (the scene's "marker")
HULL_RGB = (242, 191, 26)  # the hull's colour in the overlay (the scene's "hull")


# ------------------------------------------------------------------- recording
@dataclasses.dataclass(frozen=True)
class Recording:
    """A closed-loop run, per flapping cycle (``n`` cycles).

    ``boundary_*`` arrays have ``n + 1`` entries (the start of each cycle, then the
    end of the last one); the others have ``n``.
    """

    boundary_time_s: np.ndarray  # (n+1,) s
    boundary_position_m: np.ndarray  # (n+1,) hull surge position, m
    boundary_velocity_m_s: np.ndarray  # (n+1,) hull surge velocity, m/s
    gaits: np.ndarray  # (n, 4) gait of each cycle, finsim.gait.COLUMNS
    target_m: np.ndarray  # (n,) target position, m
    thrust_request_n: np.ndarray  # (n,) PID request, N
    thrust_applied_n: np.ndarray  # (n,) mean applied thrust over the cycle, N
    target_range_m: tuple[float, float]  # (min, max) of the target draw, m

    @property
    def duration_s(self) -> float:
        return float(self.boundary_time_s[-1] - self.boundary_time_s[0])

    def cycle_at(self, time_s: np.ndarray) -> np.ndarray:
        """Index of the cycle holding each time, clipped to ``[0, n-1]``."""
        k = np.searchsorted(self.boundary_time_s, time_s, side="right") - 1
        return np.clip(k, 0, len(self.gaits) - 1)

    def hull_position_m(self, time_s) -> np.ndarray:
        """Hull position at ``time_s`` (any shape), m: cubic Hermite between cycle ends."""
        t = np.asarray(time_s, dtype=float)
        k = self.cycle_at(t)
        t0, t1 = self.boundary_time_s[k], self.boundary_time_s[k + 1]
        h = t1 - t0
        s = np.clip((t - t0) / h, 0.0, 1.0)
        x0, x1 = self.boundary_position_m[k], self.boundary_position_m[k + 1]
        v0, v1 = self.boundary_velocity_m_s[k], self.boundary_velocity_m_s[k + 1]
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        h01 = -2 * s**3 + 3 * s**2
        h11 = s**3 - s**2
        return h00 * x0 + h10 * h * v0 + h01 * x1 + h11 * h * v1

    def cycle_phase(self, time_s) -> np.ndarray:
        """Phase within the cycle at ``time_s``, cycles in ``[0, 1]``."""
        t = np.asarray(time_s, dtype=float)
        k = self.cycle_at(t)
        t0, t1 = self.boundary_time_s[k], self.boundary_time_s[k + 1]
        return np.clip((t - t0) / (t1 - t0), 0.0, 1.0)


class _RecordingPlant:
    """Wraps a closed-loop plant; records the state at every cycle boundary."""

    def __init__(self, plant):
        self._plant = plant
        self.times = [float(plant.time_s)]
        self.positions = [float(plant.position_m)]
        self.velocities = [float(getattr(plant, "velocity_m_s", 0.0))]
        self.gaits: list[np.ndarray] = []

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def step(self, gait):
        out = self._plant.step(gait)
        self.gaits.append(np.asarray(gait, dtype=float).reshape(4).copy())
        self.times.append(float(self._plant.time_s))
        self.positions.append(float(self._plant.position_m))
        self.velocities.append(float(getattr(self._plant, "velocity_m_s", 0.0)))
        return out


def record_run(config, searcher: str, w_t: float, seconds: float, forward_model=None,
               show_progress: bool = True) -> Recording:
    """Run the closed loop of ``config`` until ``seconds`` of simulated time are covered.

    Args:
      config: a :class:`finsim.experiment.config.ClosedLoopConfig`.
      searcher, w_t: the inverse searcher and thrust weight.
      seconds: simulated time to cover, s (> 0); the run stops at the first cycle
        boundary at or after it, or at the end of the config's targets.
      forward_model: the searcher's forward model (None: the shipped LSTM).

    The plant gets the same sensor stream as ``finsim closed-loop`` with this seed
    (``SeedSequence(seed).spawn(3)[1]``), so the video shows the same run.
    """
    from finsim.experiment.loop import iter_closed_loop, make_plant

    if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"--seconds = {seconds!r}: must be a finite number > 0 (s)")
    if forward_model is None:
        from finsim.surrogate import resolve_forward_model

        forward_model = resolve_forward_model("default")
    sensor_rng = np.random.default_rng(np.random.SeedSequence(config.seed).spawn(3)[1])
    plant = _RecordingPlant(make_plant(config, forward_model, sensor_rng))
    rows = []
    n_max = config.n_targets * config.cycles_per_target
    # The bar counts simulated seconds, not cycles: the run stops at ``seconds``, usually
    # long before its n_max cycles, and a cycle's duration depends on its gait.
    bar = progress(total=float(seconds), desc="closed loop", unit="sim s") \
        if show_progress else None
    t_done = 0.0
    for row in iter_closed_loop(config, searcher, w_t, forward_model=forward_model,
                                            plant=plant):
        rows.append(row)
        if bar is not None:
            t_now = min(float(plant.times[-1]), float(seconds))
            bar.update(t_now - t_done)
            t_done = t_now
        if plant.times[-1] >= seconds:
            break
    if bar is not None:
        bar.total = bar.n  # ends at 100 % also when the cycles ran out before ``seconds``
        bar.refresh()
        bar.close()
    return Recording(
        boundary_time_s=np.array(plant.times),
        boundary_position_m=np.array(plant.positions),
        boundary_velocity_m_s=np.array(plant.velocities),
        gaits=np.array(plant.gaits).reshape(-1, 4),
        target_m=np.array([r["target_m"] for r in rows]),
        thrust_request_n=np.array([r["thrust_request_n"] for r in rows]),
        thrust_applied_n=np.array([r["thrust_applied_n"] for r in rows]),
        target_range_m=(config.target_min_m, config.target_max_m),
    )


@dataclasses.dataclass(frozen=True)
class FrameState:
    """What one frame shows."""

    time_s: float  # s
    hull_position_m: float  # m
    fin_angles_rad: tuple[float, float, float, float]  # FIN_JOINTS order, rad
    target_m: float  # m
    thrust_request_n: float  # N
    thrust_applied_n: float  # N
    gait: tuple[float, float, float, float]  # the cycle's gait


def frame_states(rec: Recording, times_s: Sequence[float]) -> list[FrameState]:
    """The scene state at each of ``times_s`` (s), see the module docstring (Replay)."""
    from finsim.motor import MotorModel

    from finsim import gait as gait_mod

    motor = MotorModel()
    t = np.asarray(times_s, dtype=float)
    k = rec.cycle_at(t)
    phase = rec.cycle_phase(t)
    x = rec.hull_position_m(t)
    folded, sign = gait_mod.fold(rec.gaits)
    states = []
    for i in range(len(t)):
        g = rec.gaits[k[i]]
        h = motor.histories(folded[k[i]][None, :], samples_per_cycle=1, n_cycles=1,
                            start_cycle=float(phase[i]))
        stroke = math.radians(float(h.stroke_deg[0, 0]))
        pitch = float(sign[k[i]]) * math.radians(float(h.pitch_deg[0, 0]))
        states.append(FrameState(
            time_s=float(t[i]), hull_position_m=float(x[i]),
            fin_angles_rad=(stroke, pitch, stroke, pitch), target_m=float(rec.target_m[k[i]]),
            thrust_request_n=float(rec.thrust_request_n[k[i]]),
            thrust_applied_n=float(rec.thrust_applied_n[k[i]]),
            gait=tuple(float(v) for v in g)))
    return states


# ---------------------------------------------------------------------- scene
class SceneRenderer:
    """Offscreen renderer of ``models/mjcf/scene.xml`` for :class:`FrameState` s.

    Call :func:`select_backend` first. Use as a context manager (frees the GL context).

    Args:
      width, height: frame size, px (even, >= 16).
      camera: one of :data:`CAMERAS`: ``side`` (the scene's camera tracking the hull
        from starboard), ``top`` (fixed, over the course), ``chase`` (a
        free camera 1.5 m behind, above and to starboard of the hull, looking at it
        and ahead along the course).
      shadow_size: shadow map size, px (the scene asks 2048; smaller is cheaper).
    """

    def __init__(self, width: int = 640, height: int = 360, camera: str = "chase",
                 shadow_size: int = 1024, scene_path: str | os.PathLike | None = None):
        check_size(width, height)
        if camera not in CAMERAS:
            raise ValueError(f"--camera = {camera!r}: must be one of {list(CAMERAS)}")
        if isinstance(shadow_size, bool) or not isinstance(shadow_size, int) or shadow_size < 64:
            raise ValueError(f"--shadow-size = {shadow_size!r}: must be an integer >= 64 (px)")
        try:
            import mujoco
        except (ImportError, AttributeError, OSError) as exc:
            raise RenderBackendError(f"cannot load MuJoCo's GL backend "
                                     f"{os.environ.get('MUJOCO_GL')!r} ({exc}): {OSMESA_HINT}") \
                from None
        from finsim.paths import MJCF_DIR

        self._mujoco = mujoco
        path = Path(scene_path) if scene_path is not None else MJCF_DIR / "scene.xml"
        self.model = mujoco.MjModel.from_xml_path(str(path))
        self.model.vis.quality.shadowsize = shadow_size
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
        # A geom's explicit rgba (here from the default class) overrides its material's
        # colour in MuJoCo; the scene means the material colours, so use those.
        has_mat = self.model.geom_matid >= 0
        self.model.geom_rgba[has_mat] = self.model.mat_rgba[self.model.geom_matid[has_mat]]
        self.data = mujoco.MjData(self.model)
        self._hull_adr = int(self.model.joint(HULL_JOINT).qposadr[0])
        self._fin_adr = [int(self.model.joint(j).qposadr[0]) for j in FIN_JOINTS]
        self._target_mocap = int(self.model.body("target").mocapid[0])
        self.camera_name = camera
        if camera == "chase":
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = self.model.body("hull").id
            cam.distance, cam.azimuth, cam.elevation = 1.5, 35.0, -25.0
            self._camera: Any = cam
        else:
            self._camera = camera
        try:
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
        except (ImportError, AttributeError, OSError, RuntimeError) as exc:
            hint = OSMESA_HINT if os.environ.get("MUJOCO_GL") == "osmesa" else EGL_HINT
            raise RenderBackendError(f"cannot create an offscreen GL context with "
                                     f"MUJOCO_GL={os.environ.get('MUJOCO_GL')} ({exc}): {hint}") \
                from None
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = 1  # the scene's water fog
        self.width, self.height = width, height

    def render(self, state: FrameState) -> np.ndarray:
        """The frame of ``state``: uint8 ``(height, width, 3)``, no overlay."""
        mj = self._mujoco
        self.data.qpos[:] = 0.0
        self.data.qvel[:] = 0.0
        self.data.qpos[self._hull_adr] = state.hull_position_m
        for adr, angle in zip(self._fin_adr, state.fin_angles_rad):
            self.data.qpos[adr] = angle
        self.data.mocap_pos[self._target_mocap] = (state.target_m, TARGET_OFFSET_Y_M, 0.0)
        self.data.time = state.time_s
        mj.mj_forward(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self._camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


MAX_SIZE_PX: Final = 4096  # largest frame side, px (H.264 level 5.1 and MuJoCo's buffer)


def check_size(width, height) -> None:
    """Raise ``ValueError`` unless width and height are even integers in 16..MAX_SIZE_PX (px)."""
    for name, v in (("--width", width), ("--height", height)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 16 or v > MAX_SIZE_PX or v % 2:
            raise ValueError(f"{name} = {v!r}: must be an even integer in 16..{MAX_SIZE_PX} (px; "
                             "H.264 in yuv420p needs even sizes)")


# --------------------------------------------------------------------- overlay
def _font(size_px: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1: fixed-size bitmap font
        return ImageFont.load_default()


def draw_overlay(frame: np.ndarray, state: FrameState,
                 target_range_m: tuple[float, float] = (0.0, 10.0)) -> np.ndarray:
    """Frame with the text overlay and the track bar, uint8 ``(h, w, 3)`` (a new array).

    Text (top left): time (s), target and position (m), thrust request and applied
    thrust (N), and the gait. Track bar (bottom): ``target_range_m`` with the hull
    (hull colour) and the target (marker colour).
    """
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    h, w = frame.shape[:2]
    d = ImageDraw.Draw(img, "RGBA")
    size = max(8, h // 24)
    font = _font(size)
    s, p, f, o = state.gait
    lines = [f"t = {state.time_s:5.2f} s   target {state.target_m:5.2f} m   "
             f"x {state.hull_position_m:5.2f} m",
             f"thrust request {state.thrust_request_n:+.2f} N   applied "
             f"{state.thrust_applied_n:+.2f} N",
             f"gait {s:+.0f} deg  {p:+.0f} deg  {f:.2f} Hz  {o:+.3f} cyc"]
    pad = max(2, size // 3)
    line_h = size + pad
    box_w = min(w - 2, int(max(d.textlength(t, font=font) for t in lines)) + 2 * pad)
    d.rectangle([0, 0, box_w, len(lines) * line_h + pad], fill=(0, 0, 0, 140))
    for i, text in enumerate(lines):
        d.text((pad, pad + i * line_h), text, fill=(255, 255, 255), font=font)
    # track bar
    lo, hi = target_range_m
    span = max(hi - lo, 1e-9)
    y = h - max(6, h // 18)
    x0, x1 = int(0.05 * w), int(0.95 * w)
    d.line([x0, y, x1, y], fill=(255, 255, 255, 200), width=max(1, h // 180))
    r = max(2, h // 60)

    def px(v):
        return int(round(x0 + (min(max(v, lo), hi) - lo) / span * (x1 - x0)))

    xt = px(state.target_m)
    d.polygon([(xt - r, y - 2 * r), (xt + r, y - 2 * r), (xt, y)], fill=MARKER_RGB)
    xh = px(state.hull_position_m)
    d.ellipse([xh - r, y - r, xh + r, y + r], fill=HULL_RGB)
    d.text((x0, y - 2 * r - size - 1), f"{lo:g} m", fill=(255, 255, 255), font=font)
    d.text((x1 - int(d.textlength(f"{hi:g} m", font=font)), y - 2 * r - size - 1), f"{hi:g} m",
           fill=(255, 255, 255), font=font)
    return np.asarray(img).copy()


# ---------------------------------------------------------------------- encode
class VideoWriteError(OSError):
    """ffmpeg did not produce the MP4 (it failed, or the disk is full); names the file.

    The file at the path is left as it was: the video is encoded into a temporary file
    beside it and moved into place only once it holds a readable video.
    """


MAX_FRAMES: Final = 30_000  # frames of one clip: 20 min at 25 fps (the default clip is 200)


def check_frames(seconds: float, fps: float) -> int:
    """Frames of a clip of ``seconds`` at ``fps``; ``ValueError`` unless 1..MAX_FRAMES."""
    for name, v in (("--seconds", seconds), ("--fps", fps)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v!r}: must be a finite number > 0")
    n = math.floor(seconds * fps + 1e-9)
    if n > MAX_FRAMES:
        raise ValueError(f"--seconds {seconds:g} x --fps {fps:g} = {n:,} frames: at most "
                         f"{MAX_FRAMES:,} frames per clip; lower --fps or --seconds")
    return max(1, n)


def write_mp4(path: str | os.PathLike, frames, width: int, height: int, fps: float,
              total: int | None = None, show_progress: bool = True) -> int:
    """Encode ``frames`` (an iterable of uint8 ``(height, width, 3)``) as H.264 MP4.

    Returns the number of frames written. Uses imageio-ffmpeg's bundled ffmpeg. The
    video goes to a temporary file beside ``path`` and replaces ``path`` only when
    ffmpeg has written a readable video of at least one frame.

    Raises:
      VideoWriteError: ffmpeg failed or could not write (disk full, ...); ``path`` is
        unchanged and no partial file is left.
      ValueError: a frame of the wrong shape or type.
    """
    import imageio_ffmpeg

    check_size(width, height)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.part{os.getpid()}{path.suffix or '.mp4'}")
    n = 0
    bar = progress(total=total, desc="render", unit="frame") if show_progress else None
    try:
        writer = imageio_ffmpeg.write_frames(str(tmp), (width, height), fps=fps, codec="libx264",
                                             pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
                                             macro_block_size=1, quality=7,
                                             ffmpeg_log_level="error", output_params=["-f", "mp4"])
        try:
            writer.send(None)  # start ffmpeg
            for frame in frames:
                if frame.shape != (height, width, 3) or frame.dtype != np.uint8:
                    raise ValueError(f"frame {n}: shape {frame.shape} {frame.dtype}, expected "
                                     f"({height}, {width}, 3) uint8")
                writer.send(np.ascontiguousarray(frame))
                n += 1
                if bar is not None:
                    bar.update(1)
        finally:
            writer.close()
        _check_video(tmp, path, n)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:
        if isinstance(exc, VideoWriteError):
            raise
        reason = (getattr(exc, "strerror", None) or str(exc).splitlines()[0]) if str(exc) else type(exc).__name__
        raise VideoWriteError(f"ffmpeg could not write the video: {reason}") from exc
    finally:
        Path(tmp).unlink(missing_ok=True)
        if bar is not None:
            bar.close()
    return n


def _check_video(tmp: Path, path: Path, n: int) -> None:
    """Raise :class:`VideoWriteError` unless ``tmp`` holds a readable video of ``n >= 1`` frames."""
    import imageio_ffmpeg

    size = tmp.stat().st_size if tmp.exists() else 0
    if n == 0 or size == 0:
        raise VideoWriteError(f"ffmpeg wrote no video for {str(path)!r} ({n} frame(s) sent, "
                              f"{size} bytes written); the disk may be full or ffmpeg failed")
    try:
        gen = imageio_ffmpeg.read_frames(str(tmp))
        next(gen)  # the header: ffmpeg can parse the file
        gen.close()
    except (OSError, RuntimeError, StopIteration) as exc:
        raise VideoWriteError(f"ffmpeg wrote an unreadable video for {str(path)!r}: "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def read_mp4(path: str | os.PathLike) -> tuple[dict, list[np.ndarray]]:
    """Decode an MP4 with imageio-ffmpeg: ``(meta, frames)``, frames uint8 ``(h, w, 3)``."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(b, dtype=np.uint8).reshape(h, w, 3) for b in gen]
    return meta, frames
