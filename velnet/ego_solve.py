"""The least-squares solves of the motion-field equations: the six camera-frame velocities (vx, vy, vz in m/s; wx,
wy, wz in rad/s) from a field over the exposure and a depth, differentiably (velnet.motion_field ends in them; the
oracle runs them on a render's true field).

The field is the image displacement over the exposure (data_tools.motion_labels): for a static point at normalised
image coordinates (x, y) and depth Z, field / (f T) = A(x, y, Z) [v; w] with, per pixel, the rows
  [-1/Z, 0, x/Z, x y, -(1 + x^2), y] and [0, -1/Z, y/Z, 1 + y^2, -x y, -x]
(data_tools.camera.Camera.motion_field_px_per_s). Through a global shutter the frame shows the field's lines, its
doubled-angle form; the lifted solve reads (v, w) from them up to one global sign (solve_lifted), then each pixel's
field is signed by it and solved as a signed one (signed_by).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

# The normal equations' ridge, relative to their mean diagonal: keeps them solvable where a frame cannot show a
# direction (all far, or a flat field), which then goes to 0 rather than to thousands of m/s.
RIDGE = 1e-6
LOG_DEPTH_MIN, LOG_DEPTH_MAX = -5.0, 8.0  # the depths the solve takes, log m: 7 mm to 3 km (the sky)
LIFTED_STEPS = 8  # Levenberg-Marquardt steps of the lifted solve after its linear start
RESIGN_STEPS = 3  # re-sign the field by the last solve and solve it signed, this many times
# A rolling shutter's rows see the motion of their own times: (v, w) varies over a readout (hand-held shake of up to
# 4 Hz turns by up to a radian of phase over 90 ms), so the solve takes it as a polynomial in the row time. The
# oracle's error falls to degree 3, little beyond (python -m benchmarks.motion_field_solve on a 64 px hand-held set).
ROW_TIME_DEGREE = 3


def grid_coords(h: int, w: int, width_px: int, height_px: int, focal_px: float,
                device=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised image coordinates (x, y) (h, w) of the centres of an h x w grid over a width_px x height_px image."""
    u = (torch.arange(w, device=device, dtype=torch.float32) + 0.5) * (width_px / w)
    v = (torch.arange(h, device=device, dtype=torch.float32) + 0.5) * (height_px / h)
    y, x = torch.meshgrid((v - height_px / 2) / focal_px, (u - width_px / 2) / focal_px, indexing="ij")
    return x, y


def solve_ego_motion(field_px: torch.Tensor, depth_m: torch.Tensor, exposure_s: torch.Tensor, focal_px: float,
                     width_px: int, height_px: int, weight: torch.Tensor | None = None,
                     readout_s: float = 0.0) -> torch.Tensor:
    """Least-squares (v, w) (N, 6) at the frame time from a field (N, 2, h, w) in px over the exposure and depth
    (N, 1, h, w) in m.

    exposure_s (N,) s; weight (N, 1, h, w) >= 0 per pixel (0 leaves a pixel out: the sky's depth is unknown).
    readout_s > 0 (a rolling shutter): grid row r was exposed about its own time t_r (data_tools.frame_model.row_times_s)
    and shows the motion of then, so (v, w) is solved as a polynomial of degree ROW_TIME_DEGREE in t_r and its value
    at t = 0 (the frame time, the labels' time) returned. Solved by the normal equations with a small ridge, so
    gradients flow to field and depth.
    """
    A, scale = _design(field_px, depth_m, exposure_s, focal_px, width_px, height_px, readout_s)
    n, m = A.shape[0], A.shape[-1]
    b = (field_px / scale.reshape(n, 1, 1, 1)).reshape(n, -1)  # the image velocity, rad/s
    h, w = field_px.shape[-2:]
    wts = torch.ones_like(b) if weight is None else weight.expand(n, 2, h, w).reshape(n, -1)
    AtA = torch.einsum("npi,np,npj->nij", A, wts, A)
    AtA = AtA + _ridge(AtA) * torch.eye(m, device=A.device, dtype=A.dtype)
    Atb = torch.einsum("npi,np,np->ni", A, wts, b)
    return torch.linalg.solve(AtA, Atb)[:, :6]


def _design(field_px: torch.Tensor, depth_m: torch.Tensor, exposure_s: torch.Tensor, focal_px: float, width_px: int,
            height_px: int, readout_s: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """(A (N, 2hw, m), scale (N,)): the image velocity (field_px / scale, rad/s) is A theta, theta the 6 velocities
    (m/s, rad/s), or through a rolling shutter (readout_s > 0) their ROW_TIME_DEGREE + 1 polynomial coefficients in
    the row time (m = 6 (degree + 1)); scale = f T, px of field per rad/s (0 for a frame without exposure)."""
    n, _, h, w = field_px.shape
    x, y = grid_coords(h, w, width_px, height_px, focal_px, field_px.device)
    x, y = x.expand(n, h, w), y.expand(n, h, w)
    scale = focal_px * exposure_s.reshape(n)
    if readout_s > 0:
        # Row r shows the point seen at the frame time (the pixel's) where it was at t_r: the field equations hold
        # there, t_r times the image velocity away (1-2 px of hand-held shake over a 90 ms readout).
        sc = scale.reshape(n, 1, 1, 1)
        b = torch.where(sc > 0, field_px / sc.clamp_min(1e-12), torch.zeros_like(field_px))
        t_r = ((torch.arange(h, device=x.device, dtype=x.dtype) + 0.5) / h - 0.5).view(1, h, 1) * readout_s
        x, y = x + b[:, 0] * t_r, y + b[:, 1] * t_r
    A = torch.stack(_flow_rows(x, y, 1.0 / depth_m[:, 0].clamp_min(1e-3)), dim=1)  # (N, 2, h, w, 6)
    if readout_s > 0:
        # Row times in readouts (-0.5..0.5) keep the columns of one scale; the grid row's time is its rows' mean.
        tau = (torch.arange(h, device=A.device, dtype=A.dtype) + 0.5) / h - 0.5
        A = torch.cat([A * tau.view(1, 1, h, 1, 1) ** k for k in range(ROW_TIME_DEGREE + 1)], dim=-1)
    return A.reshape(n, -1, A.shape[-1]), scale


# An axis is observable where the frame narrows the prior: its posterior standard deviation under this share of
# the prior's (the frame's own standard deviation on it under about twice the prior's). Elsewhere the frame does
# not say, and the axis returns the prior's mean and width.
OBSERVABLE_SHRINK = 0.9


def solve_map(field_px: torch.Tensor, depth_m: torch.Tensor, exposure_s: torch.Tensor, focal_px: float,
              width_px: int, height_px: int, prior_mean: torch.Tensor, prior_cov: torch.Tensor,
              field_var_px2: torch.Tensor | float, weight: torch.Tensor | None = None,
              readout_s: float = 0.0, either_sign: bool = False,
              sign_temperature: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """The posterior (mean (N, 6), covariance (N, 6, 6)) of (v, w) (m/s, rad/s) at the frame time, from a signed
    field (N, 2, h, w) px over the exposure with per-pixel noise variance field_var_px2 ((N, 1, h, w) px^2, or one
    number) and depth (N, 1, h, w) m, under a Gaussian prior (prior_mean (6,), prior_cov (6, 6), the training set's).

    The field equations are linear in (v, w) (solve_ego_motion), so the posterior is Gaussian: precision
    A^T W A + prior_cov^-1 with W the pixels' weights over their variances. A frame without exposure, or a field
    that does not depend on an axis, leaves that axis at the prior. Through a rolling shutter the row-time
    polynomial's higher coefficients take the same covariance about 0 (the motion changes over a readout by no more
    than it is). either_sign: the field is known up to one sign of the whole (a global shutter's), and of b and -b
    the posterior takes the more probable under the prior (the one whose data term pulls the way the prior's mean
    lies; with a zero-mean prior, b as given). With a sign_temperature T > 0 it is instead the mixture of the two
    signs' posteriors, each weighted by its evidence with the log-odds divided by T (a frame's stated field
    variances overstate what it holds, so the evidence as stated is overconfident: posterior.fit_posterior fits T): its
    mean and covariance (the two components' own, plus their means' spread), so that a frame that cannot tell the
    sign answers near the prior on the axes the sign moves."""
    return solve_map_temperatures(field_px, depth_m, exposure_s, focal_px, width_px, height_px, prior_mean,
                                  prior_cov, field_var_px2, weight, readout_s, either_sign, (sign_temperature,))[0]


def solve_map_temperatures(field_px: torch.Tensor, depth_m: torch.Tensor, exposure_s: torch.Tensor, focal_px: float,
                           width_px: int, height_px: int, prior_mean: torch.Tensor, prior_cov: torch.Tensor,
                           field_var_px2: torch.Tensor | float, weight: torch.Tensor | None, readout_s: float,
                           either_sign: bool, temperatures: tuple[float, ...]
                           ) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """solve_map's (mean, covariance) at each of several sign temperatures, the frame's equations solved once."""
    A, scale = _design(field_px, depth_m, exposure_s, focal_px, width_px, height_px, readout_s)
    n, m = A.shape[0], A.shape[-1]
    dt = torch.float64  # the prior and the frame's information can differ by many orders of magnitude
    A = A.to(dt) * scale.to(dt).reshape(n, 1, 1)  # px of field per unit of theta: 0 without exposure
    b = field_px.to(dt).reshape(n, -1)
    h, w = field_px.shape[-2:]
    var = torch.as_tensor(field_var_px2, dtype=dt, device=A.device)
    var = var.expand(n, 1, h, w)
    wts = torch.ones(n, 1, h, w, dtype=dt, device=A.device) if weight is None else weight.to(dt).expand(n, 1, h, w)
    wts = (wts / var.clamp_min(1e-12)).expand(n, 2, h, w).reshape(n, -1)
    k = m // 6
    prior_prec = torch.block_diag(*[torch.linalg.inv(prior_cov.to(dt))] * k)
    mu = torch.cat([prior_mean.to(dt)] + [torch.zeros(6, dtype=dt, device=A.device)] * (k - 1))
    prec = torch.einsum("npi,np,npj->nij", A, wts, A) + prior_prec
    data, pull = torch.einsum("npi,np,np->ni", A, wts, b), (prior_prec @ mu)[None].expand(n, m)
    cov = torch.linalg.inv(prec)
    step, base = torch.einsum("nij,nj->ni", cov, data), torch.einsum("nij,nj->ni", cov, pull)
    out = []
    for t in temperatures:
        if not either_sign:
            mean, c = base + step, cov
        else:
            # The least posterior cost of b is b'Wb + mu'P mu - r'C r with r = data + pull; of -b the same with
            # r = -data + pull: the difference is 4 data'C pull, so the log-odds of b over -b is 2 data'C pull.
            odds = 2 * (step * pull).sum(dim=1)
            # Each sign's mean is C pull +- C data; at T = 0 the more probable one, above it their mixture.
            p = torch.sigmoid(odds / float(t)) if t else (odds >= 0).to(dt)
            mean = base + (2 * p - 1)[:, None] * step
            c = cov + (4 * p * (1 - p))[:, None, None] * step[:, :, None] * step[:, None, :]
        out.append((mean[:, :6].to(field_px.dtype), c[:, :6, :6].to(field_px.dtype)))
    return out


def posterior_axes(mean: torch.Tensor, cov: torch.Tensor, prior_mean: torch.Tensor,
                   prior_cov: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(value (N, 6), standard deviation (N, 6), observable (N, 6) bool) of each axis of a posterior: an axis the
    frame does not narrow below OBSERVABLE_SHRINK of the prior's width returns the prior's mean and width."""
    sd = cov.diagonal(dim1=1, dim2=2).clamp_min(0).sqrt()
    prior_sd = prior_cov.diagonal().clamp_min(0).sqrt().to(sd)
    observable = sd < OBSERVABLE_SHRINK * prior_sd
    value = torch.where(observable, mean, prior_mean.to(mean).expand_as(mean))
    return value, torch.where(observable, sd, prior_sd.expand_as(sd)), observable


def shrink_axes(estimate: torch.Tensor, estimate_sd: torch.Tensor, prior_mean: torch.Tensor, prior_sd: torch.Tensor,
                var_scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(value, sd, observable), each (N, 6): per axis a frame's estimate (N, 6) of variance estimate_sd^2 times
    var_scale (6,) combined with a Gaussian prior (prior_mean, prior_sd (6,)) by their precisions; an axis the frame
    does not narrow below OBSERVABLE_SHRINK of the prior's width returns the prior's mean and width (posterior_axes).
    Axis by axis, not jointly: the frame's errors are not the Gaussian its variances state (they are correlated
    over pixels and with the depth), and one scale a frame cannot correct them on every axis at once."""
    p2 = prior_sd.to(estimate).pow(2).clamp_min(1e-24)
    e2 = estimate_sd.pow(2) * var_scale.to(estimate)
    w = p2 / (p2 + e2)  # how far the frame moves the answer from the prior's mean
    mean = prior_mean.to(estimate) + w * (estimate - prior_mean.to(estimate))
    cov = torch.diag_embed(p2 * (1 - w))
    return posterior_axes(mean, cov, prior_mean.to(estimate), torch.diag(p2))


def ego_from_dense(field_px: torch.Tensor, log_depth: torch.Tensor, exposure_s: torch.Tensor, focal_px: float,
                   width_px: int, height_px: int, weight: torch.Tensor | None = None,
                   readout_s: float = 0.0, lifted: bool = False) -> torch.Tensor:
    """(N, 6) in the targets' units (vx, vy, vz m/s; wx, wy, wz deg/s) from a field (N, 2, h, w) px (its doubled-
    angle form where `lifted`) and log depth (N, 1, h, w): the solve a motion_field model ends in, and the oracle's
    (the true field and depth)."""
    depth = log_depth.clamp(LOG_DEPTH_MIN, LOG_DEPTH_MAX).exp()
    if not lifted:
        vw = solve_ego_motion(field_px, depth, exposure_s, focal_px, width_px, height_px, weight, readout_s)
    else:  # each pixel's sign from the lifted solve's field, then the linear solve on the signed field, re-signed
        lifted_vw = solve_lifted(field_px, depth, exposure_s, focal_px, width_px, height_px, weight)
        # Two starts for the signs: the lifted answer, and its rotation alone (the lines fix the rotation well, while
        # their faint translation can be far off: a frame at 122 deg/s solved to 10.6 m/s sideways for 0.2, which
        # signs its pixels into a consistent wrong answer; a car's field is its translation's, which the rotation
        # alone signs wrong). Each frame keeps the one whose signed field its solve fits better.
        best, best_cost = None, None
        for start in (lifted_vw, torch.cat([torch.zeros_like(lifted_vw[:, :3]), lifted_vw[:, 3:]], dim=1)):
            vw = start
            for _ in range(RESIGN_STEPS):
                signed = signed_by(field_px, vw, depth, focal_px, width_px, height_px)
                vw = solve_ego_motion(signed, depth, exposure_s, focal_px, width_px, height_px, weight)
            cost = _fit_cost(signed, vw, depth, focal_px, width_px, height_px, exposure_s, weight)
            if best is None:
                best, best_cost = vw, cost
            else:
                better = cost < best_cost
                best = torch.where(better[:, None], vw, best)
                best_cost = torch.where(better, cost, best_cost)
        vw = best
    return torch.cat([vw[:, :3], torch.rad2deg(vw[:, 3:])], dim=1)


def _fit_cost(field_px: torch.Tensor, vw: torch.Tensor, depth_m: torch.Tensor, focal_px: float, width_px: int,
              height_px: int, exposure_s: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """(N,) the weighted squared misfit (normalised units) of a field (N, 2, h, w) px and (v, w) (N, 6, rad/s)."""
    n = field_px.shape[0]
    model = motion_of(vw, depth_m, focal_px, width_px, height_px)
    b = field_px / (focal_px * exposure_s.reshape(n, 1, 1, 1))
    wts = torch.ones_like(b[:, :1]) if weight is None else weight
    return ((b - model) ** 2 * wts).sum(dim=(1, 2, 3)).detach()


def motion_of(vw: torch.Tensor, depth_m: torch.Tensor, focal_px: float, width_px: int,
               height_px: int) -> torch.Tensor:
    """(N, 2, h, w) the image motion (normalised units, 1/s) that (v, w) (N, 6, rad/s) gives a depth map (N, 1, h, w) m."""
    n, _, h, w = depth_m.shape
    x, y = grid_coords(h, w, width_px, height_px, focal_px, depth_m.device)
    ax, ay = _flow_rows(x.expand(n, h, w), y.expand(n, h, w), 1.0 / depth_m[:, 0].clamp_min(1e-3))
    return torch.stack([torch.einsum("nhwi,ni->nhw", a, vw.to(a.dtype)) for a in (ax, ay)], dim=1)


def signed_by(g_px: torch.Tensor, vw: torch.Tensor, depth_m: torch.Tensor, focal_px: float, width_px: int,
              height_px: int) -> torch.Tensor:
    """The field (N, 2, h, w) px of a doubled-angle form g, each pixel's sign the one nearer the field of (v, w)
    (N, 6, rad/s): the lifted solve sets the frame's one sign, the linear solve then reads the signed field (the
    lifted fit of f f^T weighs the faint translation part far below the rotation's; measured on true fields
    and predicted depths, translation 1.4-2.1x zero velocity lifted, 0.35-0.53x so)."""
    guide = motion_of(vw, depth_m, focal_px, width_px, height_px)
    f = undouble(g_px)
    flip = (f * guide).sum(dim=1, keepdim=True) < 0
    return torch.where(flip, -f, f)


def doubled(field_px: torch.Tensor) -> torch.Tensor:
    """A field (N, 2, h, w) -> its doubled-angle form |f| (cos 2a, sin 2a) (N, 2, h, w): the same for f and -f."""
    du, dv = field_px[:, 0], field_px[:, 1]
    r = (du * du + dv * dv + 1e-12).sqrt()
    return torch.stack([(du * du - dv * dv) / r, 2 * du * dv / r], dim=1)


def undouble(g_px: torch.Tensor) -> torch.Tensor:
    """The doubled-angle form (N, 2, h, w) -> the field of its two signs whose x component is >= 0 (N, 2, h, w)."""
    r = g_px.norm(dim=1)
    a = 0.5 * torch.atan2(g_px[:, 1], g_px[:, 0])  # in (-pi/2, pi/2]
    return torch.stack([r * torch.cos(a), r * torch.sin(a)], dim=1)


def _flow_rows(x: torch.Tensor, y: torch.Tensor, inv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The motion-field equations' rows (..., 6) for u and v at normalised coordinates x, y and inverse depth."""
    zero, one = torch.zeros_like(x), torch.ones_like(x)
    return (torch.stack([-inv, zero, x * inv, x * y, -(one + x * x), y], dim=-1),
            torch.stack([zero, -inv, y * inv, one + y * y, -x * y, -x], dim=-1))


def solve_lifted(g_px: torch.Tensor, depth_m: torch.Tensor, exposure_s: torch.Tensor, focal_px: float,
                 width_px: int, height_px: int, weight: torch.Tensor | None = None) -> torch.Tensor:
    """(v, w) (N, 6), up to one global sign, from a field's doubled-angle form g (N, 2, h, w) px over the exposure.

    Per pixel f f^T (from g: |f|^2 (1 + cos 2a) / 2, |f|^2 (1 - cos 2a) / 2, |f|^2 sin 2a / 2) = A Theta A^T with
    Theta = (v, w) (v, w)^T, linear in Theta's entries (the off-diagonal pixel term counted twice, as in a Frobenius
    norm). One direction of Theta never shows: v . w (A [[0, I], [I, 0]] A^T = 0 at every pixel), so its vz-wz entry
    is left out and v w^T is read from the v-w block up to a multiple of I. v and w are the leading eigenvectors of
    their diagonal blocks, v = B u / sqrt(u^T B u) with u held fixed for the gradient (the Rayleigh quotient is
    stationary there; eigh's own gradient is unbounded when eigenvalues meet, as in a frame that does not move), and
    w's sign relative to v is the one whose field's outer products fit the frame's better.
    """
    n, _, h, w = g_px.shape
    out_dtype, dt = g_px.dtype, torch.float64  # 20 unknowns whose normal equations square the conditioning
    x, y = grid_coords(h, w, width_px, height_px, focal_px, g_px.device)
    ax, ay = _flow_rows(x.to(dt).expand(n, h, w), y.to(dt).expand(n, h, w),
                        1.0 / depth_m[:, 0].to(dt).clamp_min(1e-3))
    g = g_px.to(dt) / (focal_px * exposure_s.to(dt).reshape(n, 1, 1, 1))
    r2 = g.pow(2).sum(dim=1)
    r = (r2 + 1e-18).sqrt()
    m = torch.stack([(r2 + r * g[:, 0]) / 2, (r2 - r * g[:, 0]) / 2, r * g[:, 1] / 2], dim=1)  # xx, yy, xy
    iu = torch.triu_indices(6, 6, device=g.device)
    keep = ~((iu[0] == 2) & (iu[1] == 5))  # vz-wz: fixed at 0, the invisible v . w direction taken out
    iu = iu[:, keep]
    half = torch.where(iu[0] == iu[1], 0.5, 1.0).to(dt)

    def coef(a, b):  # a^T Theta b as a row over Theta's upper triangle
        outer = a[..., :, None] * b[..., None, :]
        return (outer + outer.transpose(-1, -2))[..., iu[0], iu[1]] * half

    D = torch.stack([coef(ax, ax), coef(ay, ay), coef(ax, ay)], dim=1).reshape(n, -1, iu.shape[1])
    wts = torch.ones(n, 1, h, w, device=g.device, dtype=dt) if weight is None else weight.to(dt)
    wts = (wts.expand(n, 1, h, w) * torch.tensor([1.0, 1.0, 2.0], dtype=dt, device=g.device).view(1, 3, 1, 1))
    wts = wts.reshape(n, -1)
    DtD = torch.einsum("npi,np,npj->nij", D, wts, D)
    DtD = DtD + _ridge(DtD) * torch.eye(iu.shape[1], dtype=dt, device=g.device)
    theta = torch.linalg.solve(DtD, torch.einsum("npi,np,np->ni", D, wts, m.reshape(n, -1)))
    T = torch.zeros(n, 6, 6, device=g.device, dtype=dt)
    T[:, iu[0], iu[1]] = theta
    T = T + T.transpose(1, 2) - torch.diag_embed(torch.diagonal(T, dim1=1, dim2=2))
    floor = 1e-4 * T.diagonal(dim1=1, dim2=2).abs().sum(dim=1).detach() + 1e-12  # (N,): a block that barely moves
    v, w_ = _leading(T[:, :3, :3], floor), _leading(T[:, 3:, 3:], floor)
    with torch.no_grad():  # w's sign relative to v: the one whose field's lines fit the frame's better
        fits = []
        for sgn in (1.0, -1.0):
            b = torch.stack([torch.einsum("nhwi,ni->nhw", a, torch.cat([v, sgn * w_], dim=1)) for a in (ax, ay)], 1)
            pred = torch.stack([b[:, 0] ** 2, b[:, 1] ** 2, b[:, 0] * b[:, 1]], dim=1).reshape(n, -1)
            fits.append((wts * (pred - m.reshape(n, -1)) ** 2).sum(dim=1))
        sign = torch.where(fits[1] < fits[0], -1.0, 1.0).to(dt)
    theta = torch.cat([v, w_ * sign[:, None]], dim=1)
    # Gauss-Newton on the lines themselves, (A theta)(A theta)^T against f f^T: the rank-one structure the linear
    # step leaves out, and so v . w too (unrolled: the gradient goes through every step).
    A = torch.stack([ax, ay], dim=1).reshape(n, 2, -1, 6)  # (N, 2, hw, 6)
    wp = wts.reshape(n, 3, -1)
    target = m.reshape(n, 3, -1)
    def residual(th):
        b = torch.einsum("nkpi,ni->nkp", A, th)  # (N, 2, hw)
        return b, torch.stack([b[:, 0] ** 2, b[:, 1] ** 2, b[:, 0] * b[:, 1]], dim=1) - target

    lam = torch.full((n, 1, 1), 1e-3, dtype=dt, device=g.device)
    b, res = residual(theta)
    cost = (wp * res ** 2).sum(dim=(1, 2))
    for _ in range(LIFTED_STEPS):  # Levenberg-Marquardt: a step is taken only where it lowers the cost
        J = torch.stack([2 * b[:, 0, :, None] * A[:, 0], 2 * b[:, 1, :, None] * A[:, 1],
                         b[:, 1, :, None] * A[:, 0] + b[:, 0, :, None] * A[:, 1]], dim=1)  # (N, 3, hw, 6)
        JtJ = torch.einsum("nkpi,nkp,nkpj->nij", J, wp, J)
        damp = lam * JtJ.diagonal(dim1=1, dim2=2).mean(dim=1)[:, None, None] + 1e-12
        step = torch.linalg.solve(JtJ + damp * torch.eye(6, dtype=dt, device=g.device),
                                  torch.einsum("nkpi,nkp,nkp->ni", J, wp, res))
        b_new, res_new = residual(theta - step)
        cost_new = (wp * res_new ** 2).sum(dim=(1, 2))
        ok = cost_new < cost
        theta = torch.where(ok[:, None], theta - step, theta)
        b = torch.where(ok[:, None, None], b_new, b)
        res = torch.where(ok[:, None, None], res_new, res)
        cost = torch.where(ok, cost_new, cost)
        lam = torch.where(ok[:, None, None], lam / 3, lam * 10)
    return theta.to(out_dtype)


def _ridge(AtA: torch.Tensor) -> torch.Tensor:
    """(N, 1, 1) the ridge of normal equations (N, k, k): RIDGE times their mean diagonal (and never 0)."""
    return RIDGE * AtA.diagonal(dim1=1, dim2=2).mean(dim=1)[:, None, None].detach() + 1e-12


def _leading(B: torch.Tensor, floor: torch.Tensor) -> torch.Tensor:
    """(N, k) b with b b^T the best rank-one fit of symmetric B (N, k, k): B u / sqrt(u^T B u), u its leading
    eigenvector held fixed for the gradient, the eigenvalue floored at floor (N,) so a block with no positive
    direction gives a short b, never a long one."""
    with torch.no_grad():
        u = torch.linalg.eigh(B)[1][..., -1]
    Bu = torch.einsum("nij,nj->ni", B, u)
    return Bu / torch.maximum((u * Bu).sum(dim=1), floor)[:, None].sqrt()


SIGN_MARGIN = 0.02  # the relative difference of the two warps' photometric errors below which no sign is read


def photometric_sign(cur: torch.Tensor, prev: torch.Tensor, flow_px: torch.Tensor) -> int:
    """+1 when the previous frame, sampled where cur's points were a frame interval before (u - flow), matches cur
    better than sampled at u + flow; -1 the other way; 0 when the two are within SIGN_MARGIN of each other, or where
    neither warp fits cur better than the previous frame as it is (nothing moved between them: no sign to read).

    cur, prev (1, C, H, W); flow_px (1, 2, H, W): the image motion between the frames (px), of one sign or the other.
    """
    _, _, H, W = cur.shape
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
    errs = []
    for s in (1.0, -1.0, 0.0):  # 0: the previous frame unwarped
        gx = (u - s * flow_px[0, 0]) / (W - 1) * 2 - 1
        gy = (v - s * flow_px[0, 1]) / (H - 1) * 2 - 1
        grid = torch.stack([gx, gy], dim=-1)[None]
        warped = F.grid_sample(prev.float(), grid, mode="bilinear", padding_mode="zeros", align_corners=True)
        inside = ((gx.abs() <= 1) & (gy.abs() <= 1)).float()
        errs.append(float(((warped - cur.float()).abs().mean(dim=1)[0] * inside).sum() / inside.sum().clamp_min(1)))
    if abs(errs[0] - errs[1]) <= SIGN_MARGIN * max(errs[0], errs[1], 1e-12):
        return 0
    if min(errs[:2]) >= errs[2] * (1 - SIGN_MARGIN):  # no warp beats standing still
        return 0
    return 1 if errs[0] < errs[1] else -1


def align_sign(pred: torch.Tensor, target: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
    """pred (N, 6) or its negative, per frame, whichever is nearer target (N, 6): the scoring up to one global sign.
    scale (6,): each axis's unit of distance (the training labels' spread), so that the sign is not chosen by
    whichever axis has the largest numbers (deg/s over m/s: a walker's forward speed flipped with a faint turn)."""
    s = torch.ones(pred.shape[1], dtype=pred.dtype) if scale is None else scale.to(pred.dtype).reshape(-1)
    flip = ((pred + target) / s).pow(2).sum(dim=1) < ((pred - target) / s).pow(2).sum(dim=1)
    return torch.where(flip[:, None], -pred, pred)
