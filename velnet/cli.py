"""velnet's command line: parses arguments and dispatches; each command calls one library function."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path

from .cli_baselines import (
    add_blur_speed_parser,
    add_bound_parser,
    add_estimate_blur_parser,
    add_flow_speed_parser,
    check_camera_flags,
)
from .errors import USER_ERRORS, VelnetError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str):  # noqa: D401
        """Print a one-line usage error and exit 2."""
        self.exit(EXIT_USAGE, f"velnet: error: {message}\n")


def _size(text: str) -> tuple[int, int]:
    """Parse 'WxH' into (width, height)."""
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WxH (e.g. 128x128), got '{text}'") from None


def add_render_parser(sub) -> None:
    """The `velnet render` subcommand."""
    p = sub.add_parser("render", help="render a dataset folder from a domain preset")
    p.add_argument("preset", help="blurred, sharp, frame_avg, dusk, drone, places, blur_probe or constrained")
    p.add_argument("--out", required=True, help="output dataset folder (must not exist or be empty)")
    p.add_argument("--n-sequences", type=int, dest="n_sequences")
    p.add_argument("--frames-per-sequence", type=int, dest="frames_per_sequence")
    p.add_argument("--size", type=_size, help="WxH in pixels")
    p.add_argument("--seed", type=int)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override any render config key")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_render)


def _cmd_render(args) -> int:
    """velnet render PRESET --out DIR ..."""
    from data_tools.config import apply_overrides
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset, summarise

    overrides = {}
    for key in ("n_sequences", "frames_per_sequence", "seed"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    if args.size is not None:
        overrides["width"], overrides["height"] = args.size
    overrides = apply_overrides(overrides, args.set or [])
    cfg = preset_config(args.preset, overrides)
    manifest = render_dataset(cfg, args.out, workers=args.workers, progress=not args.quiet)
    if int(os.environ.get("RANK", 0)) == 0:  # under torchrun, rank 0 speaks for all
        print(f"dataset written to {args.out}")
        print(summarise(manifest, f"{args.out}/labels.csv"))
    return 0


def _train_overrides(args) -> list[str]:
    """--set items plus the quick flags, as section.key=value strings (flags win)."""
    sets = list(args.set or [])
    flag_keys = {"data": "data.path", "out": None, "epochs": "train.epochs", "batch_size": "train.batch_size",
                 "width": "model.width", "precision": "train.precision", "seed": "train.seed"}
    for attr, key in flag_keys.items():
        v = getattr(args, attr, None)
        if v is None or key is None:
            continue
        sets.append(f"{key}={json.dumps(v)}")
    if getattr(args, "image_size", None):
        w, h = args.image_size
        sets += [f"data.image_width={w}", f"data.image_height={h}"]
    if getattr(args, "out", None):
        from pathlib import Path

        p = Path(args.out)
        sets += [f"train.out_dir={json.dumps(str(p.parent))}", f"train.name={json.dumps(p.name)}"]
    return sets


def add_train_parser(sub) -> None:
    """The `velnet train` subcommand."""
    p = sub.add_parser("train", help="train the VGG16 velocity regressor on a dataset folder")
    p.add_argument("config", nargs="?", help="experiment TOML with [data], [model], [train] sections")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/last.pt")
    p.add_argument("--data", help="dataset folder (data.path)")
    p.add_argument("--out", help="run folder (train.out_dir/train.name)")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int, dest="batch_size")
    p.add_argument("--width", type=float, help="VGG width multiplier (1.0 = the study's VGG16)")
    p.add_argument("--image-size", type=_size, dest="image_size", help="network input WxH")
    from .config import PRECISIONS

    p.add_argument("--precision", choices=PRECISIONS)
    p.add_argument("--seed", type=int)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args) -> int:
    """velnet train [CONFIG] [--set ...] [--resume]"""
    from .config import load_config
    from .train import summary_json, train

    cfg = load_config(args.config, _train_overrides(args))
    summary = train(cfg, resume=args.resume, progress=not args.quiet)
    if summary:
        print(summary_json(summary))
    return 0


def add_evaluate_parser(sub) -> None:
    """The `velnet evaluate` subcommand."""
    p = sub.add_parser("evaluate", help="metrics of a checkpoint on a dataset split")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--out", help="where to write the metrics JSON (default: beside the checkpoint)")
    p.set_defaults(func=_cmd_evaluate)


def _cmd_evaluate(args) -> int:
    """velnet evaluate --checkpoint CKPT --data DIR [--split test]"""
    from .train import evaluate_checkpoint, summary_json

    print(summary_json(evaluate_checkpoint(args.checkpoint, args.data, args.split, args.out)))
    return 0


def add_predict_parser(sub) -> None:
    """The `velnet predict` subcommand."""
    from data_tools import camera

    p = sub.add_parser("predict", help="predict the speed (m/s) of images, or the speed track of a clip or folder")
    p.add_argument("images", nargs="+", metavar="INPUT",
                   help="image files; or one video file, folder of frames or quoted glob (a speed track)")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--json", action="store_true", help="JSON (for footage: one line per frame, then the summary)")
    p.add_argument("--coverage", type=float, default=0.9, help="coverage of the conformal interval (default 0.9)")
    p.add_argument("--interval", default="absolute", choices=["absolute", "mc_dropout"],
                   help="interval width: one calibrated half-width, or scaled by the image's MC-dropout spread")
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
    for r in track.rows:
        if r["error"]:
            print(f"velnet: warning: {r['error']}", file=sys.stderr)
    for w in track.warnings:
        print(f"velnet: warning: {w}", file=sys.stderr)
    return 0


def _predict_footage(args) -> int:
    """velnet predict CLIP|FOLDER|GLOB --checkpoint CKPT [--out track.csv] [--plot track.png] [--json]."""
    from data_tools import camera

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
    args.fov_deg = camera.FOV_DEG if args.fov_deg is None else args.fov_deg
    check_camera_flags(args)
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
    for r in track.rows:
        if r["error"]:
            print(f"velnet: warning: {r['error']}", file=sys.stderr)
    for w in track.warnings:
        print(f"velnet: warning: {w}", file=sys.stderr)
    return 0


def add_run_parser(sub) -> None:
    """The `velnet run` subcommand."""
    p = sub.add_parser("run", help="run an experiment config end to end (render, train, probe, report)")
    p.add_argument("config", help="experiments/NAME.toml")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args) -> int:
    """velnet run EXPERIMENT.toml [--set ...]"""
    from .config import load_experiment
    from .study.runner import run_study

    cfg = load_experiment(args.config, args.set or [])
    actions, timings = run_study(cfg, progress=not args.quiet)
    print(f"study {cfg.study.name}: results in {cfg.study.runs_dir}/{cfg.study.name}/results, "
          f"reports in {cfg.study.reports_dir}/")
    print("built this time: " + ", ".join(f"{k} {len(v)}" for k, v in actions.items()))
    print("\n".join(timings))
    return 0


def add_report_parser(sub) -> None:
    """The `velnet report` subcommand."""
    p = sub.add_parser("report", help="regenerate reports from finished runs (no training)")
    p.add_argument("names", nargs="*", help="study names under runs/ (default: quickstart)")
    p.add_argument("--runs-dir", default="runs")
    p.add_argument("--reports-dir", help="default: the study's own reports_dir")
    p.set_defaults(func=_cmd_report)


def _cmd_report(args) -> int:
    """velnet report [NAME ...]"""
    from .study.report import report

    for p in report(args.names or ["quickstart"], runs_dir=args.runs_dir, reports_dir=args.reports_dir):
        print(p)
    return 0


def add_import_parser(sub) -> None:
    """The `velnet import` subcommand."""
    p = sub.add_parser("import", help="convert a real dataset on disk to a velnet dataset folder")
    p.add_argument("kind", choices=["kitti", "vkitti", "places", "folder"])
    p.add_argument("source", help="the dataset's root folder")
    p.add_argument("--out", required=True)
    p.add_argument("--categories", help="kitti: CSV drive,category (Road, Residential, City, Campus, Person)")
    p.add_argument("--camera", default="image_02", help="kitti: camera folder")
    p.add_argument("--variation", default="clone", help="vkitti: clone, fog, rain, morning, ...")
    p.add_argument("--indoor", help="places: CSV scene_class,indoor (0/1)")
    p.add_argument("--labels", help="folder: CSV with image, speed_mps[, sequence, frame, scene_class]")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_import)


def _cmd_import(args) -> int:
    """velnet import {kitti,vkitti,places,folder} SRC --out DIR"""
    from data_tools.importers.folder import import_folder
    from data_tools.importers.kitti import import_kitti
    from data_tools.importers.places import import_places
    from data_tools.importers.vkitti import import_vkitti

    progress = not args.quiet
    if args.kind == "kitti":
        m = import_kitti(args.source, args.out, categories=args.categories, camera=args.camera, progress=progress)
    elif args.kind == "vkitti":
        m = import_vkitti(args.source, args.out, variation=args.variation, progress=progress)
    elif args.kind == "places":
        m = import_places(args.source, args.out, indoor=args.indoor, progress=progress)
    else:
        if not args.labels:
            raise VelnetError("import folder needs --labels FILE.csv")
        m = import_folder(args.source, args.labels, args.out, progress=progress)
    print(f"dataset written to {args.out}: {m['n_frames']} frames in {m['n_sequences']} sequences "
          f"({', '.join(f'{k} {v}' for k, v in m['split_frames'].items())})")
    for w in m.get("warnings", []):
        print(f"warning: {w}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with one subcommand per library entry point."""
    p = _Parser(prog="velnet", description="Ego-velocity from single images: render, train, probe, report.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (add_render_parser, add_train_parser, add_evaluate_parser, add_predict_parser, add_import_parser,
                add_estimate_blur_parser, add_flow_speed_parser, add_blur_speed_parser, add_bound_parser, add_run_parser,
                add_report_parser):
        add(sub)
    return p


def _one_line(exc: BaseException) -> str:
    """An error message on one line: a newline or carriage return inside it (a file's name) is escaped."""
    return str(exc).replace("\r", "\\r").replace("\n", "\\n")


@contextlib.contextmanager
def _quiet_numerics():
    """Silence numpy's floating-point warnings and PIL's metadata notes for a command.

    Every number velnet reports is checked for finiteness where it is made, so a divide-by-zero
    inside a baseline is handled there; the warning itself only adds lines to stderr.
    """
    import warnings

    import numpy as np

    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=RuntimeWarning, module="numpy")
        warnings.filterwarnings("ignore", category=UserWarning, module="PIL")
        yield


def main(argv: list[str] | None = None) -> int:
    """Entry point: run one command; user errors print one line and return 2."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        with _quiet_numerics():
            return int(args.func(args) or 0)
    except (*USER_ERRORS, OSError) as exc:  # OSError: disk full, permissions, vanished files
        print(f"velnet: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("velnet: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
