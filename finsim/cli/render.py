"""``finsim render``: a closed-loop run as an offscreen MP4 (:mod:`finsim.render`)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from finsim.checks import check_seed
from finsim.cli import args as args_mod
from finsim.experiment.config import ClosedLoopConfig, load_config
from finsim.glbackend import GL_BACKENDS, RenderBackendError, select_backend
from finsim.outdir import claim_output_file
from finsim.render import (CAMERAS, SceneRenderer, check_frames, check_size, draw_overlay, frame_states,
                           record_run, write_mp4)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    args_mod.add_out_argument(parser, default="results/run.mp4", what="MP4 file to write")
    args_mod.add_seed_argument(parser, default=None,
                               what="the targets, the sensor noise and the searcher (default 0)")
    args_mod.add_config_argument(parser, what="closed-loop settings (as for finsim closed-loop)")
    parser.add_argument("--seconds", type=float, default=8.0,
                        help="simulated time the clip covers, s")
    parser.add_argument("--fps", type=float, default=25.0, help="frames per second of the video, 1/s")
    parser.add_argument("--width", type=int, default=640, help="frame width, px (even)")
    parser.add_argument("--height", type=int, default=360, help="frame height, px (even)")
    parser.add_argument("--camera", choices=CAMERAS, default="chase",
                        help="chase: behind, above and to starboard of the hull, looking ahead; "
                             "side: tracks the hull from starboard; top: fixed, over the course")
    parser.add_argument("--gl", choices=GL_BACKENDS, default=None,
                        help="OpenGL backend (sets MUJOCO_GL); default: $MUJOCO_GL, else glfw "
                             "with a display, else the headless one the machine has (osmesa, "
                             "else egl)")
    parser.add_argument("--shadow-size", type=int, default=1024,
                        help="shadow map size, px (smaller is faster)")
    args_mod.add_plant_argument(parser, None, "closed-loop plant: surrogate, blade-element or "
                                "point-mass (default: the closed-loop default)")
    parser.add_argument("--forward-model", default="default",
                        help="searcher's forward model: default (shipped LSTM), analytic "
                             "(toy surface) or module:factory")
    parser.add_argument("--searcher", default="gps", help="inverse searcher (mc, hjps, gps, ...)")
    parser.add_argument("--w-t", type=float, default=0.95,
                        help="thrust weight w_t of the inverse model's loss, in [0, 1], "
                             "dimensionless (w_k = 1 - w_t)")
    parser.add_argument("--targets", type=int, default=None, help="number of random targets (default 3)")
    parser.add_argument("--cycles-per-target", type=int, default=None,
                        help="flapping cycles spent on each target (default 6)")
    parser.add_argument("--no-overlay", action="store_true",
                        help="leave out the text overlay and track bar")
    parser.add_argument("--still", type=Path, default=None,
                        help="also save one frame as PNG to this path")
    parser.add_argument("--still-s", type=float, default=None,
                        help="time of the --still frame, s (default: the middle of the clip)")


def _closed_loop_config(args):
    base = ClosedLoopConfig() if args.config is None else load_config(args.config)
    # Flags given on the command line win over --config; without either, a short clip:
    # seed 0, 3 targets x 6 cycles.
    changes: dict[str, Any] = {"searchers": (args.searcher,), "weights": (args.w_t,)}
    for key, value, short in (("seed", args.seed, 0), ("n_targets", args.targets, 3),
                              ("cycles_per_target", args.cycles_per_target, 6)):
        if value is not None:
            changes[key] = check_seed(value) if key == "seed" else value
        elif args.config is None:
            changes[key] = short
    if args.plant is not None:
        changes["plant"] = args.plant
    return dataclasses.replace(base, **changes)


def run(args: argparse.Namespace) -> int:
    # Validate everything cheap before the GL backend is chosen and anything runs.
    check_size(args.width, args.height)
    check_frames(args.seconds, args.fps)  # a bound on the work: at most MAX_FRAMES
    if args.still is not None and Path(args.still).suffix.lower() != ".png":
        raise ValueError(f"--still = {str(args.still)!r}: give a .png file name")
    with claim_output_file(args.out, what="finsim render"):
        return _render(args)


def _render(args: argparse.Namespace) -> int:
    how = ("--gl" if args.gl is not None else "$MUJOCO_GL" if os.environ.get("MUJOCO_GL")
           else "the machine's headless default")
    try:
        backend = select_backend(args.gl)
    except RenderBackendError as exc:
        print(f"finsim render: {exc}", file=sys.stderr)
        return 3
    print(f"finsim render: OpenGL backend {backend} ({how})", file=sys.stderr)
    from finsim.surrogate import resolve_forward_model

    config = _closed_loop_config(args)
    model = resolve_forward_model(args.forward_model, "--forward-model")
    rec = record_run(config, args.searcher, args.w_t, args.seconds, forward_model=model)
    seconds = min(args.seconds, rec.duration_s)
    n_frames = max(1, int(math.floor(seconds * args.fps + 1e-9)))
    times = np.arange(n_frames) / args.fps
    states = frame_states(rec, times)
    still_i = None
    if args.still is not None:
        t_still = seconds / 2 if args.still_s is None else args.still_s
        still_i = int(np.clip(round(t_still * args.fps), 0, n_frames - 1))
    try:
        renderer = SceneRenderer(args.width, args.height, args.camera, args.shadow_size)
    except RenderBackendError as exc:
        print(f"finsim render: {exc}", file=sys.stderr)
        return 3
    with renderer:
        def frames():
            for i, st in enumerate(states):
                img = renderer.render(st)
                if not args.no_overlay:
                    img = draw_overlay(img, st, rec.target_range_m)
                if i == still_i:
                    from PIL import Image

                    Path(args.still).parent.mkdir(parents=True, exist_ok=True)
                    Image.fromarray(img).save(args.still)
                yield img

        n = write_mp4(args.out, frames(), args.width, args.height, args.fps, total=n_frames)
    print(f"wrote {args.out}: {n} frames, {args.width}x{args.height} px, {args.fps:g} fps, "
          f"{seconds:.2f} s of simulated time, {len(rec.gaits)} cycles, GL {backend}"
          + (f"; still {args.still}" if args.still is not None else ""))
    return 0
