"""Where the blind reader goes next: the blur speed read from a bird's-eye view of the near ground.

    python -m benchmarks.blind_bev [--frames 24] [--seed 5] [--spacing-m 0.03] [--rows 64] [--cols 96]

velnet's blind reader (velnet.baselines.whittle_blur) models each 32 px ground patch as one box of L px; at 128 px
its patches are shorter than twice the blurs they must read (L = 9-22 px at 10-25 m/s), where a box's spectrum
cannot be resolved. This probe resamples the near ground onto a bird's-eye grid (metres; `--spacing-m` a sample,
`--rows` along the travel from the bottom image row, `--cols` across it). Straight travel blurs every ground point
there by the same box of V T metres along the travel, so one 2-D periodogram of the grid holds many box lengths.
Its Whittle likelihood: a power-law texture isotropic on the ground (amplitude and slope unknown), the box, the
image's own low-pass (each row's pixel footprint on the ground, box-sampled and bilinearly resampled, scaled by an
unknown factor) and the frame's white noise carried through the resampling (its variance unknown). Each column's
(tapered) mean along the travel is removed first: lane lines are constant along it, and carry no blur.

Renders blur-alone frames (`blurred` at coupling 0, 36 ms, 128 px) and their sharp twins (the negative control: a
sharp frame must read no blur), reads both, and prints a row a frame with the patch reader beside it. Single thread.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

SUB_ROWS = 8  # the image's low-pass is averaged over this many groups of grid rows (it changes with distance)


def ground_grid(gray: np.ndarray, camera, spacing_m: float, rows: int, cols: int) -> tuple[np.ndarray, ...]:
    """(grid (rows, cols) of the image resampled on the ground, the pixel footprint along and across the travel
    per grid row (rows,) m): the grid starts just beyond the ground the bottom image row sees."""
    from scipy import ndimage

    from velnet.baselines.ground_vo import ground_normal

    p, f, h = math.radians(camera.pitch_deg), camera.focal_px, camera.height_m
    forward, down = np.array([0.0, -math.sin(p), math.cos(p)]), ground_normal(camera.pitch_deg)
    v_bottom = camera.height_px - 0.5
    bottom = np.array([0.0, (v_bottom - camera.height_px / 2) / f, 1.0]) * camera.ground_depth_m(
        camera.width_px / 2, v_bottom)
    z = float(bottom @ forward) + 0.02 + (np.arange(rows) + 0.5) * spacing_m  # ground distance along the travel
    x = (np.arange(cols) + 0.5 - cols / 2) * spacing_m
    zz, xx = np.meshgrid(z, x, indexing="ij")
    X_cam = xx[..., None] * np.array([1.0, 0.0, 0.0]) + zz[..., None] * forward + h * down
    uv = camera.project(X_cam)
    grid = ndimage.map_coordinates(gray, [uv[..., 1] - 0.5, uv[..., 0] - 0.5], order=1, mode="nearest")
    depth = X_cam[:, 0, 2]
    return grid, depth ** 2 / (f * h), depth / f


class GroundGridProfile:
    """The Whittle profile likelihood of the blur speed for one ground grid (module doc)."""

    def __init__(self, grid: np.ndarray, along_m: np.ndarray, across_m: np.ndarray, spacing_m: float,
                 exposure_s: float):
        """grid (rows, cols); along_m, across_m (rows,): the pixel footprint on the ground per grid row."""
        rows, cols = grid.shape
        wz, wx = np.hanning(rows + 2)[1:-1], np.hanning(cols + 2)[1:-1]
        w = np.outer(wz, wx)
        p = (grid - (grid * wz[:, None]).sum(axis=0) / wz.sum()) * w  # each column's mean along the travel out
        self.per = np.abs(np.fft.fft2(p)) ** 2 / np.sum(w * w)
        fz, fx = np.meshgrid(np.fft.fftfreq(rows, spacing_m), np.fft.fftfreq(cols, spacing_m), indexing="ij")
        self.fz, self.exposure_s = fz, exposure_s
        fabs = np.hypot(fz, fx)
        self.log_f = np.log(np.maximum(fabs, 1e-9))
        weight = wz ** 2 / np.sum(wz ** 2)
        self.groups, self.noise = [], np.zeros_like(fabs)
        for idx in np.array_split(np.arange(rows), SUB_ROWS):
            k, share = idx[len(idx) // 2], weight[idx].sum()
            box = (np.sinc(fz * along_m[k]) * np.sinc(fx * across_m[k])) ** 2
            self.groups.append((share, box ** 3, 4 * math.pi ** 2 * ((fz * along_m[k]) ** 2 + (fx * across_m[k]) ** 2)))
            self.noise += share * spacing_m ** 2 / (along_m[k] * across_m[k]) * box ** 2
        self.mask = (fabs >= 1.5 / (min(rows, cols) * spacing_m)) & (np.abs(fz) >= 2.0 / (rows * spacing_m))
        high = fabs > 0.4 * fabs.max()
        self.x0 = np.array([2.0, math.log(np.mean(self.per[self.mask] * fabs[self.mask] ** 2)),
                            math.log(max(float(self.per[high].mean()), 1e-6)), -0.7])

    def nll(self, x: np.ndarray, gain: np.ndarray) -> float:
        """-log likelihood at nuisance x = (slope, log amplitude, log noise, log low-pass scale) and a box's gain."""
        scale2 = math.exp(2 * x[3])
        lowpass = sum(share * box * np.exp(-scale2 * q) for share, box, q in self.groups)
        lam = np.exp(x[1] - x[0] * self.log_f) * gain * lowpass + math.exp(x[2]) * self.noise
        return 0.5 * float(np.sum((np.log(lam) + self.per / lam)[self.mask]))

    def fit(self, speed_mps: float, x0: np.ndarray) -> tuple[float, np.ndarray]:
        """The least -log likelihood over the nuisance parameters at one speed, and where it is: from the last
        speed's fit and from the fixed start, the better (a warm start alone can slide into a corner where the
        texture has no power and the noise explains everything)."""
        from scipy.optimize import minimize

        gain = np.sinc(speed_mps * self.exposure_s * self.fz) ** 2
        best = None
        for start in (x0, self.x0):
            r = minimize(self.nll, start, args=(gain,), method="L-BFGS-B",
                         bounds=[(0.0, 6.0), (-60.0, 60.0), (-30.0, 20.0), (-3.0, 1.5)])
            if best is None or r.fun < best.fun:
                best = r
        return float(best.fun), best.x

    def read(self, step_mps: float = 0.25, max_mps: float = 40.0) -> tuple[float, bool]:
        """(the grid speed of the least -log likelihood m/s, whether it sits at the search's edge)."""
        grid = np.arange(step_mps, max_mps + 1e-9, step_mps)
        x, nll = self.x0, []
        for v in grid:
            f, x = self.fit(float(v), x)
            nll.append(f)
        j = int(np.argmin(nll))
        return float(grid[j]), j == len(grid) - 1


def _summary(name: str, pairs: list[tuple[float, float | None]]) -> str:
    """Measured share, median |error| and RMS relative error of (truth, estimate) pairs."""
    got = np.array([(t, e) for t, e in pairs if e is not None])
    if not len(got):
        return f"{name}: measured 0 of {len(pairs)}"
    rel = (got[:, 1] - got[:, 0]) / got[:, 0]
    return (f"{name}: measured {len(got)} of {len(pairs)}, median |error| {100 * np.median(np.abs(rel)):.1f} %, "
            f"RMS {100 * np.sqrt(np.mean(rel ** 2)):.1f} %, median signed {100 * np.median(rel):+.1f} %")


def main(argv: list[str] | None = None) -> int:
    """Render, read with both readers, print the table."""
    import torch
    from PIL import Image

    from data_tools.camera import Camera
    from data_tools.metrics import to_gray_255
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from velnet.baselines.whittle_blur import whittle_blur_speed
    from velnet.data import dataset_render_config, read_labels

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--spacing-m", type=float, default=0.03)
    ap.add_argument("--rows", type=int, default=64)
    ap.add_argument("--cols", type=int, default=96)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    root = Path(tempfile.mkdtemp(prefix="velnet-bev-"))
    over = {"width": 128, "height": 128, "n_sequences": args.frames, "frames_per_sequence": 1,
            "context_coupling": 0.0, "seed": args.seed, "split_fractions": (0.0, 0.0, 1.0)}
    render_dataset(preset_config("blurred", {**over, "exposure_s": 0.036}), root / "blurred", progress=False)
    render_dataset(preset_config("sharp", over), root / "sharp", progress=False)
    cam = Camera.from_render_config(dataset_render_config(root / "blurred")).with_exposure(0.036)
    labels = read_labels(root / "blurred")
    rows, t_read = [], 0.0
    print(f"{len(labels)} frames at 128 px, 36 ms, seed {args.seed}; ground grid {args.rows} x {args.cols} at "
          f"{args.spacing_m} m")
    print("speed_mps  blur_px  grid_mps  grid_on_sharp_mps  patch_reader_mps")
    for r in labels.itertuples():
        read = {}
        for kind in ("blurred", "sharp"):
            gray = to_gray_255(np.asarray(Image.open(root / kind / r.image).convert("RGB"), np.float64))
            t0 = time.process_time()
            v, edge = GroundGridProfile(*ground_grid(gray, cam, args.spacing_m, args.rows, args.cols),
                                        args.spacing_m, 0.036).read()
            t_read += time.process_time() - t0
            read[kind] = None if edge else v
            if kind == "blurred":
                read["patch"] = whittle_blur_speed(gray, cam).speed_mps
        rows.append((r.blur_speed_mps, read["blurred"], read["sharp"], read["patch"]))
        cell = (lambda x: "     -" if x is None else f"{x:6.2f}")
        print(f"{r.blur_speed_mps:8.2f}  {r.blur_px_max:7.1f}  {cell(read['blurred'])}  {cell(read['sharp']):>17}  "
              f"{cell(read['patch']):>16}", flush=True)
    print(_summary("ground grid", [(t, e) for t, e, _, _ in rows]))
    print(_summary("patch reader", [(t, p) for t, _, _, p in rows]))
    sharp = [s for _, _, s, _ in rows if s is not None]
    print(f"sharp twins (no blur): read at most {max(sharp, default=math.nan):.2f} m/s, median "
          f"{np.median(sharp) if sharp else math.nan:.2f} ({len(sharp)} of {len(rows)} with a maximum)")
    print(f"CPU-s: the ground-grid reader {t_read / (2 * len(rows)):.1f} a frame")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
