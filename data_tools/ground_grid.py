"""The ground-grid model of a blurred frame, the texture unknown: the near ground seen from above, and the debiased
Whittle likelihood of its periodogram in the blur speed (velnet's ground-grid reader maximises it; `velnet bound
--blind` takes its Cramér–Rao bound at the true speed).

Straight travel blurs every ground point by the same box of V T metres along the travel, so the near ground is
resampled onto a grid in metres (from just beyond the bottom image row's ground: ROWS along the travel, COLS across,
the bottom row's pixel footprint along the travel a sample), and one Whittle likelihood of its 2-D periodogram is
written in V and the nuisance parameters. It is debiased (the model's spectrum seen through the taper by its lags,
as the periodogram sees it: on a 2-3 m grid the box's zeros are a few frequency bins apart, where leakage fills
them). The model:
- the image in linear light (the tone curve undone), grey;
- a power-law texture isotropic on the ground (amplitude and slope unknown);
- velnet's renderer's low-pass: each sample's texture filtered at its mip level (the level of its footprint along
  the travel, isotropic on the ground; the texels per metre unknown, profiled over LOG2_TPM), the pixel's box and
  the bilinear resampling at each row's footprint. On images from another camera this part is a model's mismatch;
- the noise: white in the image with the shot noise's variance (the frame's own light), carried through the same
  resampling and taper by simulation, its level unknown.
Each column's (tapered) mean along the travel is removed (lane lines are constant along it and carry no blur), and
columns of a line marking (a mean far above the others) are tapered out. The model was designed at 128 px (ROWS,
COLS, the search), so a taller frame is resized to DESIGN_HEIGHT_PX high first (design_frame; the focal length scales
with it); a frame of MIN_HEIGHT_PX-128 px keeps its pixels, and its grid the same ground (grid_size: fewer, coarser
samples). Measured in docs/baselines.md, "The blind bound".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import ground_normal

DESIGN_HEIGHT_PX = 128  # the image height the grid and the search were designed at
MIN_HEIGHT_PX = 64  # the least height read: the grid's 48 samples there hold a 20-25 % bound (docs/baselines.md)
ROWS, COLS = 96, 96  # at DESIGN_HEIGHT_PX; scaled with a smaller frame's height (grid_size)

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


SLOPE_RANGE = (0.0, 6.0)  # the texture's power-law slope searched
LEVEL_RANGE = ((-90.0, 60.0), (-90.0, 20.0))  # log amplitude, log noise level


def fit_levels(per: np.ndarray, texture: np.ndarray, noise: np.ndarray, u0: np.ndarray, iters: int = 50
               ) -> tuple[float, np.ndarray]:
    """(least -log likelihood, u) of periodogram per under e = exp(u0) texture + exp(u1) noise (all (K,) bins) over
    the log levels u: from u0 scaled to its best common level (the mean of per / e: the start is then never worse
    than u0, and never a model with no power where the data has some), Newton (the expected information where the
    Hessian is not positive definite) with backtracking, within LEVEL_RANGE."""
    lo, hi = np.array([r[0] for r in LEVEL_RANGE]), np.array([r[1] for r in LEVEL_RANGE])

    def model(u: np.ndarray) -> np.ndarray:
        return np.maximum(math.exp(u[0]) * texture + math.exp(u[1]) * noise, 1e-300)

    def nll(u: np.ndarray) -> tuple[float, np.ndarray]:
        e = model(u)
        return 0.5 * float(np.sum(np.log(e) + per / e)), e

    u = np.clip(np.asarray(u0, float), lo, hi)
    u = np.clip(u + math.log(max(float(np.mean(per / model(u))), 1e-300)), lo, hi)
    cur, e = nll(u)
    for _ in range(iters):
        parts = np.stack([math.exp(u[0]) * texture / e, math.exp(u[1]) * noise / e])  # each level's share of e
        grad = 0.5 * parts @ (1.0 - per / e)
        hess = 0.5 * (parts * (2.0 * per / e - 1.0)) @ parts.T + np.diag(grad)
        if not (hess[0, 0] > 0 and np.linalg.det(hess) > 0):
            hess = 0.5 * parts @ parts.T
        try:
            step = -np.linalg.solve(hess + 1e-12 * np.trace(hess) * np.eye(2), grad)
        except np.linalg.LinAlgError:
            break
        if not np.isfinite(step).all():
            break
        t = 1.0
        while t > 1e-4:
            trial = np.clip(u + t * step, lo, hi)
            new, e_new = nll(trial)
            if new <= cur:
                break
            t *= 0.5
        else:
            break
        settled = cur - new < 1e-10 * max(abs(cur), 1.0)
        u, cur, e = trial, new, e_new
        if settled:
            break
    return cur, u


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
        # The model lives on a grid of frequencies twice as fine, so its lags cover the taper's (module doc). It is
        # real and even in both frequencies, as are its lags and the taper's, so one quadrant carries it all and
        # its transforms are DCT-Is (2 rows x 2 cols points, rows + 1 x cols + 1 of them kept).
        self.rho = np.outer(_lag_window(wz)[:rows + 1], _lag_window(wx)[:cols + 1]) / (4 * rows * cols)
        fz, fx = np.meshgrid(np.arange(rows + 1) / (2 * rows * spacing_m), np.arange(cols + 1) / (2 * cols * spacing_m),
                             indexing="ij")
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
        # Each used bin's place in the fine quadrant (a bin of negative frequency is its mirror's: the model is even).
        fi, fj = (2 * k for k in np.nonzero(self.mask))
        self.bins = (np.minimum(fi, 2 * rows - fi), np.minimum(fj, 2 * cols - fj))
        self.per = per[self.mask]
        noise = noise_per[self.mask]
        self.noise = noise / noise.mean()
        # The fixed start (slope, log amplitude, log noise level); fit searches the slope over SLOPE_RANGE whatever
        # the start's, so only its two levels are used.
        self.x0 = np.array([2.0, math.log(np.mean(self.per * dabs[self.mask] ** 2)),
                            math.log(max(float(np.mean(self.per[np.argsort(-self.noise)[:200]])), 1e-30))])

    def expected(self, lam: np.ndarray) -> np.ndarray:
        """The periodogram's expectation (used bins) of a spectrum on the fine quadrant, seen through the taper: the
        spectrum to lags, times the taper's autocorrelation, back to frequencies."""
        from scipy.fft import dctn

        return dctn(dctn(lam, type=1) * self.rho, type=1)[self.bins]

    def signal(self, speed_mps: float, j: int) -> np.ndarray:
        """The texture's transfer (fine quadrant) at one speed and texel density j: the box, then the low-pass."""
        return np.sinc(speed_mps * self.exposure_s * self.fz) ** 2 * self.lowpass[j]

    def fit(self, speed_mps: float, j: int, x0: np.ndarray) -> tuple[float, np.ndarray]:
        """The least -log likelihood over the nuisance parameters x = (slope, log amplitude, log noise level) at one
        speed and texel density j, and where it is. The two levels enter the spectrum linearly, so the slope is
        searched alone (bounded Brent), each slope's levels solved by Newton (fit_levels) from the last slope's; the
        first slope's also from the fixed start, the better kept (a warm start alone can slide into a corner where
        the texture has no power and the noise explains everything)."""
        from scipy.optimize import minimize_scalar

        signal = self.signal(speed_mps, j)
        fits: dict[float, tuple[float, np.ndarray]] = {}
        warm = np.asarray(x0[1:], float)

        def profile(slope: float) -> float:
            nonlocal warm
            t = self.expected(np.exp(-slope * self.log_f) * signal)
            starts = (warm,) if fits else (warm, self.x0[1:])
            fits[slope] = min((fit_levels(self.per, t, self.noise, u) for u in starts), key=lambda f: f[0])
            warm = fits[slope][1]
            return fits[slope][0]

        minimize_scalar(profile, bounds=SLOPE_RANGE, method="bounded", options={"xatol": 1e-3})
        slope = min(fits, key=lambda k: fits[k][0])
        return fits[slope][0], np.array([slope, *fits[slope][1]])

    def crb_mps(self, speed_mps: float, j: int, x: np.ndarray, rel_step: float = 1e-3) -> float:
        """The Cramer-Rao bound (m/s) on the speed under this likelihood at (speed, texel density j, nuisance x):
        Whittle's Fisher matrix 1/2 sum (de/dtheta_i)(de/dtheta_j) / e^2 over (V, slope, log amplitude, log
        noise), the nuisance profiled out (its Schur complement); the texel density held at j."""

        def e(theta: np.ndarray) -> np.ndarray:
            texture = np.exp(theta[2] - theta[1] * self.log_f) * self.signal(theta[0], j)
            return self.expected(texture) + math.exp(theta[3]) * self.noise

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

    def read(self, min_mps: float = 1.0, max_mps: float = 40.0, steps: int = 33) -> GridRead:
        """The speed of the least -log likelihood and the fit there: speeds log-spaced at the middle texel density,
        the other densities near its best, then 13 speeds between the best's neighbours."""
        speeds = np.geomspace(min_mps, max_mps, steps)
        mid, table = len(self.phis) // 2, np.full((len(self.phis), steps), np.inf)
        x = self.x0
        for i, v in enumerate(speeds):
            table[mid, i], x = self.fit(float(v), mid, x)
        i0 = int(np.argmin(table[mid]))
        for j in (j for j in range(len(self.phis)) if j != mid):
            x = self.x0
            for i in range(max(i0 - 2, 0), min(i0 + 3, steps)):
                table[j, i], x = self.fit(float(speeds[i]), j, x)
        j, i = np.unravel_index(int(np.argmin(table)), table.shape)
        fine = np.linspace(speeds[max(i - 1, 0)], speeds[min(i + 1, steps - 1)], 13)
        x, fits = self.x0, []
        for v in fine:
            fits.append(self.fit(float(v), int(j), x))
            x = fits[-1][1]
        k = int(np.argmin([f for f, _ in fits]))
        return GridRead(float(fine[k]), bool(i == steps - 1), bool(i == 0 and k == 0), int(j), fits[k][1])


@dataclass(frozen=True)
class GridRead:
    """One likelihood search: the speed of its least -log likelihood (m/s), whether that sits at the search's top
    or its floor (no interior maximum: too much blur to read, or none seen), and the fit there (the texel density's
    index, the nuisance (slope, log amplitude, log noise level)), where its bound is taken."""

    speed_mps: float
    at_top: bool
    at_floor: bool
    density: int
    nuisance: np.ndarray


def grid_spacing_m(camera) -> float:
    """The grid's sample (m): the ground footprint along the travel of the bottom image row's centre pixel."""
    depth = float(camera.ground_depth_m(camera.width_px / 2, camera.height_px - 0.5))
    return depth ** 2 / (camera.focal_px * camera.height_m)


def grid_size(camera) -> tuple[int, int]:
    """(rows, cols) of the grid for a camera's frame: ROWS x COLS at DESIGN_HEIGHT_PX, scaled with a smaller height
    (the grid's sample is the bottom row's footprint, so the same ground)."""
    scale = min(camera.height_px, DESIGN_HEIGHT_PX) / DESIGN_HEIGHT_PX
    return max(8, round(ROWS * scale)), max(8, round(COLS * scale))


def frame_profile(gray: np.ndarray, camera, spacing_m: float, rows: int | None = None, cols: int | None = None,
                  samples_per_px: int = 4, lod_bias: float = 0.0) -> GroundGridProfile:
    """One frame's ground-grid likelihood from its linear grey image (H, W) and its camera (rows, cols: grid_size's
    unless given)."""
    size = grid_size(camera)
    rows, cols = rows or size[0], cols or size[1]
    grid, along, across, sample_m, coords = ground_grid(gray, camera, spacing_m, rows, cols, samples_per_px)
    wz, wx = np.hanning(rows + 2)[1:-1], column_taper(grid)
    noise = noise_periodogram(gray, coords, wz, wx)
    return GroundGridProfile(grid, along, across, sample_m, noise, spacing_m, camera.exposure_s, wx=wx,
                             lod_bias=lod_bias)


def design_frame(image: np.ndarray, camera, tone: str):
    """(linear grey image (H', W'), its camera) of a display image (H, W, 3) in grey levels 0-255: over
    DESIGN_HEIGHT_PX high resized to it (Lanczos, the focal length scaled), else as it is; ValueError under
    MIN_HEIGHT_PX."""
    from PIL import Image

    h, w = image.shape[:2]
    if h < MIN_HEIGHT_PX:
        raise ValueError(f"image {w}x{h} is too small for the ground-grid model (at least {MIN_HEIGHT_PX} px high)")
    rgb = np.clip(np.rint(np.asarray(image, np.float64)), 0, 255).astype(np.uint8)  # the file's own levels
    if h > DESIGN_HEIGHT_PX:
        size = (max(1, round(w * DESIGN_HEIGHT_PX / h)), DESIGN_HEIGHT_PX)
        rgb = np.asarray(Image.fromarray(rgb).resize(size, Image.Resampling.LANCZOS))
        camera = camera.at_size(*size)
    return linear_grey(rgb, tone), camera


def grid_bound_mps(image: np.ndarray, camera, tone: str, speed_mps: float, samples_per_px: int = 4,
                   lod_bias: float = 0.0) -> float:
    """The ground-grid model's Cramér–Rao bound (m/s) on the blur speed of a display image (H, W, 3) at speed_mps,
    its nuisance parameters (texel density, slope, levels) fitted there on the image itself; inf where the camera
    has no exposure or no ground at the bottom row; ValueError under MIN_HEIGHT_PX high."""
    gray, camera = design_frame(image, camera, tone)
    spacing = grid_spacing_m(camera)
    if not (camera.exposure_s > 0 and math.isfinite(spacing) and speed_mps > 0):
        return math.inf
    profile = frame_profile(gray, camera, spacing, samples_per_px=samples_per_px, lod_bias=lod_bias)
    return profile.crb_mps(speed_mps, *profile.best_density(speed_mps))
