"""How much the motions that blur by rotation blur: blur_px_max, rates and the rotation-only field, per preset.

    python -m benchmarks.motion_blur [--sequences 40] [--size 64] [--exposure-scale 1] [--signal]

Per preset (handheld, car_turning, drone_agile): the median and quartiles of blur_px_max, the RMS angular
velocity about each camera axis, the peak rate; for handheld with motion_parts = rotation, the median
relative difference between the label field and the rotational motion-field equation at the labelled rates,
and the mean paired difference (grey levels) between the frame and its still twin (blur_speed_scale = 0).
--signal adds, per preset, what the blur leaves a reader: the frame against its still twin (the same scene, pose and
noise draw; a paired difference, not a correlation) as the mean |difference| in grey levels and the share of the
twin's gradient energy the blur removes; the twin's own gradient energy (the texture the blur acts on); the median
|field| over the exposure (px), its 90th percentile and the median depth (m) of the pixels that are not sky, and the
sky's share of the frame.
"""

from __future__ import annotations

import argparse

import numpy as np

from data_tools.camera import Camera
from data_tools.exposure import render_frame, sequence_context
from data_tools.motion_labels import motion_labels
from data_tools.presets import preset_config

PRESETS = ("handheld", "car_turning", "drone_agile")


def _frames(cfg, n_seq: int):
    """(row, labels) of frame 1 of each of the first n_seq sequences."""
    for s in range(n_seq):
        ctx = sequence_context(cfg, s)
        _, row = render_frame(cfg, ctx, 1)
        yield s, ctx, row


def measure(preset: str, n_seq: int, size: int, exposure_scale: float) -> dict:
    """blur_px_max quartiles, per-axis RMS and peak rate (deg/s) of frame 1 of n_seq sequences of a preset."""
    base = preset_config(preset)
    cfg = preset_config(preset, {"width": size, "height": size, "n_sequences": n_seq, "frames_per_sequence": 3,
                                 "exposure_s": base.exposure_s * exposure_scale})
    blur, w = [], []
    for _, _, row in _frames(cfg, n_seq):
        blur.append(row["blur_px_max"])
        w.append([row["wx_dps"], row["wy_dps"], row["wz_dps"]])
    w = np.array(w)
    q = np.percentile(blur, [25, 50, 75])
    return {"preset": preset, "blur_q25": q[0], "blur_median": q[1], "blur_q75": q[2],
            "rms_dps": np.sqrt((w ** 2).mean(axis=0)), "peak_dps": float(np.abs(w).max())}


def rotation_pattern(n_seq: int, size: int, exposure_scale: float) -> tuple[float, float, float]:
    """handheld, rotation only: (median |label - rotational field| / median |label|, median |label| px,
    mean |frame - still twin| in grey levels)."""
    over = {"width": size, "height": size, "n_sequences": n_seq, "frames_per_sequence": 3, "motion_parts": "rotation",
            "exposure_s": preset_config("handheld").exposure_s * exposure_scale}
    cfg = preset_config("handheld", over)
    still = preset_config("handheld", {**over, "blur_speed_scale": 0.0})
    cam = Camera.from_render_config(cfg)
    v, u = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)[::-1]
    rel, mag, diff = [], [], []
    for s, ctx, row in _frames(cfg, n_seq):
        lab = motion_labels(cfg, ctx, 1).astype(np.float64)
        wr = np.radians([row["wx_dps"], row["wy_dps"], row["wz_dps"]])
        du, dv = cam.motion_field_px_per_s(u, v, np.full(u.shape, 1e12), np.zeros(3), wr)
        m = np.median(np.hypot(lab[0], lab[1]))
        rel.append(np.median(np.hypot(lab[0] - du * row["exposure_s"], lab[1] - dv * row["exposure_s"])) / max(m, 1e-9))
        mag.append(m)
        img, _ = render_frame(cfg, ctx, 1)
        img0, _ = render_frame(still, sequence_context(still, s), 1)
        diff.append(np.abs(img.astype(float) - img0.astype(float)).mean())
    return float(np.median(rel)), float(np.median(mag)), float(np.mean(diff))


def signal(preset: str, n_seq: int, size: int, exposure_scale: float) -> dict:
    """What the blur leaves a reader of frame 1 of n_seq sequences of a preset (module doc, --signal), as means or
    medians over the frames."""
    from data_tools.metrics import gradient_magnitude

    base = preset_config(preset)
    over = {"width": size, "height": size, "n_sequences": n_seq, "frames_per_sequence": 3,
            "exposure_s": base.exposure_s * exposure_scale}
    cfg, still = preset_config(preset, over), preset_config(preset, {**over, "blur_speed_scale": 0.0})
    diff, removed, energy, field, field90, depth, sky = [], [], [], [], [], [], []
    for s, ctx, _ in _frames(cfg, n_seq):
        img, _ = render_frame(cfg, ctx, 1)
        img0, _ = render_frame(still, sequence_context(still, s), 1)
        diff.append(np.abs(img.astype(float) - img0.astype(float)).mean())
        e, e0 = (float((gradient_magnitude(x) ** 2).mean()) for x in (img, img0))
        removed.append(1 - e / max(e0, 1e-12))
        energy.append(e0)
        lab = motion_labels(cfg, ctx, 1).astype(np.float64)
        mag, z = np.hypot(lab[0], lab[1]), lab[2]
        ground = np.isfinite(z) & (z > 0) & (z < 1e6)
        field.append(np.median(mag))
        field90.append(np.percentile(mag, 90))
        depth.append(np.median(z[ground]) if ground.any() else np.nan)
        sky.append(1 - ground.mean())
    return {"diff": np.mean(diff), "removed": np.mean(removed), "energy": np.median(energy),
            "field": np.median(field), "field90": np.median(field90), "depth": np.nanmedian(depth), "sky": np.mean(sky)}


def main(argv=None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=40)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--exposure-scale", type=float, default=1.0, help="the study's exposure_scale (3 at 64 px)")
    ap.add_argument("--signal", action="store_true", help="also what the blur leaves a reader, per preset")
    a = ap.parse_args(argv)
    print(f"{a.sequences} sequences, frame 1 each, {a.size}x{a.size} px, exposure x {a.exposure_scale:g}")
    print("preset        blur_px_max q25 / median / q75    RMS wx, wy, wz (deg/s)   peak (deg/s)")
    for p in PRESETS:
        r = measure(p, a.sequences, a.size, a.exposure_scale)
        print(f"{p:13s} {r['blur_q25']:6.2f} / {r['blur_median']:6.2f} / {r['blur_q75']:6.2f}        "
              f"{', '.join(f'{x:5.1f}' for x in r['rms_dps'])}        {r['peak_dps']:6.1f}")
    rel, mag, diff = rotation_pattern(a.sequences, a.size, a.exposure_scale)
    print(f"handheld, rotation only: label vs rotational field {100 * rel:.1f} % of a median field of {mag:.2f} px; "
          f"frame vs its still twin {diff:.2f} grey levels (mean |difference|)")
    if a.signal:
        print("preset        |frame - still twin|  gradient energy removed  twin's gradient energy  "
              "|field| median / q90 (px)  depth median (m)  sky")
        for p in PRESETS:
            r = signal(p, a.sequences, a.size, a.exposure_scale)
            print(f"{p:13s} {r['diff']:8.2f} grey      {100 * r['removed']:8.1f} %          {r['energy']:10.0f}"
                  f"            {r['field']:6.2f} / {r['field90']:6.2f}          {r['depth']:8.2f}      "
                  f"{100 * r['sky']:5.1f} %", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
