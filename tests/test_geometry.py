"""Liner geometry: lifter profiles measured from the returned vertices, polylines (no Warp needed)."""

import math

import numpy as np
import pytest

from warpmill.geometry import (build_liner, lifter_polygon, load_polyline_csv, polyline_outline,
                               trailing_face_angle)
from warpmill.scene import PROFILES, Liner, Mill, Scene, SceneError

R = 0.2


def _inside(poly, pt):
    """Point-in-polygon by ray casting."""
    x, y = pt
    c = False
    for (x1, y1), (x2, y2) in zip(poly, np.roll(poly, -1, axis=0)):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            c = not c
    return c


def _rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


@pytest.mark.parametrize("name,trail", [("45", 45.0), ("75", 49.13), ("90", 90.0)])
def test_reference_profiles_measured(name, trail):
    h, t, b, a = PROFILES[name]
    foot_t, foot_l, top_l, top_t = lifter_polygon(R, h, t, b, a, "cw")
    # leading face (cw: on the +x side) and trailing face against the shell tangent at the lifter
    assert foot_l[0] > foot_t[0]
    lead = math.degrees(math.atan2(foot_l[1] - top_l[1], foot_l[0] - top_l[0]))
    trail_meas = math.degrees(math.atan2(foot_t[1] - top_t[1], top_t[0] - foot_t[0]))
    assert lead == pytest.approx(a, abs=1.0)
    assert trail_meas == pytest.approx(trail, abs=1.0)
    assert trailing_face_angle(h, t, b, a) == pytest.approx(trail, abs=0.01)
    # height: the top face is at y = R - h, h above the shell on the lifter's centre line
    assert top_l[1] == pytest.approx(R - h, abs=1e-12) and top_t[1] == pytest.approx(R - h, abs=1e-12)
    assert R - top_l[1] == pytest.approx(h, abs=2e-4)
    for c in (top_l, top_t):  # also radially within 0.3 mm at the corners (sagitta of the top face)
        assert R - np.linalg.norm(c) == pytest.approx(h, abs=3e-4)
    assert np.linalg.norm(top_l - top_t) == pytest.approx(t, abs=1e-15)  # top width exact
    # feet on the shell, faces straight; base chord extended to the tangent line y = R is b
    for f in (foot_l, foot_t):
        assert np.linalg.norm(f) == pytest.approx(R, abs=1e-12)

    def x_at_tangent(top, foot):
        return top[0] + (R - top[1]) * (foot[0] - top[0]) / (foot[1] - top[1])

    assert x_at_tangent(top_l, foot_l) - x_at_tangent(top_t, foot_t) == pytest.approx(b, abs=1e-12)
    assert (x_at_tangent(top_l, foot_l) + x_at_tangent(top_t, foot_t)) / 2 == pytest.approx(0.0, abs=1e-12)


def test_face_angles_by_hand_45():
    foot_t, foot_l, top_l, top_t = lifter_polygon(R, 0.015, 0.003, 0.033, 45.0, "cw")
    d = top_l - foot_l
    assert math.degrees(math.atan2(-d[1], -d[0])) == pytest.approx(45.0, abs=1e-9)
    np.testing.assert_allclose([top_l, top_t], [[0.0015, 0.185], [-0.0015, 0.185]], atol=1e-15)


def test_direction_flips_leading_face():
    h, t, b, a = PROFILES["75"]
    cw = lifter_polygon(R, h, t, b, a, "cw")
    ccw = lifter_polygon(R, h, t, b, a, "ccw")
    np.testing.assert_allclose(ccw, cw * [-1.0, 1.0], atol=1e-15)  # mirror image about x = 0
    # the steep (75 deg) face is the leading one: cw leads toward +x, ccw toward -x
    assert cw[1][0] > 0 and ccw[1][0] < 0
    run_cw = abs(cw[1][0] - cw[2][0])
    assert run_cw < abs(cw[0][0] - cw[3][0])  # short run = steep face on the leading side
    for direction, sign in (("cw", 1.0), ("ccw", -1.0)):
        s = Scene(mill=Mill(direction=direction), liner=Liner(profile="75"))
        g = build_liner(s)
        lead = g.segments[0]  # leading face of lifter 0
        assert sign * lead[:, 0].mean() > 0.0


@pytest.mark.parametrize("direction", ["cw", "ccw"])
@pytest.mark.parametrize("profile", ["45", "75", "90"])
def test_liner_features_and_orientation(profile, direction):
    s = Scene(mill=Mill(direction=direction), liner=Liner(profile=profile))
    g = build_liner(s)
    h, t, b, a = PROFILES[profile]
    assert g.shell_radius == R and g.outer_radius == R
    assert g.segments.shape == (36, 2, 2) and g.segments.dtype == np.float64
    assert g.points.shape == (24, 2) and g.points.dtype == np.float64
    assert len(g.polygons) == 12
    # every segment has the free mill space on its left
    for k, poly in enumerate(g.polygons):
        for a_, b_ in g.segments[3 * k:3 * k + 3]:
            d = b_ - a_
            n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
            mid = 0.5 * (a_ + b_)
            assert not _inside(poly, mid + 1e-5 * n) and _inside(poly, mid - 1e-5 * n)
    # the top corners are the points
    for k in range(12):
        np.testing.assert_allclose(g.points[2 * k:2 * k + 2], g.polygons[k][2:4], atol=1e-15)


def test_inner_radius():
    for profile in ("45", "90"):
        g = build_liner(Scene(liner=Liner(profile=profile)))
        assert g.inner_radius == pytest.approx(R - 0.015, abs=1e-12)
    g75 = build_liner(Scene(liner=Liner(profile="75")))  # top face off-centre: nearest is a corner
    assert R - 0.015 <= g75.inner_radius <= R - 0.015 + 1e-4
    assert g75.inner_radius == pytest.approx(math.hypot(0.020 / 2 - 0.015 / math.tan(math.radians(75)) - 0.003,
                                                        R - 0.015), abs=1e-12)
    plain = build_liner(Scene(liner=Liner(kind="plain")))
    assert plain.inner_radius == plain.outer_radius == plain.shell_radius == R
    assert plain.segments.shape == (0, 2, 2) and plain.points.shape == (0, 2) and plain.polygons == []


def test_lifter_k_rotated():
    s = Scene(liner=Liner(profile="75", count=12))
    g = build_liner(s)
    for k in (1, 3, 7, 11):
        rot = _rot(2 * math.pi * k / 12)
        np.testing.assert_allclose(g.segments[3 * k:3 * k + 3], g.segments[0:3] @ rot.T, atol=1e-15)
        np.testing.assert_allclose(g.polygons[k], g.polygons[0] @ rot.T, atol=1e-15)
    # lifter 3 of 12 is at 9 o'clock: its top face centre lies on -x at distance about R - h
    top3 = g.segments[3 * 3 + 1]
    assert top3[:, 0].mean() == pytest.approx(-(R - 0.015), abs=1e-12)


def test_triangle_lifter_and_undercut():
    tri = Scene(liner=Liner(profile="custom", top_width=0.0, bottom_width=0.03, height=0.015, face_angle=60.0))
    g = build_liner(tri)
    assert g.segments.shape == (24, 2, 2) and g.points.shape == (12, 2)
    assert all(p.shape == (3, 2) for p in g.polygons)
    # an undercut trailing face (trailing angle > 90 deg) is allowed while the polygon stays simple
    und = Scene(liner=Liner(profile="custom", top_width=0.02, bottom_width=0.015, height=0.015, face_angle=80.0))
    assert trailing_face_angle(0.015, 0.02, 0.015, 80.0) > 90.0
    und.validate()


def test_lifter_errors():
    with pytest.raises(SceneError, match="liner.count"):
        build_liner(Scene(liner=Liner(count=200)))
    with pytest.raises(SceneError, match="liner.face_angle"):
        lifter_polygon(R, 0.015, 0.003, 0.033, 180.0)
    with pytest.raises(SceneError, match="liner.height"):
        lifter_polygon(R, 0.25, 0.003, 0.033, 45.0)
    with pytest.raises(SceneError, match="liner.top_width"):
        lifter_polygon(R, 0.015, 0.5, 0.033, 45.0)  # top corner outside the shell
    with pytest.raises(SceneError, match="mill.direction"):
        lifter_polygon(R, 0.015, 0.003, 0.033, 45.0, "up")


# ----------------------------------------------------------------------------- polylines
SQUARE = [[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]]


def test_polyline_square_with_notches():
    # top edge: a V notch pointing into the mill (tip protrudes -> point); right edge: a pocket
    # cut outward into the wall (its mouth corners protrude -> points, its bottom corners don't)
    poly = [[-0.2, -0.2], [0.2, -0.2],
            [0.2, -0.05], [0.25, -0.05], [0.25, 0.05], [0.2, 0.05],  # pocket
            [0.2, 0.2], [0.05, 0.2], [0.0, 0.1], [-0.05, 0.2],  # V notch, tip at (0, 0.1)
            [-0.2, 0.2]]
    g = build_liner(Scene(liner=Liner(kind="polyline", polyline=poly)))
    pts = {tuple(np.round(p, 12)) for p in g.points}
    assert pts == {(0.0, 0.1), (0.2, -0.05), (0.2, 0.05)}
    assert (0.25, 0.05) not in pts and (0.2, 0.2) not in pts and (0.05, 0.2) not in pts
    assert g.shell_radius is None and g.segments.shape == (11, 2, 2)
    assert g.inner_radius == pytest.approx(0.1) and g.outer_radius == pytest.approx(math.hypot(0.2, 0.2))
    # edges run counter-clockwise: the interior is on the left
    for a, b in g.segments:
        d = b - a
        mid = 0.5 * (a + b) + 1e-6 * np.array([-d[1], d[0]]) / np.linalg.norm(d)
        assert _inside(g.polygons[0], mid)


def test_polyline_orientation_and_closing_point():
    cw = SQUARE[::-1] + [SQUARE[-1]]  # clockwise and explicitly closed
    P = polyline_outline(cw)
    assert P.shape == (4, 2)
    area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
    assert area > 0
    g = build_liner(Scene(liner=Liner(kind="polyline", polyline=cw)))
    assert len(g.points) == 0  # a convex outline has no protruding vertex


def test_polyline_errors():
    with pytest.raises(SceneError, match="not simple"):
        polyline_outline([[-0.2, -0.2], [0.2, 0.2], [0.2, -0.2], [-0.2, 0.2]])  # bow tie
    with pytest.raises(SceneError, match="origin"):
        polyline_outline([[0.1, 0.1], [0.3, 0.1], [0.3, 0.3], [0.1, 0.3]])
    with pytest.raises(SceneError, match="at least 3"):
        polyline_outline([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    with pytest.raises(SceneError, match="liner.polyline"):
        Scene(liner=Liner(kind="polyline", polyline=[[-0.2, -0.2], [0.2, 0.2], [0.2, -0.2], [-0.2, 0.2]])).validate()


def test_load_polyline_csv(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("# my liner\nx,y\n-0.2, -0.2\n0.2,-0.2\n0.2,0.2\n-0.2,0.2\n")
    np.testing.assert_allclose(load_polyline_csv(f), SQUARE)
    f.write_text("-0.2 -0.2\n0.2 -0.2\n0.2 0.2\n")  # whitespace separated, no header
    assert load_polyline_csv(f).shape == (3, 2)
    with pytest.raises(SceneError, match=r"liner.polyline_csv.*not found"):
        load_polyline_csv(tmp_path / "missing.csv")
    f.write_text("x,y\n1,2\nnan,3\n4,5\n")
    with pytest.raises(SceneError, match=r"liner.polyline_csv.*non-finite"):
        load_polyline_csv(f)


def test_geometry_does_not_import_the_scene():
    """The dependency is one way: warpmill.scene imports warpmill.geometry (to validate its liner),
    warpmill.geometry works from plain fields and never imports the scene."""
    import subprocess
    import sys

    code = "import sys, warpmill.geometry; print('warpmill.scene' in sys.modules)"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == "False", (p.stdout, p.stderr)
