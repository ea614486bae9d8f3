"""velnet's command line: parses arguments and dispatches; each command calls one library function."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys

from .cli_baselines import (
    add_blur_speed_parser,
    add_bound_parser,
    add_estimate_blur_parser,
    add_flow_speed_parser,
)
from .cli_predict import add_predict_parser
from .errors import EXIT_USAGE, USER_ERRORS, VelnetError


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
        for w in manifest.get("warnings", []):
            print(f"velnet: warning: {w}", file=sys.stderr)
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


def add_run_parser(sub) -> None:
    """The `velnet run` subcommand."""
    p = sub.add_parser("run", help="run an experiment config end to end (render, train, probe, report)")
    p.add_argument("config", help="experiments/NAME.toml")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args) -> int:
    """velnet run EXPERIMENT.toml [--set ...]"""
    from .study.registry import load_study
    from .study.runner import run_study

    cfg = load_study(args.config, args.set or [])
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
    p.add_argument("--ages", action="store_true",
                   help="only rewrite the report-folder table of REPORTS_DIR/README.md (default reports/) from git: "
                        "each folder's revision and the code it reads changed since; no results needed")
    p.set_defaults(func=_cmd_report)


def _cmd_report(args) -> int:
    """velnet report [NAME ...] | velnet report --ages [--reports-dir DIR]"""
    from .study.report import report, write_folder_ages

    if args.ages:
        if args.names:
            raise VelnetError("--ages rewrites one reports folder's table and takes no study names")
        print(write_folder_ages(args.reports_dir or "reports"))
        return 0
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
