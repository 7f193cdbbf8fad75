"""Ball-lifter contact geometry (issue 9 item 3, "lifter edges push twice").

A ball touches a convex lifter at its closest feature only: a face when its centre projects
strictly inside the face, a convex (top) corner when the centre lies in the corner's Voronoi
region (outside both faces that meet there).  So a ball pressed by delta into a lifter feels
k_n delta along the face normal / the corner-to-centre direction, wherever it presses, also
within sqrt(2 r delta) of a face's end, and one touch logs one impact event.  Where a face
meets the shell (a lifter foot) the corner is concave: a ball there touches both, and the
forces add.

Expected values come from the physics (k_n delta, k_n from the scene's material, SPEC Table 1)
and from the lifter definition (SPEC's profile table: height, top width, bottom width,
leading-face angle; the flat-frame construction documented in warpmill/geometry.py: lifter 0
centred at 12 o'clock with its leading face toward +x for a "cw" mill, top face at y = R - h,
faces cut where they meet the shell, lifter k turned by 2 pi k / 12 counter-clockwise).  The
forces come out of the step kernel: one step from rest, so no dashpot or friction force acts.
"""

import math

import numpy as np
import pytest

from helpers import scene, sphere_mass
from warpmill.engine import Simulation
from warpmill.geometry import build_liner
from warpmill.schema import KIND_BALL_LIFTER, KIND_BALL_SHELL

R = 0.2  # shell radius [m] (SPEC §1: D = 0.4 m)
KN = 4.0e5  # ball-wall normal stiffness [N/m] (SPEC Table 1)
DELTA = 1.0e-4  # how far each ball is pressed into the liner [m]
COUNT = 12
PROFILES = {  # name: height, top width, bottom width, leading-face angle (SPEC's table)
    "45": (0.015, 0.003, 0.033, 45.0),
    "75": (0.015, 0.003, 0.020, 75.0),
    "90": (0.015, 0.020, 0.020, 90.0),
}
DIAMETERS = (0.030, 0.010)  # the 30 mm ball and the smallest reference ball
TOL = 0.01  # 1 % of k_n delta, on the force vector (magnitude and direction)


def _scene(profile, diameter=0.030):
    # one kernel variant for every case here (2D, friction, lifters, events): the cases vary
    # positions, sizes and profiles, not features
    return scene("2d", **{"mill.gravity": 0.0, "mill.speed_percent_critical": 0.0, "liner.profile": profile,
                          "media.diameter": diameter, "materials.ball_liner.kn": KN, "run.events": True})


# ----------------------------------------------------------------------------- geometry
def _cut(top, base):
    """Point where the line from ``top`` (inside the shell) toward ``base`` meets the shell."""
    d = base - top
    a, b, c = d @ d, 2.0 * top @ d, top @ top - R * R
    return top + (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a) * d


def _rot(k):
    a = 2.0 * math.pi * k / COUNT
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def lifter0(profile):
    """Faces {name: (p, q, outward unit normal)} and convex corners {name: (point, face, face)}
    of lifter 0 at liner angle 0, from the profile's dimensions."""
    h, t, b, alpha = PROFILES[profile]
    u_lead = 0.5 * b - h / math.tan(math.radians(alpha))  # the leading face runs h / tan(alpha)
    top_l = np.array([u_lead, R - h])
    top_t = np.array([u_lead - t, R - h])
    foot_l = _cut(top_l, np.array([0.5 * b, R]))
    foot_t = _cut(top_t, np.array([-0.5 * b, R]))
    centre = (top_l + top_t + foot_l + foot_t) / 4.0  # inside the (convex) lifter
    faces = {}
    for name, p, q in (("leading", foot_l, top_l), ("top", top_l, top_t), ("trailing", top_t, foot_t)):
        e = (q - p) / np.linalg.norm(q - p)
        n = np.array([-e[1], e[0]])
        faces[name] = (p, q, n if n @ (0.5 * (p + q) - centre) > 0 else -n)
    corners = {"leading": (top_l, "leading", "top"), "trailing": (top_t, "top", "trailing")}
    return faces, corners


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_lifter_polygon_matches_profile_table(profile):
    """The liner the engine is given is the SPEC's profile, lifter 0 where the tests expect it
    (so the force tests below check the contacts, not a misplaced polygon)."""
    s = _scene(profile)
    assert s.mill.radius == R and s.mill.direction == "cw" and s.liner.count == COUNT
    assert s.liner.dimensions() == PROFILES[profile]
    faces, corners = lifter0(profile)
    g = build_liner(s)
    per = len(g.segments) // COUNT
    assert per == 3 and len(g.points) == 2 * COUNT
    for k in range(COUNT):
        mine = {tuple(np.round(_rot(k) @ v, 12)) for p, q, _ in faces.values() for v in (p, q)}
        theirs = {tuple(np.round(v, 12)) for seg in g.segments[per * k: per * (k + 1)] for v in seg}
        assert mine == theirs
        want = {tuple(np.round(_rot(k) @ c[0], 12)) for c in corners.values()}
        assert {tuple(np.round(v, 12)) for v in g.points[2 * k: 2 * k + 2]} == want


# ----------------------------------------------------------------------------- forces
def kernel_force(sc, centre, diameter):
    """Contact force [N] on one ball at rest at ``centre`` after one step, mill at rest."""
    sim = Simulation(sc, positions=[[centre[0], centre[1], 0.0]], diameters=[diameter], overlaps="allow",
                     threads=1)
    assert sim.liner_angle()[0] == 0.0
    sim.step(1)
    return sim.force.numpy()[0, :2].astype(np.float64)


def shell_force(centre, r):
    """k_n overlap along -centre/|centre| where the ball overlaps the shell circle, else 0."""
    rho = float(np.linalg.norm(centre))
    ov = r - (R - rho)
    return KN * ov * (-centre / rho) if ov > 0 else np.zeros(2)


def face_cases(profile, r):
    """(label, lifter, centre, expected force) for a ball pressed DELTA into each face of a
    lifter at many points along it, closely spaced near both ends."""
    faces, _ = lifter0(profile)
    band = math.sqrt(2 * r * DELTA)  # within this of an end the ball also overlaps the corner
    out = []
    k = 0
    for name, (p, q, n) in faces.items():
        length = float(np.linalg.norm(q - p))
        e = (q - p) / length
        ends = [0.02e-3, 0.1e-3, 0.3e-3, 0.6 * band, 0.9 * band, 1.5 * band]
        along = sorted({round(x, 9) for x in ends + [length - x for x in ends]
                        + list(np.linspace(0, length, 9)[1:-1]) if 0 < x < length})
        for s in along:
            c0 = p + s * e + (r - DELTA) * n
            if np.linalg.norm(c0) >= R:  # centre beyond the shell (a 90 deg foot): no such ball
                continue
            f0 = KN * DELTA * n + shell_force(c0, r)  # a foot is a concave corner: both push
            rot = _rot(k % COUNT)
            out.append((f"{name} face, {s * 1e3:.2f} of {length * 1e3:.2f} mm from its start",
                        k % COUNT, rot @ c0, rot @ f0))
            k += 1
    return out


def corner_cases(profile, r, n_dir=9):
    """(label, lifter, centre, expected force) for a ball at r - DELTA from each convex corner,
    in directions spanning the corner's exterior angle (face normal to face normal)."""
    faces, corners = lifter0(profile)
    out = []
    k = 0
    for name, (pt, f1, f2) in corners.items():
        a1 = math.atan2(faces[f1][2][1], faces[f1][2][0])
        a2 = math.atan2(faces[f2][2][1], faces[f2][2][0])
        span = (a2 - a1 + math.pi) % (2 * math.pi) - math.pi  # the short way: the exterior angle
        assert 0 < abs(span) < math.pi
        for a in a1 + span * np.linspace(0, 1, n_dir):
            u = np.array([math.cos(a), math.sin(a)])
            c0 = pt + (r - DELTA) * u
            rot = _rot(k % COUNT)
            out.append((f"{name} corner, direction {math.degrees(a - a1):.1f} deg from the {f1} face normal",
                        k % COUNT, rot @ c0, rot @ (KN * DELTA * u + shell_force(c0, r))))
            k += 1
    return out


def _check(sc, cases, d):
    bad, worst = [], 0.0
    for label, lifter, c, f_exp in cases:
        f = kernel_force(sc, c, d)
        err = float(np.linalg.norm(f - f_exp)) / (KN * DELTA)
        worst = max(worst, err)
        if err > TOL:
            bad.append(f"  d={d * 1e3:.0f} mm lifter {lifter} {label}: |F|/(k delta) = "
                       f"{np.linalg.norm(f) / (KN * DELTA):.3f} (want {np.linalg.norm(f_exp) / (KN * DELTA):.3f}), "
                       f"|F - F_want|/(k delta) = {err:.3f}")
    return bad, worst


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_face_push_is_k_delta_along_the_whole_face(profile):
    """Pressed DELTA into any face at any point, also near a top corner: k_n delta along the
    face normal (no extra corner contact), plus the shell's push where the ball is also in the
    concave corner at the face's foot."""
    sc = _scene(profile)
    bad = []
    for d in DIAMETERS:
        cases = face_cases(profile, d / 2)
        assert len(cases) >= 40
        bad += _check(sc, cases, d)[0]
    assert not bad, f"{len(bad)} face points push wrong:\n" + "\n".join(bad)


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_corner_push_is_k_delta_from_the_corner(profile):
    """A ball at r - DELTA from a convex corner, anywhere in the corner's exterior angle (its
    edges included, where face and corner meet): k_n delta from the corner toward the centre."""
    sc = _scene(profile)
    bad = []
    for d in DIAMETERS:
        bad += _check(sc, corner_cases(profile, d / 2), d)[0]
    assert not bad, f"{len(bad)} corner points push wrong:\n" + "\n".join(bad)


def _on_shell_at(gap, lo, hi):
    """Polar angle (from 12 o'clock, toward +x) in [lo, hi] where gap(angle) = 0 (bisection)."""
    assert gap(lo) < 0 < gap(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(mid) < 0 else (lo, mid)
    return lo


def _at(rho, phi):
    return rho * np.array([math.sin(phi), math.cos(phi)])


def foot_cases(profile, r):
    """(label, lifter, centre, expected force) at the lifter's feet and on the shell."""
    faces, corners = lifter0(profile)
    rho = R - r + DELTA  # pressed DELTA into the shell
    out = []
    for name in ("leading", "trailing"):
        p, q, n = faces[name]
        p, q = (p, q) if name == "leading" else (q, p)  # p: the foot, q: the top corner
        length = float(np.linalg.norm(q - p))
        away = 0.3 if n[0] > 0 else -0.3  # polar angles away from the lifter

        def gap(phi, clear):  # distance from the face's line minus (r + clear)
            return (_at(rho, phi) - p) @ n - (r + clear)

        phi_foot = math.atan2(p[0], p[1])
        # in the concave corner: DELTA into the shell and DELTA into the face
        c = _at(rho, _on_shell_at(lambda a: away * gap(a, -DELTA), *sorted((phi_foot, phi_foot + away))))
        t = (c - p) @ (q - p) / length**2
        if 0 < t < 1:
            out.append((f"{name} foot, into shell and face", 0, c, KN * DELTA * (n - c / np.linalg.norm(c))))
        # on the shell 0.5 mm clear of the face: the shell alone
        c = _at(rho, _on_shell_at(lambda a: away * gap(a, 0.5e-3), *sorted((phi_foot, phi_foot + away))))
        out.append((f"beside the {name} foot, shell only", 0, c, -KN * DELTA * c / np.linalg.norm(c)))
    # DELTA into the shell and DELTA onto a top corner (a ball as tall as the lifter), where the
    # centre is in the corner's region: shell and corner both push
    for name, (pt, f1, f2) in corners.items():
        if np.linalg.norm(pt) + r - DELTA <= rho:
            continue
        away = 0.3 if name == "leading" else -0.3
        phi_pt = math.atan2(pt[0], pt[1])
        c = _at(rho, _on_shell_at(lambda a: away * (np.linalg.norm(_at(rho, a) - pt) - (r - DELTA)),
                                  *sorted((phi_pt, phi_pt + away))))
        u = (c - pt) / np.linalg.norm(c - pt)
        others = [f[0] if np.array_equal(f[1], pt) else f[1] for f in (faces[f1], faces[f2])]  # far ends
        if all((c - pt) @ (o - pt) < 0 for o in others):  # projects beyond pt on both faces
            out.append((f"{name} corner and shell", 0, c, KN * DELTA * (u - c / np.linalg.norm(c))))
    half = math.pi / COUNT  # midway between lifters 0 and 1
    c = _at(rho, -half)
    out.append(("shell midway between lifters", 0, c, -KN * DELTA * c / np.linalg.norm(c)))
    return out


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_foot_is_a_concave_corner_and_shell_pushes_once(profile):
    """A ball pressed DELTA into both the shell and a face at a lifter foot: both push (two
    contacts, k_n delta each; likewise shell and top corner for a ball as tall as the lifter).
    A ball pressed DELTA into the shell beside a foot, clear of the face, or midway between
    lifters: the shell alone pushes, k_n delta radially."""
    sc = _scene(profile)
    bad, n_two = [], 0
    for d in DIAMETERS:
        cases = foot_cases(profile, d / 2)
        n_two += sum("shell only" not in c[0] and "midway" not in c[0] for c in cases)
        bad += _check(sc, cases, d)[0]
    assert n_two >= 2  # the 10 mm ball sits in both foot corners of every profile
    assert not bad, "\n".join(bad)


# ----------------------------------------------------------------------------- events
def _push(sc, centre, direction, speed):
    """Push a ball of the scene's size from ``centre`` at ``speed`` along ``direction``; step
    until well after it bounced; returns (events, ball mass, velocity after)."""
    d = sc.media.diameter
    v0 = speed * np.asarray(direction)
    sim = Simulation(sc, positions=[[centre[0], centre[1], 0.0]], velocities=[[v0[0], v0[1], 0.0]],
                     overlaps="allow", threads=1)
    m = sphere_mass(d)
    t_c = math.pi * math.sqrt(m / KN)  # undamped contact time, longer than the damped one
    sim.step(int((GAP / speed + 3 * t_c) / sim.dt))
    return sim.take_events(close_open=True), m, sim.state_numpy()[1][0, :2]


GAP = 0.2e-3  # the ball starts this far from the liner [m]


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_one_event_per_touch_near_a_corner(profile):
    """A 10 mm ball pushed straight onto a face 0.2 mm from a top corner (so during the impact it
    overlaps the corner too), or straight at a corner: one ball-lifter impact event, impact
    energy 1/2 m v^2, and the ball bounces back."""
    d, speed, end = 0.010, 1.0, 0.2e-3
    r = d / 2
    sc = _scene(profile, d)
    faces, corners = lifter0(profile)
    # the peak overlap delta is 0.5 to 1 x v sqrt(m / k) ~ 0.1 mm: the corner, ``end`` from the face
    # point, lies within sqrt(2 r delta) of it, so the ball overlaps the corner too
    assert 0.5 * speed * math.sqrt(sphere_mass(d) / KN) > end**2 / (2 * r)
    tops = [c[0] for c in corners.values()]
    shots = []
    for name, (p, q, n) in faces.items():
        for corner, other, which in ((p, q, "start"), (q, p, "end")):
            if any(np.array_equal(corner, c) for c in tops):  # an end at a top corner, not a foot
                at = corner + end * (other - corner) / np.linalg.norm(other - corner)
                shots.append((f"{name} face {end * 1e3:.1f} mm from its {which}", at + (r + GAP) * n, -n))
    for name, (pt, f1, f2) in corners.items():
        u = faces[f1][2] + faces[f2][2]
        u /= np.linalg.norm(u)
        shots.append((f"{name} corner", pt + (r + GAP) * u, -u))
    assert len(shots) == 6
    bad = []
    for label, c, direction in shots:
        ev, m, v1 = _push(sc, c, direction, speed)
        assert v1 @ direction < 0, label  # it bounced
        assert np.all(ev["kind"] == KIND_BALL_LIFTER), label
        if len(ev) != 1:
            bad.append(f"  {label}: {len(ev)} events, impact energies {ev['e_imp'].tolist()} J")
            continue
        assert ev["e_imp"][0] == pytest.approx(0.5 * m * speed**2, rel=1e-3), label
    assert not bad, "one touch, more than one event:\n" + "\n".join(bad)


def test_state_carries_the_liner_rotation_of_its_step():
    """The step kernel reads each world's (cos, sin) of the liner angle from the State (written
    for the next step by the world's first ball): after steps, a set speed and a set angle it
    is the cosine and sine of the angle the host keeps (``liner_angle``), world by world."""
    from warpmill.engine import Simulation

    scenes = [scene("2d", **{"mill.speed_percent_critical": f, "media.diameter": 0.03}) for f in (50, 90)]
    sim = Simulation(scenes, overlaps="allow")

    def check():
        cs = sim.state.liner_cs.numpy()
        theta = sim.liner_angle()
        np.testing.assert_allclose(cs[:, 0], np.cos(theta), rtol=0, atol=2e-6)
        np.testing.assert_allclose(cs[:, 1], np.sin(theta), rtol=0, atol=2e-6)

    check()
    sim.set_omega([s.omega() for s in scenes])
    sim.step(7)
    assert abs(sim.liner_angle()[1]) > 7 * 1e-5  # each step turns the liner by more than the tolerance
    check()
    sim.set_liner_angle([1.0, -2.5])
    check()
    sim.step(3001)
    check()
    sim.set_omega([-3.0, 11.0])
    sim.step(5)
    check()


def test_contact_that_ends_far_from_the_liner_frees_its_slot():
    """A ball touching the plain shell and flying inward leaves the liner's reach in one step
    (the step kernel then skips the liner's contact tests for it, ``kernels/step.near_liner``):
    its liner slot must still be freed and its impact event closed at that step."""
    d, delta, speed = 0.030, 1.0e-5, 2.0
    r = d / 2
    sc = scene("2d", **{"mill.gravity": 0.0, "mill.speed_percent_critical": 0.0, "liner.kind": "plain",
                        "media.diameter": d, "materials.ball_liner.kn": KN, "run.events": True})
    rho = R - r + delta  # pressed delta into the shell at 6 o'clock, moving up at ``speed``
    sim = Simulation(sc, positions=[[0.0, -rho, 0.0]], velocities=[[0.0, speed, 0.0]], overlaps="allow",
                     threads=1)
    assert speed * sim.dt > 2 * delta  # one step takes it out of the shell's reach (R - r)
    sim.step(1)
    assert (sim.walls.wall_id.numpy()[0] >= 0).sum() == 1  # the touch holds a slot
    sim.step(1)
    assert sim.state_numpy()[0][0, 1] > -(R - r)
    assert np.all(sim.walls.wall_id.numpy()[0] < 0)  # freed
    ev = sim.take_events()  # closed (not still open)
    assert len(ev) == 1 and ev["kind"][0] == KIND_BALL_SHELL and ev["t1"][0] > ev["t0"][0] >= 0
