"""What one frame holds about its six ego-velocities (v m/s, w rad/s in the camera frame), the scene known: the
6x6 Fisher matrix and its per-axis Cramér–Rao bounds, and the rotation's sign, which no local bound sees.

A Fisher bound is local: it says how well a reader can place (v, w) near the truth, not whether the frame tells
the truth from its mirror. Through a global shutter a box-blurred frame is the same whichever way its exposure
path is travelled, so (v, w) and (-v, -w) render alike, and only the prior on the forward travel (a walker, a car,
a drone move forwards) leaves the rotation a sign to read. `sign_separation` measures that: the distance, in the
frame's own noise, from the truth's render to the nearest render with the rotation reversed and the forward speed
held, found by a projected Gauss–Newton fit over the other five axes. Two hypotheses d apart in noise units are
told apart at best on Phi(d / 2) of draws (the ideal two-point test): an upper bound on any one-frame reader's sign
accuracy, since the real reader knows neither the scene, nor the forward speed, nor which mirror it faces.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .bound import EPS, MAX_BOUND_SAMPLES, SAMPLES_PER_CRB, FrameModel, Measurement
from .poses import extrinsic_from_pose

EGO_AXES = ("vx_mps", "vy_mps", "vz_mps", "wx_dps", "wy_dps", "wz_dps")
FORWARD = 2  # the camera frame's forward axis (vz): the prior holds its sign
FREE = [k for k in range(6) if k != FORWARD]  # the axes the sign's mirror fit moves
MIN_STEPS = (0.05,) * 3 + (0.01,) * 3  # the smallest difference step of each axis (m/s, rad/s)
SIGN_ITERS = 4  # Gauss–Newton steps of the mirror fit (it settles in 2-3 on hand-held frames)
SIGN_SAMPLING_TOL = 0.005  # the sign's fit is redone at twice the samples until its ideal accuracy moves by less


class LocalMotion:
    """Constant camera-frame velocity v (m/s) and angular velocity w (rad/s) about a pose: R(t) = R0 exp([w] (t - t0)),
    p(t) = p0 + R0 v (t - t0). The motion the 6x6 Fisher matrix differentiates (a trajectory's pose interface)."""

    def __init__(self, R0: np.ndarray, p0: np.ndarray, t0: float, v_cam: np.ndarray, w_cam: np.ndarray):
        """The motion through pose (R0, p0) at t0 with camera-frame velocities v_cam, w_cam."""
        self.R0, self.p0, self.t0 = np.asarray(R0, float), np.asarray(p0, float), float(t0)
        self.v, self.w = np.asarray(v_cam, float), np.asarray(w_cam, float)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(camera-to-world rotation, centre) at time t (Rodrigues' formula for the rotation)."""
        dt = t - self.t0
        theta = self.w * dt
        a = float(np.linalg.norm(theta))
        K = np.array([[0, -theta[2], theta[1]], [theta[2], 0, -theta[0]], [-theta[1], theta[0], 0]])
        if a < 1e-12:
            E = np.eye(3) + K
        else:
            E = np.eye(3) + np.sin(a) / a * K + (1 - np.cos(a)) / a ** 2 * (K @ K)
        return self.R0 @ E, self.p0 + self.R0 @ (self.v * dt)


class EgoModel:
    """A frame as a function of a constant (v m/s, w rad/s) over its own exposure, about its pose at the frame time."""

    def __init__(self, model: FrameModel, rel_step: float = EPS, theta: np.ndarray | None = None):
        """The frame's labelled motion theta (6,) (or the given one, about the same pose) and each axis's difference
        step (rel_step of it, MIN_STEPS at least)."""
        tr, self.model = model.ctx.trajectory, model
        self.R0, self.p0 = tr.pose(model.t_s)
        v_cam = extrinsic_from_pose(self.R0, self.p0)[:3, :3] @ tr.velocity(model.t_s) * model.scale
        self.theta = (np.concatenate([v_cam, tr.angular_velocity_cam(model.t_s) * model.scale]) if theta is None
                      else np.asarray(theta, float))
        self.steps = np.maximum(rel_step * np.abs(self.theta), MIN_STEPS)

    def at(self, th: np.ndarray, antithetic: bool = False) -> Measurement:
        """The frame rendered along constant (v, w) = th over its own exposure (factor 1: the frame's speed);
        antithetic: FrameModel.measure's (the sign's renders, whose two ways of a path must render alike)."""
        m = self.model
        motion = LocalMotion(self.R0, self.p0, m.t_s, th[:3], th[3:])
        return m.measure(m.speed_mps, replace(m.ctx, trajectory=motion), antithetic)


def ego_fisher(model: FrameModel, rel_step: float = EPS) -> tuple[np.ndarray, np.ndarray]:
    """(Fisher matrix (6, 6) of (v m/s, w rad/s), CRB per axis (6,) in m/s and deg/s) of a frame's ego-motion from blur.

    The frame's motion over its exposure is taken as constant at its labelled camera-frame velocities (LocalMotion);
    each axis is perturbed by rel_step of its magnitude (at least 0.05 m/s or 0.01 rad/s) both ways, the sampling
    fixed, and F = J^T diag(1 / sigma^2) J over the usable values. The per-axis bound is sqrt(diag(F^-1)): what the
    frame holds about that axis with the other five unknown.
    """
    ego = EgoModel(model, rel_step)
    theta, steps = ego.theta, ego.steps
    moving = np.abs(theta) > 3 * steps
    for _ in range(3):  # as frame_bound: refine the sampling until it resolves a bound's change of blur
        base = ego.at(theta)
        J = []
        for k in range(6):
            d = np.zeros(6)
            d[k] = steps[k]
            J.append(((ego.at(theta + d).mean_dn - ego.at(theta - d).mean_dn) / (2 * steps[k]))[base.usable])
        J = np.stack(J, axis=1)  # (values, 6)
        info = J.T @ (J / base.var_dn2[base.usable][:, None])
        try:
            crb = np.sqrt(np.clip(np.diag(np.linalg.inv(info)), 0, None))
        except np.linalg.LinAlgError:
            crb = np.full(6, np.inf)
        if not moving.any() or not np.isfinite(crb).all():
            break
        need = model.samples(SAMPLES_PER_CRB / float(np.min(crb[moving] / np.abs(theta[moving]))))
        if need <= model.n_samples:
            break
        model.n_samples = need
    crb[3:] = np.degrees(crb[3:])
    return info, crb


def _reversed(th: np.ndarray, w: np.ndarray) -> np.ndarray:
    """th with its rotation moved onto the half-space w' . w <= 0 (the nearest such point), the rest as it is."""
    out = th.copy()
    over = float(out[3:] @ w)
    if over > 0:
        out[3:] -= over / float(w @ w) * w
    return out


def _mirror_fit(ego: EgoModel, start: np.ndarray, iters: int) -> tuple[float, np.ndarray]:
    """(d^2, theta') of the projected Gauss–Newton fit from start (6,) of the render nearest the truth's with the
    rotation against ego.theta's and the forward speed held, at the model's sampling, antithetic renders."""
    theta, steps, w = ego.theta, ego.steps, ego.theta[3:]
    truth = ego.at(theta, True)
    use = truth.usable
    target, inv_var = truth.mean_dn[use].astype(np.float64), 1.0 / truth.var_dn2[use]

    def residual(th: np.ndarray) -> np.ndarray:
        """The render at th less the truth's, over the truth's usable values (DN)."""
        return ego.at(th, True).mean_dn[use] - target

    th, best_d2, best, best_r, damping = start.copy(), math.inf, start.copy(), None, 1e-3
    for _ in range(iters):
        r = residual(th)
        d2 = float(np.sum(r * r * inv_var))
        if d2 < best_d2 * (1 - 1e-3):
            best_d2, best, best_r = d2, th, r
        else:  # no progress: step from the best point again, more cautiously
            th, r, damping = best, best_r, damping * 10
        J = np.stack([(residual(th + np.eye(6)[k] * steps[k]) - r) / steps[k] for k in FREE], axis=1)
        A = J.T @ (J * inv_var[:, None])
        A += damping * np.diag(np.diag(A)) + 1e-12 * np.eye(len(FREE))
        step = np.zeros(6)
        step[FREE] = np.linalg.solve(A, -(J.T @ (r * inv_var)))
        th = _reversed(th + step, w)
    r = residual(th)
    d2 = float(np.sum(r * r * inv_var))
    return (d2, th) if d2 < best_d2 else (best_d2, best)


def sign_separation(model: FrameModel, rel_step: float = EPS, iters: int = SIGN_ITERS,
                    theta: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """(d, theta') : the distance d (noise standard deviations) from the frame's render at its true (v, w) to the
    nearest render theta' (6,) whose rotation points against the truth's (w' . w <= 0) with the forward speed held.
    theta: the (v m/s, w rad/s) (6,) to test in place of the frame's labelled motion (about the same pose).

    The fit starts at the mirror (-vx, -vy, vz, -w), the global shutter's exact twin but for the forward travel, and
    takes projected Gauss–Newton steps over the five free axes (forward differences), keeping the best point met.
    Every render is antithetic: a path and its reverse are one exposure, and the sampling's odd-in-time error (each
    slice's in-pixel position) would otherwise tell them apart (13 noise sd between (0, w) and (0, -w) at 12
    samples, 3.4 at 48; 0 antithetic). What is left of the sampling's error still moves d (2.8 at 48 samples, 2.4
    at 192 on a 32 px frame), so the fit is redone at twice the samples until Phi(d / 2), the figure d is for, moves
    by under SIGN_SAMPLING_TOL (the model's n_samples, at most MAX_BOUND_SAMPLES, kept): once, where d is large.
    d is 0 for a frame without rotation or exposure.
    """
    ego = EgoModel(model, rel_step, theta)
    if model.exposure_s <= 0 or float(ego.theta[3:] @ ego.theta[3:]) == 0.0:
        return 0.0, ego.theta.copy()
    start = ego.theta.copy()
    start[FREE] *= -1
    d2, th = _mirror_fit(ego, start, iters)
    while model.n_samples < MAX_BOUND_SAMPLES:
        model.n_samples = model.samples(2 * model.n_samples)
        d2_fine, th = _mirror_fit(ego, th, max(1, iters // 2))
        moved = abs(ideal_sign_accuracy(math.sqrt(d2_fine)) - ideal_sign_accuracy(math.sqrt(d2))) > SIGN_SAMPLING_TOL
        d2 = d2_fine
        if not moved:
            break
    return math.sqrt(d2), th


def ideal_sign_accuracy(d: float) -> float:
    """Phi(d / 2): the share of draws on which the ideal two-point test tells hypotheses d noise units apart."""
    return 0.5 * math.erfc(-d / (2 * math.sqrt(2)))
