"""velnet's command line: parses arguments and dispatches; each command calls one library function."""

from __future__ import annotations

import argparse
import json
import sys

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
    print(f"dataset written to {args.out}")
    print(summarise(manifest, f"{args.out}/labels.csv"))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with one subcommand per library entry point."""
    p = _Parser(prog="velnet", description="Ego-velocity from single images: render, train, probe, report.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("render", help="render a dataset folder from a domain preset")
    r.add_argument("preset", help="blurred, sharp, frame_avg, dusk, drone, places, blur_probe or constrained")
    r.add_argument("--out", required=True, help="output dataset folder (must not exist or be empty)")
    r.add_argument("--n-sequences", type=int, dest="n_sequences")
    r.add_argument("--frames-per-sequence", type=int, dest="frames_per_sequence")
    r.add_argument("--size", type=_size, help="WxH in pixels")
    r.add_argument("--seed", type=int)
    r.add_argument("--workers", type=int, default=1)
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override any render config key")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_render)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point: run one command; user errors print one line and return 2."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        print(f"velnet: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("velnet: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
