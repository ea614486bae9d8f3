"""The ray caster's inner loops, compiled by numba: the slab test of boxes, and the per-sample shading.

Each loop does, per ray or sample, the IEEE operations its numpy reference in data_tools/raycast.py
does, in the same order and at the same precision (float32 where numpy works in float32), without
fast-math, so renders are byte-identical with and without numba (tests/test_render.py). The functions
whose numba versions round differently from numpy's (exp, log2, pow) are computed by numpy between the
loops. Compiled on first use and cached on disk beside this file; where numba is not installed the
numpy references render, slower.
"""

from __future__ import annotations

import math

import numpy as np

NEAR_M = 0.05


def slab_boxes(boxes, rects, lo, hi, o, inv, t_best, obj, axis):
    """For each box (ascending index), each sample s and ray (y, x) of its rectangle: keep the nearest slab hit."""
    n = t_best.shape[0]
    for j in range(len(boxes)):
        b = boxes[j]
        x0, x1, y0, y1 = rects[j, 0], rects[j, 1], rects[j, 2], rects[j, 3]
        for s in range(n):
            for y in range(y0, y1):
                for x in range(x0, x1):
                    t1 = (lo[b, 0] - o[s, 0]) * inv[s, y, x, 0]
                    t2 = (hi[b, 0] - o[s, 0]) * inv[s, y, x, 0]
                    tmin0, tmax0 = min(t1, t2), max(t1, t2)
                    t1 = (lo[b, 1] - o[s, 1]) * inv[s, y, x, 1]
                    t2 = (hi[b, 1] - o[s, 1]) * inv[s, y, x, 1]
                    tmin1, tmax1 = min(t1, t2), max(t1, t2)
                    t1 = (lo[b, 2] - o[s, 2]) * inv[s, y, x, 2]
                    t2 = (hi[b, 2] - o[s, 2]) * inv[s, y, x, 2]
                    tmin2, tmax2 = min(t1, t2), max(t1, t2)
                    tnear = max(max(tmin0, tmin1), tmin2)
                    tfar = min(min(tmax0, tmax1), tmax2)
                    if tnear <= tfar and tnear > NEAR_M and tnear < t_best[s, y, x]:
                        t_best[s, y, x] = tnear
                        obj[s, y, x] = b
                        axis[s, y, x] = 0 if tmin0 == tnear else (1 if tmin1 == tnear else 2)


def rotate(dirs, R, out):
    """out[s, y, x] = R[s] @ dirs[s, y, x]: camera-frame ray directions (n, H, W, 3) to world, per sample s.

    Summed as numpy's einsum sums three products on this machine, (0 + 2) + 1, so the directions
    (and every hit after them) equal the reference's bit for bit.
    """
    n, H, W, _ = dirs.shape
    for s in range(n):
        for y in range(H):
            for x in range(W):
                a0, a1, a2 = dirs[s, y, x, 0], dirs[s, y, x, 1], dirs[s, y, x, 2]
                for k in range(3):
                    out[s, y, x, k] = (a0 * R[s, k, 0] + a2 * R[s, k, 2]) + a1 * R[s, k, 1]


def surface_geometry(idx, obj, t, d, ax, org, org_div, box_material, box_tint, ground_i, ground_f, lane_x, dashed,
                     focal_px, sqrt_spp, mat, tint, X, uu, vv, off, footprint):
    """Per hit sample k (ray idx[k]): world point, material, tint, face coordinates, object offset, footprint (m).

    ground_i = (road, sidewalk, verge, marking, ceiling) material ids; ground_f = (road_half_m, sidewalk_m).
    """
    road, sidewalk, verge, marking, ceiling = ground_i[0], ground_i[1], ground_i[2], ground_i[3], ground_i[4]
    kerb = ground_f[0] + ground_f[1]
    for k in range(len(idx)):
        i = idx[k]
        oi = i // org_div
        for c in range(3):
            X[k, c] = org[oi, c] + t[i] * d[i, c]
        o = obj[i]
        if o >= 0:
            mat[k] = box_material[o]
            for c in range(3):
                tint[k, c] = box_tint[o, c]
            off[k] = o * 3.731
        else:
            for c in range(3):
                tint[k, c] = 1.0
            off[k] = 0.0
            if o == -2:  # GROUND: road, sidewalk or verge by |x|, lane markings over them
                a_x = abs(X[k, 0])
                m = road if a_x < ground_f[0] else (sidewalk if a_x < kerb else verge)
                for lane in range(len(lane_x)):
                    on = abs(X[k, 0] - lane_x[lane]) < 0.08
                    if dashed[lane]:
                        on = on and np.mod(X[k, 2], 12.0) < 4.0
                    if on:
                        m = marking
                mat[k] = m
            else:
                mat[k] = ceiling
        a = ax[i]
        uu[k] = X[k, 2] if a == 0 else X[k, 0]
        vv[k] = X[k, 2] if a == 1 else X[k, 1]
        cos_inc = abs(d[i, a]) + 1e-3
        footprint[k] = t[i] / (focal_px * cos_inc) / sqrt_spp


def _pulse_cover(x, period, width, filt):
    """Fraction of [x - f/2, x + f/2] covered by pulses [k P, k P + w) (raycast._pulse_cover, one sample)."""
    f = max(filt, 1e-6)
    y1, y0 = x + f / 2, x - f / 2
    i1 = np.floor(y1 / period) * width + min(np.mod(y1, period), width)
    i0 = np.floor(y0 / period) * width + min(np.mod(y0, period), width)
    return (i1 - i0) / f


def surface_radiance(idx, obj, ax, d, level, mat, tint, X, uu, vv, off, footprint, fog, bank, mat_tex, mat_rgb,
                     mat_tpm, mat_pattern, pat_f, pat_grid, facade_mats, glass, mat_glass_id, light_f, indoor, out):
    """Per hit sample k: textured, patterned, windowed albedo x (ambient + sun) with haze, into out[idx[k]] (float32).

    pat_f rows: (period, joint, joint_albedo, vary, period2) per pattern; light_f rows: ambient, sun colour,
    sun direction (unit), horizon colour, indoor colour. fog is 1 - exp(-t / haze) per sample (numpy's exp).
    """
    size = bank.shape[2]
    for k in range(len(idx)):
        i = idx[k]
        m = mat[k]
        a = ax[i]
        tpm = mat_tpm[m]
        ti = np.int64((vv[k] + off[k]) * tpm) % size
        tj = np.int64((uu[k] + off[k]) * tpm) % size
        detail = bank[level[k], mat_tex[m], ti, tj]
        alb0 = mat_rgb[m, 0] * tint[k, 0] * detail
        alb1 = mat_rgb[m, 1] * tint[k, 1] * detail
        alb2 = mat_rgb[m, 2] * tint[k, 2] * detail
        p = mat_pattern[m]
        if p >= 0:
            along = (vv[k] if a == 1 else uu[k]) + off[k]
            across = (uu[k] if a == 1 else vv[k]) + off[k]
            period, joint, dark, vary, period2 = pat_f[p, 0], pat_f[p, 1], pat_f[p, 2], pat_f[p, 3], pat_f[p, 4]
            filt = footprint[k]
            cover = _pulse_cover(along, period, joint, filt)
            ci = np.floor(along / period)
            if pat_grid[p]:
                cover = max(cover, _pulse_cover(across, period2, joint, filt))
                cj = np.floor(across / period2)
            else:
                cj = 0.0 * ci
            fade = min(max(2.0 - 4.0 * filt / period, 0.0), 1.0)
            h = np.mod(math.sin(ci * 12.9898 + cj * 78.233) * 43758.5453, 1.0)
            cell = 1.0 + vary * (2.0 * h - 1) * fade
            factor = cell * (1 - cover) + dark * cover
            alb0 *= factor
            alb1 *= factor
            alb2 *= factor
        o = obj[i]
        if o >= 0 and a != 1 and (m == facade_mats[0] or m == facade_mats[1] or m == facade_mats[2]):
            fu = np.mod((X[k, 2] if a == 0 else X[k, 0]) + off[k], 3.0)
            fv = np.mod(X[k, 1], 3.2)
            if fu > 0.8 and fu < 2.2 and fv > 1.0 and fv < 2.5 and X[k, 1] > 1.0:
                g = np.float32(1.0) + np.float32(0.5) * detail  # float32, as numpy computes it
                alb0, alb1, alb2 = glass[0] * g, glass[1] * g, glass[2] * g
        # The face normal: one axis, against the ray; the ground's is up.
        n1 = 0.0
        if o == -2:
            n1 = 1.0
            ndot = light_f[2, 1]
        else:
            na = -np.sign(d[i, a])
            ndot = na * light_f[2, a]
            if a == 1:
                n1 = na
        if indoor:
            w = 0.75 + 0.25 * n1 ** 2
            irr0, irr1, irr2 = light_f[4, 0] * w, light_f[4, 1] * w, light_f[4, 2] * w
        else:
            lam = max(ndot, 0.0)
            w = 0.8 + 0.2 * n1
            irr0 = light_f[0, 0] * w + light_f[1, 0] * lam
            irr1 = light_f[0, 1] * w + light_f[1, 1] * lam
            irr2 = light_f[0, 2] * w + light_f[1, 2] * lam
        r0, r1, r2 = alb0 * irr0, alb1 * irr1, alb2 * irr2
        if not indoor:
            f = fog[k]
            r0 = r0 * (1 - f) + light_f[3, 0] * f
            r1 = r1 * (1 - f) + light_f[3, 1] * f
            r2 = r2 * (1 - f) + light_f[3, 2] * f
        out[i, 0] = np.float32(r0)
        out[i, 1] = np.float32(r1)
        out[i, 2] = np.float32(r2)


_COMPILED: dict = {}


def compiled(name: str):
    """The numba-compiled loop `name` of this module (compiled on first use, cached on disk), or None without numba."""
    if name not in _COMPILED:
        try:
            import numba
        except ImportError:  # numba is a dependency; a platform without its wheels still renders, slower
            _COMPILED[name] = None
        else:
            if not isinstance(globals()["_pulse_cover"], numba.core.registry.CPUDispatcher):
                # The shading loop calls it: a compiled loop can call only compiled functions.
                globals()["_pulse_cover"] = numba.njit(cache=True, nogil=True)(_pulse_cover)
            _COMPILED[name] = numba.njit(cache=True, nogil=True)(globals()[name])
    return _COMPILED[name]
