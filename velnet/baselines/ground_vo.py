"""Two-frame metric ego-speed by direct alignment of the ground plane (known camera height, pitch, focal).

A ground point X1 (camera-1 frame: x right, y down, z forward) satisfies n.X1 = h, with n the
downward unit normal (0, cos p, sin p) for a camera pitched down by p and h its height. After the
camera moves by c (camera-1 frame) and turns by R, the point is X2 = R (X1 - c), so ground pixels
map between the frames through the homography  H = K R (I - c n^T / h) K^-1.  Every ground
pixel takes part, so there is no feature to lose at high speed: the forward travel D, lateral
shift L and yaw psi are found by a coarse search over D (the whole 0-40 m/s range at once,
forward, or backwards too on request) and a local refinement of (D, L, psi), minimising the robust photometric error
between frame 1 and frame 2 warped back onto it. Pixels that do not fit the ground model
(cars, poles, facades, independently moving objects) are outliers the trimmed error ignores,
which is seed 002's residual test in photometric form.

A pair is reported as unmeasurable, never as a number, when the ground has too little texture,
too few ground pixels stay in view, or the error minimum is not clearly below the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from data_tools.camera import Camera, ground_normal
from data_tools.metrics import to_gray_255

MAX_SPEED_MPS = 40.0
MIN_GROUND_PX = 60
MIN_TEXTURE = 0.8  # grey levels: mean gradient over the ground below this is blank
MIN_CONFIDENCE = 0.15
TRIM = 0.95  # the best 95 % of pixel errors count: off-ground outliers out, lane markings in
# A second minimum of the coarse cost curve farther than this from the best, and whose cost lies within this
# fraction of the best's depth (median cost - best cost) above the best, is an alias: periodic ground lines up
# there too, and the pair is reported unmeasurable. Chosen on renders of their own seed (benchmarks.vo_ambiguity,
# seed 101, blurred 64 px at 36 ms, 120 pairs at 0.5-30 m/s and 90 at 18-30): every pair off by over 50 % (6 of
# 210) had its best minimum at the search's end, which `aliases` catches whatever these are (3.8 % unmeasured, none
# over 50 %, p99 10.3 %); interior rivals within 0.1 of the depth then unmeasured no further pair, within 0.3 one
# more good one (0.5 %). Separations of 0.25-1 m made no difference.
AMBIGUITY_SEPARATION_M = 0.5
AMBIGUITY_COST_FRACTION = 0.1
MAX_CANDIDATES = 4  # of an ambiguous pair: its best and up to three other minima


@dataclass
class GroundMotion:
    """Result of a two-frame ground-plane alignment: metres per frame, radians, and a confidence in [0, 1]."""

    speed_mps: float | None
    forward_m: float
    lateral_m: float
    yaw_rad: float
    confidence: float
    n_ground_px: int
    reason: str | None = None
    # Forward travel (m) of each minimum that fits (the best first; more than one: periodic ground, unmeasured)
    # and the coarse cost curve (forward travel m, error) they came from; both empty where nothing was searched.
    candidates_m: tuple[float, ...] = ()
    curve: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
    range_m: tuple[float, float] = (-math.inf, math.inf)  # the forward travel (m) the search covered


def ground_homography(K: np.ndarray, normal: np.ndarray, height_m: float, forward_m: float, lateral_m: float,
                      yaw_rad: float, pitch_deg: float) -> np.ndarray:
    """Homography taking frame-1 ground pixels to frame 2 for a move of forward/lateral metres and a yaw turn."""
    p = math.radians(pitch_deg)
    fwd = np.array([0.0, -math.sin(p), math.cos(p)])  # world forward in the camera frame
    c = forward_m * fwd + lateral_m * np.array([1.0, 0.0, 0.0])
    up = -normal
    # Rotation of the camera about the world vertical (Rodrigues), applied as X2 = R^T (X1 - c).
    ux = np.array([[0, -up[2], up[1]], [up[2], 0, -up[0]], [-up[1], up[0], 0]])
    R = np.eye(3) + math.sin(yaw_rad) * ux + (1 - math.cos(yaw_rad)) * ux @ ux
    return K @ R.T @ (np.eye(3) - np.outer(c, normal) / height_m) @ np.linalg.inv(K)


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples of img at pixel-centre coordinates (x, y) and which lie inside it."""
    h, w = img.shape
    ok = (x >= 0.5) & (x <= w - 0.5) & (y >= 0.5) & (y <= h - 0.5)
    vals = ndimage.map_coordinates(img, [y - 0.5, x - 0.5], order=1, mode="nearest")
    return vals, ok


class GroundAligner:
    """Photometric error of the ground under candidate motions, for one pair of frames."""

    def __init__(self, frame1, frame2, dt_s: float, camera_height_m: float, focal_px: float, pitch_deg: float,
                 max_depth_m: float = 60.0, smooth_px: float | None = None):
        if smooth_px is None:  # about 0.7 px at 64 px wide, growing with resolution against sensor noise
            smooth_px = 0.7 * math.sqrt(max(np.shape(frame1)[1], 1) / 64)
        g1 = ndimage.gaussian_filter(to_gray_255(frame1), smooth_px)
        g2 = ndimage.gaussian_filter(to_gray_255(frame2), smooth_px)
        if g1.shape != g2.shape:
            raise ValueError(f"frames differ in size: {g1.shape[::-1]} vs {g2.shape[::-1]}")
        h, w = g1.shape
        self.g1, self.g2, self.dt_s, self.h_m, self.pitch = g1, g2, dt_s, camera_height_m, pitch_deg
        self.K = Camera(w, h, focal_px).matrix()
        self.n = ground_normal(pitch_deg)
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
        rays = np.stack([(xs - w / 2) / focal_px, (ys - h / 2) / focal_px, np.ones_like(xs)], axis=-1)
        down = rays @ self.n
        with np.errstate(divide="ignore"):
            depth = np.where(down > 1e-6, camera_height_m / down, np.inf)  # along z: rays have z = 1
        mask = np.isfinite(depth) & (depth < max_depth_m)
        grad = np.hypot(*np.gradient(g1))
        self.texture = float(grad[mask].mean()) if mask.any() else 0.0
        self.x, self.y = xs[mask], ys[mask]
        self.v1, self.v2 = g1[mask], g2[mask]
        self.n_ground = int(mask.sum())

    def _warp_errors(self, H: np.ndarray, src_vals: np.ndarray, dst_img: np.ndarray) -> np.ndarray:
        """|src - dst(H p)| for the ground pixels p of the source frame that land inside the destination."""
        p = H @ np.stack([self.x, self.y, np.ones_like(self.x)])
        z = p[2]
        front = z > 1e-6
        safe = np.where(front, z, 1.0)
        vals, ok = _sample(dst_img, np.where(front, p[0] / safe, -1e9), np.where(front, p[1] / safe, -1e9))
        ok &= front
        return np.abs(vals[ok] - src_vals[ok])

    def error(self, forward_m: float, lateral_m: float = 0.0, yaw_rad: float = 0.0) -> tuple[float, float]:
        """(trimmed mean absolute grey error, fraction of ground pixels in view) of one motion, both ways.

        Frame 1's ground is warped into frame 2 and frame 2's back into frame 1: moving forward,
        the near ground of frame 1 leaves the view, but all of frame 2's ground is still in frame 1,
        so the compared set, and with it the error's meaning, stays the same across candidates.
        """
        H = ground_homography(self.K, self.n, self.h_m, forward_m, lateral_m, yaw_rad, self.pitch)
        e = np.concatenate([self._warp_errors(H, self.v1, self.g2),
                            self._warp_errors(np.linalg.inv(H), self.v2, self.g1)])
        k = len(e)
        if k < 2 * MIN_GROUND_PX:
            return float("inf"), k / max(2 * self.n_ground, 1)
        e = np.sort(e)
        return float(e[: max(1, int(TRIM * k))].mean()), k / (2 * self.n_ground)


def coarse_curve(al: GroundAligner, dt_s: float, reverse: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(forward travel m (K,), trimmed error (K,)) over the whole speed range: forward only, or both ways."""
    d_max = MAX_SPEED_MPS * dt_s
    grid = np.linspace(-d_max, d_max, 161) if reverse else np.linspace(-d_max / 40, d_max, 82)
    return grid, np.array([al.error(d)[0] for d in grid])


def curve_minima(errs: np.ndarray) -> list[int]:
    """Indices of the local minima of a cost curve (finite, no higher than either finite neighbour), lowest first."""
    e = np.where(np.isfinite(errs), errs, np.inf)
    left, right = np.r_[np.inf, e[:-1]], np.r_[e[1:], np.inf]
    idx = np.flatnonzero(np.isfinite(e) & (e <= left) & (e <= right))
    return [int(i) for i in idx[np.argsort(e[idx], kind="stable")]]


def aliases(grid: np.ndarray, errs: np.ndarray, best: int) -> tuple[list[int], str]:
    """(minima of the curve that rival the best one, why), ([], "") where none does.

    Two kinds: the best lies at an end of the searched range, where the cost still falls outward (at 20-30 m/s
    through a long exposure the near ground blurs flat and "almost no motion" fits; no forward camera at 0.5 m/s
    or more has its minimum there), and an interior minimum exists: it rivals the end (an end is never a rival of an
    interior best: it is no minimum of the range). Or a second interior
    minimum farther than AMBIGUITY_SEPARATION_M from the best whose cost is within AMBIGUITY_COST_FRACTION of the
    best's depth below the curve's median: periodic ground lines up there too."""
    finite = errs[np.isfinite(errs)]
    depth = float(np.median(finite)) - errs[best]
    minima = curve_minima(errs)
    if best in (0, len(grid) - 1):
        inner = [k for k in minima if 0 < k < len(grid) - 1]
        return (inner[:1], "range end") if inner else ([], "")
    if depth <= 0:
        return [], ""
    far = [k for k in minima if 0 < k < len(grid) - 1 and abs(grid[k] - grid[best]) > AMBIGUITY_SEPARATION_M
           and errs[k] - errs[best] <= AMBIGUITY_COST_FRACTION * depth]
    return (far, "periodic") if far else ([], "")


def _refine(al: GroundAligner, forward0: float, step0: float) -> tuple[tuple[float, float, float], float]:
    """((forward m, lateral m, yaw rad), error) refined from a coarse forward travel: shrinking coordinate steps,
    then a parabola through the finest forward samples."""
    best, e_best = (float(forward0), 0.0, 0.0), al.error(forward0)[0]
    steps = [step0, 0.1 * max(abs(best[0]), 0.2), math.radians(1.0)]
    for _ in range(6):
        improved = False
        for dim in range(3):
            for sgn in (-1, 1):
                cand = list(best)
                cand[dim] += sgn * steps[dim]
                e = al.error(*cand)[0]
                if e < e_best:
                    best, e_best, improved = tuple(cand), e, True
        if not improved:
            steps = [s / 2 for s in steps]
    fine = np.linspace(best[0] - steps[0] * 2, best[0] + steps[0] * 2, 9)
    fe = np.array([al.error(d, best[1], best[2])[0] for d in fine])
    j = int(np.argmin(fe))
    if 0 < j < len(fine) - 1 and np.isfinite(fe[j - 1:j + 2]).all():
        a, b, c = fe[j - 1], fe[j], fe[j + 1]
        den = a - 2 * b + c
        off = 0.5 * (a - c) / den if den > 0 else 0.0
        forward = float(fine[j] + np.clip(off, -1, 1) * (fine[1] - fine[0]))
    else:
        forward = float(fine[j])
    return (forward, best[1], best[2]), float(min(e_best, fe[j]))


def ground_plane_motion(frame1, frame2, camera: Camera, reverse: bool = False) -> GroundMotion:
    """Metric ego-motion between two frames of `camera` (frame_interval_s apart) from the ground plane, or why not.

    A vehicle camera moves forward, and the search covers 0 to MAX_SPEED_MPS forward only: at 20-30 m/s a
    backward move can fit slightly better than the true forward travel D (in the failing pairs the two
    summed to ~3.1 m, where periodic ground structure lines up again), so a both-ways search picks it
    (benchmarks.ego_speed, 64 px: 90th-percentile error 50 % both ways, 6 % forward only).
    `reverse=True` searches backwards too. Where a second, distinct minimum of the cost curve rivals the best
    (`aliases`), the pair is unmeasurable ("periodic ground: X m or Y m") and `candidates_m` holds each
    minimum's refined forward travel, best first, for a third frame to choose from (`resolve_aliases`).
    """
    h, w = np.shape(frame1)[:2]
    camera = camera.at_size(w, h)
    dt_s = camera.frame_interval_s
    al = GroundAligner(frame1, frame2, dt_s, camera.height_m, camera.focal_px, camera.pitch_deg)
    if al.n_ground < MIN_GROUND_PX:
        return GroundMotion(None, 0, 0, 0, 0.0, al.n_ground, "too little ground in view")
    if al.texture < MIN_TEXTURE:
        return GroundMotion(None, 0, 0, 0, 0.0, al.n_ground, f"ground has no texture (mean gradient "
                            f"{al.texture:.2f} grey levels)")
    grid, errs = coarse_curve(al, dt_s, reverse)
    if not np.isfinite(errs).any():
        return GroundMotion(None, 0, 0, 0, 0.0, al.n_ground, "the ground leaves the view at every candidate motion")
    i = int(np.nanargmin(np.where(np.isfinite(errs), errs, np.nan)))
    (forward, lateral, yaw), e_best = _refine(al, grid[i], grid[1] - grid[0])
    typical = float(np.median(errs[np.isfinite(errs)]))
    confidence = float(np.clip(1 - e_best / max(typical, 1e-9), 0, 1))
    _, in_view = al.error(forward, lateral, yaw)
    speed = math.hypot(forward, lateral) / dt_s
    curve = (tuple(float(g) for g in grid), tuple(float(e) for e in errs))
    if confidence < MIN_CONFIDENCE:
        return GroundMotion(None, forward, lateral, yaw, confidence, al.n_ground,
                            f"no clear alignment of the ground (confidence {confidence:.2f})")
    if in_view < 0.1:
        return GroundMotion(None, forward, lateral, yaw, confidence, al.n_ground,
                            "too little of the ground stays in view between the frames")
    span = (float(grid[0]), float(grid[-1]))
    rivals, kind = aliases(grid, errs, i)
    if rivals:
        # every other interior minimum below the curve's median too (at most MAX_CANDIDATES): a third frame
        # chooses among them, and the truth need not be the lowest rival
        typical_k = [k for k in curve_minima(errs) if 0 < k < len(grid) - 1 and k != i and errs[k] < typical]
        ks = list(dict.fromkeys([*rivals, *typical_k]))[:MAX_CANDIDATES - 1]
        cands = (forward, *[_refine(al, grid[k], grid[1] - grid[0])[0][0] for k in ks])
        what = "periodic ground" if kind == "periodic" else "alignments fit at the search's end and inside it"
        return GroundMotion(None, forward, lateral, yaw, confidence, al.n_ground,
                            f"{what}: " + " or ".join(f"{d:.2f} m" for d in cands), cands, curve, span)
    return GroundMotion(speed, forward, lateral, yaw, confidence, al.n_ground, None, (forward,), curve, span)


# Consecutive pairs (0.1 s apart) agree on the speed within this fraction: 25 % of 25 m/s in 0.1 s is over 6 g,
# while an alias sits metres away (near no motion, or a ground period off).
CONTINUITY = 0.25


def in_range_speeds(m: GroundMotion, dt_s: float) -> list[float]:
    """The speeds (m/s) of a pair's candidates whose forward travel lies inside the range its search covered (a
    refinement that wandered outside it, e.g. backwards on a forward-only search, is no answer of that search)."""
    lo, hi = m.range_m
    return [abs(c) / dt_s for c in m.candidates_m if lo <= c <= hi]


def _agrees(v: float, others: list[float]) -> bool:
    """Whether speed v (m/s) is within CONTINUITY of one of others."""
    return any(abs(v - o) <= CONTINUITY * max(v, o, 1e-9) for o in others)


def resolve_aliases(motions: list[GroundMotion | None], dts_s: list[float]) -> list[tuple[float | None, str | None]]:
    """(speed m/s or None, why not) of consecutive pairs of one sequence or clip, ambiguous pairs resolved.

    An ambiguous pair (several `candidates_m`) takes the one in-range candidate that agrees (CONTINUITY) with a
    measured neighbour's speed; with no measured neighbour, the one that agrees with a candidate of an ambiguous
    neighbour (one speed that fits both pairs). Two or no agreeing candidates: it stays unmeasured with its
    reason. Resolved pairs become measured neighbours in turn; `None` entries (no pair: a break) separate runs.
    """
    out = [(None, "no pair") if m is None else (m.speed_mps, m.reason) for m in motions]
    ambiguous = [m is not None and len(m.candidates_m) > 1 for m in motions]
    changed = True
    while changed:
        changed = False
        for k, m in enumerate(motions):
            if not ambiguous[k] or out[k][0] is not None:
                continue
            near = [j for j in (k - 1, k + 1) if 0 <= j < len(motions) and motions[j] is not None]
            known = [out[j][0] for j in near if out[j][0] is not None]
            if not known:  # only ambiguous neighbours: their in-range candidates
                known = [v for j in near if ambiguous[j] for v in in_range_speeds(motions[j], dts_s[j])]
            fits = [v for v in in_range_speeds(m, dts_s[k]) if _agrees(v, known)]
            if len(fits) == 1:
                out[k], changed = (fits[0], None), True
    return out
