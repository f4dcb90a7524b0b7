"""Benchmark ``finsim render``: frames per second of the offscreen renderer.

For one GL backend (``--gl``, chosen before MuJoCo is imported, so one backend per
process; ``--gl all`` runs this script once per available backend in subprocesses),
renders ``--frames`` frames of a flapping vehicle (fins swept over a cycle, hull
moving) ``--repeats`` times and prints the median frames per second of:

* ``scene``: ``mj_forward`` + ``Renderer.update_scene`` + ``render`` (the GL part),
  for each shadow-map size in ``--shadow-sizes``;
* ``overlay``: the Pillow text overlay and track bar alone;
* ``encode``: H.264 encoding with imageio-ffmpeg alone (pre-rendered frames);
* ``pipeline``: all three, as ``finsim render`` runs them (default shadow size).

Usage: ``python scripts/benchmark_render.py [--gl all|osmesa|egl] [--width 640]
[--height 360] [--frames 60] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import ctypes.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from finsim import glbackend, render


def states(n: int) -> list[render.FrameState]:
    out = []
    for i in range(n):
        ph = 2 * np.pi * i / 20
        out.append(render.FrameState(
            time_s=i / 25, hull_position_m=0.02 * i,
            fin_angles_rad=(0.7 * np.sin(ph), -0.5 * np.sign(np.cos(ph)),
                            0.7 * np.sin(ph), -0.5 * np.sign(np.cos(ph))),
            target_m=0.8, thrust_request_n=1.0, thrust_applied_n=0.9,
            gait=(40.0, 30.0, 1.25, 0.0)))
    return out


def rate(fn, n: int, repeats: int, desc: str) -> float:
    fn()  # warm up
    rates = []
    for _ in tqdm(range(repeats), desc=desc, leave=False):
        t0 = time.perf_counter()
        fn()
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def bench(gl: str, width: int, height: int, n: int, repeats: int, shadow_sizes) -> None:
    glbackend.select_backend(gl)
    sts = states(n)
    results = []
    for shadow in shadow_sizes:
        with render.SceneRenderer(width, height, "side", shadow) as r:
            results.append((f"scene, shadow {shadow} px",
                            rate(lambda: [r.render(s) for s in sts], n, repeats, f"scene {shadow}")))
    with render.SceneRenderer(width, height, "side", 1024) as r:
        frames = [r.render(s) for s in sts]
        results.append(("overlay", rate(lambda: [render.draw_overlay(f, s) for f, s in
                                                 zip(frames, sts)], n, repeats, "overlay")))
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "b.mp4"
            results.append(("encode", rate(lambda: render.write_mp4(
                path, iter(frames), width, height, 25, show_progress=False), n, repeats, "encode")))

            def pipeline():
                render.write_mp4(path, (render.draw_overlay(r.render(s), s) for s in sts),
                                 width, height, 25, show_progress=False)

            results.append(("pipeline (shadow 1024 px)", rate(pipeline, n, repeats, "pipeline")))
    for name, fps in results:
        print(f"| {gl} | {width}x{height} | {name} | {fps:.1f} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gl", default="all", choices=("all",) + glbackend.GL_BACKENDS,
                   help="GL backend, or all available headless ones")
    p.add_argument("--width", type=int, default=640, help="frame width, px")
    p.add_argument("--height", type=int, default=360, help="frame height, px")
    p.add_argument("--frames", type=int, default=60, help="frames per repeat")
    p.add_argument("--repeats", type=int, default=5, help="repeats (the median is printed)")
    p.add_argument("--shadow-sizes", default="512,1024,2048",
                   help="comma-separated shadow map sizes, px")
    args = p.parse_args()
    shadows = [int(s) for s in args.shadow_sizes.split(",")]
    if args.gl != "all":
        bench(args.gl, args.width, args.height, args.frames, args.repeats, shadows)
        return
    print("| GL | size | stage | frames/s (median) |")
    print("|---|---|---|---|")
    for gl, lib in (("osmesa", "OSMesa"), ("egl", "EGL")):
        if ctypes.util.find_library(lib) is None:
            print(f"| {gl} | - | not available (no lib{lib}) | - |")
            continue
        cmd = [sys.executable, __file__, "--gl", gl, "--width", str(args.width),
               "--height", str(args.height), "--frames", str(args.frames),
               "--repeats", str(args.repeats), "--shadow-sizes", args.shadow_sizes]
        env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"| {gl} | - | failed: {proc.stderr.strip().splitlines()[-1]} | - |")
            continue
        sys.stdout.write(proc.stdout)
        sys.stdout.flush()


if __name__ == "__main__":
    main()
