"""benchmarks/vs_liggghts: the pure-Python parts (no LIGGGHTS needed): the liner STL covers the
liner's outline with inward normals, the damping map reproduces warpmill's dashpots and the
restitution, and the deck and data file say what the scene says."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

import warpmill
from warpmill import physics

HERE = Path(__file__).resolve().parent.parent / "benchmarks" / "vs_liggghts"
sys.path.insert(0, str(HERE))

import deck  # noqa: E402
import liner_mesh  # noqa: E402
import mapping  # noqa: E402

HEADLINE = ["domain.dimension=slab", "domain.slab_thickness=0.2", "media.diameter=0.01", "time.settle=0.3",
            "time.revolutions=0.1", "time.steady_start_rev=0"]


@pytest.fixture(scope="module")
def scene():
    return warpmill.load_scene(None, HEADLINE)


def _inside(poly, pts):
    """Even-odd point-in-polygon of (P, 2) points."""
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    a, b = poly[None, :, :], np.roll(poly, -1, axis=0)[None, :, :]
    cond = (a[..., 1] > y) != (b[..., 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = a[..., 0] + (y - a[..., 1]) * (b[..., 0] - a[..., 0]) / (b[..., 1] - a[..., 1])
    return (np.sum(cond & (x < xint), axis=1) % 2) == 1


@pytest.mark.parametrize("direction", ["cw", "ccw"])
def test_stl_covers_the_liner_outline(scene, tmp_path, direction):
    s = scene.with_overrides([f"mill.direction={direction}"])
    geom = s.geometry()
    R, T, arc = s.mill.radius, s.slab_thickness(), 0.5
    path = tmp_path / "liner.stl"
    liner_mesh.write_stl(path, liner_mesh.liner_mesh(s, T, arc))
    tris = liner_mesh.read_stl(path)
    outline = liner_mesh.liner_outline(geom, arc)
    # every triangle is a vertical half-quad from z = 0 to z = T over one outline edge
    assert np.all(np.isin(np.round(tris[..., 2], 12), [0.0, round(T, 12)]))
    n = liner_mesh.normals(tris)
    assert np.allclose(n[:, 2], 0.0, atol=1e-9)
    assert len(tris) == 2 * len(outline)
    edges = np.stack([outline, np.roll(outline, -1, axis=0)], axis=1)
    tri_xy = {tuple(np.round(np.sort(t[:, :2], axis=0).ravel(), 9)) for t in tris}
    # lateral area = perimeter x T: the quads tile the extruded outline, no gaps or overlaps
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1).sum()
    perimeter = np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1).sum()
    assert area == pytest.approx(perimeter * T, rel=1e-9)
    assert len(tri_xy) >= len(outline)
    # every lifter face of warpmill's geometry is an outline edge (same orientation: mill on the left)
    for a, b in geom.segments:
        hit = np.all(np.isclose(edges[:, 0], a, atol=1e-12) & np.isclose(edges[:, 1], b, atol=1e-12), axis=1)
        assert hit.sum() == 1, (a, b)
    # the other vertices lie on the shell, no shell chord longer than the arc step
    face_pts = geom.segments.reshape(-1, 2)
    on_face = np.array([np.any(np.all(np.isclose(face_pts, p, atol=1e-12), axis=1)) for p in outline])
    assert np.allclose(np.hypot(*outline[~on_face].T), R, rtol=1e-12)
    shell_edge = ~np.array([any(np.allclose(e, f, atol=1e-12) for f in geom.segments) for e in edges])
    chord = np.linalg.norm(edges[shell_edge, 1] - edges[shell_edge, 0], axis=1)
    assert chord.max() <= 2 * R * math.sin(math.radians(arc) / 2) * (1 + 1e-9)
    # the outline encloses the free cross-section: pi R^2 less the 12 lifters, within the chord sag
    x, y = outline.T
    signed = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert signed > 0  # counter-clockwise
    lifters = 0.0
    for poly in geom.polygons:  # straight-based outline + the circular segment under its base chord
        px, py = poly.T
        lifters += abs(0.5 * np.sum(px * np.roll(py, -1) - np.roll(px, -1) * py))
        th = 2 * math.asin(np.linalg.norm(poly[1] - poly[0]) / (2 * R))
        lifters += 0.5 * R * R * (th - math.sin(th))
    assert abs(signed - (math.pi * R * R - lifters)) <= perimeter * liner_mesh.sagitta(R, arc)
    # every normal points into the mill: a step along it from the facet lands in the free space
    c = tris.mean(axis=1)[:, :2]
    eps = 1e-5
    assert np.all(_inside(outline, c + eps * n[:, :2]))
    assert not np.any(_inside(outline, c - eps * n[:, :2]))


def test_plain_shell_outline_is_the_sampled_circle():
    s = warpmill.load_scene(None, ["domain.dimension=slab", "liner.kind=plain"])
    o = liner_mesh.liner_outline(s.geometry(), 1.0)
    assert len(o) == 360 and np.allclose(np.hypot(*o.T), s.mill.radius)
    assert liner_mesh.sagitta(0.2, 0.5) == pytest.approx(0.2 * (1 - math.cos(math.radians(0.25))))


def test_damping_map_gives_warpmill_dashpots_and_restitution(scene):
    p = mapping.liggghts_params(scene)
    m = physics.sphere_mass(0.01, 7800.0)
    for pair, mat, m_eff in ((p.ball_ball, scene.materials.ball_ball, m / 2), (p.ball_wall, scene.materials.ball_liner, m)):
        zeta = physics.damping_ratio(mat.restitution)
        assert pair.m_eff == pytest.approx(m_eff)
        # LIGGGHTS hooke/stiffness (absolute_damping off): dashpot = meff * gamma
        assert m_eff * pair.gamman == pytest.approx(2 * zeta * math.sqrt(m_eff * mat.kn), rel=1e-12)
        assert m_eff * pair.gammat == pytest.approx(2 * zeta * math.sqrt(m_eff * mat.ks), rel=1e-12)
        assert (pair.kn, pair.kt, pair.friction) == (mat.kn, mat.ks, mat.friction)
        assert mapping.restitution_of(pair.gamman, pair.kn, m_eff) == pytest.approx(mat.restitution, rel=1e-12)
        # an independent check: integrate a head-on impact of m* under k delta + m* gamma v (RK4)
        k, g, v0 = pair.kn, pair.gamman, 1.0
        tc = physics.contact_time(k, m_eff, mat.restitution)
        h = tc / 4000
        x, v = 0.0, v0  # overlap, approach speed

        def acc(x, v):
            return -(k * x + m_eff * g * v) / m_eff

        for _ in range(6000):
            k1x, k1v = v, acc(x, v)
            k2x, k2v = v + 0.5 * h * k1v, acc(x + 0.5 * h * k1x, v + 0.5 * h * k1v)
            k3x, k3v = v + 0.5 * h * k2v, acc(x + 0.5 * h * k2x, v + 0.5 * h * k2v)
            k4x, k4v = v + h * k3v, acc(x + h * k3x, v + h * k3v)
            xn = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
            vn = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            if xn < 0:  # separation: interpolate the exit speed
                v = v + (vn - v) * (x / (x - xn))
                break
            x, v = xn, vn
        assert -v / v0 == pytest.approx(mat.restitution, rel=2e-3)
    assert p.matrix("gamman") == [p.ball_ball.gamman, p.ball_wall.gamman, p.ball_wall.gamman, p.ball_wall.gamman]


def test_deck_and_data_follow_the_scene(scene, tmp_path):
    from warpmill.model import build_model
    from warpmill.plan import plan

    pl = plan(scene)
    text = deck.deck(scene, settle_steps=pl.settle_steps, rotation_steps=pl.rotation_steps,
                     sample_every=pl.sample_every, dt=pl.dt, skin=0.002, ranks=2)
    assert scene.omega() < 0  # cw
    assert f"axis 0. 0. -1. period {scene.revolution_period():.12g}" in text
    assert "boundary f f p" in text and "processors 2 1 1" in text
    assert f"run {pl.settle_steps}\n" in text and f"run {pl.rotation_steps}\n" in text
    assert f"timestep {pl.dt:.12g}" in text
    assert "pair_style gran model hooke/stiffness tangential history" in text
    ccw = scene.with_overrides(["mill.direction=ccw"])
    assert "axis 0. 0. 1. period" in deck.deck(ccw, settle_steps=1, rotation_steps=1, sample_every=1, dt=pl.dt,
                                               skin=0.002, ranks=1)
    x0 = build_model(scene).x0
    assert len(x0) == 8640
    deck.write_data(tmp_path / "balls.data", x0, 0.01, 7800.0, 0.21, 0.2)
    lines = (tmp_path / "balls.data").read_text().splitlines()
    atoms = np.array([[float(v) for v in ln.split()] for ln in lines[lines.index("Atoms") + 2:]])
    assert atoms.shape == (8640, 7) and np.all(atoms[:, 1] == mapping.BALL)
    assert np.allclose(atoms[:, 4:7], np.column_stack([x0[:, :2], np.mod(x0[:, 2], 0.2)]), atol=1e-12)
    assert np.all((atoms[:, 6] >= 0) & (atoms[:, 6] < 0.2))
    log = "Loop time of 0.253467 on 2 procs for 758 steps with 144 atoms, finish time X\n"
    assert deck.parse_loops(log) == [{"time_s": 0.253467, "procs": 2, "steps": 758, "atoms": 144}]


def test_full_3d_mill_mesh_closes_the_ends(tmp_path):
    """The 3D case's liner mesh: the shell and lifters extruded over the mill's length in layers
    of at most 0.2 m, and two end discs that tile the free cross-section exactly (its area, no
    overlap: every triangle counter-clockwise seen from inside the mill), normals into the mill,
    their rims the outline's own vertices, no vertex shared by more than 9 triangles."""
    s = warpmill.load_scene(None, ["domain.dimension=3d", "media.diameter=0.01"])
    L, arc = s.mill.length, 0.5
    outline = liner_mesh.liner_outline(s.geometry(), arc)
    path = tmp_path / "liner.stl"
    liner_mesh.write_stl(path, liner_mesh.liner_mesh(s, L, arc, end_walls=True))
    tris = liner_mesh.read_stl(path)
    n = liner_mesh.normals(tris)
    flat = np.isclose(np.abs(n[:, 2]), 1.0)
    walls, discs = tris[~flat], tris[flat]
    assert len(walls) == 2 * 2 * len(outline)  # two layers of 0.2 m
    assert np.allclose(n[~flat, 2], 0.0, atol=1e-9)
    x, y = outline.T
    free_area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    for z, sign in ((0.0, 1.0), (L, -1.0)):
        d = discs[np.isclose(discs[:, 0, 2], z)]
        assert np.allclose(d[..., 2], z)
        assert np.allclose(liner_mesh.normals(d)[:, 2], sign)  # +z at z = 0, -z at z = L: into the mill
        # signed areas seen from inside all positive and summing to the free area: a tiling
        e1, e2 = d[:, 1, :2] - d[:, 0, :2], d[:, 2, :2] - d[:, 0, :2]
        signed = sign * 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        assert np.all(signed > 0)
        assert signed.sum() == pytest.approx(free_area, rel=1e-12)
        pts = np.round(d[..., :2].reshape(-1, 2), 9)
        keys, counts = np.unique(pts, axis=0, return_counts=True)
        assert counts.max() <= 9
        rim = {tuple(p) for p in np.round(outline, 9)}
        assert rim <= {tuple(k) for k in keys}  # the disc meets the walls at the outline's vertices
        assert np.all(_inside(outline, d[..., :2].mean(axis=1)))
    with pytest.raises(ValueError, match="not star-shaped"):
        liner_mesh.end_disc(outline[::-1], 0.0, True)


def test_deck_and_data_of_the_full_3d_mill(tmp_path):
    from warpmill.model import build_model

    s = warpmill.load_scene(None, ["domain.dimension=3d", "media.diameter=0.01"])
    text = deck.deck(s, settle_steps=10, rotation_steps=10, sample_every=5, dt=1e-6, skin=0.002, ranks=2)
    assert "boundary f f f" in text
    x0 = build_model(s).x0
    deck.write_data(tmp_path / "balls.data", x0, 0.01, 7800.0, 0.21, s.mill.length, periodic=False)
    lines = (tmp_path / "balls.data").read_text().splitlines()
    assert f"{-deck.MARGIN:.9g} {s.mill.length + deck.MARGIN:.12g} zlo zhi" in lines
    atoms = np.array([[float(v) for v in ln.split()] for ln in lines[lines.index("Atoms") + 2:]])
    assert np.allclose(atoms[:, 4:7], x0, atol=1e-12)
    with pytest.raises(ValueError, match="runs slab and 3d scenes, not domain.dimension = '2d'"):
        deck.deck(warpmill.load_scene(None, ["domain.dimension=2d"]), settle_steps=1, rotation_steps=1,
                  sample_every=1, dt=1e-6, skin=0.002, ranks=1)
