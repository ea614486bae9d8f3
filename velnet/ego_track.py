"""The ego-motion of a clip over time from a motion-field model: per frame its six velocities with their intervals,
and through a global shutter their sign from the neighbouring frame.

A global shutter's frame holds its motion up to one sign of the whole six-vector (velnet.motion_field). The
previous frame settles it: the frame's field, carried over the interval between the frames (field x dt /
exposure), maps the previous frame onto this one better one way than the other (motion_field.photometric_sign).
A frame without a readable previous frame, or whose two warps fit alike, keeps the model's sign, marked so.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from data_tools.files import atomic_write_text, csv_text

from .config import EGO_TARGETS, unit_of, value_keys
from .ego_solve import photometric_sign
from .errors import VelnetError
from .footage import Selection, open_footage
from .motion_field import MotionFieldNet
from .predict import (
    check_request,
    exposure_input_error,
    load_predictor,
    model_input,
    ood_warning,
    qualify,
    resolve_method,
)
from .track import Track

# sign: "neighbour" (read from the previous frame), "rolling" (a rolling shutter's frame carries it), "unresolved"
# (no previous frame, or its two warps fit alike: the model's own sign, which is a guess)
# TARGET_observable: whether the frame narrowed the training prior on that axis (False: value and interval are the
# prior's); empty for a model without a posterior solve.
EGO_TRACK_COLUMNS = ("frame", "time_s", *[k for t in EGO_TARGETS for k in value_keys(t)],
                     *[f"{t}_observable" for t in EGO_TARGETS], "sign", "ood_score", "ood", "source", "error")


def is_ego_checkpoint(cfg) -> bool:
    """Whether a checkpoint's config is a motion-field model of the six ego-velocities (its track is this one)."""
    return cfg.model.head == "motion_field" and tuple(cfg.data.targets) == tuple(EGO_TARGETS)


def ego_track(inputs: list[str], checkpoint: str, sel: Selection | None = None, dt_s: float = 0.1,
              coverage: float = 0.9, method: str = "auto", exposure_s: float | None = None,
              progress: bool = True) -> Track:
    """The six-velocity track of a video, folder, glob or image list from a motion-field model (EGO_TRACK_COLUMNS).

    exposure_s (s) is required: the solve reads the field over the exposure. Frames that cannot be decoded get a
    row with their error.
    """
    from tqdm import tqdm

    sel = sel or Selection()
    check_request(coverage, method, _camera(exposure_s))
    if not math.isfinite(dt_s) or not 0 < dt_s <= 3600:
        raise VelnetError(f"--dt must be in (0, 3600] seconds, got {dt_s}")
    model, cfg, cal, no_cal = load_predictor(checkpoint)
    resolve_method(method, cal)
    if not isinstance(model, MotionFieldNet):
        raise VelnetError(f"checkpoint {checkpoint} is not a motion_field model; its track is the speed track")
    if exposure_s is None:
        raise VelnetError("a motion_field model solves with the exposure time: give the footage's --exposure-s")
    if why := exposure_input_error(cal, exposure_s):
        raise VelnetError(f"--exposure-s: {why}")
    W, H = cfg.data.image_width, cfg.data.image_height
    frames, _ = open_footage(inputs, sel, dt_s)
    rows, prev = [], None
    warnings = [] if cal is not None else [f"{no_cal}: no interval, no OOD score"]
    # Through a global shutter a signed model's sign is its guess as much as a lifted one's: both read it from the
    # previous frame.
    rolling = model.sign_in_frame
    bar = tqdm(desc="track", unit="frame", disable=not progress, dynamic_ncols=True, leave=False)
    try:
        for fr in frames:
            row = {c: None for c in EGO_TRACK_COLUMNS} | {"frame": fr.index, "time_s": fr.time_s, "source": fr.name}
            rows.append(row)
            bar.update(1)
            if fr.error:
                row["error"], prev = fr.error, None
                continue
            x = model_input(fr.image, W, H)[0][None]
            q = qualify(model, cal, x, coverage, method, [exposure_s], EGO_TARGETS)
            sign = 1
            if rolling:
                row["sign"] = "rolling"
            else:
                sign = _neighbour_sign(model, x, q.trunk, prev, exposure_s, fr.time_s - prev[1] if prev else None)
                row["sign"] = "neighbour" if sign else "unresolved"
                sign = sign or 1
            _fill(row, q, sign, cal)
            prev = (x, fr.time_s)
    finally:
        bar.close()
    if not any(r["vx_mps"] is not None for r in rows):
        raise VelnetError(f"{inputs[0]}: no frame could be read" + (f" ({rows[0]['error']})" if rows else ""))
    return Track(rows, ego_summary(rows), warnings, "ego_motion")


def _camera(exposure_s: float | None):
    """The camera flags a request checks (the exposure alone)."""
    from .predict import CameraOverride

    return CameraOverride(exposure_s=exposure_s)


def _neighbour_sign(model: MotionFieldNet, x_u8: torch.Tensor, dense: torch.Tensor, prev: tuple | None,
                    exposure_s: float, dt_s: float | None) -> int:
    """+1 / -1: the six-vector's sign as the previous frame (prev = (input (1, 3, H, W) uint8, time s)) shows it,
    dt_s (s) before this one, from this frame's dense prediction (1, 4, h, w) (qualify's pass); 0 without a
    previous frame or where the two warps fit alike."""
    if prev is None or not dt_s or dt_s <= 0:
        return 0
    with torch.no_grad():
        field = model.signed_field_px(dense, torch.tensor([exposure_s], dtype=torch.float32))
    flow = F.interpolate(field, size=x_u8.shape[-2:], mode="bilinear", align_corners=False) * (dt_s / exposure_s)
    return photometric_sign(x_u8.float(), prev[0].float(), flow)


def _fill(row: dict, q, sign: int, cal: dict | None) -> None:
    """A track row's six values and intervals from qualify's answer for one frame, times the frame's sign."""
    vals = np.atleast_1d(q.speed_mps[0]).astype(float)
    for k, t in enumerate(EGO_TARGETS):
        key, lo_key, hi_key = value_keys(t)
        row[key] = sign * float(vals[k])
        if q.lo_mps is not None and math.isfinite(q.hi_mps[0][k]):
            lo, hi = sign * float(q.lo_mps[0][k]), sign * float(q.hi_mps[0][k])
            row[lo_key], row[hi_key] = min(lo, hi), max(lo, hi)
        if q.observable is not None:
            row[f"{t}_observable"] = bool(q.observable[0][k])
    if q.ood_score is not None:
        row["ood_score"] = float(q.ood_score[0])
        row["ood"] = bool(ood_warning(row["ood_score"], cal))


def ego_summary(rows: list[dict]) -> dict:
    """Counts (frames, predicted, undecodable, OOD, sign from the neighbour) and each velocity's median."""
    ok = [r for r in rows if r["vx_mps"] is not None]
    return {"frames": len(rows), "predicted": len(ok), "undecodable": sum(1 for r in rows if r["error"]),
            "ood": sum(1 for r in ok if r["ood"]), "sign_from_neighbour": sum(1 for r in ok if r["sign"] == "neighbour"),
            **{f"median_{t}": float(np.median([r[t] for r in ok])) for t in EGO_TARGETS}}


def ego_summary_lines(track: Track) -> list[str]:
    """The summary as a few lines of text."""
    s = track.summary
    med = ", ".join(f"{t} {s['median_' + t]:.2f}" for t in EGO_TARGETS)
    return [f"{s['predicted']} of {s['frames']} frames predicted ({s['undecodable']} undecodable, {s['ood']} out of "
            f"distribution), sign from the previous frame on {s['sign_from_neighbour']}", f"medians: {med}"]


def write_ego_track_csv(path: str | Path, track: Track) -> None:
    """The track as CSV (EGO_TRACK_COLUMNS; empty cells where a value could not be measured), atomically."""
    import pandas as pd

    atomic_write_text(path, csv_text(pd.DataFrame(track.rows, columns=list(EGO_TRACK_COLUMNS))))


def plot_ego_track(path: str | Path, track: Track, title: str = "") -> None:
    """Each of the six velocities over time with its interval as a band, frames of an unresolved sign marked; PNG."""
    from .tables import pyplot, savefig

    plt = pyplot()
    ok = [r for r in track.rows if r["vx_mps"] is not None]
    t = np.array([r["time_s"] for r in ok], np.float64)
    fig, axs = plt.subplots(2, 3, figsize=(11, 5), sharex=True)
    for ax, target in zip(axs.flat, EGO_TARGETS):
        key, lo_key, hi_key = value_keys(target)
        ax.plot(t, [r[key] for r in ok], color="C0", lw=1.2)
        banded = [r for r in ok if r[lo_key] is not None]
        if banded:
            ax.fill_between([r["time_s"] for r in banded], [r[lo_key] for r in banded], [r[hi_key] for r in banded],
                            color="C0", alpha=0.2, lw=0)
        guess = [r for r in ok if r["sign"] == "unresolved"]
        if guess:
            ax.plot([r["time_s"] for r in guess], [r[key] for r in guess], "x", color="C3", ms=4)
        ax.set_title(f"{target} ({unit_of(target)})", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axs[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title or "ego-motion track (x: sign not read from the previous frame)", fontsize=10)
    savefig(fig, Path(path))
