"""The command line of the physics baselines: `estimate-blur`, `blur-speed`, `flow-speed`, and the camera flags
they share with the speed track (velnet.cli assembles the parser and dispatches)."""

from __future__ import annotations

import json

from .errors import VelnetError


def add_estimate_blur_parser(sub) -> None:
    """The `velnet estimate-blur` subcommand."""
    p = sub.add_parser("estimate-blur", help="classical linear-motion blur angle and length of one image")
    p.add_argument("image")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_estimate_blur)


def _require_size(img, path: str, what: str):
    """img (H, W, 3), or a one-line error naming path when it is too small for a baseline."""
    from .baselines import check_image_size

    try:
        check_image_size(img.shape[1], img.shape[0], what)
    except ValueError as exc:
        raise VelnetError(f"{path}: {exc}") from None
    return img


def _baseline_image(path: str, what: str):
    """An image file as float RGB (H, W, 3) in grey levels 0-255, refused when too small for a baseline."""
    from .data import load_image

    return _require_size(load_image(path) * 255.0, path, what)


def _cmd_estimate_blur(args) -> int:
    """velnet estimate-blur IMAGE [--json]"""
    import math

    from .baselines.blur import estimate_linear_blur

    img = _baseline_image(args.image, "blur estimation")
    try:
        est = estimate_linear_blur(img)
    except ValueError as exc:
        raise VelnetError(f"{args.image}: {exc}") from None
    if not all(math.isfinite(v) for v in (est.angle_deg, est.length_px, est.confidence)):
        raise VelnetError(f"{args.image}: no blur could be estimated (non-finite result)")
    out = {"path": args.image, "angle_deg": est.angle_deg, "length_px": est.length_px, "confidence": est.confidence}
    print(json.dumps(out) if args.json else f"{args.image}  angle_deg {est.angle_deg:.1f}  "
          f"length_px {est.length_px:.2f}  confidence {est.confidence:.2f}")
    return 0


def _add_camera_flags(p) -> None:
    """--camera-height-m, --fov-deg, --focal-px, --pitch-deg (defaults: velnet's render camera)."""
    from data_tools import camera

    p.add_argument("--camera-height-m", type=float, default=camera.HEIGHT_M, dest="camera_height_m")
    p.add_argument("--fov-deg", type=float, dest="fov_deg",
                   help=f"horizontal field of view (default {camera.FOV_DEG:g}, velnet's render camera)")
    p.add_argument("--focal-px", type=float, dest="focal_px",
                   help="focal length in px, in place of --fov-deg (KITTI: 721.5 with --camera-height-m 1.65)")
    p.add_argument("--pitch-deg", type=float, default=camera.PITCH_DEG, dest="pitch_deg",
                   help="downward camera pitch")


def check_camera_flags(args) -> None:
    """One-line errors for non-finite or unphysical --camera-height-m, --pitch-deg, --fov-deg, --focal-px, and for
    --fov-deg with --focal-px (one would silently override the other); --fov-deg takes its default where neither is
    given."""
    import math

    from data_tools import camera

    if args.fov_deg is not None and args.focal_px is not None:
        raise VelnetError("give --fov-deg or --focal-px, not both: each sets the focal length")
    if args.fov_deg is None:
        args.fov_deg = camera.FOV_DEG
    for name in ("camera_height_m", "pitch_deg", "fov_deg", "focal_px"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise VelnetError(f"--{name.replace('_', '-')} must be a finite number, got {v}")
    if args.camera_height_m <= 0 or not 1 <= args.fov_deg <= 170 or not -60 <= args.pitch_deg <= 60:
        raise VelnetError("--camera-height-m must be positive, --fov-deg in [1, 170], --pitch-deg in [-60, 60]")
    if args.focal_px is not None and args.focal_px <= 0:
        raise VelnetError(f"--focal-px must be positive, got {args.focal_px}")


def _camera(args, image, exposure_s: float = 0.0, frame_interval_s: float | None = None):
    """The Camera the (checked) flags describe for an image (H, W, 3)."""
    from data_tools.camera import FRAME_INTERVAL_S, Camera

    h, w = image.shape[:2]
    kw = {"height_m": args.camera_height_m, "pitch_deg": args.pitch_deg, "exposure_s": exposure_s,
          "frame_interval_s": FRAME_INTERVAL_S if frame_interval_s is None else frame_interval_s}
    cam = Camera(w, h, args.focal_px, **kw) if args.focal_px is not None else Camera.from_fov(w, h, args.fov_deg, **kw)
    cam.validate()
    return cam


def add_blur_speed_parser(sub) -> None:
    """The `velnet blur-speed` subcommand."""
    p = sub.add_parser("blur-speed", help="metric speed from the motion blur of one image's ground plane (no learning)")
    p.add_argument("image")
    p.add_argument("--exposure-s", type=float, required=True, dest="exposure_s", help="the image's exposure time")
    _add_camera_flags(p)
    p.add_argument("--turn", action="store_true",
                   help="search the yaw rate with the speed (deg/s, turning right; 0 where no turn shows)")
    p.add_argument("--method", choices=("ground_blur", "whittle"), default="ground_blur",
                   help="ground_blur: the box signature of the ground's streaks; whittle: the ground-grid reader "
                        "(the texture unknown, its Whittle likelihood on a bird's-eye grid; velnet's renders, "
                        "at least 64 px high, 1-2 CPU-s)")
    p.add_argument("--tone", choices=("gamma", "srgb"), default="gamma",
                   help="the image's tone curve, undone before the whittle reader (velnet's renders: gamma)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_blur_speed)


def _cmd_blur_speed(args) -> int:
    """velnet blur-speed IMAGE --exposure-s T [--camera-height-m 1.65] [--fov-deg 80 | --focal-px F] [--turn]
    [--method ground_blur | whittle] [--json]"""
    import math

    from .baselines import working_size
    from .baselines.ground_blur import ground_blur_speed

    if not math.isfinite(args.exposure_s) or not 0 < args.exposure_s <= 10:
        raise VelnetError(f"--exposure-s must be in (0, 10] seconds, got {args.exposure_s}")
    check_camera_flags(args)
    img = _baseline_image(args.image, "ground blur")
    if args.method == "whittle":
        return _blur_speed_whittle(args, img)
    img, cam = working_size(img, _camera(args, img, exposure_s=args.exposure_s))
    r = ground_blur_speed(img, cam, search_yaw=args.turn)
    out = {"path": args.image, "speed_mps": r.speed_mps, "confidence": r.confidence, "n_pixels": r.n_pixels,
           "reason": r.reason, "method": "single_image_ground_blur"}
    if args.turn:
        out["yaw_rate_dps"] = r.yaw_rate_dps
    turn = f"  yaw_rate_dps {r.yaw_rate_dps:+.1f}" if args.turn and r.speed_mps is not None else ""
    return _speed_out(out, args.json, f"{args.image}: speed cannot be read from its blur: {r.reason}", turn)


def _blur_speed_whittle(args, img) -> int:
    """`velnet blur-speed --method whittle`: the ground-grid reader on one image (float RGB 0-255)."""
    from .baselines.ground_grid_blur import ground_grid_blur_speed

    if args.turn:
        raise VelnetError("--turn is the ground_blur method's; the whittle reader reads straight travel only")
    try:
        r = ground_grid_blur_speed(img, _camera(args, img, exposure_s=args.exposure_s), tone=args.tone)
    except ValueError as exc:
        raise VelnetError(f"{args.image}: {exc}") from None
    out = {"path": args.image, "speed_mps": r.speed_mps, "crb_mps": r.crb_mps, "reason": r.reason,
           "method": "single_image_blind_ml"}
    crb = f"  crb_mps {r.crb_mps:.3f}" if r.crb_mps is not None else ""
    return _speed_out(out, args.json, f"{args.image}: speed cannot be read from its blur: {r.reason}", crb)


def add_flow_speed_parser(sub) -> None:
    """The `velnet flow-speed` subcommand."""
    p = sub.add_parser("flow-speed", help="metric speed from two consecutive frames (ground-plane alignment)")
    p.add_argument("frame1")
    p.add_argument("frame2")
    p.add_argument("--dt", type=float, default=0.1, help="seconds between the frames (velnet renders: 0.1)")
    _add_camera_flags(p)
    p.add_argument("--reverse", action="store_true",
                   help="the camera may also move backwards (default: forward only, as a vehicle camera)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_flow_speed)


def _cmd_flow_speed(args) -> int:
    """velnet flow-speed FRAME1 FRAME2 [--dt 0.1] [--camera-height-m 1.65] [--fov-deg 80 | --focal-px F] [--reverse]"""
    import math

    from .baselines import working_size
    from .baselines.flow import flow_speed_mps
    from .data import load_image

    if not math.isfinite(args.dt) or not 0 < args.dt <= 3600:
        raise VelnetError(f"--dt must be in (0, 3600] seconds, got {args.dt}")
    check_camera_flags(args)
    a, b = load_image(args.frame1) * 255.0, load_image(args.frame2) * 255.0
    if a.shape != b.shape:
        raise VelnetError(f"frames differ in size: {a.shape[1]}x{a.shape[0]} vs {b.shape[1]}x{b.shape[0]}")
    _require_size(a, args.frame1, "two-frame speed")
    cam = _camera(args, a, frame_interval_s=args.dt)
    (a, _), (b, cam) = working_size(a, cam), working_size(b, cam)
    out = flow_speed_mps(a, b, cam, args.reverse)
    return _speed_out(out, args.json, f"{args.frame1} -> {args.frame2}: speed cannot be measured: {out['reason']}")


def _speed_out(out: dict, as_json: bool, unread: str, extra: str = "") -> int:
    """Print a baseline's speed record (JSON, or one line with `extra` after the speed, then its confidence where it
    has one); a record without a speed is still printed as JSON and then refused with the one error line `unread`."""
    if as_json:
        print(json.dumps(out, allow_nan=False))
    if out["speed_mps"] is None:
        raise VelnetError(unread)
    if not as_json:
        confidence = f"  confidence {out['confidence']:.2f}" if "confidence" in out else ""
        print(f"speed_mps {out['speed_mps']:.3f}{extra}{confidence}")
    return 0


def add_bound_parser(sub) -> None:
    """The `velnet bound` subcommand."""
    p = sub.add_parser("bound", help="Cramér–Rao bound on speed from blur of a rendered dataset's frames")
    p.add_argument("dataset", help="a dataset folder rendered by velnet (its manifest holds the scene's config)")
    p.add_argument("--out", required=True, help="the table to write (CSV, one row a frame)")
    p.add_argument("--frames", type=int, default=None, help="this many frames, spread over the split (default: all)")
    p.add_argument("--split", default="test", choices=("train", "val", "test", "all"))
    p.add_argument("--oracle-ml", action="store_true", dest="oracle_ml",
                   help="also read each frame by maximum likelihood with the scene known (efficiency = RMSE / CRB)")
    p.add_argument("--draws", type=int, default=100, help="noise draws a frame for --oracle-ml")
    p.add_argument("--workers", type=int, default=1, help="processes sharing the frames (the table is the same)")
    p.add_argument("--ego", action="store_true",
                   help="also the bound on each of the six ego-velocities (the 6x6 Fisher matrix; crb_vx_mps ...)")
    p.add_argument("--sign", action="store_true",
                   help="with --ego: also the rotation's sign, the distance (noise sd) of the nearest render with it "
                        "reversed and the forward speed held (sign_sep) and the ideal test's accuracy (sign_ideal)")
    p.add_argument("--blind", action="store_true",
                   help="also the bounds with the texture unknown: the patch model's (crb_blind_mps) and the "
                        "ground-grid reader's model's at the true speed (crb_grid_mps; docs/baselines.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_bound)


def _cmd_bound(args) -> int:
    """velnet bound DATASET --out CSV [--frames N] [--split S] [--oracle-ml --draws K] [--ego [--sign]] [--blind]"""
    from data_tools.config import ConfigError
    from data_tools.files import check_outputs

    from .bound import bound_table, summary
    from .tables import write_csv

    try:
        check_outputs([("--out", args.out)], [("dataset", args.dataset)])
    except ConfigError as exc:
        raise VelnetError(str(exc)) from None
    if args.oracle_ml and args.draws < 2:
        raise VelnetError(f"--draws must be at least 2 with --oracle-ml (its RMSE needs two draws), got {args.draws}")
    table = bound_table(args.dataset, None if args.split == "all" else args.split, args.frames,
                        args.draws if args.oracle_ml else 0, progress=not args.quiet, ego=args.ego,
                        workers=args.workers, blind=args.blind, sign=args.sign)
    write_csv(args.out, table)
    print(summary(table))
    print(f"wrote {args.out}")
    return 0
