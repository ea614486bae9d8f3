"""The command line of `velnet predict`: the speed (or other target) of images with intervals, and the track of a
clip or folder of frames (the speed track, or the ego-motion track of a motion-field model); velnet.cli assembles
the parser and dispatches."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .cli_baselines import check_camera_flags
from .errors import EXIT_USAGE, VelnetError


def add_predict_parser(sub) -> None:
    """The `velnet predict` subcommand."""
    from data_tools import camera

    p = sub.add_parser("predict", help="predict the speed (m/s) of images, or the speed track of a clip or folder")
    p.add_argument("images", nargs="+", metavar="INPUT",
                   help="image files; or one video file, folder of frames or quoted glob (a speed track)")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--json", action="store_true", help="JSON (for footage: one line per frame, then the summary)")
    p.add_argument("--coverage", type=float, default=0.9, help="coverage of the conformal interval (default 0.9)")
    p.add_argument("--interval", default="auto", choices=["auto", "absolute", "mc_dropout", "posterior"],
                   help="interval width: one calibrated half-width (absolute), scaled by the image's MC-dropout "
                   "spread, or by a motion_field model's posterior standard deviation per axis (posterior); auto "
                   "(default): posterior where the model has one, else absolute")
    p.add_argument("--exposure-s", type=float, help="exposure of the images (default: EXIF ExposureTime)")
    p.add_argument("--focal-px", type=float, help="focal length in px of the full image (default: EXIF)")
    p.add_argument("--fov-deg", type=float, help="horizontal field of view, in place of --focal-px")
    p.add_argument("--explain", metavar="OUT.png", help="write input-gradient saliency over the input image (a "
                   "motion_field model: its predicted field and depth)")
    g = p.add_argument_group("footage (a video, a folder of frames, a glob, or images with --out/--plot)")
    g.add_argument("--out", metavar="TRACK.csv", help="write the speed track as CSV")
    g.add_argument("--plot", metavar="TRACK.png", help="draw the speed track")
    g.add_argument("--every", type=int, default=1, help="keep every Nth frame")
    g.add_argument("--fps", type=float, help="keep at most this many frames per second")
    g.add_argument("--start", type=float, default=0.0, help="first second to read")
    g.add_argument("--end", type=float, help="last second to read")
    g.add_argument("--dt", type=float, default=camera.FRAME_INTERVAL_S,
                   help="seconds between frames of a folder or glob (a video has its own timestamps)")
    g.add_argument("--camera-height-m", type=float, default=camera.HEIGHT_M, dest="camera_height_m",
                   help="the VO camera's height above the ground")
    g.add_argument("--pitch-deg", type=float, default=camera.PITCH_DEG, dest="pitch_deg", help="its downward pitch")
    g.add_argument("--reverse", action="store_true", help="VO also searches backward travel")
    g.add_argument("--no-vo", action="store_true", dest="no_vo", help="skip the two-frame VO column")
    g.add_argument("--vo-max-side", type=int, default=320, dest="vo_max_side",
                   help="VO aligns frame pairs resized to at most this long side in px (default 320)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_predict)


def _cmd_predict(args) -> int:
    """velnet predict IMAGE ... --checkpoint CKPT [--json]; exit 2 if any image failed. Footage: a speed track."""
    from .footage import is_footage
    from .predict import CameraOverride, predict_images

    if is_footage(args.images) or args.out or args.plot:
        return _predict_footage(args)
    camera = CameraOverride(exposure_s=args.exposure_s, focal_px=args.focal_px, fov_deg=args.fov_deg)
    results = predict_images(args.images, args.checkpoint, coverage=args.coverage, method=args.interval,
                             camera=camera, explain=args.explain)
    if args.json:
        print(json.dumps([r.as_json() for r in results], indent=2, allow_nan=False))
    for r in results:
        if r.error:
            print(f"velnet: error: {r.error}", file=sys.stderr)
        elif not args.json:
            print(r.as_text())
            for w in r.warnings:
                print(f"velnet: warning: {r.path}: {w}", file=sys.stderr)
    return EXIT_USAGE if any(r.error for r in results) else 0


def _ego_footage(args, sel) -> int:
    """velnet predict CLIP --checkpoint MOTION_FIELD_CKPT --exposure-s T: the six-velocity track."""
    from .ego_track import ego_summary_lines, ego_track, plot_ego_track, write_ego_track_csv
    from .track import json_lines

    track = ego_track(args.images, args.checkpoint, sel, dt_s=args.dt, coverage=args.coverage, method=args.interval,
                      exposure_s=args.exposure_s, progress=not args.quiet)
    if args.out:
        write_ego_track_csv(args.out, track)
    if args.plot:
        plot_ego_track(args.plot, track, title=Path(args.images[0]).name)
    print(json_lines(track) if args.json else "\n".join(ego_summary_lines(track) + [
        f"written: {p}" for p in (args.out, args.plot) if p]))
    return _track_warnings(track)


def _predict_footage(args) -> int:
    """velnet predict CLIP|FOLDER|GLOB --checkpoint CKPT [--out track.csv] [--plot track.png] [--json]."""

    from .checkpoint import checkpoint_config, load_checkpoint
    from .config import SPEED, unit_of, value_keys
    from .ego_track import is_ego_checkpoint
    from .footage import Selection
    from .track import (
        VOCamera,
        json_lines,
        plot_track,
        speed_track,
        summary_lines,
        track_outputs_apart,
        write_track_csv,
    )

    if args.explain:
        raise VelnetError("--explain takes single images, not footage")
    check_camera_flags(args)  # --fov-deg defaults there, where --focal-px is not given
    track_outputs_apart(args.images, args.checkpoint, [("--out", args.out), ("--plot", args.plot)])
    if not 32 <= args.vo_max_side <= 4096:
        raise VelnetError(f"--vo-max-side must be in [32, 4096] px, got {args.vo_max_side}")
    vo = None if args.no_vo else VOCamera(args.camera_height_m, args.pitch_deg, args.fov_deg, args.focal_px,
                                          args.reverse, args.vo_max_side)
    sel = Selection(args.every, args.fps, args.start, args.end)
    if is_ego_checkpoint(checkpoint_config(load_checkpoint(args.checkpoint), args.checkpoint)):
        return _ego_footage(args, sel)
    track = speed_track(args.images, args.checkpoint, sel, dt_s=args.dt, coverage=args.coverage,
                        method=args.interval, exposure_s=args.exposure_s, vo=vo, progress=not args.quiet)
    if args.out:
        write_track_csv(args.out, track)
    if args.plot:
        plot_track(args.plot, track, title=Path(args.images[0]).name)
    if args.json:
        print(json_lines(track))
    else:
        key, lo, hi = value_keys(track.target)
        what, unit = ("speed" if track.target == SPEED else track.target), f" {unit_of(track.target)}".rstrip()
        if not args.out:
            for r in track.rows:
                if r[key] is not None:
                    band = f"  [{r[lo]:.1f}, {r[hi]:.1f}]" if r[lo] is not None else ""
                    vo_txt = f"  vo {r['vo_speed_mps']:.1f}" if r.get("vo_speed_mps") is not None else ""
                    print(f"{r['time_s']:8.3f} s  {what} {r[key]:.1f}{unit}{band}{vo_txt}")
        print("\n".join(summary_lines(track)))
        for path in (args.out, args.plot):
            if path:
                print(f"written: {path}")
    return _track_warnings(track)


def _track_warnings(track) -> int:
    """Print a track's unreadable frames and its warnings to stderr, one line each; exit code 0."""
    for r in track.rows:
        if r["error"]:
            print(f"velnet: warning: {r['error']}", file=sys.stderr)
    for w in track.warnings:
        print(f"velnet: warning: {w}", file=sys.stderr)
    return 0
