"""Speed of single images from a checkpoint alone: the `velnet predict` library function.

Each answer carries a conformal interval, an out-of-distribution score and warnings when the
image's camera (focal length x exposure, which set blur in pixels) differs from the training
camera by more than the training data covers. Images are centre-cropped to the training aspect
ratio and then resized, so the scene is never squashed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from data_tools.files import check_outputs
from data_tools.poses import focal_from_fov_px

from .config import SPEED, is_motion, unit_of
from .errors import VelnetError
from .explain import explanation_paths, write_explanation

# Beyond the exposure range of the training data, blur scales this much further before we warn.
CAMERA_TOLERANCE = 1.5
# A model given the exposure as an input is not asked about one this many times outside its training range:
# its speed there is an extrapolation of a learned curve (1e9 s gave -52 m/s), not a measurement.
EXPOSURE_INPUT_FACTOR = 4.0


@dataclass
class Prediction:
    """One image's result: a speed and interval in m/s, an OOD score and warnings, or the error that stopped it."""

    path: str
    speed_mps: float | None = None
    lo_mps: float | None = None
    hi_mps: float | None = None
    coverage: float | None = None
    ood_score: float | None = None
    warnings: list[str] = field(default_factory=list)
    error: str | None = None
    preprocess: str | None = None
    exposure_s: float | None = None  # the exposure the model was given (models with the exposure input)
    # A model of any target but the speed alone: each target's value and interval (target -> (value, lo, hi);
    # lo, hi may be None), in the target's own unit (velnet.config.unit_of).
    values: dict[str, tuple[float, float | None, float | None]] | None = None
    predicts_speed: bool = True  # the model has a speed_mps output: the record carries speed_mps, lo_mps, hi_mps
    # A motion-field model's answer through a global shutter is the six-vector or its negative: one frame does not
    # say which (False); True through a rolling shutter; None for other models.
    sign_known: bool | None = None
    # A posterior-solving motion-field model: per target whether the frame narrowed the training prior (False: the
    # value and interval are the prior's, the frame does not say); None for other models.
    observable: dict[str, bool] | None = None

    def as_json(self) -> dict:
        """The --json record (finite numbers or null only); speed keys only where the model predicts a speed."""
        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)

        out = {"path": self.path}
        if self.predicts_speed:
            out.update({"speed_mps": num(self.speed_mps), "lo_mps": num(self.lo_mps), "hi_mps": num(self.hi_mps)})
        out.update({"coverage": self.coverage, "ood_score": num(self.ood_score), "warnings": list(self.warnings),
                    "error": self.error, "preprocess": self.preprocess, "exposure_s": num(self.exposure_s)})
        for t, (v, lo, hi) in (self.values or {}).items():
            out.update({t: num(v), f"{t}_lo": num(lo), f"{t}_hi": num(hi)})
        if self.sign_known is not None:
            out["sign_known"] = self.sign_known
        for t, obs in (self.observable or {}).items():
            out[f"{t}_observable"] = obs
        return out

    def as_text(self) -> str:
        """One line: path, speed (or every target in its unit), interval, warnings."""
        if self.values:
            line = self.path + "".join(f"  {t} {v:.2f}" + (f" {unit_of(t)}" if unit_of(t) else "")
                                       + (f" [{lo:.2f}, {hi:.2f}]" if lo is not None else "")
                                       + (" (prior)" if self.observable and not self.observable.get(t, True) else "")
                                       for t, (v, lo, hi) in self.values.items())
            if self.coverage is not None and any(lo is not None for _, lo, _ in self.values.values()):
                line += f"  ({self.coverage * 100:.0f}% intervals)"
        else:
            line = f"{self.path}  speed {self.speed_mps:.1f} m/s"
        if self.lo_mps is not None and not self.values:
            line += f"  [{self.lo_mps:.1f}, {self.hi_mps:.1f}] {self.coverage * 100:.0f}%"
        if self.exposure_s is not None:
            line += f"  at exposure {self.exposure_s * 1000:.2f} ms"
        if self.warnings:
            line += "  (" + "; ".join(self.warnings) + ")"
        return line


@dataclass(frozen=True)
class CameraOverride:
    """What the user says about the camera of the images; None means read EXIF or assume the training camera."""

    exposure_s: float | None = None
    focal_px: float | None = None
    fov_deg: float | None = None


def read_exif_camera(path: str | Path, width_px: int) -> dict:
    """Exposure (s) and focal length (px, of the full image width) from EXIF where present."""
    import warnings

    from PIL import Image

    out = {"exposure_s": None, "focal_px": None}
    try:
        with warnings.catch_warnings(), Image.open(path) as im:
            warnings.simplefilter("ignore")  # malformed EXIF (e.g. 'Tag data larger than file') reads as absent
            exif = im.getexif()
            sub = exif.get_ifd(0x8769) if exif else {}
    except Exception:
        return out
    tags = {**dict(exif or {}), **dict(sub or {})}

    def number(v):
        try:
            f = float(v[0]) / float(v[1]) if isinstance(v, tuple) else float(v)
        except (TypeError, ValueError, ZeroDivisionError):
            return None
        return f if math.isfinite(f) and f > 0 else None

    exposure = number(tags.get(0x829A))  # ExposureTime
    if exposure is not None and exposure < 60:
        out["exposure_s"] = exposure
    elif tags.get(0x829A) is not None:  # there, but not a time a frame was exposed for: say so, not "no tag"
        out["exposure_note"] = f"has an EXIF ExposureTime of {tags.get(0x829A)} s, which is not an exposure time"
    f35 = number(tags.get(0xA405))  # FocalLengthIn35mmFilm: a 36 mm wide frame
    if f35 is not None:
        out["focal_px"] = f35 / 36.0 * width_px
    else:
        f_mm, res, unit = number(tags.get(0x920A)), number(tags.get(0xA20E)), tags.get(0xA210, 2)
        if f_mm is not None and res is not None:  # FocalLength x FocalPlaneXResolution (per inch or cm)
            per_mm = res / (25.4 if unit == 2 else 10.0 if unit == 3 else float("nan"))
            if math.isfinite(per_mm):
                out["focal_px"] = f_mm * per_mm
    return out


def centre_crop_to_aspect(arr: np.ndarray, width: int, height: int) -> tuple[np.ndarray, str]:
    """Centre crop (H, W, 3) to the aspect ratio width:height; returns the crop and what was done."""
    h, w = arr.shape[:2]
    target = width / height
    if abs(w / h - target) < 1e-3:
        return arr, f"resize {w}x{h} to {width}x{height}"
    if w / h > target:
        cw = max(1, int(round(h * target)))
        x0 = (w - cw) // 2
        crop = arr[:, x0:x0 + cw]
    else:
        ch = max(1, int(round(w / target)))
        y0 = (h - ch) // 2
        crop = arr[y0:y0 + ch]
    return crop, f"centre crop {crop.shape[1]}x{crop.shape[0]} of {w}x{h}, resize to {width}x{height}"


def camera_warnings(cal_camera: dict, image_focal_px: float | None, image_exposure_s: float | None,
                    crop_w: int, input_w: int) -> list[str]:
    """Warnings where focal length x exposure (blur px per m/s) leaves what the training data covers."""
    out = []
    f_train, t_train = cal_camera.get("focal_px"), cal_camera.get("exposure_s")
    if image_focal_px is not None and f_train:
        f_in = image_focal_px * input_w / crop_w  # focal length at the network input
        ratio = f_in / f_train
        if not 1 / CAMERA_TOLERANCE <= ratio <= CAMERA_TOLERANCE:
            out.append(f"focal length {f_in:.0f} px at the input is {ratio:.2f}x the training camera's "
                       f"{f_train:.0f} px: blur in px scales with it")
    if image_exposure_s is not None and t_train is not None:
        lo = (cal_camera.get("exposure_min_s") or t_train) / CAMERA_TOLERANCE
        hi = (cal_camera.get("exposure_max_s") or t_train) * CAMERA_TOLERANCE
        if not lo <= image_exposure_s <= hi:
            out.append(f"exposure {image_exposure_s * 1000:.1f} ms is outside the training range "
                       f"{lo * 1000:.1f}-{hi * 1000:.1f} ms: blur scales with it")
    return out


def motion_camera_warnings(targets: tuple[str, ...], cal_camera: dict, image_focal_px: float | None,
                           image_exposure_s: float | None, crop_w: int, input_w: int) -> list[str]:
    """camera_warnings for a model of a motion; for any other model (a depth), one line saying they were skipped."""
    if is_motion(targets):
        return camera_warnings(cal_camera, image_focal_px, image_exposure_s, crop_w, input_w)
    if image_focal_px is None and image_exposure_s is None:
        return []
    return [f"camera check skipped: the model predicts {', '.join(targets)}, not a motion, and the check compares "
            "the blur a motion makes (focal length x exposure) with the training camera's"]


def exposure_input_error(cal: dict | None, exposure_s: float) -> str | None:
    """Why a model with the exposure input cannot be asked about exposure_s (s), or None: outside its calibration's
    training exposures by more than EXPOSURE_INPUT_FACTOR."""
    cam = (cal or {}).get("camera") or {}
    lo, hi = cam.get("exposure_min_s") or cam.get("exposure_s"), cam.get("exposure_max_s") or cam.get("exposure_s")
    if not lo or not hi:
        return None
    if lo / EXPOSURE_INPUT_FACTOR <= exposure_s <= hi * EXPOSURE_INPUT_FACTOR:
        return None
    return (f"exposure {exposure_s * 1000:.4g} ms is more than {EXPOSURE_INPUT_FACTOR:g}x outside the "
            f"{lo * 1000:.4g}-{hi * 1000:.4g} ms the model was trained on: it takes the exposure as an input, and a "
            "speed there would be an extrapolation, not a reading")


def load_predictor(checkpoint: str | Path):
    """(model, Config, calibration dict or None, why there is none) from a checkpoint alone; bad calibration refused."""
    from .calibration import CalibrationError, ood_dim, validate_calibration
    from .checkpoint import RESUME_ONLY, model_from_checkpoint

    model, cfg, ckpt = model_from_checkpoint(checkpoint, return_checkpoint=True)
    if cfg.model.depth_input:
        raise VelnetError(f"checkpoint {checkpoint} reads each frame's true depth map as a fourth input "
                          "(model.depth_input: a study's oracle); an image alone cannot be predicted with it")
    if "calibration" not in ckpt:
        why = (f"{Path(checkpoint).name} is a resume checkpoint and carries no calibration; use the run's best.pt"
               if all(k in ckpt for k in RESUME_ONLY) else "checkpoint has no calibration (trained by an older velnet)")
        return model, cfg, None, why
    try:
        cal = validate_calibration(ckpt["calibration"], ood_dim(model, (cfg.data.image_height, cfg.data.image_width)),
                                   model.n_outputs)
    except CalibrationError as exc:
        raise VelnetError(f"checkpoint {checkpoint}: invalid calibration: {exc}") from None
    return model, cfg, cal, None


def check_request(coverage: float, method: str, camera: CameraOverride) -> None:
    """VelnetError for a coverage outside (0, 1), an unknown interval method or unphysical camera values."""
    from .calibration import METHODS

    if not 0 < coverage < 1 or not math.isfinite(coverage):
        raise VelnetError(f"--coverage must be in (0, 1), got {coverage}")
    if method not in ("auto", *METHODS):
        raise VelnetError(f"--interval must be one of auto, {', '.join(METHODS)}, got '{method}'")
    for name, v in (("--exposure-s", camera.exposure_s), ("--focal-px", camera.focal_px)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise VelnetError(f"{name} must be a positive number, got {v}")
    if camera.fov_deg is not None and not (math.isfinite(camera.fov_deg) and 1 <= camera.fov_deg <= 179):
        raise VelnetError(f"--fov-deg must be in [1, 179], got {camera.fov_deg}")


def resolve_method(method: str, cal: dict | None) -> str:
    """The interval method a request gets: "auto" is the posterior's where the checkpoint's calibration holds one
    (a motion-field model's posterior solve), else the absolute one; VelnetError for posterior where it does not."""
    has = cal is not None and "posterior_residuals" in cal
    if method == "auto":
        return "posterior" if has else "absolute"
    if method == "posterior" and cal is not None and not has:
        raise VelnetError("--interval posterior needs a motion_field model that solves for a posterior (its "
                          "checkpoint's calibration has no posterior residuals)")
    return method


def model_input(arr: np.ndarray, width: int, height: int) -> tuple[torch.Tensor, int, str]:
    """float RGB (H, W, 3) in [0, 1] -> (uint8 network input (3, height, width), crop width in px, what was done)."""
    from .data import image_to_input

    crop, how = centre_crop_to_aspect(arr, width, height)
    return (image_to_input(crop, (height, width))[0] * 255.0).round().to(torch.uint8), crop.shape[1], how


@dataclass
class Qualified:
    """Speeds (N,) in m/s of a batch ((N, D) for D targets) with intervals (lo, hi, or None) and OOD scores (or None)."""

    speed_mps: np.ndarray
    lo_mps: np.ndarray | None = None
    hi_mps: np.ndarray | None = None
    ood_score: np.ndarray | None = None
    trunk: torch.Tensor | None = None  # the trunk's output (N, ...): a motion-field model's dense field (N, 4, h, w)
    observable: np.ndarray | None = None  # (N, D) bool: a posterior solve's axes that the frame narrowed


def qualify(model, cal: dict | None, x_u8: torch.Tensor, coverage: float, method: str,
            exposure_s=None, targets: tuple[str, ...] = ("speed_mps",)) -> Qualified:
    """The model's speeds for inputs (N, 3, H, W) uint8, with conformal intervals and OOD scores where calibrated.

    exposure_s (N,) in s: read only by a model with the exposure input.
    """
    from .calibration import NONNEGATIVE_TARGETS, intervals, mc_dropout, ood_scores
    from .inference import exposure_side, one_pass
    from .posterior import has_posterior

    # The prediction, the OOD features and the trunk's output (the track's dense field) from one forward pass.
    speed, feats, trunk = one_pass(model, x_u8, exposure_s)
    speed = np.asarray(speed, np.float64)
    # A magnitude (the targets whose intervals are cut at 0) is never negative, whatever a regression head
    # extrapolates to: its raw output below 0 is reported as 0.
    magnitude = [t in NONNEGATIVE_TARGETS for t in targets]
    if any(magnitude):  # (N,) for one target, (N, D) for several
        speed = np.where(np.asarray(magnitude) if speed.ndim == 2 else magnitude[0], np.maximum(speed, 0.0), speed)
    sigma = observable = None
    if has_posterior(model):
        with torch.no_grad():
            _, sd, obs = model.posterior(trunk, exposure_side(model, exposure_s))
        sigma, observable = sd.double().numpy(), obs.numpy()
    if cal is None:
        return Qualified(speed, trunk=trunk, observable=observable)
    method = resolve_method(method, cal)
    if method == "mc_dropout":
        sigma = mc_dropout(model, x_u8, exposure_s=exposure_s)[1]
    lo, hi = intervals(cal, speed, sigma, coverage, method, targets)
    return Qualified(speed, lo, hi, ood_scores(cal["ood"], feats), trunk, observable)


def ood_warning(score: float, cal: dict) -> str | None:
    """The warning for an OOD score above the checkpoint's threshold, else None."""
    if score <= cal["ood"]["threshold"]:
        return None
    return (f"out of distribution: feature distance {score:.2f} > {cal['ood']['threshold']:.2f} (99th percentile "
            "of held-out training-domain images); the speed is a guess")


def predict_images(paths: list[str], checkpoint: str, coverage: float = 0.9, method: str = "auto",
                   camera: CameraOverride = CameraOverride(), explain: str | None = None) -> list[Prediction]:
    """Predict each image's speed with an interval; a bad image gets an error entry, the others are still predicted."""
    from .data import load_image

    check_request(coverage, method, camera)
    targets = explanation_paths(explain, len(paths))
    check_outputs([("--explain", t) for t in targets], [("checkpoint", checkpoint), *[("input image", p) for p in paths]])
    model, cfg, cal, no_cal = load_predictor(checkpoint)
    resolve_method(method, cal)
    W, H = cfg.data.image_width, cfg.data.image_height
    names = cfg.data.targets
    speedy, only_speed = SPEED in names, names == (SPEED,)
    out = []
    for p in paths:
        try:
            arr = load_image(p)
        except VelnetError as exc:
            out.append(Prediction(str(p), error=str(exc), predicts_speed=speedy))
            continue
        x, crop_w, how = model_input(arr, W, H)
        exif = read_exif_camera(p, arr.shape[1])
        exposure = camera.exposure_s or exif["exposure_s"]
        if cfg.model.takes_exposure and exposure is None:
            what = exif.get("exposure_note") or "has no EXIF ExposureTime"
            out.append(Prediction(str(p), error=f"{p}: the model takes the exposure time as an input and the image "
                                                 f"{what}; give --exposure-s", predicts_speed=speedy))
            continue
        if cfg.model.takes_exposure and (why := exposure_input_error(cal, exposure)):
            out.append(Prediction(str(p), error=f"{p}: {why}", predicts_speed=speedy))
            continue
        q = qualify(model, cal, x[None], coverage, method, [exposure] if cfg.model.takes_exposure else None, names)
        vals = np.atleast_1d(q.speed_mps[0]).astype(float)
        if not np.isfinite(vals).all():
            out.append(Prediction(str(p), error=f"{p}: the model's output is not finite ({vals.tolist()})",
                                  predicts_speed=speedy))
            continue
        pr = Prediction(str(p), speed_mps=float(vals[0]) if only_speed else None, preprocess=how,
                        exposure_s=exposure if cfg.model.takes_exposure else None, predicts_speed=speedy)
        if q.observable is not None:
            pr.observable = {t: bool(o) for t, o in zip(names, q.observable[0])}
        if cfg.model.head == "motion_field":
            pr.sign_known = model.sign_in_frame
            if not pr.sign_known:
                pr.warnings.append("global shutter: one frame gives the six velocities up to one sign (this answer or "
                                   "its negative); a clip's track reads it from the previous frame")
        lo = hi = [None] * len(names)
        if cal is None:
            pr.warnings.append(f"{no_cal}: no interval, no OOD score")
        else:
            lo, hi = np.atleast_1d(q.lo_mps[0]).astype(float), np.atleast_1d(q.hi_mps[0]).astype(float)
            pr.coverage, pr.ood_score = coverage, float(q.ood_score[0])
            pr.warnings += [w for w in [ood_warning(pr.ood_score, cal)] if w]
            if not np.isfinite(hi).all():
                lo = hi = [None] * len(names)
                pr.warnings.append(f"too few validation frames ({cal['n_val']}) for a {coverage:.0%} interval")
            lo = [None if v is None else float(v) for v in lo]
            hi = [None if v is None else float(v) for v in hi]
            focal = camera.focal_px or (focal_from_fov_px(arr.shape[1], camera.fov_deg) if camera.fov_deg
                                        else exif["focal_px"])
            pr.warnings += motion_camera_warnings(names, cal["camera"], focal, exposure, crop_w, W)
        if only_speed:
            pr.lo_mps, pr.hi_mps = lo[0], hi[0]
        else:
            pr.values = {t: (float(v), lo[k], hi[k]) for k, (t, v) in enumerate(zip(names, vals))}
            if speedy:
                k = names.index(SPEED)
                pr.speed_mps, pr.lo_mps, pr.hi_mps = float(vals[k]), lo[k], hi[k]
        if targets:
            write_explanation(model, x[None], targets[len(out)], pr.exposure_s)
        out.append(pr)
    return out
