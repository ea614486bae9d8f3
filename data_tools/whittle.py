"""What a blurred ground holds about speed when its texture is unknown: the Whittle model of a frame's ground patches.

The geometry is known (camera height, pitch, focal length, exposure): a ground pixel's depth follows from its row,
so a forward speed V draws at every ground patch p a streak along a known direction u_p whose length L_p = V g_p
grows with V (g_p: px of streak a m/s over the exposure, from the camera's motion field at the patch centre). Over
a small patch the blur is close to one box kernel of that length, whose transfer function is
K(f) = sinc(L_p f.u_p) (f in cycles/px). The texture is unknown: a stationary Gaussian field with the power-law
spectrum S_p(f) = exp(a_p) |f|^-beta (a per-patch amplitude, since perspective scales a power law's amplitude and not
its slope, and one slope beta for the frame), seen through the frame's noise of variance sigma_p^2. Whittle's
approximation makes each patch's periodogram I_p(f) an independent exponential variable of mean

    lambda_p(f) = exp(a_p) |f|^-beta K_p(f)^2 + sigma_p^2,

so the log-likelihood is -sum (log lambda + I / lambda) and the Fisher information of theta = (V, beta, a_1..a_P)
is 1/2 sum over f != 0 of (d log lambda / d theta)(d log lambda / d theta)^T (each f and -f carry one periodogram
value between them). The blind bound on V is 1 / sqrt of its Schur complement: the nuisance parameters profiled out.
Everything here is numpy on arrays of any shape, so the 1-D box blur of a power-law texture is the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera

MIN_FREQ = 1.5  # in units of 1/patch: the lowest frequencies carry the mean and the light's gradient, not blur
HORIZON_MARGIN_PX = 2.0
SUB_POINTS = 4  # a patch's blur is sampled on SUB_POINTS x SUB_POINTS points: its length changes with the row


@dataclass(frozen=True)
class Patches:
    """A frame's ground patches: top-left corners (P,) px, side px, and at J points inside each the streak's
    direction u (P, J, 2) and its px per m/s of forward travel over the exposure (P, J)."""

    top: np.ndarray
    left: np.ndarray
    size_px: int
    u: np.ndarray
    px_per_mps: np.ndarray

    def __len__(self) -> int:
        """The number of patches."""
        return len(self.top)


def patch_size_px(height_px: int) -> int:
    """The side of a ground patch: a quarter of the image height, at least 16 px (even, for the FFT)."""
    return max(16, 2 * (height_px // 8))


def ground_patches(camera: Camera, size_px: int | None = None) -> Patches:
    """Non-overlapping square patches wholly below the horizon, with the streak's direction and length per m/s of
    forward travel over camera.exposure_s at SUB_POINTS^2 points of each (camera: the frame's, at its own size)."""
    h, w = camera.height_px, camera.width_px
    n = size_px or patch_size_px(h)
    horizon = h / 2 - camera.focal_px * math.tan(math.radians(camera.pitch_deg))
    first = int(math.ceil(max(horizon + HORIZON_MARGIN_PX, 0.0)))
    tops = np.arange(h - n, first - 1, -n)  # from the bottom row up: the near ground first
    lefts = np.arange((w % n) // 2, w - n + 1, n)
    top, left = (a.ravel() for a in np.meshgrid(tops, lefts, indexing="ij"))
    j = SUB_POINTS * SUB_POINTS
    if len(top) == 0:
        return Patches(np.zeros(0, int), np.zeros(0, int), n, np.zeros((0, j, 2)), np.zeros((0, j)))
    offs = (np.arange(SUB_POINTS) + 0.5) * n / SUB_POINTS
    oy, ox = (a.ravel() for a in np.meshgrid(offs, offs, indexing="ij"))
    cu, cv = left[:, None] + ox[None], top[:, None] + oy[None]
    p = math.radians(camera.pitch_deg)
    forward = np.array([0.0, -math.sin(p), math.cos(p)])  # unit forward travel in the camera frame
    du, dv = camera.motion_field_px_per_s(cu, cv, camera.ground_depth_m(cu, cv), forward, np.zeros(3))
    speed_px = np.hypot(du, dv)  # px/s at 1 m/s
    u = np.stack([du, dv], axis=-1) / np.maximum(speed_px, 1e-12)[..., None]
    return Patches(top.astype(int), left.astype(int), n, u, speed_px * camera.exposure_s)


def frequencies(size_px: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(|f| (n, n), f.u (P, J, n, n), mask (n, n)) of an n x n patch's FFT bins for directions u (P, J, 2)
    (cycles/px); the mask keeps f at MIN_FREQ / n or more."""
    f = np.fft.fftfreq(size_px)
    fy, fx = np.meshgrid(f, f, indexing="ij")
    fabs = np.hypot(fx, fy)
    proj = u[..., 0, None, None] * fx + u[..., 1, None, None] * fy
    return fabs, proj, fabs >= MIN_FREQ / size_px


def _sinc2_and_slope(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sinc(x)^2 and its derivative d sinc(x)^2 / dx (np.sinc: sin(pi x) / (pi x))."""
    s = np.sinc(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        ds = np.where(np.abs(x) > 1e-9, (np.cos(np.pi * x) - s) / x, 0.0)
    return s * s, 2.0 * s * ds


def box_gain(speed_mps: float, fabs: np.ndarray, proj: np.ndarray, px_per_mps: np.ndarray) -> tuple[np.ndarray, ...]:
    """The box's power gain |K|^2 averaged over each patch's J points, and its derivative in V: each (P, ...bins)."""
    g = px_per_mps.reshape(*px_per_mps.shape, *((1,) * fabs.ndim))
    g2, dg2 = _sinc2_and_slope(speed_mps * g * proj)
    return g2.mean(axis=1), (dg2 * g * proj).mean(axis=1)


def power_law(beta: float, log_amp: np.ndarray, fabs: np.ndarray) -> np.ndarray:
    """The texture's spectrum exp(a_p) |f|^-beta (P, ...bins)."""
    amp = np.exp(np.clip(log_amp, -50, 50)).reshape(-1, *((1,) * fabs.ndim))
    return amp * np.power(np.maximum(fabs, 1e-12), -beta)


def spectrum(speed_mps: float, beta: float, log_amp: np.ndarray, noise_var: np.ndarray, fabs: np.ndarray,
             proj: np.ndarray, px_per_mps: np.ndarray) -> np.ndarray:
    """lambda (P, ...bins) of the module doc, the box's gain averaged over each patch's J points: log_amp and
    noise_var (P,), px_per_mps (P, J), fabs (...bins), proj (P, J, ...bins)."""
    return _nuisance_terms(beta, log_amp, noise_var, fabs, box_gain(speed_mps, fabs, proj, px_per_mps)[0])[0]


def log_spectrum_gradient(speed_mps: float, beta: float, log_amp: np.ndarray, noise_var: np.ndarray,
                          fabs: np.ndarray, proj: np.ndarray, px_per_mps: np.ndarray) -> tuple[np.ndarray, ...]:
    """d log lambda / d (V, beta, a_p) at every bin, each (P, ...bins): the a_p derivative is patch p's own (the
    signal's share of the bin's power), and d / d log noise is 1 less it."""
    gain, dgain = box_gain(speed_mps, fabs, proj, px_per_mps)
    lam, d_beta, share = _nuisance_terms(beta, log_amp, noise_var, fabs, gain)
    return power_law(beta, log_amp, fabs) * dgain / lam, d_beta, share


def _nuisance_terms(beta: float, log_amp: np.ndarray, noise_var: np.ndarray, fabs: np.ndarray,
                    gain: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lambda, d log lambda / d beta, the signal's share of lambda = d log lambda / d a_p), each (P, ...bins), at a
    box gain (P, ...bins): what the Fisher matrix and the profile's gradient both read."""
    sig = power_law(beta, log_amp, fabs) * gain
    lam = sig + noise_var.reshape(-1, *((1,) * fabs.ndim))
    share = sig / lam
    return lam, -share * np.log(np.maximum(fabs, 1e-12)), share


def fisher_matrix(speed_mps: float, beta: float, log_amp: np.ndarray, noise_var: np.ndarray, fabs: np.ndarray,
                  proj: np.ndarray, px_per_mps: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The (2 + P, 2 + P) Whittle Fisher matrix of (V, beta, a_1..a_P) over the masked bins (module doc)."""
    d_v, d_beta, d_a = log_spectrum_gradient(speed_mps, beta, log_amp, noise_var, fabs, proj, px_per_mps)
    m = np.broadcast_to(mask, d_v.shape[1:]).astype(np.float64)
    n_p = len(log_amp)
    axes = tuple(range(1, d_v.ndim))
    fm = np.zeros((2 + n_p, 2 + n_p))
    fm[0, 0] = np.sum(d_v * d_v * m)
    fm[0, 1] = fm[1, 0] = np.sum(d_v * d_beta * m)
    fm[1, 1] = np.sum(d_beta * d_beta * m)
    fm[0, 2:] = fm[2:, 0] = np.sum(d_v * d_a * m, axis=axes)
    fm[1, 2:] = fm[2:, 1] = np.sum(d_beta * d_a * m, axis=axes)
    fm[2:, 2:] = np.diag(np.sum(d_a * d_a * m, axis=axes))
    return 0.5 * fm


def profiled_information(fm: np.ndarray) -> float:
    """The information on the first parameter with the others profiled out: its Schur complement (>= 0)."""
    rest = fm[1:, 1:]
    cross = fm[0, 1:]
    try:
        sol = np.linalg.solve(rest, cross)
    except np.linalg.LinAlgError:
        sol = np.linalg.lstsq(rest, cross, rcond=None)[0]
    return float(max(fm[0, 0] - cross @ sol, 0.0))


class Profile:
    """The profile likelihood of V for one frame's periodograms (P, n, n): at each speed the nuisance parameters
    (beta, a_1..a_P, and the log noise variance unless noise_var (P,) is given) are fitted by L-BFGS with the
    analytic gradient; the box's gain is computed once a speed, since the nuisance parameters do not move it."""

    def __init__(self, per: np.ndarray, patches: Patches, noise_var: np.ndarray | None = None):
        """per: periodograms of the patches; noise_var: each patch's noise variance where known (else fitted)."""
        self.per, self.patches, self.noise_var = per, patches, noise_var
        self.fabs, self.proj, self.mask = frequencies(patches.size_px, patches.u)
        high = self.fabs >= 0.35
        low = np.array([np.mean(p[self.mask] * self.fabs[self.mask] ** 2) for p in per])
        x0 = [2.0, *np.log(np.maximum(low, 1e-9))]
        if noise_var is None:
            x0.append(math.log(max(float(per[:, high].mean()), 1e-6)))
        self.x0 = np.array(x0)

    def _noise(self, x: np.ndarray) -> np.ndarray:
        """Each patch's noise variance (P,) at nuisance vector x."""
        if self.noise_var is not None:
            return self.noise_var
        return np.full(len(self.patches), math.exp(min(max(float(x[-1]), -30.0), 30.0)))

    def nll_and_grad(self, x: np.ndarray, gain: np.ndarray) -> tuple[float, np.ndarray]:
        """-log likelihood and its gradient over the nuisance vector at one speed's box gain (P, n, n)."""
        n_p = len(self.patches)
        lam, d_beta, share = _nuisance_terms(float(x[0]), x[1:1 + n_p], self._noise(x), self.fabs, gain)
        w = 0.5 * (1.0 - self.per / lam) * self.mask  # d nll / d log lambda at each bin
        grad = [np.sum(w * d_beta)], np.sum(w * share, axis=(1, 2))
        grad = np.concatenate([*grad, [np.sum(w * (1.0 - share))]] if self.noise_var is None else grad)
        return neg_log_likelihood(lam, self.per, self.mask), grad

    def fit(self, speed_mps: float, x0: np.ndarray | None = None) -> tuple[float, np.ndarray]:
        """The least -log likelihood at one speed over the nuisance parameters, and where it is."""
        from scipy.optimize import minimize

        gain = box_gain(speed_mps, self.fabs, self.proj, self.patches.px_per_mps)[0]
        x0 = self.x0 if x0 is None else x0
        bounds = [(0.0, 6.0)] + [(-40.0, 40.0)] * len(self.patches) + [(-20.0, 20.0)] * (self.noise_var is None)
        r = minimize(self.nll_and_grad, x0, args=(gain,), jac=True, method="L-BFGS-B", bounds=bounds,
                     options={"maxiter": 200})
        return float(r.fun), r.x


def blind_information(camera: Camera, mean_dn: np.ndarray, var_dn2: np.ndarray, speed_mps: float) -> float:
    """The Whittle information on V (1/(m/s)^2, nuisance parameters profiled out) of a frame's ground, its texture
    unknown: the spectrum's slope and amplitudes are those that fit the noise-free frame's expected periodograms
    (its own texture's, at the true speed), its noise the frame's own (var_dn2). mean_dn, var_dn2: (H, W[, C])."""
    gray = mean_dn.mean(axis=-1) if mean_dn.ndim == 3 else mean_dn
    var = var_dn2.mean(axis=-1) / var_dn2.shape[-1] if var_dn2.ndim == 3 else var_dn2  # mean of C channels
    patches = ground_patches(camera)
    if len(patches) == 0 or speed_mps <= 0:
        return 0.0
    n = patches.size_px
    noise = np.array([var[t:t + n, left:left + n].mean() for t, left in zip(patches.top, patches.left)])
    expected = periodograms(gray, patches) + noise[:, None, None]  # E I = the texture's periodogram + the noise
    prof = Profile(expected, patches, noise_var=noise)
    x = prof.fit(speed_mps)[1]
    fm = fisher_matrix(speed_mps, float(x[0]), x[1:], noise, prof.fabs, prof.proj, patches.px_per_mps, prof.mask)
    return profiled_information(fm)


def taper(size_px: int) -> np.ndarray:
    """A separable Hann window (n, n): the patch's edges would leak the power law's low frequencies everywhere."""
    w = np.hanning(size_px + 2)[1:-1]
    return np.outer(w, w)


def periodograms(gray: np.ndarray, patches: Patches) -> np.ndarray:
    """(P, n, n) tapered periodograms of the patches of a (H, W) grey image, each patch's mean removed; normalised so
    that white noise of variance s^2 has expectation s^2."""
    n = patches.size_px
    w = taper(n)
    out = np.empty((len(patches), n, n))
    for k, (t, left) in enumerate(zip(patches.top, patches.left)):
        p = gray[t:t + n, left:left + n].astype(np.float64)
        p = (p - np.sum(p * w) / np.sum(w)) * w
        out[k] = np.abs(np.fft.fft2(p)) ** 2 / np.sum(w * w)
    return out


def neg_log_likelihood(lam: np.ndarray, per: np.ndarray, mask: np.ndarray) -> float:
    """Whittle's -log likelihood (halved over the f / -f pairs) of periodograms per under spectra lam."""
    m = np.broadcast_to(mask, lam.shape)
    return 0.5 * float(np.sum((np.log(lam) + per / lam)[m]))
