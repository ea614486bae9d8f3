"""The limit of what one frame holds about speed from blur: its Fisher information, the Cramér–Rao bound, and a
maximum-likelihood oracle that knows the scene and the pose.

A frame's pixel values are y_p = mu_p(v) + noise, mu_p the noise-free render at blur speed v (the speed that
moves the camera during the exposure, `blur_speed_scale` x the sequence's own) and the noise the camera stage's
(data_tools.imaging). Under a Gaussian approximation of that noise, I(v) = sum_p (d mu_p / d v)^2 / sigma_p^2
and no unbiased estimator of v has a standard deviation below 1 / sqrt(I(v)). Everything else of the frame (scene,
pose, exposure, gain, sub-frame sampling) is held fixed: this is the bound of blur alone, with the scene known.

The measurement is the stored 8-bit value of each colour the sensor measured (all three, or the one a Bayer filter
passes): mu = 255 tone(r), r the noise-free linear signal, and sigma^2 = (255 tone'(r))^2 var(r) + 1/12 (the 8-bit
rounding), var(r) the sensor's (`simple`: read and shot noise in signal units; `photon`: Poisson electrons, read
noise, gain and the ADC's rounding). Saturated values (r at or above white) carry nothing and are left out; JPEG
compression is not modelled. Derivatives are central differences at v (1 +- eps) with the sample count fixed.

The render's own sampling (a sub-frame a pixel of motion) is too coarse to differentiate: each sample ray
that crosses an edge steps a pixel by 1/n of the edge's contrast, and an estimator that knows the sampled
model locks onto those steps (measured at 64 px, 10 px of blur: ML at 0.3-0.5x the "bound" with 12 samples,
1.05-1.24x with 192). So the bound renders BOUND_SUBFRAME_PX of motion a sample: the exposure integral, not
its sampling, and at least SAMPLES_PER_CRB samples across the blur change of one bound (where the frame is read
to a per cent, 0.05 px is still coarse: 0.7-0.8x at 3-5 m/s of blur speed, 1.0x after). docs/benchmarks.md,
"The bound", has the measurements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera
from .exposure import T0_S, sensor_light
from .frame_model import (
    SequenceContext,
    blur_extent_px,
    blur_speed_scale,
    centre_cast,
    exposure_and_gain,
    ray_dirs,
    render_linear,
)
from .imaging import tone_curve
from .presets import RenderConfig

# Relative step of the central difference: at BOUND_SUBFRAME_PX, eps 0.05 and 0.15 give bounds within 4 %.
EPS = 0.1
BOUND_SUBFRAME_PX = 0.05  # no pixel moves more than this between the bound's samples
MAX_BOUND_SAMPLES = 1024
SAMPLES_PER_CRB = 4.0  # samples across the blur one bound's change of speed adds: n >= SAMPLES_PER_CRB / crb_rel
QUANT_VAR_DN2 = 1.0 / 12.0  # variance of rounding to whole grey levels


@dataclass(frozen=True)
class Measurement:
    """A frame's noise-free 8-bit means (DN), their noise variances (DN^2) and which values carry information."""

    mean_dn: np.ndarray
    var_dn2: np.ndarray
    usable: np.ndarray  # bool: not saturated
    linear: np.ndarray  # the noise-free linear signal r
    electrons: np.ndarray | None  # photon sensor: mean electrons collected


@dataclass(frozen=True)
class FrameBound:
    """The bound of one frame: Fisher information (1/(m/s)^2), its CRB (m/s, relative), and why where infinite."""

    blur_speed_mps: float
    fisher: float
    crb_mps: float  # inf where the frame holds no blur (reason says why)
    crb_rel: float
    noise_model: str
    reason: str
    n_samples: int
    # The noise-free frame the bound rests on, for what else reads it (the blind bound): None where no blur.
    measurement: Measurement | None = field(default=None, compare=False, repr=False)


def tone_slope(r: np.ndarray, tone: str) -> np.ndarray:
    """d tone(r) / d r of data_tools.imaging.tone_curve (r clipped away from 0, where the gamma curve's slope diverges)."""
    r = np.clip(r, 1e-6, 1.0)
    if tone == "srgb":
        return np.where(r <= 0.0031308, 12.92, 1.055 / 2.4 * np.power(r, 1 / 2.4 - 1))
    return (1 / 2.2) * np.power(r, 1 / 2.2 - 1)


def noise_model(cfg: RenderConfig, gain: float) -> str:
    """The camera stage's noise in words, for the bound's table."""
    if cfg.sensor == "photon":
        text = (f"photon: Poisson electrons, read {cfg.read_noise_e:g} e-, full well {cfg.full_well_e:g} e-, "
                f"gain {gain:.3g}, {cfg.adc_bits}-bit ADC")
    else:
        text = f"simple: read {cfg.read_noise:g}, shot {cfg.shot_noise:g}, gain {cfg.gain:g}"
    text += ", 8-bit" + (", Bayer (one colour a pixel)" if cfg.cfa == "bayer_rggb" else "")
    return text + (f", JPEG {cfg.jpeg_quality} not modelled" if cfg.jpeg_quality else "")


def measurement(cfg: RenderConfig, light: np.ndarray, exposure_s: float, gain: float) -> Measurement:
    """The 8-bit means and variances of the light at the sensor (sensor_light's output) under cfg's noise."""
    if cfg.sensor == "photon":
        e = np.clip(light, 0, None) * (exposure_s * cfg.full_well_e)
        levels = 2 ** cfg.adc_bits - 1
        r = e * gain / cfg.full_well_e
        var_r = (gain / cfg.full_well_e) ** 2 * (e + cfg.read_noise_e ** 2) + (1.0 / levels) ** 2 / 12
        usable = (e < cfg.full_well_e) & (r < 1.0)
    else:
        e = None
        r = light
        var_r = cfg.gain ** 2 * cfg.read_noise ** 2 + cfg.gain * cfg.shot_noise * np.clip(light, 0, None)
        usable = r < 1.0
    r = np.clip(r, 0.0, 1.0)
    mean = 255.0 * tone_curve(r, cfg.tone)
    var = (255.0 * tone_slope(r, cfg.tone)) ** 2 * var_r + QUANT_VAR_DN2
    return Measurement(mean, var, usable, r, e)


def fisher_information(mean_at, var_dn2: np.ndarray, usable: np.ndarray, v: float, eps: float = EPS) -> float:
    """sum over usable values of (d mean / d v)^2 / var, d/dv a central difference of mean_at(v) at v (1 +- eps)."""
    d = (np.asarray(mean_at(v * (1 + eps)), np.float64) - np.asarray(mean_at(v * (1 - eps)), np.float64)) / (2 * eps * v)
    return float(np.sum((d ** 2 / var_dn2)[usable]))


class FrameModel:
    """One rendered frame as a function of its blur speed: noise-free measurements at any v, the sampling fixed."""

    def __init__(self, cfg: RenderConfig, ctx: SequenceContext, frame: int):
        """Set up frame `frame` of ctx: its pose, exposure and gain, and a first sample count (frame_bound refines it)."""
        self.cfg, self.ctx = cfg, ctx
        self.cam = Camera.from_render_config(cfg)
        self.dirs = ray_dirs(self.cam, (0.5, 0.5))
        self.t_s = T0_S + frame / cfg.frame_rate_hz
        self.centre = centre_cast(ctx, cfg, self.cam, self.dirs, self.t_s)
        self.exposure_s, self.gain = exposure_and_gain(ctx, cfg, self.cam, self.centre)
        if cfg.frame_avg:
            self.exposure_s = 0.0
        self.scale = blur_speed_scale(cfg, ctx, frame, self.t_s)
        self.speed_mps = float(np.linalg.norm(ctx.trajectory.velocity(self.t_s)))
        self.blur_speed_mps = self.speed_mps * self.scale if self.exposure_s > 0 else 0.0
        path = self.exposure_s * self.scale * (1 + EPS)
        self.blur_px = 0.0
        if path > 0:
            tr = self.ctx.trajectory
            self.blur_px = float(blur_extent_px(self.centre, self.cam, tr, self.t_s - path / 2,
                                                 self.t_s + path / 2).max())
        self.n_samples = self.samples(self.blur_px / BOUND_SUBFRAME_PX)

    def samples(self, n: float) -> int:
        """At least n samples (and aa_samples), a whole number of cycles of the in-pixel pattern, at most the cap."""
        aa = self.cfg.aa_samples
        return int(min(aa * math.ceil(max(n, 1.0) / aa), aa * (MAX_BOUND_SAMPLES // aa)))

    def measure(self, blur_speed_mps: float, ctx: SequenceContext | None = None,
                antithetic: bool = False) -> Measurement:
        """The frame's noise-free measurement with the camera moving at blur_speed_mps during the exposure (along
        ctx's trajectory where given: ego_fisher's local motions), the sampling fixed. antithetic: the radiance
        the mean of the render and its reverse (render_linear's `reverse`), twice the cost."""
        ctx = ctx or self.ctx
        factor = blur_speed_mps / self.speed_mps if self.speed_mps > 0 else 1.0
        rad = sum(render_linear(ctx, self.cfg, self.cam, self.dirs, self.t_s, self.exposure_s * factor, self.centre,
                                self.cfg.readout_s * factor, n_samples=self.n_samples, reverse=rev)[0]
                  for rev in ((False, True) if antithetic else (False,))) / (2 if antithetic else 1)
        light = sensor_light(rad, self.cfg, ctx.light_per_s)
        return measurement(self.cfg, light, self.exposure_s, self.gain)

    def noisy(self, m: Measurement, rng: np.random.Generator) -> np.ndarray:
        """One draw of the stored 8-bit values (DN) of a noise-free measurement, by the camera stage's own noise."""
        cfg = self.cfg
        if cfg.sensor == "photon":
            levels = 2 ** cfg.adc_bits - 1
            e = rng.poisson(m.electrons).astype(np.float64) + cfg.read_noise_e * rng.standard_normal(m.linear.shape)
            e = np.clip(e, 0, cfg.full_well_e)
            r = np.clip(np.round(e * self.gain / cfg.full_well_e * levels), 0, levels) / levels
        else:
            sd = np.sqrt(cfg.gain ** 2 * cfg.read_noise ** 2 + cfg.gain * cfg.shot_noise * m.linear)
            r = np.clip(m.linear + sd * rng.standard_normal(m.linear.shape), 0, 1)
        return np.round(255.0 * tone_curve(r, cfg.tone))


SATURATED_SHARE = 0.5  # a frame whose values are mostly clipped: its bound names saturation as the reason


def frame_bound(model: FrameModel, eps: float = EPS) -> FrameBound:
    """The Cramér–Rao bound on a frame's blur speed (module doc); infinite, with the reason, where it holds no blur."""
    cfg, v = model.cfg, model.blur_speed_mps
    noise = noise_model(cfg, model.gain)
    if model.exposure_s <= 0:
        return FrameBound(0.0, 0.0, math.inf, math.inf, noise, "no exposure: the frame holds no blur", model.n_samples)
    if v <= 1e-9:
        return FrameBound(0.0, 0.0, math.inf, math.inf, noise,
                          "the camera does not move during the exposure (blur speed 0)", model.n_samples)
    for _ in range(3):  # refine the sampling until it resolves a bound's change of blur
        m = model.measure(v)
        info = fisher_information(lambda s: model.measure(s).mean_dn, m.var_dn2, m.usable, v, eps)
        if info <= 0:
            saturated = 1.0 - float(np.mean(m.usable))
            reason = (f"{100 * saturated:.0f} % of the pixels are saturated (clipped at full scale): lower the "
                      "exposure or the light" if saturated >= SATURATED_SHARE
                      else "no pixel changes with the blur speed")
            return FrameBound(v, 0.0, math.inf, math.inf, noise, reason, model.n_samples)
        crb = 1.0 / math.sqrt(info)
        need = model.samples(SAMPLES_PER_CRB / (crb / v))
        if need <= model.n_samples:
            break
        model.n_samples = need
    return FrameBound(v, info, crb, crb / v, noise, "", model.n_samples, m)


# The oracle's grid: speeds v (1 + c), c over +-ML_SPAN_CRB bounds (at least +-ML_MIN_SPAN), ML_GRID points.
ML_SPAN_CRB = 6.0
ML_MIN_SPAN = 0.02
ML_GRID = 25


def oracle_ml(model: FrameModel, bound: FrameBound, draws: int, rng: np.random.Generator) -> np.ndarray:
    """`draws` maximum-likelihood estimates (m/s) of the frame's blur speed, each from its own noise draw.

    The oracle knows the scene, the pose and the noise model: it renders the frame noise-free on a grid of
    speeds around the truth (every grid point a render, the sampling fixed), scores each draw's Gaussian
    log-likelihood at every grid speed, and refines the best by a parabola through it and its neighbours.
    """
    v = bound.blur_speed_mps
    span = min(max(ML_SPAN_CRB * bound.crb_rel, ML_MIN_SPAN), 0.9)
    cs = np.linspace(-span, span, ML_GRID)  # odd: c = 0 (the truth) is on the grid
    grid = [model.measure(v * (1 + c)) for c in cs]
    usable = np.logical_and.reduce([g.usable for g in grid])
    means = np.stack([g.mean_dn[usable] for g in grid])
    variances = np.stack([g.var_dn2[usable] for g in grid])
    log_det = np.log(variances).sum(axis=1)
    truth = grid[ML_GRID // 2]
    out = np.empty(draws)
    for k in range(draws):
        y = model.noisy(truth, rng)[usable]
        ll = -0.5 * (np.sum((y[None] - means) ** 2 / variances, axis=1) + log_det)
        j = int(np.argmax(ll))
        c = cs[j]
        if 0 < j < ML_GRID - 1:
            den = ll[j - 1] - 2 * ll[j] + ll[j + 1]
            if den < 0:
                c += 0.5 * (ll[j - 1] - ll[j + 1]) / den * (cs[1] - cs[0])
        out[k] = v * (1 + c)
    return out


def at_blur_speed(model: FrameModel, blur_speed_mps: float) -> FrameModel:
    """The same frame with the camera moving at blur_speed_mps during its exposure (pose, scene, light unchanged)."""
    model.blur_px *= blur_speed_mps / max(model.blur_speed_mps, 1e-12)
    model.blur_speed_mps = float(blur_speed_mps)
    model.n_samples = model.samples(model.blur_px / BOUND_SUBFRAME_PX)
    return model


def area_weights(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in) weights of an area (box) resize along one axis: output cell j averages its share of inputs."""
    edges = np.linspace(0, n_in, n_out + 1)
    w = np.zeros((n_out, n_in))
    for j in range(n_out):
        lo, hi = edges[j], edges[j + 1]
        for i in range(int(np.floor(lo)), int(np.ceil(hi))):
            w[j, i] = min(hi, i + 1) - max(lo, i)
    return w / w.sum(axis=1, keepdims=True)


def resized_fisher(model: FrameModel, size_hw: tuple[int, int], eps: float = EPS) -> float:
    """Fisher information of the frame area-resized to size_hw (the network's input), each colour on its own sites.

    Each output value is a weighted mean of the input values of its colour (the measured colour of each sensor
    site behind a Bayer filter); independent noise gives it variance sum w^2 sigma^2. Saturated sites drop out.
    """
    v = model.blur_speed_mps
    lo, mid, hi = (model.measure(v * f) for f in (1 - eps, 1.0, 1 + eps))
    d = (hi.mean_dn - lo.mean_dn) / (2 * eps * v)
    planes = _colour_planes(model.cfg, d.shape)
    Ry, Cx = area_weights(d.shape[0], size_hw[0]), area_weights(d.shape[1], size_hw[1])
    info = 0.0
    for k, site in enumerate(planes):
        ch = (slice(None), slice(None)) + ((k,) if d.ndim == 3 else ())
        m = (site & mid.usable[ch]).astype(np.float64)
        norm = Ry @ m @ Cx.T
        ok = norm > 0
        dm = (Ry @ (m * d[ch]) @ Cx.T)[ok] / norm[ok]
        var = ((Ry ** 2) @ (m * mid.var_dn2[ch]) @ (Cx ** 2).T)[ok] / norm[ok] ** 2
        info += float(np.sum(dm ** 2 / var))
    return info


def _colour_planes(cfg: RenderConfig, shape: tuple[int, ...]) -> list[np.ndarray]:
    """Boolean site masks (H, W) of each colour the sensor measures: R, G, B of an RGGB mosaic, or every site thrice."""
    H, W = shape[:2]
    if cfg.cfa != "bayer_rggb":
        return [np.ones((H, W), bool)] * 3
    r, c = np.mgrid[0:H, 0:W]
    return [(r % 2 == 0) & (c % 2 == 0), (r + c) % 2 == 1, (r % 2 == 1) & (c % 2 == 1)]
