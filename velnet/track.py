"""The speed of a clip over time: per frame the CNN's speed with its interval and OOD score, per pair the VO speed.

The single-image CNN and the two-frame ground-plane visual odometry (velnet.baselines.ground_vo) are
independent estimates; on footage without ground truth their agreement is the user's best hint of
whether the model transfers. Frames stream through (one previous frame kept for VO, CNN inputs
batched), so memory stays flat with the clip's length; rows are a few numbers each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from data_tools.camera import FOV_DEG, HEIGHT_M, PITCH_DEG, Camera
from data_tools.files import atomic_write_text, check_outputs, csv_text, strict_json

from .checkpoint import require_single_target
from .config import SPEED, is_motion, unit_of, value_keys
from .errors import VelnetError
from .footage import Frame, Selection, frame_files, open_footage
from .predict import (
    CameraOverride,
    check_request,
    exposure_input_error,
    load_predictor,
    model_input,
    motion_camera_warnings,
    ood_warning,
    qualify,
)

TRACK_COLUMNS = ("frame", "time_s", "speed_mps", "lo_mps", "hi_mps", "ood_score", "ood", "vo_speed_mps",
                 "vo_reason", "source", "error")


def track_columns(target: str = SPEED) -> tuple[str, ...]:
    """The track's columns for a model of `target`: TRACK_COLUMNS for the speed; for any other target its own
    value and interval keys (velnet.config.value_keys) and no VO columns (VO measures a speed)."""
    if target == SPEED:
        return TRACK_COLUMNS
    return ("frame", "time_s", *value_keys(target), "ood_score", "ood", "source", "error")
# On most frames beyond the CNN's interval: the two estimates disagree, so the model likely does not transfer.
DISAGREE_FRACTION = 0.5
MIN_PAIRS_FOR_VERDICT = 5


@dataclass(frozen=True)
class VOCamera:
    """The camera the two-frame VO assumes: mount height (m), downward pitch (deg), focal length or field of view."""

    height_m: float = HEIGHT_M
    pitch_deg: float = PITCH_DEG
    fov_deg: float = FOV_DEG
    focal_px: float | None = None  # of the full frame; overrides fov_deg
    reverse: bool = False  # also search backward travel
    # Pairs are aligned at most this wide: a 640x360 pair took 3.2 s at full size (benchmarks.track), and the
    # ground-plane alignment is already within 1.6 % median at 128x96 (benchmarks.ego_speed).
    max_side_px: int = 320

    def at(self, width_px: int, height_px: int, dt_s: float) -> Camera:
        """The Camera of a frame pair of this size taken dt_s apart (validated)."""
        kw = {"height_m": self.height_m, "pitch_deg": self.pitch_deg, "frame_interval_s": dt_s}
        cam = (Camera(width_px, height_px, self.focal_px, **kw) if self.focal_px is not None
               else Camera.from_fov(width_px, height_px, self.fov_deg, **kw))
        cam.validate()
        return cam


@dataclass
class Track:
    """Rows (one per frame, TRACK_COLUMNS), the summary (counts, agreement) and warnings said once."""

    rows: list[dict]
    summary: dict
    warnings: list[str] = field(default_factory=list)
    target: str = SPEED  # what the model predicts: the rows' value keys are value_keys(target)


def _vo_motion(prev: Frame | None, fr: Frame, vo: VOCamera):
    """(GroundMotion, dt s) of the pair (prev, fr), or (None, why no pair could be aligned)."""
    from .baselines import MIN_IMAGE_PX, working_size
    from .baselines.ground_vo import ground_plane_motion

    if prev is None:
        return None, "no previous decoded frame"
    dt = fr.time_s - prev.time_s
    if not math.isfinite(dt) or dt <= 0:
        return None, f"frame times do not increase ({prev.time_s} -> {fr.time_s} s)"
    if prev.image.shape != fr.image.shape:
        return None, "frame size changed"
    h, w = fr.image.shape[:2]
    if min(h, w) < MIN_IMAGE_PX:
        return None, f"frames under {MIN_IMAGE_PX} px"
    cam = vo.at(w, h, dt)
    (a, _), (b, cam) = (working_size(prev.image * 255.0, cam, vo.max_side_px),
                        working_size(fr.image * 255.0, cam, vo.max_side_px))
    # the cost curve is not read again (resolve_aliases reads the candidates): dropped, so a long clip's memory
    # stays a few numbers a frame
    return replace(ground_plane_motion(a, b, cam, vo.reverse), curve=((), ())), dt


def _vo_columns(rows: list[dict], pairs: list[tuple]) -> None:
    """Fill vo_speed_mps and vo_reason of each row from its pair, periodic-ground pairs resolved by their
    neighbours (velnet.baselines.ground_vo.resolve_aliases), so the track has no aliasing jumps."""
    from .baselines.ground_vo import resolve_aliases

    motions = [m for m, _ in pairs]
    resolved = resolve_aliases(motions, [dt if m is not None else 1.0 for m, dt in pairs])
    for row, (m, why), (speed, reason) in zip(rows, pairs, resolved):
        row["vo_speed_mps"], row["vo_reason"] = (speed, reason) if m is not None else (None, why)


def _camera_warnings(cal: dict | None, target: str, kind: str, exposure_s: float | None, focal_px: float | None,
                     crop_w: int, input_w: int) -> list[str]:
    """Warnings said once for the clip: no exposure known for a video, a camera outside the training data."""
    if cal is None:
        return []
    out = []
    cam = cal.get("camera") or {}
    if exposure_s is None and kind == "video" and cam.get("exposure_s") is not None and is_motion((target,)):
        lo, hi = cam.get("exposure_min_s") or cam["exposure_s"], cam.get("exposure_max_s") or cam["exposure_s"]
        out.append(f"a video carries no exposure time: the frames are taken to have the training exposure "
                   f"({lo * 1000:.1f}-{hi * 1000:.1f} ms); blur scales with it, so give --exposure-s")
    out += motion_camera_warnings((target,), cam, focal_px, exposure_s, crop_w, input_w)
    return out


def _checked_request(checkpoint: str, coverage: float, method: str, exposure_s: float | None, vo: VOCamera | None,
                     dt_s: float, batch_size: int):
    """(model, Config, calibration, why none) of a track's checkpoint once every request value is checked."""
    check_request(coverage, method, CameraOverride(exposure_s=exposure_s, focal_px=vo.focal_px if vo else None))
    if not math.isfinite(dt_s) or not 0 < dt_s <= 3600:
        raise VelnetError(f"--dt must be in (0, 3600] seconds, got {dt_s}")
    if not 1 <= batch_size <= 4096:
        raise VelnetError(f"batch size must be in [1, 4096], got {batch_size}")
    model, cfg, cal, no_cal = load_predictor(checkpoint)
    require_single_target(cfg, checkpoint, "the speed track")
    if cfg.model.takes_exposure and exposure_s is None:
        raise VelnetError("the model takes the exposure time as an input: give the footage's --exposure-s")
    if cfg.model.takes_exposure and (why := exposure_input_error(cal, exposure_s)):
        raise VelnetError(f"--exposure-s: {why}")
    return model, cfg, cal, no_cal


def speed_track(inputs: list[str], checkpoint: str, sel: Selection | None = None, dt_s: float = 0.1,
                coverage: float = 0.9, method: str = "auto", exposure_s: float | None = None,
                vo: VOCamera | None = VOCamera(), batch_size: int = 32, progress: bool = True) -> Track:
    """The speed track of a video, folder, glob or image list: CNN speed, interval and OOD per frame, VO per pair.

    `sel` picks frames (default: all); `vo=None` skips the two-frame VO. Frames that cannot be decoded get a
    row with their error. A model of another target (a depth) gives its own track, named by its target, and no VO.
    """
    from tqdm import tqdm

    sel = sel or Selection()
    model, cfg, cal, no_cal = _checked_request(checkpoint, coverage, method, exposure_s, vo, dt_s, batch_size)
    W, H = cfg.data.image_width, cfg.data.image_height
    target = cfg.data.targets[0]
    key, lo_key, hi_key = value_keys(target)
    frames, kind = open_footage(inputs, sel, dt_s)
    rows: list[dict] = []
    warnings = [] if cal is not None else [f"{no_cal}: no interval, no OOD score"]
    if vo is not None and target != SPEED:
        warnings.append(f"two-frame VO skipped: the model predicts {target}, which VO does not measure")
        vo = None
    columns = track_columns(target)
    pending: list[tuple[dict, torch.Tensor]] = []

    def flush():
        if not pending:
            return
        side = [exposure_s] * len(pending) if cfg.model.takes_exposure else None
        q = qualify(model, cal, torch.stack([x for _, x in pending]), coverage, method, side, (target,))
        for k, (row, _) in enumerate(pending):
            row[key] = float(q.speed_mps[k])
            if q.lo_mps is not None and math.isfinite(q.hi_mps[k]):
                row[lo_key], row[hi_key] = float(q.lo_mps[k]), float(q.hi_mps[k])
            if q.ood_score is not None:
                row["ood_score"] = float(q.ood_score[k])
                row["ood"] = bool(ood_warning(row["ood_score"], cal))
        pending.clear()

    prev, first, pairs, paired = None, True, [], []
    bar = tqdm(desc="track", unit="frame", disable=not progress, dynamic_ncols=True, leave=False)
    try:
        for fr in frames:
            row = {c: None for c in columns} | {"frame": fr.index, "time_s": fr.time_s, "source": fr.name}
            rows.append(row)
            bar.update(1)
            if fr.error:
                row["error"], prev = fr.error, None
                continue
            if vo is not None:
                pairs.append(_vo_motion(prev, fr, vo))
                paired.append(row)
            x, crop_w, _ = model_input(fr.image, W, H)
            if first:  # the camera is the clip's: judged once, on its first readable frame
                warnings += _camera_warnings(cal, target, kind, exposure_s, vo.focal_px if vo else None, crop_w, W)
                first = False
            pending.append((row, x))
            prev = fr
            if len(pending) >= batch_size:
                flush()
        flush()
    finally:
        bar.close()
    _vo_columns(paired, pairs)
    if not any(r[key] is not None for r in rows):
        raise VelnetError(f"{inputs[0]}: no frame could be read" + (f" ({rows[0]['error']})" if rows else ""))
    if cal is not None and not any(r[lo_key] is not None for r in rows if r[key] is not None):
        warnings.append(f"too few validation frames ({cal['n_val']}) for a {coverage:.0%} interval")
    summary = summarise(rows, target)
    return Track(rows, summary, warnings + _disagreement(summary, coverage), target)


def _disagreement(summary: dict, coverage: float) -> list[str]:
    """The warning when VO lies outside the CNN's interval on most of enough frames, else none."""
    frac = summary.get("vo_outside_interval_frac")
    if frac is None or summary["vo_pairs_measured"] < MIN_PAIRS_FOR_VERDICT or frac <= DISAGREE_FRACTION:
        return []
    return [f"the two-frame VO speed lies outside the CNN's {coverage:.0%} interval on "
            f"{summary['vo_outside_interval']} of {summary['vo_with_interval']} frames: the model "
            "probably does not transfer to this footage (or the VO camera flags are wrong)"]


def summarise(rows: list[dict], target: str = SPEED) -> dict:
    """Counts (frames, predicted, undecodable, OOD, VO measured) and CNN-VO agreement (median |diff|, correlation);
    for a model of another target, the counts and the median of its value (median_<target>)."""
    from .scoring import correlation

    key = value_keys(target)[0]
    ok = [r for r in rows if r[key] is not None]
    times = [r["time_s"] for r in rows if r["time_s"] is not None and math.isfinite(r["time_s"])]
    counts = {"frames": len(rows), "predicted": len(ok), "undecodable": sum(1 for r in rows if r["error"]),
              "ood": sum(1 for r in ok if r["ood"])}
    if target != SPEED:
        return {**counts, "duration_s": (max(times) - min(times)) if times else None,
                f"median_{target}": float(np.median([r[key] for r in ok]))}
    both = [r for r in ok if r["vo_speed_mps"] is not None]
    cnn, vo = np.array([r["speed_mps"] for r in both]), np.array([r["vo_speed_mps"] for r in both])
    banded = [r for r in both if r["lo_mps"] is not None]
    outside = sum(1 for r in banded if not r["lo_mps"] <= r["vo_speed_mps"] <= r["hi_mps"])
    return {**counts, "vo_pairs_measured": len(both), "duration_s": (max(times) - min(times)) if times else None,
            "median_abs_cnn_minus_vo_mps": float(np.median(np.abs(cnn - vo))) if len(both) else None,
            "corr_cnn_vo": correlation(vo, cnn) if len(both) >= 3 else None,
            "vo_with_interval": len(banded), "vo_outside_interval": outside,
            "vo_outside_interval_frac": outside / len(banded) if banded else None,
            "median_speed_mps": float(np.median([r["speed_mps"] for r in ok]))}


def summary_lines(track: Track) -> list[str]:
    """The summary as a few lines of text."""
    s = track.summary
    if track.target != SPEED:
        unit = f" {unit_of(track.target)}" if unit_of(track.target) else ""
        return [f"{s['predicted']} of {s['frames']} frames predicted ({s['undecodable']} undecodable, {s['ood']} out "
                f"of distribution), median {track.target} {s['median_' + track.target]:.2f}{unit}"]
    lines = [f"{s['predicted']} of {s['frames']} frames predicted ({s['undecodable']} undecodable, {s['ood']} out of "
             f"distribution), median speed {s['median_speed_mps']:.2f} m/s",
             f"two-frame VO measured {s['vo_pairs_measured']} pairs"]
    if s["median_abs_cnn_minus_vo_mps"] is not None:
        corr = "n/a" if s["corr_cnn_vo"] is None or not math.isfinite(s["corr_cnn_vo"]) else f"{s['corr_cnn_vo']:.2f}"
        lines[-1] += (f": median |CNN - VO| {s['median_abs_cnn_minus_vo_mps']:.2f} m/s, correlation {corr}, VO outside "
                      f"the CNN's interval on {s['vo_outside_interval']} of {s['vo_with_interval']} frames")
    return lines


def write_track_csv(path: str | Path, track: Track) -> None:
    """The track as CSV (TRACK_COLUMNS; empty cells where a value could not be measured), atomically."""
    import pandas as pd

    atomic_write_text(path, csv_text(pd.DataFrame(track.rows, columns=list(track_columns(track.target)))))


def json_lines(track: Track) -> str:
    """One strict JSON object per frame, then one with the summary and the warnings."""
    lines = [strict_json(r, indent=None, sort_keys=False) for r in track.rows]
    lines.append(strict_json({"summary": track.summary, "warnings": track.warnings}, indent=None, sort_keys=False))
    return "\n".join(lines)


def plot_track(path: str | Path, track: Track, title: str = "", truth: tuple[list, list] | None = None) -> None:
    """The model's value over time: the CNN with its interval as a band, VO as points (a speed model), OOD frames
    marked; a PNG, atomically. Axis and title name the model's target and unit.

    `truth` (times in s, values in the target's unit), where known (a render), is drawn as a dashed line.
    """
    from .tables import pyplot, savefig

    plt = pyplot()
    key, lo_key, hi_key = value_keys(track.target)
    what = "speed" if track.target == SPEED else track.target
    ok = [r for r in track.rows if r[key] is not None]
    t = np.array([r["time_s"] for r in ok], np.float64)
    fig, ax = plt.subplots(figsize=(8, 3.2))
    if truth is not None:
        ax.plot(truth[0], truth[1], "--", color="0.4", lw=1.2, label=f"true {what}")
    ax.plot(t, [r[key] for r in ok], color="C0", lw=1.4, label="CNN, one frame")
    banded = [r for r in ok if r[lo_key] is not None]
    if banded:
        ax.fill_between([r["time_s"] for r in banded], [r[lo_key] for r in banded], [r[hi_key] for r in banded],
                        color="C0", alpha=0.2, lw=0, label="CNN interval")
    vo = [r for r in ok if r.get("vo_speed_mps") is not None]
    if vo:
        ax.plot([r["time_s"] for r in vo], [r["vo_speed_mps"] for r in vo], "o", color="C1", ms=3,
                label="VO, two frames")
    ood = [r for r in ok if r["ood"]]
    if ood:
        ax.plot([r["time_s"] for r in ood], [r[key] for r in ood], "x", color="C3", ms=6,
                label="out of distribution")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"{what} ({unit_of(track.target)})" if unit_of(track.target) else what)
    ax.set_ylim(bottom=0)
    ax.set_title(f"{title}: {what}" if title and track.target != SPEED else title or f"{what} track", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    savefig(fig, Path(path))


def track_outputs_apart(inputs: list[str], checkpoint: str, outputs: list[tuple[str, str | None]]) -> None:
    """ConfigError when --out or --plot would overwrite the checkpoint, the clip or a frame (or lie in its folder)."""
    globbed = frame_files(inputs) if len(inputs) == 1 and not Path(inputs[0]).exists() else []
    check_outputs(outputs, [("checkpoint", checkpoint), *[("input", p) for p in [*inputs, *globbed]]])
