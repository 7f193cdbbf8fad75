"""Liner geometry in the rotating liner frame (liner angle 0).

Frame: mill axis = z, x right, y up; the cross-section is the x-y plane seen from +z.  The mill
centre is the origin and the shell is the circle of radius R; 12 o'clock on the shell is (0, R).

Lifter rules.  A lifter is a general polygon given by its height h, top width t, bottom width b
and leading-face angle alpha.  The leading face is the face on the side toward which the liner
moves (for "cw" at 12 o'clock the liner moves toward +x, for "ccw" toward -x): it pushes the
charge up.  It makes the angle alpha with the shell, and its run along the shell is h / tan alpha.
The trailing face takes the rest of the base: run_trail = b - t - h / tan alpha, trailing angle =
atan(h / run_trail) (90 deg if the run is 0; above 90 deg, an undercut, is allowed as long as the
polygon stays simple).  So the 45 deg profile (3 mm top, 33 mm base, 15 mm high) has two 45 deg
faces; the 75 deg profile (3 mm top, 20 mm base) has a 75 deg leading face (4.0 mm run) and a
trailing face of about 49 deg (13.0 mm run); the 90 deg profile is a 20 mm square.

The lifter is built flat in a local frame at 12 o'clock: u along the shell tangent there (toward
the leading side), v = height above the tangent line y = R, the base chord centred at u = 0.
The angles are measured against that tangent (the lifter's base plane), the top face is the
straight segment at y = R - h (so the height is exact on the lifter's centre line and the
smallest radius of a symmetric lifter is exactly R - h), the top width is exact.  The base
corners (u = +-b/2, v = 0) lie on the tangent line, i.e. just outside the curved shell: the base is
buried in the shell.  Each face is cut where it meets the shell circle, so the exposed faces are
exactly the flat-frame faces from the top corners down to the shell; the feet are those cut
points (on the circle, a little inward of the tangent line: the chord between the feet of the
45 deg profile is 31.7 mm; sliding the corners along the faces rather than radially keeps the
face angles exact).  Lifter k = 0..count-1 is that polygon rotated about the origin by
2 pi k / count (counter-clockwise).  Against the local shell tangent at a foot, a face is
steeper by the foot's polar angle (about 4.6 deg for the 45 deg profile at R = 0.2 m).

Contact features of a lifter: segments = leading face, top face (left out if t = 0), trailing face;
points = the top corners (one if t = 0), which are convex toward the mill interior.  Every
segment (a, b) has the free mill space on its left: the normal (-(b-a)_y, (b-a)_x) points into
the mill.  Lifters on the shell must not overlap.

A "plain" liner is the shell only.  A "polyline" liner is a closed simple polygon of points in
the mill frame that contains the axis: no shell, its edges are the segments (oriented
counter-clockwise, interior on the left), and its points are the vertices that protrude into the
interior (reflex vertices of the free region: a right turn of the counter-clockwise outline).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scene_rules import SceneError


@dataclass
class LinerGeometry:
    shell_radius: float | None  # circular shell [m] (None for polyline liners)
    segments: np.ndarray  # (M, 2, 2) float64 exposed faces / polyline edges [m], free space on the left
    points: np.ndarray  # (P, 2) float64 convex corners that protrude into the mill [m]
    inner_radius: float  # smallest distance from the axis to any segment or point; shell radius if none
    outer_radius: float  # largest distance from the axis of the liner [m]
    polygons: list[np.ndarray] = field(default_factory=list)  # closed outlines for drawing, (K, 2) each


def trailing_face_angle(height, top_width, bottom_width, face_angle_deg) -> float:
    """Angle of the trailing face against the shell [deg]: atan(h / (b - t - h / tan alpha))."""
    a = math.radians(face_angle_deg)
    run = bottom_width - top_width - height * math.cos(a) / math.sin(a)
    return math.degrees(math.atan2(height, run))


def _to_shell(top, base, radius):
    """Point where the segment top -> base (top inside the circle) crosses the circle."""
    d = base - top
    a, b, c = d @ d, 2.0 * (top @ d), top @ top - radius * radius
    lam = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return top + lam * d


def lifter_polygon(radius, height, top_width, bottom_width, face_angle_deg, direction="cw") -> np.ndarray:
    """(4, 2) vertices of one lifter centred at 12 o'clock (angle 0 = +y), in the order
    [trailing foot, leading foot, leading top corner, trailing top corner] (the two top corners
    coincide when top_width = 0)."""
    R, h, t, b, a = (float(x) for x in (radius, height, top_width, bottom_width, face_angle_deg))
    if direction not in ("cw", "ccw"):
        raise SceneError(f"mill.direction = {direction!r}: must be one of 'cw', 'ccw'")
    if not 0.0 < h < R:
        raise SceneError(f"liner.height = {height!r}: must be in (0, {R:g}) m (inside the shell)")
    if not t >= 0.0:
        raise SceneError(f"liner.top_width = {top_width!r}: must be >= 0 m")
    if not b > 0.0:
        raise SceneError(f"liner.bottom_width = {bottom_width!r}: must be > 0 m")
    if not 0.0 < a < 180.0:
        raise SceneError(f"liner.face_angle = {face_angle_deg!r}: must be in (0, 180) deg")
    s = 1.0 if direction == "cw" else -1.0
    alpha = math.radians(a)
    u_lead = 0.5 * b - h * math.cos(alpha) / math.sin(alpha)
    top_l = np.array([s * u_lead, R - h])
    top_t = np.array([s * (u_lead - t), R - h])
    for corner in (top_l, top_t):
        r = math.hypot(*corner)
        if r >= R:
            raise SceneError(f"liner.top_width = {top_width!r}: a lifter top corner at radius {r:.4g} m lies "
                             f"outside the shell (radius {R:g} m); change liner.top_width, liner.bottom_width "
                             "or liner.face_angle")
    foot_l = _to_shell(top_l, np.array([s * 0.5 * b, R]), R)
    foot_t = _to_shell(top_t, np.array([-s * 0.5 * b, R]), R)
    return np.array([foot_t, foot_l, top_l, top_t], dtype=np.float64)


def _rotation(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _min_distance(segments):
    """Smallest distance from the origin to (M, 2, 2) segments."""
    if len(segments) == 0:
        return math.inf
    a, b = segments[:, 0], segments[:, 1]
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    lam = np.clip(-np.einsum("ij,ij->i", a, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + lam[:, None] * d, axis=1)))


def _empty():
    return np.zeros((0, 2, 2)), np.zeros((0, 2))


def build_liner(scene) -> LinerGeometry:
    """Liner geometry of a scene at liner angle 0, from its plain fields: scene.liner (kind, count,
    dimensions(), polyline / polyline_csv) and scene.mill (radius, direction).  This module does not
    import warpmill.scene (the scene imports it to validate its liner)."""
    liner, mill = scene.liner, scene.mill
    R = float(mill.radius)
    if liner.kind == "plain":
        segs, pts = _empty()
        return LinerGeometry(R, segs, pts, R, R, [])
    if liner.kind == "polyline":
        return _polyline_liner(liner)
    if liner.kind != "lifters":
        raise SceneError(f"liner.kind = {liner.kind!r}: must be one of 'lifters', 'plain', 'polyline'")
    h, t, b, a = liner.dimensions()
    poly = lifter_polygon(R, h, t, b, a, mill.direction)
    count = int(liner.count)
    polar = np.arctan2(poly[:, 0], poly[:, 1])
    span, spacing = float(polar.max() - polar.min()), 2.0 * math.pi / count
    if np.any(poly[:, 1] <= 0.0) or span > spacing * (1.0 + 1e-9):
        raise SceneError(f"liner.count = {count}: lifters overlap on the shell (each spans "
                         f"{math.degrees(span):.2f} deg, spacing {math.degrees(spacing):.2f} deg); reduce "
                         f"liner.count or liner.bottom_width (= {b:g} m)")
    foot_t, foot_l, top_l, top_t = poly
    faces = [(foot_l, top_l)] + ([(top_l, top_t)] if t > 0 else []) + [(top_t, foot_t)]
    if mill.direction == "ccw":  # the outline is then counter-clockwise: flip to keep the mill on the left
        faces = [(q, p) for p, q in faces]
    faces = np.array(faces)
    corners = np.array([top_l, top_t] if t > 0 else [top_l])
    outline = poly if t > 0 else poly[:3]
    segs, pts, polys = [], [], []
    for k in range(count):
        rot = _rotation(2.0 * math.pi * k / count)
        segs.append(faces @ rot.T)
        pts.append(corners @ rot.T)
        polys.append(outline @ rot.T)
    segs = np.concatenate(segs).astype(np.float64)
    return LinerGeometry(R, segs, np.concatenate(pts).astype(np.float64),
                         min(R, _min_distance(segs)), R, polys)


# ----------------------------------------------------------------------------- polylines
def load_polyline_csv(path) -> np.ndarray:
    """(K, 2) points [m] of a CSV of x,y rows (comma or whitespace separated; an optional header
    line; blank lines and '#' comments skipped).  Errors are SceneErrors naming liner.polyline_csv."""
    name = f"liner.polyline_csv = {str(path)!r}"
    p = Path(path)
    if not p.is_file():
        raise SceneError(f"{name}: file not found")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(f"{name}: cannot read the file: {e}") from None
    rows, first = [], True
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        cols = [c.strip() for c in s.split(",")] if "," in s else s.split()
        if len(cols) != 2:
            raise SceneError(f"{name}: line {lineno} has {len(cols)} columns, expected 2 (x, y in metres)")
        try:
            xy = [float(c) for c in cols]
        except ValueError:
            if first:
                first = False
                continue  # header line
            raise SceneError(f"{name}: line {lineno} is not numeric: {s!r}") from None
        first = False
        if not all(math.isfinite(v) for v in xy):
            raise SceneError(f"{name}: line {lineno} has a non-finite value: {s!r}")
        rows.append(xy)
    if len(rows) < 3:
        raise SceneError(f"{name}: a closed polyline needs at least 3 points, found {len(rows)}")
    return np.array(rows, dtype=np.float64)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _on_segment(p, a, b, eps):
    return (np.minimum(a[..., 0], b[..., 0]) - eps <= p[..., 0]) & (p[..., 0] <= np.maximum(a[..., 0], b[..., 0]) + eps) \
        & (np.minimum(a[..., 1], b[..., 1]) - eps <= p[..., 1]) & (p[..., 1] <= np.maximum(a[..., 1], b[..., 1]) + eps)


def _intersects(p1, p2, q1, q2, eps):
    """Whether segment p1p2 meets each of the segments q1q2 (touching counts)."""
    d1, d2 = _cross(q2 - q1, p1 - q1), _cross(q2 - q1, p2 - q1)
    d3, d4 = _cross(p2 - p1, q1 - p1), _cross(p2 - p1, q2 - p1)
    hit = ((d1 > eps) & (d2 < -eps) | (d1 < -eps) & (d2 > eps)) & ((d3 > eps) & (d4 < -eps) | (d3 < -eps) & (d4 > eps))
    hit |= (np.abs(d1) <= eps) & _on_segment(p1, q1, q2, eps)
    hit |= (np.abs(d2) <= eps) & _on_segment(p2, q1, q2, eps)
    hit |= (np.abs(d3) <= eps) & _on_segment(q1, p1, p2, eps)
    hit |= (np.abs(d4) <= eps) & _on_segment(q2, p1, p2, eps)
    return hit


def polyline_outline(points, name="liner.polyline") -> np.ndarray:
    """Check a closed polyline (simple, >= 3 points, contains the origin) and return it without
    a repeated closing point or duplicate neighbours, oriented counter-clockwise."""
    try:
        P = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{name}: must be a list of [x, y] points in metres") from None
    if P.ndim != 2 or P.shape[1] != 2 or not np.all(np.isfinite(P)):
        raise SceneError(f"{name}: must be a list of finite [x, y] points in metres, got shape {P.shape}")
    keep = np.ones(len(P), dtype=bool)
    keep[1:] = np.any(P[1:] != P[:-1], axis=1)  # drop duplicate neighbours ...
    P = P[keep]
    while len(P) > 1 and np.all(P[-1] == P[0]):  # ... and the repeated closing point
        P = P[:-1]
    if len(P) < 3:
        raise SceneError(f"{name}: a closed polyline needs at least 3 distinct points, found {len(P)}")
    scale = float(np.max(np.abs(P)))
    eps = 1e-12 * scale * scale
    E = np.roll(P, -1, axis=0) - P  # edge i: P[i] -> P[i+1]
    area = 0.5 * float(np.sum(_cross(P, np.roll(P, -1, axis=0))))
    n = len(P)
    fold = (np.abs(_cross(E, np.roll(E, -1, axis=0))) <= eps) & (np.einsum("ij,ij->i", E, np.roll(E, -1, axis=0)) < 0)
    if np.any(fold):
        i = int(np.argmax(fold))
        raise SceneError(f"{name}: the polyline folds back on itself at point {(i + 1) % n} {P[(i + 1) % n].tolist()}")
    Q = np.roll(P, -1, axis=0)
    for i in range(n - 2):
        j = np.arange(i + 2, n if i > 0 else n - 1)
        hit = _intersects(P[i], Q[i], P[j], Q[j], eps)
        if np.any(hit):
            k = int(j[np.argmax(hit)])
            raise SceneError(f"{name}: the polyline is not simple: edge {i} crosses edge {k}")
    if abs(area) <= eps:
        raise SceneError(f"{name}: the polyline encloses no area")
    y1, y2 = P[:, 1], Q[:, 1]
    cond = (y1 > 0) != (y2 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = P[:, 0] - y1 * (Q[:, 0] - P[:, 0]) / (y2 - y1)
    if int(np.sum(cond & (xint > 0))) % 2 == 0:
        raise SceneError(f"{name}: the polyline must enclose the mill axis (the origin)")
    return P if area > 0 else P[::-1].copy()


def _polyline_liner(liner) -> LinerGeometry:
    if liner.polyline_csv is not None:
        name = f"liner.polyline_csv = {str(liner.polyline_csv)!r}"
        P = polyline_outline(load_polyline_csv(liner.polyline_csv), name)
    elif liner.polyline is not None:
        P = polyline_outline(liner.polyline, "liner.polyline")
    else:
        raise SceneError("liner.polyline = None: set liner.polyline or liner.polyline_csv for liner.kind = 'polyline'")
    Q = np.roll(P, -1, axis=0)
    segs = np.stack([P, Q], axis=1)
    E_in, E_out = P - np.roll(P, 1, axis=0), Q - P
    scale = float(np.max(np.abs(P)))
    reflex = _cross(E_in, E_out) < -1e-12 * scale * scale  # right turn of a CCW outline: protrudes inward
    inner = _min_distance(segs)
    if inner <= 0.0:
        raise SceneError("liner.polyline: the mill axis (origin) lies on the polyline")
    return LinerGeometry(None, segs, P[reflex].copy(), inner, float(np.max(np.linalg.norm(P, axis=1))), [P])


__all__ = ["LinerGeometry", "lifter_polygon", "trailing_face_angle", "build_liner", "load_polyline_csv",
           "polyline_outline"]
