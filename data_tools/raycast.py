"""Vectorised ray casting of a Scene through a pinhole camera, and shading in linear light.

Boxes are tested only against the rays inside their projected screen rectangle,
so the cost follows the screen area each box covers, not pixels x boxes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels
from .camera import Camera
from .scene import MAT, MATERIAL_PATTERNS, MATERIALS, Scene
from .textures import MIP_LEVELS, TEXTURE_SIZE, texture_bank, texture_index

SKY, GROUND, CEILING = -1, -2, -3
# True: cast and shade with the numpy references instead of data_tools.kernels (benchmarks.render, tests).
REFERENCE = False
NEAR_M = 0.05
_FAR_POINT_M = 1.0e4

_MAT_TEX = np.array([texture_index(MATERIALS[m][0]) for m in MATERIALS], dtype=np.int64)
_MAT_RGB = np.array([MATERIALS[m][1] for m in MATERIALS], dtype=np.float32)
_MAT_TPM = np.array([MATERIALS[m][2] for m in MATERIALS], dtype=np.float32)
PATTERN_NAMES = ("kerb", "slabs", "tiles", "mats", "pickets", "rail_posts")
_MAT_PATTERN = np.array([PATTERN_NAMES.index(MATERIAL_PATTERNS[m]) if m in MATERIAL_PATTERNS else -1
                         for m in MATERIALS], dtype=np.int64)


@dataclass
class Hit:
    """Per-pixel result of a cast: distance along the ray (m), object id, face axis, world points."""

    t_m: np.ndarray  # (H, W) ray length; far for sky
    obj: np.ndarray  # (H, W) box index, or SKY / GROUND / CEILING
    axis: np.ndarray  # (H, W) axis of the face normal (0 x, 1 y, 2 z)
    dirs_world: np.ndarray  # (H, W, 3)
    origin: np.ndarray  # (3,)

    def points(self) -> np.ndarray:
        """World points (H, W, 3) hit by each ray; sky rays get a point far along the ray."""
        t = np.where(self.obj == SKY, _FAR_POINT_M, self.t_m)
        return self.origin + t[..., None] * self.dirs_world


def cast(scene: Scene, cam: Camera, dirs_cam: np.ndarray, R_cw: np.ndarray, origin: np.ndarray,
         far_m: float) -> Hit:
    """Cast one ray per pixel from `origin` with orientation R_cw; nearest hit wins."""
    hit = cast_stack(scene, cam, dirs_cam[None], np.asarray(R_cw)[None], np.asarray(origin, np.float64)[None], far_m)
    return Hit(hit.t_m, hit.obj, hit.axis, hit.dirs_world, np.asarray(origin, dtype=np.float64))


def cast_stack(scene: Scene, cam: Camera, dirs_cam: np.ndarray, R_cw: np.ndarray, origins: np.ndarray,
               far_m: float, row0: np.ndarray | None = None) -> Hit:
    """Cast n whole images of rays at once: dirs_cam (n, H, W, 3), R_cw (n, 3, 3), origins (n, 3).

    The samples of one frame (sub-frames of the exposure, positions in the pixel) are tested
    against each box together, inside the union of the box's screen rectangles over the samples,
    so Python loops once per box per frame rather than once per box per sample. Returns a Hit
    whose arrays are (n*H, W) and whose origin is per ray. With `row0` (n,) each sample is a band
    of H rows of the camera's image starting at row row0[k] (a rolling shutter's rows, each with its
    own pose), and the screen rectangles are placed accordingly.
    """
    n, H, W = dirs_cam.shape[:3]
    rotate = None if REFERENCE else kernels.compiled("rotate")
    if rotate is None:
        d = np.einsum("nhwj,nkj->nhwk", dirs_cam, R_cw)  # world directions
    else:
        d = np.empty(np.shape(dirs_cam), np.float64)
        rotate(np.ascontiguousarray(dirs_cam, np.float64), np.ascontiguousarray(R_cw, np.float64), d)
    o = np.asarray(origins, dtype=np.float64)
    on = o[:, None, None, :]
    t_best = np.full((n, H, W), far_m)
    obj = np.full((n, H, W), SKY, dtype=np.int64)
    axis = np.full((n, H, W), 1, dtype=np.int8)
    dy = d[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = np.where(dy < -1e-9, -on[..., 1] / dy, np.inf)
    m = tg < t_best
    t_best[m], obj[m] = tg[m], GROUND
    if scene.ceiling_m is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = np.where(dy > 1e-9, (scene.ceiling_m - on[..., 1]) / dy, np.inf)
        m = tc < t_best
        t_best[m], obj[m] = tc[m], CEILING
    if len(scene.box_material):
        _cast_boxes_stack(scene, cam, d, R_cw, o, far_m, t_best, obj, axis, row0)
    return Hit(t_best.reshape(n * H, W), obj.reshape(n * H, W), axis.reshape(n * H, W), d.reshape(n * H, W, 3),
               np.broadcast_to(on, (n, H, W, 3)).reshape(n * H, W, 3))


def _cast_boxes_stack(scene, cam, d, R_cw, o, far_m, t_best, obj, axis, row0=None):
    """Slab tests of every box visible in any sample against all samples' rays in the union rectangle."""
    n, H, W = t_best.shape
    lo, hi = scene.boxes_min, scene.boxes_max
    corners = np.stack([np.stack([np.where(c & 1, hi[:, 0], lo[:, 0]), np.where(c & 2, hi[:, 1], lo[:, 1]),
                                  np.where(c & 4, hi[:, 2], lo[:, 2])], axis=-1) for c in range(8)], axis=1)
    # (corners - o_k) @ R_k for every sample k: (n, B, 8, 3) in each sample's camera frame. Only the screen
    # rectangles (the culling) come from these; a batched matmul is several times faster than einsum here.
    R = np.asarray(R_cw, np.float64)
    Xc = (np.matmul(corners.reshape(1, -1, 3), R) - np.matmul(o[:, None, :], R)).reshape(n, len(lo), 8, 3)
    z = Xc[..., 2]
    in_front = z > NEAR_M
    visible = in_front.any(axis=2) & (z.min(axis=2) < far_m)  # (n, B)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = cam.focal_px
        u = f * Xc[..., 0] / z + W / 2
        # a band's rows start at row0 of the whole image, whose centre row is cam.height_px / 2
        v = f * Xc[..., 1] / z + (H / 2 if row0 is None else cam.height_px / 2 - np.asarray(row0)[:, None, None])
    all_front = in_front.all(axis=2)
    with np.errstate(invalid="ignore"):
        x0s = np.where(all_front, np.clip(np.floor(u.min(axis=2)), 0, W), 0)
        x1s = np.where(all_front, np.clip(np.ceil(u.max(axis=2)) + 1, 0, W), W)
        y0s = np.where(all_front, np.clip(np.floor(v.min(axis=2)), 0, H), 0)
        y1s = np.where(all_front, np.clip(np.ceil(v.max(axis=2)) + 1, 0, H), H)
    big = np.iinfo(np.int64).max
    X0 = np.where(visible, x0s, big).min(axis=0)
    X1 = np.where(visible, x1s, -1).max(axis=0)
    Y0 = np.where(visible, y0s, big).min(axis=0)
    Y1 = np.where(visible, y1s, -1).max(axis=0)
    inv = 1.0 / np.where(np.abs(d) < 1e-12, 1e-12, d)
    boxes = np.nonzero(visible.any(axis=0) & (X0 < X1) & (Y0 < Y1))[0]
    rects = np.stack([X0[boxes], X1[boxes], Y0[boxes], Y1[boxes]], axis=1).astype(np.int64)
    slab_kernel()(boxes.astype(np.int64), rects, np.ascontiguousarray(lo, np.float64),
                  np.ascontiguousarray(hi, np.float64), np.ascontiguousarray(o, np.float64), inv, t_best, obj, axis)


def _slab_boxes_numpy(boxes, rects, lo, hi, o, inv, t_best, obj, axis):
    """Slab test of each box (ascending index) against the rays in its rectangle, nearest hit kept in place.

    The reference arithmetic; data_tools.kernels.slab_boxes does the same operations in the same order
    per ray, so the two give the same hits bit for bit (tests/test_render.py).
    """
    # One contiguous plane per axis: numpy's reductions over a trailing axis of length 3 are several
    # times slower than elementwise maximum/minimum of three planes (the same numbers).
    inv_ax = [np.ascontiguousarray(inv[..., k]) for k in range(3)]
    o_ax = [o[:, k, None, None] for k in range(3)]
    for b, (x0, x1, y0, y1) in zip(boxes, rects):
        tmin, tmax = [], []
        for k in range(3):
            iv = inv_ax[k][:, y0:y1, x0:x1]
            t1 = (lo[b, k] - o_ax[k]) * iv
            t2 = (hi[b, k] - o_ax[k]) * iv
            tmin.append(np.minimum(t1, t2))
            tmax.append(np.maximum(t1, t2))
        tnear = np.maximum(np.maximum(tmin[0], tmin[1]), tmin[2])
        tfar = np.minimum(np.minimum(tmax[0], tmax[1]), tmax[2])
        tb = t_best[:, y0:y1, x0:x1]
        m = (tnear <= tfar) & (tnear > NEAR_M) & (tnear < tb)
        if not m.any():
            continue
        tb[m] = tnear[m]
        obj[:, y0:y1, x0:x1][m] = b
        # The entry face's axis: the first axis whose slab entry is the latest (argmax's tie rule).
        tn = tnear[m]
        axis[:, y0:y1, x0:x1][m] = np.where(tmin[0][m] == tn, 0, np.where(tmin[1][m] == tn, 1, 2))


def slab_kernel():
    """The slab test in use: the numba-compiled loop (data_tools.kernels), else (or with REFERENCE) numpy's."""
    return (None if REFERENCE else kernels.compiled("slab_boxes")) or _slab_boxes_numpy


@dataclass(frozen=True)
class Light:
    """Illumination: sun direction and colour, ambient, sky colours, haze distance."""

    sun_dir: tuple[float, float, float]
    sun_rgb: tuple[float, float, float]
    ambient_rgb: tuple[float, float, float]
    horizon_rgb: tuple[float, float, float]
    zenith_rgb: tuple[float, float, float]
    haze_m: float
    indoor_rgb: tuple[float, float, float] = (0.55, 0.53, 0.48)


LIGHTS = {
    "day": Light((0.35, 0.8, -0.45), (1.0, 0.97, 0.9), (0.35, 0.38, 0.45), (0.65, 0.72, 0.82), (0.25, 0.4, 0.75), 350.0),
    "dusk": Light((-0.7, 0.12, 0.7), (0.35, 0.16, 0.06), (0.06, 0.06, 0.10), (0.22, 0.12, 0.08), (0.03, 0.04, 0.10),
                  120.0, indoor_rgb=(0.20, 0.16, 0.10)),
}


def _ground_material(scene: Scene, X: np.ndarray) -> np.ndarray:
    """Material id of ground points (N, 3): road, lane markings, sidewalk or verge by |x|."""
    g = scene.ground
    ax = np.abs(X[:, 0])
    mat = np.where(ax < g.road_half_m, g.road, np.where(ax < g.road_half_m + g.sidewalk_m, g.sidewalk, g.verge))
    for lx, dashed in zip(g.lane_x, g.dashed):
        on = np.abs(X[:, 0] - lx) < 0.08
        if dashed:
            on &= np.mod(X[:, 2], 12.0) < 4.0
        mat = np.where(on, MAT["marking"], mat)
    return mat


def _pulse_cover(x: np.ndarray, period: float, width: float, filter_m: np.ndarray) -> np.ndarray:
    """Fraction of [x - f/2, x + f/2] covered by pulses [k P, k P + w): a square wave box-filtered exactly.

    Procedural joints and bars are filtered at each sample's footprint, so they stay sharp near
    the camera and fade to their mean far away instead of aliasing.
    """
    def integral(y):
        return np.floor(y / period) * width + np.minimum(np.mod(y, period), width)

    f = np.maximum(filter_m, 1e-6)
    return (integral(x + f / 2) - integral(x - f / 2)) / f


def _cell_hash(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer cell (i, j)."""
    return np.mod(np.sin(i * 12.9898 + j * 78.233) * 43758.5453, 1.0)


def _pattern(kind: str, along: np.ndarray, across: np.ndarray, filt: np.ndarray) -> np.ndarray:
    """Multiplicative albedo factor (N,) of a procedural pattern on face coordinates (m), filtered at `filt` (m)."""
    spec = PATTERNS[kind]
    period, joint, dark, vary = spec["period_m"], spec["joint_m"], spec["joint_albedo"], spec["vary"]
    # Joint lines (or bars) along the face, and across it for two-axis grids.
    cover = _pulse_cover(along, period, joint, filt)
    if spec["grid"]:
        cover = np.maximum(cover, _pulse_cover(across, spec.get("period2_m", period), joint, filt))
    # Per-cell brightness (stones, slabs, tiles), faded to 1 where a cell is under two samples wide.
    ci = np.floor(along / period)
    cj = np.floor(across / spec.get("period2_m", period)) if spec["grid"] else 0.0 * ci
    fade = np.clip(2.0 - 4.0 * filt / period, 0.0, 1.0)
    cell = 1.0 + vary * (2.0 * _cell_hash(ci, cj) - 1.0) * fade
    return cell * (1 - cover) + dark * cover


# Procedural patterns of near-field structure: joints of kerbs, paving slabs, tiles; fence pickets; rail posts.
PATTERNS = {
    "kerb": {"period_m": 1.0, "joint_m": 0.03, "joint_albedo": 0.35, "vary": 0.3, "grid": False},
    "slabs": {"period_m": 0.6, "joint_m": 0.025, "joint_albedo": 0.4, "vary": 0.2, "grid": True},
    "tiles": {"period_m": 0.5, "joint_m": 0.015, "joint_albedo": 0.45, "vary": 0.15, "grid": True},
    "mats": {"period_m": 1.0, "joint_m": 0.03, "joint_albedo": 0.3, "vary": 0.35, "grid": True},
    "pickets": {"period_m": 0.16, "joint_m": 0.08, "joint_albedo": 0.15, "vary": 0.0, "grid": False},
    "rail_posts": {"period_m": 2.0, "joint_m": 0.18, "joint_albedo": 0.35, "vary": 0.0, "grid": False},
}
# The patterns as tables for the compiled shading loop: (period, joint, joint albedo, vary, second period), grid.
_PAT_F = np.array([[PATTERNS[k]["period_m"], PATTERNS[k]["joint_m"], PATTERNS[k]["joint_albedo"], PATTERNS[k]["vary"],
                    PATTERNS[k].get("period2_m", PATTERNS[k]["period_m"])] for k in PATTERN_NAMES], np.float64)
_PAT_GRID = np.array([PATTERNS[k]["grid"] for k in PATTERN_NAMES], np.bool_)
_FACADE_MATS = np.array([MAT["brick"], MAT["plaster"], MAT["concrete"]], np.int64)


def shade(scene: Scene, hit: Hit, cam: Camera, illumination: str, samples_per_px: int = 1,
          lod_bias: float = 0.0) -> np.ndarray:
    """Linear-light radiance (H, W, 3) float32 of a cast: textured albedo x (ambient + sun), haze, sky.

    Textures are filtered at each sample's footprint (a pixel's footprint over sqrt(samples_per_px)).
    Shaded by the numba loops of data_tools.kernels where numba is installed, else by _shade_numpy:
    the same pixels bit for bit (tests/test_render.py).
    """
    geometry, radiance = kernels.compiled("surface_geometry"), kernels.compiled("surface_radiance")
    if geometry is None or radiance is None or REFERENCE:
        return _shade_numpy(scene, hit, cam, illumination, samples_per_px, lod_bias)
    light = LIGHTS[illumination]
    H, W = hit.t_m.shape
    obj = hit.obj.ravel()
    t = hit.t_m.ravel()
    d = hit.dirs_world.reshape(-1, 3)
    out = np.empty((H * W, 3), dtype=np.float32)
    sky = obj == SKY
    _shade_sky(out, sky, d, light, scene.ceiling_m is not None)
    idx = np.nonzero(~sky)[0]
    if not len(idx):
        return out.reshape(H, W, 3)
    ax = hit.axis.ravel().astype(np.int64)
    org = hit.origin[None] if hit.origin.ndim == 1 else hit.origin.reshape(-1, 3)
    org_div = H * W if hit.origin.ndim == 1 else 1
    g = scene.ground
    n = len(idx)
    mat, tint, X = np.empty(n, np.int64), np.empty((n, 3)), np.empty((n, 3))
    uu, vv, off, footprint = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    geometry(idx, obj, t, d, ax, np.ascontiguousarray(org, np.float64), org_div, scene.box_material,
             np.ascontiguousarray(scene.box_tint, np.float64),
             np.array([g.road, g.sidewalk, g.verge, MAT["marking"], MAT["ceiling"]], np.int64),
             np.array([g.road_half_m, g.sidewalk_m], np.float64), np.array(g.lane_x, np.float64).reshape(-1),
             np.array(g.dashed, np.bool_).reshape(-1), float(cam.focal_px), float(np.sqrt(max(samples_per_px, 1))),
             mat, tint, X, uu, vv, off, footprint)
    # numpy's log2 and exp, as the reference computes them (numba's round differently in the last bit).
    level = np.clip(np.floor(np.log2(np.maximum(footprint * _MAT_TPM[mat], 1e-6)) + lod_bias), 0,
                    MIP_LEVELS - 1).astype(np.int64)
    fog = 1.0 - np.exp(-t[idx] / light.haze_m)
    sun = np.array(light.sun_dir) / np.linalg.norm(light.sun_dir)
    light_f = np.array([light.ambient_rgb, light.sun_rgb, sun, light.horizon_rgb, light.indoor_rgb], np.float64)
    radiance(idx, obj, ax, d, level, mat, tint, X, uu, vv, off, footprint, fog, texture_bank(), _MAT_TEX, _MAT_RGB,
             _MAT_TPM, _MAT_PATTERN, _PAT_F, _PAT_GRID, _FACADE_MATS, _MAT_RGB[MAT["glass"]], MAT["glass"], light_f,
             scene.ceiling_m is not None, out)
    return out.reshape(H, W, 3)



def _shade_sky(out: np.ndarray, sky: np.ndarray, d: np.ndarray, light: Light, indoor: bool) -> None:
    """Sky radiance into out[sky]: horizon to zenith by elevation outdoors, near black indoors."""
    e = np.clip(d[sky, 1], 0, 1) ** 0.6
    hz, zn = np.array(light.horizon_rgb), np.array(light.zenith_rgb)
    out[sky] = (hz[None] * (1 - e[:, None]) + zn[None] * e[:, None]) if not indoor else 0.02


def _shade_numpy(scene: Scene, hit: Hit, cam: Camera, illumination: str, samples_per_px: int = 1,
                 lod_bias: float = 0.0) -> np.ndarray:
    """shade() in numpy: the reference arithmetic of data_tools.kernels' shading loops."""
    light = LIGHTS[illumination]
    bank = texture_bank()
    H, W = hit.t_m.shape
    obj = hit.obj.ravel()
    t = hit.t_m.ravel()
    d = hit.dirs_world.reshape(-1, 3)
    ax = hit.axis.ravel().astype(np.int64)
    out = np.empty((H * W, 3), dtype=np.float32)
    sky = obj == SKY
    e = np.clip(d[sky, 1], 0, 1) ** 0.6
    hz, zn = np.array(light.horizon_rgb), np.array(light.zenith_rgb)
    indoor = scene.ceiling_m is not None
    out[sky] = (hz[None] * (1 - e[:, None]) + zn[None] * e[:, None]) if not indoor else 0.02
    s = ~sky
    if not s.any():
        return out.reshape(H, W, 3)
    org = hit.origin if hit.origin.ndim == 1 else hit.origin.reshape(-1, 3)[s]
    X = org + t[s, None] * d[s]
    o_s = obj[s]
    mat = np.empty(len(o_s), dtype=np.int64)
    tint = np.ones((len(o_s), 3))
    is_box = o_s >= 0
    mat[is_box] = scene.box_material[o_s[is_box]]
    tint[is_box] = scene.box_tint[o_s[is_box]]
    g = o_s == GROUND
    mat[g] = _ground_material(scene, X[g])
    mat[o_s == CEILING] = MAT["ceiling"]
    a = ax[s]
    # Texture coordinates on the face plane; a per-object offset decorrelates repeats.
    uu = np.where(a == 0, X[:, 2], X[:, 0])
    vv = np.where(a == 1, X[:, 2], X[:, 1])
    off = np.where(is_box, o_s * 3.731, 0.0)
    tpm = _MAT_TPM[mat]
    cos_inc = np.abs(d[s][np.arange(len(a)), a]) + 1e-3
    # Surface length (m) one sample spans: the pixel's footprint shared among the samples in it.
    footprint_m = t[s] / (cam.focal_px * cos_inc) / np.sqrt(max(samples_per_px, 1))
    # Mip level l is blurred by 0.5 * 2**l texels: the finest level that still filters one sample's footprint.
    level = np.clip(np.floor(np.log2(np.maximum(footprint_m * tpm, 1e-6)) + lod_bias), 0,
                    MIP_LEVELS - 1).astype(np.int64)
    ti = np.mod(((vv + off) * tpm).astype(np.int64), TEXTURE_SIZE)
    tj = np.mod(((uu + off) * tpm).astype(np.int64), TEXTURE_SIZE)
    detail = bank[level, _MAT_TEX[mat], ti, tj]
    albedo = _MAT_RGB[mat] * tint * detail[:, None]
    pat = _MAT_PATTERN[mat]
    if (pat >= 0).any():
        along = np.where(a == 1, vv, uu) + off
        across = np.where(a == 1, uu, vv) + off
        for k, kind in enumerate(PATTERN_NAMES):
            m = pat == k
            if m.any():
                albedo[m] *= _pattern(kind, along[m], across[m], footprint_m[m])[:, None]
    # Windows on facades: a grid of dark glass panes on the vertical faces.
    facade = np.isin(mat, (MAT["brick"], MAT["plaster"], MAT["concrete"])) & (a != 1) & is_box
    if facade.any():
        fu = np.mod(np.where(a == 0, X[:, 2], X[:, 0]) + off, 3.0)
        fv = np.mod(X[:, 1], 3.2)
        win = facade & (fu > 0.8) & (fu < 2.2) & (fv > 1.0) & (fv < 2.5) & (X[:, 1] > 1.0)
        albedo[win] = _MAT_RGB[MAT["glass"]] * (1.0 + 0.5 * detail[win, None])
    normal = np.zeros((len(a), 3))
    normal[np.arange(len(a)), a] = -np.sign(d[s][np.arange(len(a)), a])
    normal[g] = (0, 1, 0)
    if indoor:
        # Indoors: diffuse ceiling light, stronger on the floor than on the walls.
        irr = np.array(light.indoor_rgb)[None] * (0.75 + 0.25 * normal[:, 1:2] ** 2)
    else:
        sun = np.array(light.sun_dir) / np.linalg.norm(light.sun_dir)
        lam = np.clip(normal @ sun, 0, None)[:, None]
        irr = np.array(light.ambient_rgb)[None] * (0.8 + 0.2 * normal[:, 1:2]) + np.array(light.sun_rgb)[None] * lam
    rad = albedo * irr
    if not indoor:
        fog = 1.0 - np.exp(-t[s] / light.haze_m)
        rad = rad * (1 - fog[:, None]) + hz[None] * fog[:, None]
    out[s] = rad
    return out.reshape(H, W, 3)
