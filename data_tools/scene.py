"""Procedural static scenes: scene classes, their layouts, materials and speed ranges.

World frame: x right, y up, z forward along the road; the ground is y = 0.
A scene is a ground plane (road, lane markings, sidewalk, verge), an optional
ceiling, and axis-aligned boxes (facades, walls, poles, trunks, canopies, cars).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# name: (texture, linear RGB albedo, texels per metre)
MATERIALS: dict[str, tuple[str, tuple[float, float, float], float]] = {
    "asphalt": ("asphalt", (0.08, 0.08, 0.085), 80.0),
    "marking": ("noise", (0.75, 0.75, 0.70), 40.0),
    "grass": ("grass", (0.10, 0.20, 0.05), 50.0),
    "sidewalk": ("gravel", (0.30, 0.28, 0.26), 60.0),
    "brick": ("brick", (0.40, 0.17, 0.10), 40.0),
    "plaster": ("noise_fine", (0.55, 0.50, 0.40), 25.0),
    "concrete": ("noise_fine", (0.35, 0.35, 0.34), 30.0),
    "metal": ("noise", (0.22, 0.23, 0.25), 40.0),
    "bark": ("noise_fine", (0.12, 0.07, 0.04), 60.0),
    "foliage": ("grass", (0.04, 0.13, 0.03), 30.0),
    "car": ("noise", (0.45, 0.45, 0.45), 15.0),
    "floor": ("noise_fine", (0.30, 0.20, 0.12), 30.0),
    "wall": ("noise", (0.65, 0.63, 0.58), 20.0),
    "ceiling": ("noise", (0.75, 0.75, 0.75), 15.0),
    "mat": ("gravel", (0.08, 0.15, 0.35), 40.0),
    "glass": ("noise", (0.04, 0.05, 0.07), 10.0),
    "door": ("noise_fine", (0.25, 0.14, 0.07), 30.0),
    "kerb": ("gravel", (0.38, 0.37, 0.35), 80.0),
    "fence": ("noise_fine", (0.60, 0.57, 0.50), 40.0),
    "guardrail": ("noise", (0.40, 0.42, 0.45), 40.0),
}
# Materials that carry a procedural pattern of joints or bars (raycast.PATTERNS): near-field edges.
MATERIAL_PATTERNS = {"kerb": "kerb", "sidewalk": "slabs", "floor": "tiles", "mat": "mats", "fence": "pickets",
                     "guardrail": "rail_posts"}
MATERIAL_NAMES = tuple(MATERIALS)
MAT = {name: i for i, name in enumerate(MATERIAL_NAMES)}
FACADES = (MAT["brick"], MAT["plaster"], MAT["concrete"])

# Speed ranges in m/s: the context that `context_coupling` ties to the class.
SPEED_RANGES_MPS: dict[str, tuple[float, float]] = {
    "highway": (20.0, 30.0),
    "rural": (12.0, 22.0),
    "residential": (6.0, 13.0),
    "city": (3.0, 11.0),
    "campus": (1.0, 5.0),
    "indoor": (0.5, 2.5),
    "arena": (0.0, 2.0),
}
SCENE_CLASSES = tuple(SPEED_RANGES_MPS)
INDOOR_CLASSES = ("indoor", "arena")


@dataclass
class Ground:
    """Ground-plane layout across x (metres); lane lines at `lane_x`, dashed where `dashed`."""

    road_half_m: float
    sidewalk_m: float = 0.0
    lane_x: tuple[float, ...] = ()
    dashed: tuple[bool, ...] = ()
    road: int = MAT["asphalt"]
    sidewalk: int = MAT["sidewalk"]
    verge: int = MAT["grass"]


@dataclass
class Scene:
    """A static scene: ground, optional ceiling height, and boxes (min/max corners, material, tint)."""

    scene_class: str
    ground: Ground
    ceiling_m: float | None = None
    boxes_min: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    boxes_max: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    box_material: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    box_tint: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    lane_x_m: float = 0.0  # where the camera drives


class _Builder:
    """Collects boxes, splitting long ones so frustum culling stays effective."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.mins: list = []
        self.maxs: list = []
        self.mats: list = []
        self.tints: list = []

    def box(self, x0, x1, y0, y1, z0, z1, mat: int, tint=None, seg_m: float = 12.0) -> None:
        """Add an axis-aligned box, cut into pieces of at most `seg_m` along z."""
        if tint is None:
            tint = 1.0 + 0.15 * self.rng.standard_normal(3)
        tint = np.clip(np.asarray(tint, dtype=np.float64), 0.3, 2.0)
        n = max(1, int(np.ceil((z1 - z0) / seg_m)))
        edges = np.linspace(z0, z1, n + 1)
        for a, b in zip(edges[:-1], edges[1:]):
            self.mins.append((min(x0, x1), y0, a))
            self.maxs.append((max(x0, x1), y1, b))
            self.mats.append(mat)
            self.tints.append(tint)

    def finish(self, scene_class: str, ground: Ground, ceiling_m=None, lane_x_m=0.0) -> Scene:
        """Freeze the collected boxes into a Scene."""
        return Scene(
            scene_class=scene_class, ground=ground, ceiling_m=ceiling_m,
            boxes_min=np.array(self.mins, dtype=np.float64).reshape(-1, 3),
            boxes_max=np.array(self.maxs, dtype=np.float64).reshape(-1, 3),
            box_material=np.array(self.mats, dtype=np.int64),
            box_tint=np.array(self.tints, dtype=np.float64).reshape(-1, 3),
            lane_x_m=lane_x_m,
        )


def _along(rng, z0, z1, gap_lo, gap_hi):
    """Positions along z from z0 to z1 with random gaps in [gap_lo, gap_hi]."""
    z = z0 + rng.uniform(0, gap_hi)
    while z < z1:
        yield z
        z += rng.uniform(gap_lo, gap_hi)


def _trees(b: _Builder, rng, z0, z1, x_lo, x_hi, gap_lo, gap_hi, both=True):
    """Trees (trunk box plus canopy box) on one or both sides."""
    for side in ((-1, 1) if both else (1,)):
        for z in _along(rng, z0, z1, gap_lo, gap_hi):
            x = side * rng.uniform(x_lo, x_hi)
            h = rng.uniform(2.0, 3.5)
            r = rng.uniform(0.12, 0.25)
            b.box(x - r, x + r, 0, h, z - r, z + r, MAT["bark"])
            c = rng.uniform(1.2, 2.5)
            b.box(x - c, x + c, h - 0.3, h + rng.uniform(1.5, 3.5), z - c, z + c, MAT["foliage"])


def _poles(b: _Builder, rng, z0, z1, x, gap_lo, gap_hi, height=(5.0, 8.0), both=True):
    """Thin vertical poles (lamp posts, utility poles)."""
    for side in ((-1, 1) if both else (1,)):
        for z in _along(rng, z0, z1, gap_lo, gap_hi):
            r = 0.1
            b.box(side * x - r, side * x + r, 0, rng.uniform(*height), z - r, z + r, MAT["metal"])


def _cars(b: _Builder, rng, z0, z1, x, gap_lo, gap_hi, p=0.7):
    """Parked cars: a body box and a cabin box, random paint."""
    for side in (-1, 1):
        for z in _along(rng, z0, z1, gap_lo, gap_hi):
            if rng.random() > p:
                continue
            paint = rng.uniform(0.2, 1.8, 3)
            xc = side * x
            b.box(xc - 0.9, xc + 0.9, 0.25, 1.0, z, z + 4.2, MAT["car"], tint=paint)
            b.box(xc - 0.8, xc + 0.8, 1.0, 1.45, z + 1.0, z + 3.2, MAT["glass"], tint=paint * 0 + 1)


def _kerbs(b: _Builder, z0, z1, x, height=0.12, width=0.3):
    """Kerb stones along both road edges at |x| = x (their joints are near-field edges)."""
    for side in (-1, 1):
        b.box(side * x - width / 2, side * x + width / 2, 0, height, z0, z1, MAT["kerb"], tint=(1, 1, 1), seg_m=30.0)


def _fences(b: _Builder, rng, z0, z1, x, height, gap_lo=2.0, gap_hi=12.0, both=True):
    """Picket fences or railings in runs of 8-40 m with gaps (gates, driveways), at |x| = x."""
    for side in ((-1, 1) if both else (1,)):
        z = z0 + rng.uniform(0, gap_hi)
        while z < z1:
            run = rng.uniform(8.0, 40.0)
            xc = side * (x + rng.uniform(-0.2, 0.2))
            b.box(xc - 0.04, xc + 0.04, 0, height * rng.uniform(0.85, 1.15), z, z + run, MAT["fence"], seg_m=30.0)
            z += run + rng.uniform(gap_lo, gap_hi)


def _buildings(b: _Builder, rng, z0, z1, x_lo, x_hi, w_lo, w_hi, h_lo, h_hi, gap_hi, depth=12.0):
    """Building blocks whose facades face the road."""
    for side in (-1, 1):
        z = z0 + rng.uniform(0, gap_hi)
        while z < z1:
            w = rng.uniform(w_lo, w_hi)
            x = rng.uniform(x_lo, x_hi)
            h = rng.uniform(h_lo, h_hi)
            mat = int(rng.choice(FACADES))
            xa, xb = (x, x + depth) if side > 0 else (-x - depth, -x)
            b.box(xa, xb, 0, h, z, z + w, mat, seg_m=40.0)
            z += w + rng.uniform(0.0, gap_hi)


def build_scene(scene_class: str, rng: np.random.Generator, z0: float, z1: float) -> Scene:
    """Lay out a scene of `scene_class` covering z in [z0, z1] metres."""
    b = _Builder(rng)
    if scene_class == "highway":
        g = Ground(road_half_m=7.5, sidewalk_m=0.0, lane_x=(-7.3, -3.75, 0.0, 3.75, 7.3),
                   dashed=(False, True, False, True, False))
        for side in (-1, 1):
            b.box(side * 9.0 - 0.1, side * 9.0 + 0.1, 0.0, 0.8, z0, z1, MAT["guardrail"], seg_m=10.0)
        _poles(b, rng, z0, z1, 10.0, 35.0, 60.0, height=(8.0, 11.0))
        _trees(b, rng, z0, z1, 14.0, 35.0, 8.0, 40.0)
        return b.finish(scene_class, g, lane_x_m=1.9)
    if scene_class == "rural":
        g = Ground(road_half_m=3.5, lane_x=(-3.3, 0.0, 3.3), dashed=(False, True, False))
        _trees(b, rng, z0, z1, 5.0, 20.0, 3.0, 14.0)
        _poles(b, rng, z0, z1, 5.0, 25.0, 45.0, height=(6.0, 8.0), both=False)
        _poles(b, rng, z0, z1, 4.0, 15.0, 30.0, height=(0.9, 1.1))  # delineator posts
        _fences(b, rng, z0, z1, 4.8, 1.2, gap_lo=3.0, gap_hi=25.0)
        return b.finish(scene_class, g, lane_x_m=1.75)
    if scene_class == "residential":
        g = Ground(road_half_m=5.0, sidewalk_m=2.0, lane_x=(0.0,), dashed=(True,))
        _buildings(b, rng, z0, z1, 10.0, 14.0, 8.0, 14.0, 5.0, 9.0, 8.0, depth=10.0)
        _kerbs(b, z0, z1, 5.0)
        _fences(b, rng, z0, z1, 7.1, 1.0, gap_lo=2.5, gap_hi=6.0)
        _trees(b, rng, z0, z1, 7.5, 8.5, 6.0, 15.0)
        _cars(b, rng, z0, z1, 4.0, 6.0, 14.0, p=0.6)
        return b.finish(scene_class, g, lane_x_m=1.5)
    if scene_class == "city":
        g = Ground(road_half_m=6.0, sidewalk_m=3.0, lane_x=(-3.0, 0.0, 3.0), dashed=(True, False, True))
        _buildings(b, rng, z0, z1, 9.0, 9.5, 10.0, 25.0, 12.0, 35.0, 1.0, depth=15.0)
        _kerbs(b, z0, z1, 6.0)
        _fences(b, rng, z0, z1, 6.45, 1.0, gap_lo=4.0, gap_hi=20.0)  # pedestrian railings
        _cars(b, rng, z0, z1, 5.0, 5.0, 7.0, p=0.8)
        _poles(b, rng, z0, z1, 6.5, 15.0, 25.0)
        return b.finish(scene_class, g, lane_x_m=1.5)
    if scene_class == "campus":
        g = Ground(road_half_m=2.0, sidewalk_m=0.0, road=MAT["sidewalk"], verge=MAT["grass"])
        _buildings(b, rng, z0, z1, 8.0, 16.0, 15.0, 40.0, 6.0, 15.0, 15.0, depth=20.0)
        _trees(b, rng, z0, z1, 3.0, 7.0, 5.0, 12.0)
        _poles(b, rng, z0, z1, 2.5, 12.0, 20.0, height=(3.5, 4.5))
        _kerbs(b, z0, z1, 2.0, height=0.06, width=0.15)
        return b.finish(scene_class, g, lane_x_m=0.0)
    if scene_class == "indoor":
        half = rng.uniform(1.5, 2.5)
        ceiling = rng.uniform(2.6, 3.2)
        g = Ground(road_half_m=50.0, road=MAT["floor"])
        wall = MAT["wall"]
        tint = 1.0 + 0.1 * rng.standard_normal(3)
        for side in (-1, 1):
            b.box(side * half, side * (half + 0.3), 0, ceiling, z0, z1, wall, tint=tint, seg_m=6.0)
            for z in _along(rng, z0, z1, 3.0, 9.0):
                if rng.random() < 0.5:
                    b.box(side * (half - 0.05), side * half, 0, 2.1, z, z + 1.0, MAT["door"])
                else:
                    d = rng.uniform(0.3, 0.6)
                    b.box(side * (half - d), side * half, 0, rng.uniform(0.7, 1.9), z, z + rng.uniform(0.6, 2.0),
                          MAT["car"], tint=rng.uniform(0.3, 1.5, 3))
        b.box(-half, half, 0, ceiling, z1, z1 + 0.3, wall, tint=tint)
        return b.finish(scene_class, g, ceiling_m=ceiling, lane_x_m=rng.uniform(-0.4, 0.4))
    if scene_class == "arena":
        half = 10.0
        g = Ground(road_half_m=100.0, road=MAT["mat"])
        for side in (-1, 1):
            b.box(side * half, side * (half + 0.5), 0, 7.0, -half, half, MAT["wall"], seg_m=4.0)
            b.box(-half, half, 0, 7.0, side * half, side * (half + 0.5), MAT["concrete"] if side > 0 else MAT["brick"])
        for _ in range(int(rng.integers(6, 14))):
            x, z = rng.uniform(-8.5, 8.5, 2)
            if abs(x) < 2.5 and abs(z) < 2.5:
                continue
            s = rng.uniform(0.3, 1.2)
            b.box(x - s, x + s, 0, rng.uniform(0.4, 3.0), z - s, z + s, int(rng.choice(FACADES)))
        _poles(b, rng, -8.0, 8.0, 9.0, 4.0, 6.0, height=(6.5, 7.0))
        return b.finish(scene_class, g, ceiling_m=7.0)
    raise ValueError(f"unknown scene class '{scene_class}'")
