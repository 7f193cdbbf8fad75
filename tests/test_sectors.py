"""The liner's angular sectors (``warpmill.model.liner_sectors``) against brute force: every
lifter face and corner within a ball radius of a ball centre is listed in the centre's sector
(the kernel tests only those), for each lifter profile, a polyline liner and ball sizes."""

import math

import numpy as np
import pytest

from helpers import box_polyline, scene
from warpmill.model import LINER_SECTORS, build_model, sector_of


def _dist_to_segment(c, a, b):
    e = b - a
    t = np.clip(((c - a) @ e) / (e @ e), 0.0, 1.0)
    return np.linalg.norm(c - (a + t[:, None] * e), axis=1)


def _cases():
    for prof in ("45", "75", "90"):
        for d in (0.01, 0.03):
            yield f"{prof}-{d}", scene("2d", **{"liner.profile": prof, "media.diameter": d})
    yield "polyline", scene("2d", **{"liner.kind": "polyline", "liner.polyline": box_polyline(0.15, 10.0),
                                     "media.diameter": 0.02})


@pytest.mark.parametrize("name,s", list(_cases()), ids=[c[0] for c in _cases()])
def test_every_face_and_corner_within_reach_is_in_the_sector(name, s):
    m = build_model(s)
    r = float(m.radius.max())
    rng = np.random.default_rng(3)
    n = 20000
    rho = rng.uniform(0.0, m.world_inner_r[0] + 2 * r if m.world_shell_r[0] else 0.25, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    c = np.stack([rho * np.cos(phi), rho * np.sin(phi)], 1)
    sec = sector_of(c[:, 0], c[:, 1])
    seg_a, seg_b, pts = m.seg_a[:, :2], m.seg_b[:, :2], m.pts[:, :2]
    listed_s = [set(m.sec_seg[m.sec_seg_start[q]:m.sec_seg_start[q + 1]].tolist()) for q in range(LINER_SECTORS)]
    listed_p = [set(m.sec_pt[m.sec_pt_start[q]:m.sec_pt_start[q + 1]].tolist()) for q in range(LINER_SECTORS)]
    near = 0
    for k in range(len(seg_a)):
        hit = np.flatnonzero(_dist_to_segment(c, seg_a[k], seg_b[k]) < r)
        near += len(hit)
        assert all(k in listed_s[q] for q in sec[hit]), f"segment {k} missing from a sector"
    for k in range(len(pts)):
        hit = np.flatnonzero(np.linalg.norm(c - pts[k], axis=1) < r)
        assert all(k in listed_p[q] for q in sec[hit]), f"corner {k} missing from a sector"
    assert near > 100  # the sample reached the liner
    # and the sectors do prune: a centre tests a few faces, not all
    sizes = np.diff(m.sec_seg_start)
    assert sizes.max() <= max(4, len(seg_a) // 4)


@pytest.mark.parametrize("name,s", list(_cases()), ids=[c[0] for c in _cases()])
def test_each_corner_lists_the_two_faces_that_meet_there(name, s):
    """The kernel's corner test visits only the corner's own faces (``Model.pt_seg``): for a
    closed liner, exactly two per convex corner, and each has an end at the corner."""
    m = build_model(s)
    assert len(m.pt_seg_start) == len(m.pts) + 1
    for k in range(len(m.pts)):
        faces = m.pt_seg[m.pt_seg_start[k]:m.pt_seg_start[k + 1]]
        assert len(faces) == 2, (k, faces)
        for j in faces:
            ends = np.array([m.seg_a[j, :2], m.seg_b[j, :2]])
            assert np.min(np.linalg.norm(ends - m.pts[k, :2], axis=1)) < 1e-12
