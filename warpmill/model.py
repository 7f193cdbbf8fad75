"""The static model of a batch of mills: balls, liners, materials, per world.

Data flows scene -> model (this file) -> state stepped by the engine.  A single
mill is a batch of one world.  Worlds of one batch share the dimension, the
precision, the integrator and gravity (``warpmill.plan.KERNEL_SHARED``; a mix is
refused) and step at the smallest of their time steps (``run`` and the sweep ask
for one time step, ``warpmill.plan``); each has its own speed, liner, materials
and balls.

Frames: the mill axis is z; x to the right, y up; "cw" turns clockwise seen from
+z (the feed end), so its angular velocity about +z is negative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpmill.kernels.features import Features

from . import physics
from .fill import place_balls, slice_thickness
from .geometry import LinerGeometry, build_liner
from .plan import KERNEL_SHARED, check_batch
from .scene import Scene
from .schema import CORNER_TOL


@dataclass
class Model:
    """Numpy arrays of the model; the engine copies them to the Warp device."""

    features: Features
    dt: float
    """Time step [s]."""
    skin: float
    """Verlet skin [m]."""
    scenes: list
    radius: np.ndarray
    """Ball radii [m], shape (n,)."""
    mass: np.ndarray
    """Ball masses [kg], shape (n,): the mass of the steel sphere, also in 2D."""
    inertia: np.ndarray
    """Moments of inertia [kg m^2], shape (n,): 2/5 m r^2 (3D), 1/2 m r^2 (2D disc)."""
    ball_world: np.ndarray
    """World of each ball, shape (n,)."""
    x0: np.ndarray
    """Initial positions [m], shape (n, 3)."""
    world_shell_r: np.ndarray
    world_inner_r: np.ndarray
    world_length: np.ndarray
    """Axial extent of the simulated charge [m]: L (3D), slab period T, ball diameter (2D)."""
    world_scale: np.ndarray
    """Factor from the simulated slice to the whole mill length (L / slice)."""
    mat: np.ndarray
    """Per-world pair table, shape (2 w, 5): rows w*2 + pair (kernels.contacts.PAIR_BALL_BALL,
    PAIR_BALL_LINER), columns k_n, k_s, zeta, mu, clip."""
    seg_a: np.ndarray
    seg_b: np.ndarray
    seg_start: np.ndarray
    pts: np.ndarray
    pt_start: np.ndarray
    sectors: int
    """Angular sectors of the liner frame (``liner_sectors``)."""
    sec_seg_start: np.ndarray
    """Segments of sector s of world w: sec_seg[sec_seg_start[w S + s] : sec_seg_start[w S + s + 1]]."""
    sec_seg: np.ndarray
    """Global segment indices, ascending within a sector."""
    sec_pt_start: np.ndarray
    sec_pt: np.ndarray
    """Convex corners of each sector, likewise."""
    pt_seg_start: np.ndarray
    pt_seg: np.ndarray
    """Segments that end at corner k: pt_seg[pt_seg_start[k] : pt_seg_start[k + 1]] (``corner_segments``)."""
    world_origin: np.ndarray
    """Offset of each world in the hash grid's space [m], shape (w, 3)."""
    grid_dims: tuple
    """Cells of the hash grid along x, y, z: enough to hold every world's tile without
    wrapping, up to ``MAX_GRID_CELLS`` (beyond, buckets are shared; still correct)."""
    gravity: np.ndarray
    liners: list = field(default_factory=list)

    @property
    def n_balls(self) -> int:
        return len(self.radius)

    @property
    def n_worlds(self) -> int:
        return len(self.scenes)


def _features(scenes: list[Scene], liners: list[LinerGeometry]) -> Features:
    s0 = scenes[0]
    check_batch(scenes, KERNEL_SHARED, time_step=False)  # dimension, precision, integrator, gravity
    friction = any(
        (m.friction > 0 and m.ks > 0) for s in scenes for m in (s.materials.ball_ball, s.materials.ball_liner)
    )
    dim = s0.domain.dimension
    return Features(
        dim=2 if dim == "2d" else 3,
        float64=s0.run.precision == "float64",
        friction=friction,
        clip_normal=any(m.clip_normal for s in scenes for m in (s.materials.ball_ball, s.materials.ball_liner)),
        shell=any(g.shell_radius is not None for g in liners),
        segments=any(len(g.segments) + len(g.points) > 0 for g in liners),
        endwalls=dim == "3d",
        periodic=dim == "slab",
        events=any(s.run.events for s in scenes),
        integrator=s0.time.integrator,
    )


SKIN_FRACTION = 0.4
"""Verlet skin as a fraction of the smallest ball radius.  The list holds the pairs closer
than their contact distance plus the skin and is rebuilt once a ball has moved half the
skin: a larger skin means longer lists (more pairs tested every step), a smaller one more
frequent rebuilds; 0.4 r_min lets a ball move 0.2 r_min between rebuilds.  Measured on the
headline slab's settled charge (one thread, 2026-12-22, best of 3 x 1 500 steps in one process,
turning / just stopped): 0.4 r 193 / 148 ns a ball-step with 3.9 listed pairs a ball and a
rebuild every ~95 steps; 0.25 r 199 / 154 (3.3 pairs); 0.15 r 200 / 166 (2.9 pairs, a rebuild
every ~35 steps): the shorter rows do not pay for the rebuilds.  On the study's 2d 10 mm batch
(36 worlds, 14 184 balls, events on, turning, one thread, 2026-12-22, best of 4 x 2 000 steps
round robin in one process): 0.4 r 110.8 ns a ball-step (1.66 listed pairs a ball, a rebuild
every ~82 steps), 0.6 r 111.7 (1.89, ~123), 0.8 r 113.7 (2.10, ~163): nor do the longer rows
pay for fewer rebuilds."""

INERTIA_FACTOR = {2: 0.5, 3: 0.4}
"""k of the moment of inertia I = k m r^2 by dimension: a disc (2D) 1/2, a sphere 2/5."""

NO_SLIDING_MU = 1e30
"""Friction coefficient stored for mu = inf (no sliding): the kernels' Coulomb cap mu F_n
with a finite number, never reached."""

BUILD_COST_NS = {"grid_fixed": 85_000.0, "grid_ball": 180.0, "pair": 4.0}
"""What a list build costs on one CPU core [ns] (2-core VM, 2026-12-22, the study's 2d mills
of 1 and 12 worlds, ``benchmarks/bench_rebuild.py``): the hash grid about 85 us whatever the
mill (the grid's build; the same for Warp's ``HashGrid`` before 2026-12-22 and the cell grid
since, within the VM's noise) plus 180 ns a ball; testing every pair of a world 4 ns a pair.
``neighbor_build`` picks the cheaper."""


def neighbor_build(ball_world: np.ndarray, cpu_host: bool) -> str:
    """The list build a batch gets by default ("auto"): where the CPU's host rebuilds the list
    (``cpu_host``), "brute" (every pair of a world tested, ``kernels/neighbors.py``) if its
    pairs cost less than the hash grid (``BUILD_COST_NS``: small worlds, such as the 2D mills
    of 30 to 15 mm balls), else "grid".  A GPU, and the device loop (which rebuilds the list
    itself, with the grid), take the grid."""
    if not cpu_host or not len(ball_world):
        return "grid"
    sizes = np.bincount(np.asarray(ball_world)).astype(np.float64)
    c = BUILD_COST_NS
    brute = c["pair"] * 0.5 * float(np.dot(sizes, sizes))
    return "brute" if brute < c["grid_fixed"] + c["grid_ball"] * len(ball_world) else "grid"


MAX_GRID_CELLS = 1 << 22
"""Cap on the hash grid's cells (one int32 per cell, ``CellGrid.start``: 16 MiB).  Past it the grid wraps:
worlds share buckets, which costs candidate tests but never correctness (the list
build takes only partners of the ball's own world)."""


def _tile_worlds(n_worlds: int, reach: float, length: float, cut: float, dim: int):
    """Offsets placing the worlds on a square tiling of the x-y plane, one tile of
    2 reach + 4 cut per world, and the hash-grid dims that cover the tiling
    (cell = cut)."""
    spacing = 2.0 * reach + 4.0 * cut
    nx = int(math.ceil(math.sqrt(n_worlds)))
    ny = int(math.ceil(n_worlds / nx))
    w = np.arange(n_worlds)
    origin = np.zeros((n_worlds, 3))
    origin[:, 0] = (w % nx) * spacing
    origin[:, 1] = (w // nx) * spacing
    cx = int(math.ceil(nx * spacing / cut)) + 1
    cy = int(math.ceil(ny * spacing / cut)) + 1
    cz = 1 if dim == 2 else int(math.ceil(length / cut)) + 3
    cells = cx * cy * cz
    if cells > MAX_GRID_CELLS:
        shrink = (MAX_GRID_CELLS / cells) ** (1.0 / 3.0 if dim == 3 else 0.5)
        cx, cy = max(1, int(cx * shrink)), max(1, int(cy * shrink))
        if dim == 3:
            cz = max(1, int(cz * shrink))
    return origin, (cx, cy, cz)


LINER_SECTORS = 64
"""Angular sectors of the liner frame: a ball near the liner tests only the lifter faces and
corners listed in its own sector (with 12 lifters, 1-2 of each instead of all ~40 and ~24)."""


def pseudo_angle(x, y):
    """A monotone stand-in for the angle of (x, y) from +x, counter-clockwise, in [0, 4): 1 at
    +y, 2 at -x, 3 at -y; t = |y| / (|x| + |y|) within each quadrant.  One division instead of
    an arctangent: the kernel (``kernels/walls.py`` sector_of) finds a ball's sector with it."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    den = np.abs(x) + np.abs(y)
    t = np.divide(np.abs(y), den, out=np.zeros_like(den), where=den > 0)
    return np.where(y >= 0, np.where(x >= 0, t, 2.0 - t), np.where(x < 0, 2.0 + t, 4.0 - t))


def sector_of(x, y, n: int = LINER_SECTORS):
    """The sector (0 .. n - 1) of a ball centre (x, y) in the liner frame: sector k holds the
    pseudo-angles [4 k / n, 4 (k + 1) / n)."""
    return np.clip((pseudo_angle(x, y) * (n / 4.0)).astype(int), 0, n - 1)


def _unwrapped_pseudo_angle(a: float) -> float:
    """The pseudo-angle of the direction at angle ``a`` [rad], plus 4 per turn: monotone in a."""
    turns = math.floor(a / (2 * math.pi))
    r = a - 2 * math.pi * turns
    return 4.0 * turns + float(pseudo_angle(math.cos(r), math.sin(r)))


def _angle_span(a, b):
    """Angular interval [lo, hi] (lo <= hi, hi - lo < pi) of segment a-b seen from the axis."""
    ta = math.atan2(a[1], a[0])
    d = math.atan2(b[1], b[0]) - ta
    d = (d + math.pi) % (2 * math.pi) - math.pi
    return ta + min(0.0, d), ta + max(0.0, d)


def _segment_distance(a, b):
    """Distance of segment a-b from the axis (the origin of the liner frame)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    e = b - a
    t = np.clip(-(a @ e) / max(e @ e, 1e-300), 0.0, 1.0)
    return float(np.hypot(*(a + t * e)))


def liner_sectors(items, reach: float, n: int = LINER_SECTORS):
    """For each of the ``n`` sectors of the liner frame (``sector_of``: equal spans of the
    pseudo-angle), the indices of ``items`` (segments (a, b) or points p, 2D, with their global
    index) that a ball centre in the sector may touch: an item within ``reach`` (the largest
    radius) of a centre lies within asin(reach / rho_min) of it in angle, rho_min the item's
    distance from the axis, so each item is listed in every sector its angular span widened by
    that much (and 1e-6 rad for the kernel's rounding) meets; the pseudo-angle is monotone in
    the angle, so that span maps onto a run of sectors.  Returns a list of n ascending index
    lists."""
    out = [set() for _ in range(n)]
    for k, item in items:
        if len(item) == 2 and np.ndim(item[0]) == 1:  # a segment
            lo, hi = _angle_span(*item)
            rho = _segment_distance(*item)
        else:
            lo = hi = math.atan2(item[1], item[0])
            rho = math.hypot(item[0], item[1])
        delta = math.pi if rho <= reach else math.asin(reach / rho) + 1e-6
        lo, hi = lo - delta, hi + delta
        if hi - lo >= 2 * math.pi:
            sec = range(n)
        else:
            sec = range(int(math.floor(_unwrapped_pseudo_angle(lo) * n / 4.0)),
                        int(math.floor(_unwrapped_pseudo_angle(hi) * n / 4.0)) + 1)
        for s in sec:
            out[s % n].add(k)
    return [sorted(x) for x in out]


def corner_segments(points, segments, first: int = 0) -> list[list[int]]:
    """For each corner of a liner, the indices (``first`` + position in ``segments``, ascending)
    of the segments with an end at it: the faces whose Voronoi regions bound the corner's
    (``kernels/walls.py`` ``in_corner_region``).  A polygon's corner has two, a polyline's open
    end one."""
    out = []
    for p in points:
        p = np.asarray(p, dtype=float)[:2]
        row = []
        for k, (a, b) in enumerate(segments):
            a = np.asarray(a, dtype=float)[:2]
            b = np.asarray(b, dtype=float)[:2]
            eps2 = CORNER_TOL * float(np.dot(b - a, b - a))
            if float(np.dot(a - p, a - p)) <= eps2 or float(np.dot(b - p, b - p)) <= eps2:
                row.append(first + k)
        out.append(row)
    return out


def _csr(name, per_world):
    """Flatten per-world sector lists into ``name`` (indices) and ``name_start`` (offsets)."""
    rows = [row for world in per_world for row in world]
    start = np.zeros(len(rows) + 1, dtype=np.int32)
    start[1:] = np.cumsum([len(r) for r in rows])
    flat = np.array([k for r in rows for k in r], dtype=np.int32)
    return {name: flat if len(flat) else np.zeros(1, np.int32), name + "_start": start}


def per_world(values, n_worlds: int, name: str) -> list[np.ndarray]:
    """Explicit per-ball ``values`` as one float array per world: an array (or a list of one)
    for one world, a list of ``n_worlds`` arrays for a batch (balls are stored world by world)."""
    if n_worlds == 1:
        return [np.asarray(values, dtype=float)]
    if not isinstance(values, (list, tuple)) or len(values) != n_worlds:
        raise ValueError(f"{name}: a batch of {n_worlds} worlds takes a list of {n_worlds} arrays, one per world")
    return [np.asarray(v, dtype=float) for v in values]


def rows_of_three(a, name: str) -> np.ndarray:
    """``a`` as (n, 3) rows of floats (any array whose last axis holds x, y, z, or a flat one
    of 3 n values), or an error naming ``name``."""
    a = np.asarray(a, dtype=float)
    if a.size % 3 or (a.ndim >= 2 and a.shape[-1] != 3):
        raise ValueError(f"{name}: shape {a.shape} is not one (x, y, z) row per ball, (n, 3)")
    return a.reshape(-1, 3)


def check_given_balls(x: np.ndarray, d: np.ndarray, scene: Scene, geometry: LinerGeometry, w: int) -> None:
    """Balls given by the caller (positions ``x``, diameters ``d``) must be balls of world
    ``w``'s mill: finite, of positive diameter, with their centres inside the liner's outer
    radius (and, in 3D, between the end walls; in 2D in the plane z = 0).  A centre outside
    cannot be pushed back by the liner, whose contact pushes it further out."""
    name = f"positions of world {w}"
    bad = ~np.isfinite(x).all(1)
    if bad.any():
        raise ValueError(f"{name}: ball {int(np.flatnonzero(bad)[0])} has a non-finite coordinate")
    bad = ~(np.isfinite(d) & (d > 0))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"diameters of world {w}: ball {k} has diameter {float(d[k])!r}; must be finite and > 0")
    rho = np.hypot(x[:, 0], x[:, 1])
    out = rho >= geometry.outer_radius
    if out.any():
        k = int(np.flatnonzero(out)[0])
        raise ValueError(f"{name}: ball {k} is at radius {rho[k]:.6g} m from the axis, outside the liner "
                         f"(its outer radius {geometry.outer_radius:.6g} m); centres must lie inside it")
    dim = scene.domain.dimension
    if dim == "3d":
        length = scene.mill.length
        out = (x[:, 2] < 0.0) | (x[:, 2] > length)
        if out.any():
            k = int(np.flatnonzero(out)[0])
            raise ValueError(f"{name}: ball {k} is at z = {x[k, 2]:.6g} m, outside the end walls; "
                             f"centres must have 0 <= z <= mill.length = {length:g} m")
    elif dim == "2d":
        out = x[:, 2] != 0.0
        if out.any():
            k = int(np.flatnonzero(out)[0])
            raise ValueError(f"{name}: ball {k} is at z = {x[k, 2]:.6g} m; a 2D mill's discs lie in the plane z = 0")


def wrap_axial(x: np.ndarray, period: float) -> np.ndarray:
    """A copy of positions ``x`` (n, 3) with z wrapped into [0, ``period``): a periodic slab's
    balls are the same balls at any image, and its kernels take two balls' separation along z
    to be shorter than one period (``kernels/contacts.make_min_image``)."""
    x = np.array(x, dtype=np.float64, copy=True)
    z = np.mod(x[:, 2], period)
    z[z >= period] = 0.0  # np.mod of a tiny negative value rounds up to the period itself
    x[:, 2] = z
    return x


def build_model(
    scenes: Scene | list[Scene],
    positions: np.ndarray | None = None,
    diameters: np.ndarray | None = None,
) -> Model:
    """Build the model of a batch; balls are placed by the fill unless ``positions``
    (and ``diameters``) are given: an array for one world, a list of arrays (one per world)
    for a batch (``per_world``)."""
    if isinstance(scenes, Scene):
        scenes = [scenes]
    for s in scenes:
        s.validate()
    liners = [build_liner(s) for s in scenes]
    feat = _features(scenes, liners)
    dt = min(s.time_step() for s in scenes)

    radius, mass, inertia, world, xs = [], [], [], [], []
    seg_a, seg_b, seg_start, pts, pt_start = [], [], [0], [], [0]
    sec_seg, sec_pt = [], []  # per world: a list of LINER_SECTORS index lists
    pt_seg = []  # per world: a list per corner
    mat = np.zeros((2 * len(scenes), 5))
    shell_r, inner_r, length, scale = [], [], [], []
    reach = 0.0
    if positions is not None:
        positions = per_world(positions, len(scenes), "positions")
        if diameters is not None:
            diameters = per_world(diameters, len(scenes), "diameters")
    for w, (s, g) in enumerate(zip(scenes, liners)):
        if positions is not None:
            x = rows_of_three(positions[w], f"positions of world {w}")
            if s.domain.dimension == "slab":  # the slab's axial coordinate into [0, T), as the integrator keeps it
                x = wrap_axial(x, slice_thickness(s))
            d = np.full(len(x), s.max_diameter()) if diameters is None else diameters[w].reshape(-1)
            if len(d) != len(x):
                raise ValueError(f"diameters of world {w}: {len(d)} given for {len(x)} positions")
            check_given_balls(x, d, s, g, w)
        else:
            rng = np.random.default_rng(s.run.seed)  # a world fills alike alone or in a batch
            x, d = place_balls(s, g.inner_radius, rng)
        r = 0.5 * d
        m = np.array([physics.sphere_mass(di, s.media.density) for di in d])
        k = INERTIA_FACTOR[feat.dim]
        radius.append(r)
        mass.append(m)
        inertia.append(k * m * r * r)
        world.append(np.full(len(d), w, dtype=np.int32))
        xs.append(x)
        for pair, pm in ((0, s.materials.ball_ball), (1, s.materials.ball_liner)):
            mu = pm.friction if math.isfinite(pm.friction) else NO_SLIDING_MU
            mat[2 * w + pair] = (pm.kn, pm.ks, physics.damping_ratio(pm.restitution), mu, float(pm.clip_normal))
        shell_r.append(g.shell_radius if g.shell_radius is not None else 0.0)
        inner_r.append(g.inner_radius)
        thick = slice_thickness(s)
        length.append(thick)
        scale.append(s.mill.length / thick)
        k0, p0 = len(seg_a), len(pts)
        for a, b in g.segments:
            seg_a.append((a[0], a[1], 0.0))
            seg_b.append((b[0], b[1], 0.0))
        seg_start.append(len(seg_a))
        for p in g.points:
            pts.append((p[0], p[1], 0.0))
        pt_start.append(len(pts))
        r_world = 0.5 * float(np.max(d))
        sec_seg.append(liner_sectors([(k0 + k, (a, b)) for k, (a, b) in enumerate(g.segments)], r_world))
        sec_pt.append(liner_sectors([(p0 + k, p) for k, p in enumerate(g.points)], r_world))
        pt_seg.append(corner_segments(g.points, g.segments, k0))
        reach = max(reach, g.outer_radius)

    radius = np.concatenate(radius)
    r_min = float(radius.min())
    skin = SKIN_FRACTION * r_min
    cut = 2.0 * float(radius.max()) + skin
    origin, grid_dims = _tile_worlds(len(scenes), reach, max(length), cut, feat.dim)
    g0 = scenes[0].mill.gravity  # shared by every world (check_batch above)
    return Model(
        features=feat,
        dt=dt,
        skin=skin,
        scenes=scenes,
        radius=radius,
        mass=np.concatenate(mass),
        inertia=np.concatenate(inertia),
        ball_world=np.concatenate(world),
        x0=np.concatenate(xs),
        world_shell_r=np.array(shell_r),
        world_inner_r=np.array(inner_r),
        world_length=np.array(length),
        world_scale=np.array(scale),
        mat=mat,
        seg_a=np.array(seg_a, dtype=float).reshape(-1, 3),
        seg_b=np.array(seg_b, dtype=float).reshape(-1, 3),
        seg_start=np.array(seg_start, dtype=np.int32),
        pts=np.array(pts, dtype=float).reshape(-1, 3),
        pt_start=np.array(pt_start, dtype=np.int32),
        sectors=LINER_SECTORS,
        **_csr("sec_seg", sec_seg),
        **_csr("sec_pt", sec_pt),
        **_csr("pt_seg", pt_seg),
        world_origin=origin,
        grid_dims=grid_dims,
        gravity=np.array([0.0, -g0, 0.0]),
        liners=liners,
    )
