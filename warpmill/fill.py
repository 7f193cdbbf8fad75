"""Initial charge: ball count from the filling, sizes, and a non-overlapping placement.

Balls go on a slightly open lattice (spacing 1.05 d_max) in the lowest part of
the free space inside the liner, with a small random jitter drawn from the
scene's seed, then settle under gravity (the engine does that) before the mill
turns.  The same seed gives the same charge.
"""

from __future__ import annotations

import math

import numpy as np

from . import physics
from .scene import Scene, SceneError

LATTICE_GAP = 1.05
"""Lattice spacing in units of the largest diameter: 5 % gaps, so no two balls touch."""


def slice_thickness(scene: Scene) -> float:
    """Axial extent [m] of the simulated charge: the mill length in 3D, the slab
    thickness, or one (largest) ball diameter for a 2D slice."""
    dim = scene.domain.dimension
    if dim == "3d":
        return scene.mill.length
    if dim == "slab":
        return scene.slab_thickness()
    return scene.max_diameter()


def ball_count(scene: Scene) -> int:
    """Balls in the simulated slice for the scene's filling J (or its explicit count).

    J is the bulk volume of the charge (voids included) over the mill volume;
    3D/slab: N = J V phi3 / <v_ball>; 2D: N = J A phi2 / <a_disc> (SPEC §1, §3).
    """
    if scene.media.count is not None:
        return int(scene.media.count)
    diam, frac = scene.ball_diameters()
    diam = np.asarray(diam)
    frac = np.asarray(frac)
    j = scene.media.filling_percent / 100.0
    area = math.pi * scene.mill.radius**2
    if scene.domain.dimension == "2d":
        mean_area = float(np.sum(frac * math.pi * diam**2 / 4.0))
        n = j * area * physics.PACKING_2D / mean_area
    else:
        mean_vol = float(np.sum(frac * math.pi * diam**3 / 6.0))
        n = j * area * slice_thickness(scene) * physics.PACKING_3D / mean_vol
    return max(1, int(round(n)))


def ball_diameters(scene: Scene, n: int, rng: np.random.Generator) -> np.ndarray:
    """Diameters of n balls drawn to the number fractions (exact counts, shuffled)."""
    diam, frac = scene.ball_diameters()
    counts = np.floor(np.asarray(frac) * n).astype(int)
    rest = n - counts.sum()
    order = np.argsort(-(np.asarray(frac) * n - counts))
    counts[order[:rest]] += 1
    d = np.repeat(np.asarray(diam, dtype=float), counts)
    rng.shuffle(d)
    return d


def _lattice(scene: Scene, free_radius: float, spacing: float) -> np.ndarray:
    """Lattice points (K, 3) inside the free disc, lowest first."""
    dim = scene.domain.dimension
    k = int(math.ceil(free_radius / spacing)) + 1
    rows = []
    dy = spacing * math.sqrt(3.0) / 2.0
    for iy in range(-2 * k, 2 * k + 1):
        y = iy * dy
        shift = 0.5 * spacing if iy % 2 else 0.0
        xs = np.arange(-k, k + 1) * spacing + shift
        rows.append(np.stack([xs, np.full_like(xs, y)], axis=1))
    xy = np.concatenate(rows)
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) <= free_radius]
    if dim == "2d":
        zs = np.array([0.0])
    else:
        thick = slice_thickness(scene)
        r = 0.5 * scene.max_diameter()
        if dim == "slab":
            nz = max(1, int(math.floor(thick / spacing)))
            zs = (np.arange(nz) + 0.5) * (thick / nz)
        else:
            nz = max(1, int(math.floor((thick - 2 * r) / spacing)) + 1)
            zs = r * LATTICE_GAP + np.arange(nz) * spacing
            zs = zs[zs <= thick - r * LATTICE_GAP]
    pts = np.concatenate([np.column_stack([xy, np.full(len(xy), z)]) for z in zs])
    order = np.lexsort((pts[:, 2], pts[:, 0], pts[:, 1]))
    return pts[order]


def _clear_of(pts: np.ndarray, r_new: float, placed: np.ndarray, r_placed: np.ndarray, period: float | None):
    """Mask of lattice points whose ball would not touch any placed ball."""
    ok = np.ones(len(pts), dtype=bool)
    if not len(placed):
        return ok
    for a in range(0, len(pts), 2048):
        d = pts[a:a + 2048, None, :] - placed[None, :, :]
        if period:
            d[..., 2] -= period * np.round(d[..., 2] / period)
        gap = np.sqrt((d * d).sum(-1)) - (r_new + r_placed)[None, :] * LATTICE_GAP
        ok[a:a + 2048] = (gap > 0).all(1)
    return ok


def place_balls(scene: Scene, inner_radius: float, rng: np.random.Generator, n: int | None = None):
    """Positions (n, 3) and diameters (n,) of the initial charge of one world.

    ``inner_radius`` is the radius free of liner (inside the lifter tops).  Sizes are
    placed from the largest down, each on its own lattice (spacing 1.05 d), lowest
    places first, skipping places that would touch a ball already placed.
    """
    if n is None:
        n = ball_count(scene)
    d = ball_diameters(scene, n, rng)
    pos = np.zeros((n, 3))
    period = slice_thickness(scene) if scene.domain.dimension == "slab" else None
    placed = np.zeros(n, dtype=bool)
    for size in sorted(set(d.tolist()), reverse=True):
        idx = np.nonzero(d == size)[0]
        spacing = LATTICE_GAP * size
        free = inner_radius - 0.5 * size * LATTICE_GAP
        if free <= 0:
            raise SceneError(
                f"media.diameter = {size}: balls do not fit inside the liner (free radius {inner_radius:.4g} m)"
            )
        pts = _lattice(scene, free, spacing)
        pts = pts[_clear_of(pts, 0.5 * size, pos[placed], 0.5 * d[placed], period)]
        if len(pts) < len(idx):
            raise SceneError(
                f"media: {n} balls do not fit on the fill lattice ({len(pts)} places for the "
                f"{len(idx)} balls of {size * 1000:g} mm); lower media.filling_percent or media.count"
            )
        pts = pts[: len(idx)].copy()
        jitter = 0.25 * (spacing - size)
        pts[:, 0:2] += rng.uniform(-jitter, jitter, size=(len(idx), 2))
        if scene.domain.dimension != "2d":
            pts[:, 2] += rng.uniform(-jitter, jitter, size=len(idx))
            if period:
                pts[:, 2] %= period
        pos[idx] = pts
        placed[idx] = True
    return pos, d
