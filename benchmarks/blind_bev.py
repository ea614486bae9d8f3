"""Where the blind reader goes next: the blur speed read from a bird's-eye view of the near ground.

    python -m benchmarks.blind_bev [--frames 24] [--seed 5] [--spacing-m 0.03] [--rows 96] [--cols 96]

velnet's blind reader (velnet.baselines.whittle_blur) models each 32 px ground patch as one box of L px; at 128 px
its patches are shorter than twice the blurs they must read (L = 9-22 px at 10-25 m/s), where a box's spectrum
cannot be resolved. This probe resamples the near ground onto a bird's-eye grid (metres; `--spacing-m` a sample,
`--rows` along the travel from the bottom image row, `--cols` across it). Straight travel blurs every ground point
there by the same box of V T metres along the travel, so one 2-D periodogram of the grid holds many box lengths.

Its likelihood is Whittle's, debiased (the model's spectrum seen through the taper, by its lags, as the periodogram
sees it: at a 2-3 m grid the box's zeros are a few frequency bins apart, where leakage fills them):
- the image in linear light (the dataset's tone curve undone), grey;
- a power-law texture isotropic on the ground (amplitude and slope unknown);
- the renderer's low-pass: each sample's texture filtered at its mip level (the level of its footprint along the
  travel, isotropic on the ground; the texels per metre unknown, profiled over LOG2_TPM), the pixel's box and the
  bilinear resampling at each row's footprint;
- the noise: white in the image with the shot noise's variance (the frame's own light), carried through the same
  resampling and taper by simulation, its level unknown.
Each column's (tapered) mean along the travel is removed (lane lines are constant along it and carry no blur), and
columns of a line marking (a mean far above the others) are tapered out.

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
LOG2_TPM = (5.25, 5.75, 6.25)  # texel densities tried (40-76 texels a metre: the renderer's ground materials)
NOISE_DRAWS = 64  # simulated noise images behind the noise's periodogram


def linear_grey(rgb: np.ndarray, tone: str) -> np.ndarray:
    """uint8 display image (H, W, 3) -> linear light grey (H, W) in [0, 1]: the camera's tone curve undone."""
    x = np.asarray(rgb, np.float64) / 255.0
    if tone == "srgb":
        x = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    else:
        x = x ** 2.2
    return x.mean(axis=2) if x.ndim == 3 else x


def ground_grid(gray: np.ndarray, camera, spacing_m: float, rows: int, cols: int, samples_per_px: int = 4):
    """The image resampled on the ground: (grid (rows, cols), the pixel footprint along and across the travel per
    grid row (rows,) m, each grid point's texture footprint of one ray sample (rows, cols) m, the image coordinates
    [row, col] it reads). The grid starts just beyond the ground the bottom image row sees."""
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
    coords = [uv[..., 1] - 0.5, uv[..., 0] - 0.5]
    grid = ndimage.map_coordinates(gray, coords, order=1, mode="nearest")
    depth, ray = X_cam[:, 0, 2], np.linalg.norm(X_cam, axis=-1)
    # The renderer's texture footprint of one sample: ray length over (focal x the ray's cosine to the ground's
    # normal), shared among the pixel's samples (data_tools.raycast.shade).
    sample_m = ray / (f * (h / ray + 1e-3)) / math.sqrt(max(samples_per_px, 1))
    return grid, depth ** 2 / (f * h), depth / f, sample_m, coords


def column_taper(grid: np.ndarray) -> np.ndarray:
    """The taper across the travel (cols,): Hann over the widest run of columns free of line markings (a column
    whose mean is more than 6 robust deviations above the median, widened by 3 columns for the lane's drift)."""
    from scipy import ndimage

    cols = grid.shape[1]
    m = grid.mean(axis=0)
    mad = 1.4826 * np.median(np.abs(m - np.median(m))) + 1e-12
    bad = ndimage.binary_dilation(m > np.median(m) + 6 * mad, iterations=3)
    if not bad.any() or (~bad).sum() < cols // 3:
        return np.hanning(cols + 2)[1:-1]
    good = np.concatenate([[0], (~bad).astype(int), [0]])
    starts, ends = np.flatnonzero(np.diff(good) == 1), np.flatnonzero(np.diff(good) == -1)
    k = int(np.argmax(ends - starts))
    wx = np.zeros(cols)
    wx[starts[k]:ends[k]] = np.hanning(ends[k] - starts[k] + 2)[1:-1]
    return wx


def _tapered_periodogram(grid: np.ndarray, wz: np.ndarray, wx: np.ndarray) -> np.ndarray:
    """|DFT|^2 of the grid, each column's tapered mean along the travel out, tapered, over the taper's energy."""
    w = np.outer(wz, wx)
    p = (grid - (grid * wz[:, None]).sum(axis=0) / wz.sum()) * w
    return np.abs(np.fft.fft2(p)) ** 2 / np.sum(w * w)


def noise_periodogram(gray: np.ndarray, coords: list, wz: np.ndarray, wx: np.ndarray, draws: int = NOISE_DRAWS,
                      seed: int = 0) -> np.ndarray:
    """The expected periodogram (rows, cols) of the grid of the frame's noise, up to its level: white image noise
    whose variance follows the frame's light (shot noise), through the same resampling and taper (simulated)."""
    from scipy import ndimage

    std = np.sqrt(np.maximum(ndimage.uniform_filter(gray, 5), 1e-4 * max(float(gray.max()), 1e-9)))
    rng = np.random.default_rng(seed)
    acc = np.zeros(coords[0].shape)
    for _ in range(draws):
        g = ndimage.map_coordinates(std * rng.standard_normal(gray.shape), coords, order=1, mode="nearest")
        acc += _tapered_periodogram(g, wz, wx)
    return acc / draws


def _lag_window(w: np.ndarray) -> np.ndarray:
    """The taper's autocorrelation over its energy at lags 0..n-1, then -(n-1)..-1, on 2n points (FFT order)."""
    n = len(w)
    full = np.correlate(w, w, mode="full")
    out = np.zeros(2 * n)
    out[:n], out[n + 1:] = full[n - 1:], full[:n - 1]
    return out / np.sum(w * w)


class GroundGridProfile:
    """The debiased Whittle profile likelihood of the blur speed for one ground grid (module doc)."""

    def __init__(self, grid: np.ndarray, along_m: np.ndarray, across_m: np.ndarray, sample_m: np.ndarray,
                 noise_per: np.ndarray, spacing_m: float, exposure_s: float, wx: np.ndarray | None = None,
                 log2_tpm: tuple[float, ...] = LOG2_TPM, lod_bias: float = 0.0):
        """grid, sample_m (rows, cols); along_m, across_m (rows,): the pixel footprint on the ground per grid row;
        noise_per (rows, cols): the noise's expected periodogram up to its level; wx: the taper across."""
        from data_tools.textures import MIP_LEVELS

        rows, cols = grid.shape
        wz = np.hanning(rows + 2)[1:-1]
        wx = np.hanning(cols + 2)[1:-1] if wx is None else wx
        per = _tapered_periodogram(grid, wz, wx)
        self.exposure_s, self.phis = exposure_s, np.asarray(log2_tpm, float)
        self.rho = np.outer(_lag_window(wz), _lag_window(wx))
        # The model lives on a grid of frequencies twice as fine, so its lags cover the taper's (module doc).
        # Only the half spectrum (fx >= 0) is kept: the model is real and even, its lags real (rfft2).
        self.shape = (2 * rows, 2 * cols)
        fz, fx = np.meshgrid(np.fft.fftfreq(2 * rows, spacing_m), np.fft.rfftfreq(2 * cols, spacing_m), indexing="ij")
        fabs = np.hypot(fz, fx)
        self.fz, self.log_f = fz, np.log(np.maximum(fabs, 0.5 / (rows * spacing_m)))
        share = np.outer(wz, wx) ** 2
        share /= share.sum()
        groups = []
        for idx in np.array_split(np.arange(rows), SUB_ROWS):
            k = idx[len(idx) // 2]
            # The pixel's box and the bilinear resampling's triangle: sinc^2 and sinc^4 in power.
            groups.append((idx, (np.sinc(fz * along_m[k]) * np.sinc(fx * across_m[k])) ** 6))
        self.lowpass = []
        for phi in self.phis:
            tpm = 2.0 ** phi
            level = np.clip(np.floor(np.log2(np.maximum(sample_m * tpm, 1e-9)) + lod_bias), 0, MIP_LEVELS - 1)
            lp = np.zeros_like(fabs)
            for idx, pixel in groups:
                mip = np.zeros_like(fabs)
                for lv in np.unique(level[idx]):
                    sigma_m = 0.0 if lv == 0 else 2.0 ** (lv - 1) / tpm  # data_tools.textures: level l, 2**(l-1) texels
                    mip += share[idx][level[idx] == lv].sum() * np.exp(-4 * (math.pi * sigma_m * fabs) ** 2)
                lp += mip * pixel
            self.lowpass.append(lp * (np.sinc(fz / tpm) * np.sinc(fx / tpm)) ** 2)  # nearest-texel lookup
        dz, dx = np.meshgrid(np.fft.fftfreq(rows, spacing_m), np.fft.fftfreq(cols, spacing_m), indexing="ij")
        dabs = np.hypot(dz, dx)
        self.mask = (dabs >= 1.5 / (min(rows, cols) * spacing_m)) & (np.abs(dz) >= 2.0 / (rows * spacing_m))
        # Each used bin's place in the fine half spectrum (a bin of negative fx is its mirror's: the model is even).
        fi, fj = (2 * k for k in np.nonzero(self.mask))
        flip = fj > cols
        fi[flip], fj[flip] = (-fi[flip]) % (2 * rows), 2 * cols - fj[flip]
        self.bins = (fi, fj)
        self.per = per[self.mask]
        noise = noise_per[self.mask]
        self.noise = noise / noise.mean()
        self.x0 = np.array([2.0, math.log(np.mean(self.per * dabs[self.mask] ** 2)),
                            math.log(max(float(np.mean(self.per[np.argsort(-self.noise)[:200]])), 1e-30))])

    def expected(self, lam: np.ndarray) -> np.ndarray:
        """The periodogram's expectation (used bins) of a spectrum on the fine half grid, seen through the taper."""
        return np.fft.rfft2(np.fft.irfft2(lam, s=self.shape) * self.rho).real[self.bins]

    def nll(self, x: np.ndarray, signal: np.ndarray) -> tuple[float, np.ndarray]:
        """-log likelihood and its gradient at nuisance x = (slope, log amplitude, log noise level) and the signal's
        transfer (fine half grid)."""
        texture = np.exp(x[1] - x[0] * self.log_f) * signal
        e_tex, noise = self.expected(texture), math.exp(x[2]) * self.noise
        e = np.maximum(e_tex + noise, 1e-300)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # a model with no power (a bad start)
            r = 0.5 * (1.0 - self.per / e) / e  # d nll / d e
            grad = np.array([-r @ self.expected(self.log_f * texture), r @ e_tex, r @ noise])
        return 0.5 * float(np.sum(np.log(e) + self.per / e)), grad

    def fit(self, speed_mps: float, j: int, x0: np.ndarray) -> tuple[float, np.ndarray]:
        """The least -log likelihood over the nuisance parameters at one speed and texel density j, and where it is:
        from the last speed's fit and from the fixed start, the better (a warm start alone can slide into a corner
        where the texture has no power and the noise explains everything)."""
        from scipy.optimize import minimize

        signal = np.sinc(speed_mps * self.exposure_s * self.fz) ** 2 * self.lowpass[j]
        best = None
        for start in (x0, self.x0):
            r = minimize(self.nll, start, args=(signal,), method="L-BFGS-B", jac=True,
                         bounds=[(0.0, 6.0), (-90.0, 60.0), (-90.0, 20.0)])
            if best is None or r.fun < best.fun:
                best = r
        return float(best.fun), best.x

    def crb_mps(self, speed_mps: float, j: int, x: np.ndarray, rel_step: float = 1e-3) -> float:
        """The Cramer-Rao bound (m/s) on the speed under this likelihood at (speed, texel density j, nuisance x):
        Whittle's Fisher matrix 1/2 sum (de/dtheta_i)(de/dtheta_j) / e^2 over (V, slope, log amplitude, log
        noise), the nuisance profiled out (its Schur complement); the texel density held at j."""

        def e(theta: np.ndarray) -> np.ndarray:
            signal = np.sinc(theta[0] * self.exposure_s * self.fz) ** 2 * self.lowpass[j]
            return self.expected(np.exp(theta[2] - theta[1] * self.log_f) * signal) + math.exp(theta[3]) * self.noise

        theta = np.array([speed_mps, *x])
        steps = np.array([rel_step * speed_mps, 1e-4, 1e-4, 1e-4])
        grads = []
        for i, h in enumerate(steps):
            d = np.zeros(4)
            d[i] = h
            grads.append((e(theta + d) - e(theta - d)) / (2 * h))
        g, e0 = np.array(grads), np.maximum(e(theta), 1e-300)
        fisher = 0.5 * (g / e0) @ (g / e0).T
        return float(math.sqrt(max(np.linalg.inv(fisher)[0, 0], 0.0)))

    def best_density(self, speed_mps: float) -> tuple[int, np.ndarray]:
        """The texel density and nuisance parameters that fit the grid best at one speed."""
        fits = [self.fit(speed_mps, j, self.x0) for j in range(len(self.phis))]
        j = int(np.argmin([f for f, _ in fits]))
        return j, fits[j][1]

    def read(self, min_mps: float = 1.0, max_mps: float = 40.0, steps: int = 33) -> tuple[float, bool]:
        """(the speed of the least -log likelihood m/s, whether it sits at the search's top): speeds log-spaced at
        the middle texel density, the other densities near its best, then 13 speeds between the best's neighbours."""
        speeds = np.geomspace(min_mps, max_mps, steps)
        mid, table = len(self.phis) // 2, np.full((len(self.phis), steps), np.inf)
        x = self.x0
        for i, v in enumerate(speeds):
            table[mid, i], x = self.fit(float(v), mid, x)
        i0 = int(np.argmin(table[mid]))
        for j in range(len(self.phis)):
            x = self.x0
            for i in range(max(i0 - 2, 0), min(i0 + 3, steps)) if j != mid else ():
                table[j, i], x = self.fit(float(speeds[i]), j, x)
        j, i = np.unravel_index(int(np.argmin(table)), table.shape)
        fine = np.linspace(speeds[max(i - 1, 0)], speeds[min(i + 1, steps - 1)], 13)
        x, nll = self.x0, []
        for v in fine:
            f, x = self.fit(float(v), int(j), x)
            nll.append(f)
        return float(fine[int(np.argmin(nll))]), bool(i == steps - 1)


def frame_profile(rgb: np.ndarray, camera, render_cfg, spacing_m: float, rows: int, cols: int) -> GroundGridProfile:
    """One frame's ground-grid likelihood from its display image (H, W, 3) and its camera and render config."""
    gray = linear_grey(rgb, render_cfg.tone)
    grid, along, across, sample_m, coords = ground_grid(gray, camera, spacing_m, rows, cols, render_cfg.aa_samples)
    wz, wx = np.hanning(rows + 2)[1:-1], column_taper(grid)
    noise = noise_periodogram(gray, coords, wz, wx)
    return GroundGridProfile(grid, along, across, sample_m, noise, spacing_m, camera.exposure_s, wx=wx,
                             lod_bias=render_cfg.texture_lod_bias)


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
    ap.add_argument("--rows", type=int, default=96)
    ap.add_argument("--cols", type=int, default=96)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    root = Path(tempfile.mkdtemp(prefix="velnet-bev-"))
    over = {"width": 128, "height": 128, "n_sequences": args.frames, "frames_per_sequence": 1,
            "context_coupling": 0.0, "seed": args.seed, "split_fractions": (0.0, 0.0, 1.0)}
    render_dataset(preset_config("blurred", {**over, "exposure_s": 0.036}), root / "blurred", progress=False)
    render_dataset(preset_config("sharp", over), root / "sharp", progress=False)
    rc = dataset_render_config(root / "blurred")
    cam = Camera.from_render_config(rc).with_exposure(0.036)
    labels = read_labels(root / "blurred")
    rows, t_read = [], 0.0
    print(f"{len(labels)} frames at 128 px, 36 ms, seed {args.seed}; ground grid {args.rows} x {args.cols} at "
          f"{args.spacing_m} m")
    print("speed_mps  blur_px  grid_mps  grid_crb_mps  grid_on_sharp_mps  patch_reader_mps")
    for r in labels.itertuples():
        read = {}
        for kind in ("blurred", "sharp"):
            rgb = np.asarray(Image.open(root / kind / r.image).convert("RGB"))
            t0 = time.process_time()
            profile = frame_profile(rgb, cam, rc, args.spacing_m, args.rows, args.cols)
            v, top = profile.read()
            t_read += time.process_time() - t0
            read[kind] = None if top else v
            if kind == "blurred":
                # The bound of this likelihood at the true speed, its nuisance fitted there on the frame itself.
                read["crb"] = profile.crb_mps(r.blur_speed_mps, *profile.best_density(r.blur_speed_mps))
                read["patch"] = whittle_blur_speed(to_gray_255(rgb.astype(np.float64)), cam).speed_mps
        rows.append((r.blur_speed_mps, read["blurred"], read["sharp"], read["patch"], read["crb"]))
        cell = (lambda x: "     -" if x is None else f"{x:6.2f}")
        print(f"{r.blur_speed_mps:8.2f}  {r.blur_px_max:7.1f}  {cell(read['blurred'])}  {read['crb']:12.3f}  "
              f"{cell(read['sharp']):>17}  {cell(read['patch']):>16}", flush=True)
    print(_summary("ground grid", [(t, e) for t, e, _, _, _ in rows]))
    print(_summary("patch reader", [(t, p) for t, _, _, p, _ in rows]))
    got = np.array([(t, e, b) for t, e, _, _, b in rows if e is not None])
    if len(got):
        eff = np.abs(got[:, 1] - got[:, 0]) / got[:, 2]
        print(f"its bound: RMS {100 * np.sqrt(np.mean((got[:, 2] / got[:, 0]) ** 2)):.1f} % of the speed; "
              f"|error| / bound median {np.median(eff):.2f}, RMS error / RMS bound "
              f"{math.sqrt(np.mean((got[:, 1] - got[:, 0]) ** 2) / np.mean(got[:, 2] ** 2)):.2f}")
    sharp = [s for _, _, s, _, _ in rows if s is not None]
    print(f"sharp twins (no blur): read at most {max(sharp, default=math.nan):.2f} m/s, median "
          f"{np.median(sharp) if sharp else math.nan:.2f} ({len(sharp)} of {len(rows)} with a maximum)")
    print(f"CPU-s: the ground-grid reader {t_read / (2 * len(rows)):.1f} a frame")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
