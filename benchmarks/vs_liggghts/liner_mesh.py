"""The mill liner (shell + lifters) as a closed 2D outline and as an extruded triangle mesh (STL).

Built only from warpmill's public geometry (``Scene.geometry()`` -> ``warpmill.geometry.LinerGeometry``
at liner angle 0, the angle a run starts turning from).  The outline is the boundary of the free
space of the cross-section, counter-clockwise (mill interior on the left of every edge):

- each lifter contributes its exposed faces exactly (``LinerGeometry.segments``, a chain from the
  foot on one side over the top to the foot on the other);
- the shell between two lifters' feet is the circle of radius R, sampled with vertices *on* the
  circle every ``arc_deg`` degrees at most (chords: the facets lie inside the circle by at most
  the sag R (1 - cos(arc_deg / 2)), 1.9 um for R = 0.2 m at 0.5 deg).

``extrude`` turns every outline edge into a vertical quad from z0 to z1 (two triangles), normals
pointing into the mill; ``end_disc`` closes a full 3D mill's ends; ``write_stl`` writes ASCII
STL.  A polyline liner is its polygon, a plain liner the sampled circle.
"""

from __future__ import annotations

import math

import numpy as np


def sagitta(radius: float, arc_deg: float) -> float:
    """Largest inward distance of a chord over ``arc_deg`` from the circle of ``radius`` [m]."""
    return radius * (1.0 - math.cos(math.radians(arc_deg) / 2.0))


def _chains(segments: np.ndarray, tol: float) -> list[np.ndarray]:
    """Split (M, 2, 2) oriented segments into chains of points (each segment's end is the next one's
    start).  Returns a list of (K, 2) point arrays."""
    segs = [s for s in np.asarray(segments, dtype=float)]
    left = list(range(len(segs)))
    chains = []
    while left:
        # start at a segment whose start is no other segment's end
        start = next((i for i in left if not any(np.allclose(segs[i][0], segs[j][1], atol=tol)
                                                 for j in left if j != i)), left[0])
        chain = [segs[start][0], segs[start][1]]
        left.remove(start)
        while True:
            nxt = next((j for j in left if np.allclose(segs[j][0], chain[-1], atol=tol)), None)
            if nxt is None:
                break
            chain.append(segs[nxt][1])
            left.remove(nxt)
        chains.append(np.array(chain))
    return chains


def _arc(radius, a0, a1, arc_deg):
    """Points on the circle strictly between polar angles a0 and a1 (counter-clockwise, a1 > a0)."""
    n = max(1, int(math.ceil(math.degrees(a1 - a0) / arc_deg - 1e-9)))
    t = a0 + (a1 - a0) * np.arange(1, n) / n
    return np.column_stack([radius * np.cos(t), radius * np.sin(t)])


def liner_outline(geometry, arc_deg: float = 0.5) -> np.ndarray:
    """(K, 2) closed outline [m] of the free space (counter-clockwise, not repeating the first point)."""
    R = geometry.shell_radius
    if R is None:  # polyline liner: its edges are the outline
        segs = np.asarray(geometry.segments)
        return segs[:, 0].copy()
    tol = 1e-12 * R
    if len(geometry.segments) == 0:  # plain shell
        n = max(3, int(math.ceil(360.0 / arc_deg - 1e-9)))
        t = 2.0 * math.pi * np.arange(n) / n
        return np.column_stack([R * np.cos(t), R * np.sin(t)])
    chains = _chains(geometry.segments, tol)
    for c in chains:
        for end in (c[0], c[-1]):
            if abs(math.hypot(*end) - R) > 1e-9 * R:
                raise ValueError(f"a lifter chain ends off the shell at {end.tolist()} (radius {math.hypot(*end)})")
    ang = lambda p: math.atan2(p[1], p[0]) % (2.0 * math.pi)  # noqa: E731
    chains.sort(key=lambda c: ang(c[0]))
    pts = []
    for k, c in enumerate(chains):
        pts.extend(c)
        nxt = chains[(k + 1) % len(chains)]
        a0, a1 = ang(c[-1]), ang(nxt[0])
        if a1 <= a0:
            a1 += 2.0 * math.pi
        pts.extend(_arc(R, a0, a1, arc_deg))
    return np.array(pts)


def extrude(outline: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """(2K, 3, 3) triangles of the outline extruded from z0 to z1: edge p_i -> p_{i+1} gives the quad
    (p_i, z0) (p_{i+1}, z0) (p_{i+1}, z1) (p_i, z1) as two triangles."""
    p = np.asarray(outline, dtype=float)
    q = np.roll(p, -1, axis=0)
    a0 = np.column_stack([p, np.full(len(p), z0)])
    b0 = np.column_stack([q, np.full(len(p), z0)])
    b1 = np.column_stack([q, np.full(len(p), z1)])
    a1 = np.column_stack([p, np.full(len(p), z1)])
    tris = np.empty((2 * len(p), 3, 3))
    tris[0::2] = np.stack([a0, b1, b0], axis=1)
    tris[1::2] = np.stack([a0, a1, b1], axis=1)
    return tris


def normals(tris: np.ndarray) -> np.ndarray:
    """Unit normals (right-hand rule of the vertex order)."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def write_stl(path, tris: np.ndarray, name: str = "liner") -> None:
    """ASCII STL of (T, 3, 3) triangles [m]."""
    nrm = normals(tris)
    lines = [f"solid {name}"]
    for n, t in zip(nrm, tris):
        lines.append(f"  facet normal {n[0]:.9e} {n[1]:.9e} {n[2]:.9e}")
        lines.append("    outer loop")
        lines.extend(f"      vertex {v[0]:.12e} {v[1]:.12e} {v[2]:.12e}" for v in t)
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append(f"endsolid {name}")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def read_stl(path) -> np.ndarray:
    """(T, 3, 3) triangles of an ASCII STL (for tests and checks)."""
    vs = [[float(x) for x in line.split()[1:4]] for line in open(path) if line.strip().startswith("vertex")]
    return np.array(vs).reshape(-1, 3, 3)


MAX_LAYER = 0.2
"""Longest extrusion of one quad [m] (``liner_mesh``)."""
INNER_RING = 0.85
"""Radius of the end disc's first inner ring, as a fraction of the liner's smallest radius."""


def end_disc(outline: np.ndarray, z: float, up: bool) -> np.ndarray:
    """(T, 3, 3) triangles tiling the free cross-section inside ``outline`` at height ``z`` (an
    end wall), normal +z (``up``) or -z.  The outline must be star-shaped about the axis (every
    ray from the axis crosses it once, as the lifter profiles do).  A band of quads joins the
    outline to a circle at ``INNER_RING`` of its smallest radius, through the same angles; then
    circles of half as many vertices each, 0.75 times the radius, down to 12 or fewer, closed by
    a fan: few triangles share a vertex (at most 9 on the reference mill; LIGGGHTS's meshes keep
    neighbour lists per element)."""
    p = np.asarray(outline, dtype=float)
    rad = np.hypot(p[:, 0], p[:, 1])
    ang = np.arctan2(p[:, 1], p[:, 0])
    turn = np.mod(np.diff(np.concatenate([ang, ang[:1]])), 2.0 * math.pi)
    if not (np.all(turn > 0) and np.all(turn < math.pi) and abs(turn.sum() - 2.0 * math.pi) < 1e-9):
        raise ValueError("end_disc: the outline is not star-shaped about the axis (counter-clockwise)")
    tris = []

    def tri(a, b, c):
        tris.append((a, b, c) if up else (a, c, b))

    r = INNER_RING * rad.min()
    inner = r * np.column_stack([np.cos(ang), np.sin(ang)])
    n = len(p)
    for i in range(n):  # the band: quads between the outline and the first circle
        j = (i + 1) % n
        tri(inner[i], p[i], p[j])
        tri(inner[i], p[j], inner[j])
    ring_ang = ang
    while len(ring_ang) > 12:  # halve the vertices, 0.75 times the radius
        keep = ring_ang[0::2]
        r_in = 0.75 * r
        a_pts = r * np.column_stack([np.cos(ring_ang), np.sin(ring_ang)])
        b_pts = r_in * np.column_stack([np.cos(keep), np.sin(keep)])
        m = len(ring_ang)
        for k in range(len(keep)):
            i0 = 2 * k
            b0, b1 = b_pts[k], b_pts[(k + 1) % len(keep)]
            if i0 + 1 < m:
                i1, i2 = i0 + 1, (i0 + 2) % m
                tri(b0, a_pts[i0], a_pts[i1])
                tri(b0, a_pts[i1], b1)
                tri(b1, a_pts[i1], a_pts[i2])
            else:  # an odd count: the last outer vertex closes on the first one, under the first kept
                tri(b0, a_pts[i0], a_pts[0])
                tri(b0, a_pts[0], b1)
        ring_ang, r = keep, r_in
    ring = r * np.column_stack([np.cos(ring_ang), np.sin(ring_ang)])
    centre = np.zeros(2)
    for k in range(len(ring)):
        tri(centre, ring[k], ring[(k + 1) % len(ring)])
    t2 = np.array(tris)
    return np.concatenate([t2, np.full(t2.shape[:2] + (1,), z)], axis=2)


def liner_mesh(scene, thickness: float, arc_deg: float = 0.5, end_walls: bool = False) -> np.ndarray:
    """Triangles of the scene's liner, extruded over z in [0, thickness] (the slab's period, or
    the mill's length); ``end_walls``: with the two end walls of a full 3D mill, discs at z = 0
    and z = thickness closing the free cross-section, normals into the mill."""
    outline = liner_outline(scene.geometry(), arc_deg)
    # in layers of at most MAX_LAYER: LIGGGHTS refuses triangles with an angle under its
    # curvature (0.26 deg), which a 1.7 mm chord 0.4 m long has
    layers = max(1, int(math.ceil(thickness / MAX_LAYER - 1e-9)))
    zs = np.linspace(0.0, thickness, layers + 1)
    tris = np.concatenate([extrude(outline, z0, z1) for z0, z1 in zip(zs[:-1], zs[1:])])
    if end_walls:
        tris = np.concatenate([tris, end_disc(outline, 0.0, True), end_disc(outline, thickness, False)])
    return tris
