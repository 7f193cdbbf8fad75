"""Load analysis on synthetic charges whose answers are known by construction (no simulation).

Frame: x right, y up, seen from +z; a "cw" mill carries the charge up the left side.
phi below is the study angle atan2(-x, y) [deg] (12 o'clock 0, 9 o'clock 90) of the cw mill.
"""

import math

import numpy as np
import pytest

from warpmill.analysis import angles as A
from warpmill.analysis import load as L

R = 0.2  # shell radius [m], plain shell (inner radius = R)
RB = 0.005  # ball radius [m]
RC = R - RB  # circle of the ball centres touching the shell
D = 2 * RB
G = 9.81
W = 5.0  # liner angular speed [rad/s]


def pt(phi, rho):
    p = np.radians(phi)
    return np.stack([-rho * np.sin(p), rho * np.cos(p)], axis=-1)


def cw_velocity(xy, w=W):
    """Solid-body clockwise rotation at |omega| = w: v = w (y, -x)."""
    return w * np.stack([xy[..., 1], -xy[..., 0]], axis=-1)


def to3(a):
    return np.concatenate([a, np.zeros(a.shape[:-1] + (1,))], axis=-1)


def segment_charge(toe, shoulder, n=4000, frames=8, seed=1, packed=False):
    """Centres filling the part of the centre disc (radius RC) below the chord from the toe
    point to the shoulder point; on the rising side (x < 0) they move with the liner
    (solid-body cw rotation), on the falling side they are still.

    packed=False: n uniform random points per frame (overlapping, Poisson-noisy);
    packed=True: a hexagonal packing of touching balls (spacing d), turned and shifted at
    random each frame, jittered by d/20; balls over the smallest frame's count are dropped."""
    rng = np.random.default_rng(seed)
    a, b = pt(toe, RC), pt(shoulder, RC)
    nrm = np.array([b[1] - a[1], a[0] - b[0]])  # normal of the chord
    bottom = np.array([0.0, -RC])
    if np.dot(bottom - a, nrm) < 0:
        nrm = -nrm
    inside = lambda p: (np.hypot(p[:, 0], p[:, 1]) <= RC) & ((p - a) @ nrm > 0)
    if packed:
        k = int(2 * RC / D) + 3
        i, j = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
        lat = np.stack([i.ravel() + 0.5 * j.ravel(), j.ravel() * math.sqrt(3) / 2], 1) * D
        sets = []
        for _ in range(frames):
            c, s_ = np.cos(q := rng.uniform(0, np.pi)), np.sin(q)
            p = lat @ np.array([[c, s_], [-s_, c]]) + rng.uniform(0, D, 2) + rng.normal(0, D / 20, lat.shape)
            sets.append(rng.permutation(p[inside(p)]))
        n = min(len(p) for p in sets)
        x = np.stack([p[:n] for p in sets])
    else:
        xs = []
        while sum(len(x) for x in xs) < n * frames:
            p = rng.uniform(-RC, RC, (20000, 2))
            xs.append(p[inside(p)])
        x = np.concatenate(xs)[: n * frames].reshape(frames, n, 2)
    v = np.where(x[..., :1] < 0, cw_velocity(x), 0.0)
    return to3(x), to3(v)


# ----------------------------------------------------------------------------- conventions
def test_angle_conventions():
    assert A.study_angle(0.0, 1.0) == 0.0  # 12 o'clock
    assert A.study_angle(-1.0, 0.0) == pytest.approx(90.0)  # 9 o'clock
    assert A.study_angle(0.0, -1.0) == pytest.approx(180.0)
    assert A.study_angle(1.0, 0.0) == pytest.approx(270.0)  # 3 o'clock
    assert A.convert(60.0, "cw") == 60.0 and A.convert(60.0, "ccw") == 300.0
    assert A.convert(A.convert(37.0, "ccw"), "ccw") == pytest.approx(37.0)
    m, s = A.circ_mean_std([359.0, 1.0])  # wraps through 0
    assert min(m, 360 - m) == pytest.approx(0.0, abs=1e-9) and s == pytest.approx(math.sqrt(2.0))


# ----------------------------------------------------------------------------- 1. PDP
def test_pdp_single_fixed_ball_is_one_cell_of_one():
    x = np.tile([[0.0123, -0.0871, 0.0]], (10, 1, 1))
    h, xe, ye = L.position_density(x, R, ball_radius=RB)
    assert xe[1] - xe[0] == pytest.approx(RB / 2)  # default cell d/4
    assert h.sum() == pytest.approx(1.0) and h.max() == 1.0 and np.count_nonzero(h) == 1
    i, j = np.unravel_index(np.argmax(h), h.shape)
    assert xe[i] <= 0.0123 < xe[i + 1] and ye[j] <= -0.0871 < ye[j + 1]


def test_pdp_is_fraction_of_frames_occupied():
    x = np.zeros((4, 1, 3))
    x[::2, 0, 0] = 0.05  # half of the frames here, half at the centre
    h, _, _ = L.position_density(x, R, cell=0.002)
    assert sorted(h[h > 0]) == [0.5, 0.5]


# ----------------------------------------------------------------------------- 2. paths, stills
def test_particle_paths_and_still():
    x = np.random.default_rng(0).normal(size=(6, 3, 3))
    paths = L.particle_paths(x, slice(1, 5), balls=[0, 2])
    assert len(paths) == 2 and paths[1].shape == (4, 2)
    np.testing.assert_array_equal(paths[1], x[1:5, 2, :2])
    xy = pt(np.array([30.0, 150.0]), RC)
    s = L.dem_frame(to3(xy), RB, to3(cw_velocity(xy)), mill_radius=R, omega=W, direction="cw")
    np.testing.assert_allclose(s["tangential_ratio"], 1.0)
    np.testing.assert_allclose(s["theta_deg"], [30.0, 150.0])


# ----------------------------------------------------------------------------- 3, 4. toe, shoulder, repose
TOE, SHOULDER = 225.0, 60.0


def test_segment_charge_toe_shoulder_and_chord():
    x, v = segment_charge(TOE, SHOULDER, packed=True)
    st = L.shoulder_toe(x, v, RB, R, None, W, "cw")
    # Tolerance 1 deg: the chord cuts the 1 d wide centre annulus obliquely, so the annulus is
    # fully inside the segment only 1 d / (RC tan(82.5 deg)) = 0.4 deg from the ends and its
    # half-occupancy sits ~0.2 deg inside; arcs are quantised to 0.5 deg bins; the packing puts
    # the last ball anywhere within a ball's angular radius (1.5 deg) of the chord's end in
    # a frame, which 8 random frames average down to ~0.5 deg.
    assert st["toe_deg"] == pytest.approx(TOE, abs=1.0)
    assert st["shoulder_deg"] == pytest.approx(SHOULDER, abs=1.0)
    assert st["toe_rot_deg"] == st["toe_deg"]  # cw: both conventions agree
    # single frames: the last ball's position scatters by up to a ball's angular radius (1.5 deg)
    assert st["toe_std_deg"] < 2.0 and st["shoulder_std_deg"] < 2.0
    assert len(st["toe_per_group"]) == 8
    rep = L.dynamic_angle_of_repose(x, RB, R, st["toe_deg"], st["shoulder_deg"], "cw")
    a, b = pt(TOE, 1.0), pt(SHOULDER, 1.0)
    chord = math.degrees(math.atan2(b[1] - a[1], a[0] - b[0]))
    assert chord == pytest.approx(180 - (TOE + SHOULDER) / 2)  # the documented formula: 37.5
    assert rep["chord_deg"] == pytest.approx(chord, abs=1.0)  # mean of the two 1 deg errors
    # the free surface is the chord itself; 2 deg: ~12 columns of noisy half-density heights
    assert rep["surface_deg"] == pytest.approx(chord, abs=2.0)


def test_noisy_random_charge_still_gives_toe_and_shoulder():
    # 32000 overlapping random centres: single frames have Poisson dips in the annulus, the
    # profile accumulated over the 8 frames does not; tolerance as in the packed case
    x, v = segment_charge(TOE, SHOULDER, packed=False)
    st = L.shoulder_toe(x, v, RB, R, None, W, "cw", revolution=np.zeros(len(x)))
    assert st["toe_deg"] == pytest.approx(TOE, abs=1.0)
    assert st["shoulder_deg"] == pytest.approx(SHOULDER, abs=1.0)
    assert st["n_groups"] == 1 and math.isnan(st["toe_std_deg"])  # one revolution: no spread


def test_chord_formula_exact():
    rep = L.dynamic_angle_of_repose(np.zeros((1, 1, 3)), RB, R, 225.0, 60.0, "cw", min_columns=100)
    assert rep["chord_deg"] == pytest.approx(37.5, abs=1e-9)
    rep = L.dynamic_angle_of_repose(np.zeros((1, 1, 3)), RB, R, 200.0, 160.0, "cw", min_columns=100)
    assert rep["chord_deg"] == pytest.approx(0.0, abs=1e-9)  # symmetric about 6 o'clock: level


def test_flat_inclined_surface_gives_its_slope():
    slope = 35.0
    rng = np.random.default_rng(3)
    y0 = -0.03
    t = math.tan(math.radians(slope))
    p = rng.uniform(-RC, RC, (400000, 2))
    p = p[(np.hypot(p[:, 0], p[:, 1]) <= RC) & (p[:, 1] <= y0 - t * p[:, 0])][:60000]
    x = to3(p.reshape(20, 3000, 2))
    # toe and shoulder where the line meets the centre circle
    xx = np.roots([1 + t * t, -2 * t * y0, y0 * y0 - RC * RC])
    ends = A.study_angle(xx, y0 - t * xx)
    toe, sh = max(ends), min(ends)
    rep = L.dynamic_angle_of_repose(x, RB, R, toe, sh, "cw")
    # 1 deg: 60000 centres, columns one diameter wide over ~0.11 m (the middle third): the
    # half-density heights scatter ~d/10 each, the fitted slope ~0.5 deg.
    assert rep["surface_deg"] == pytest.approx(slope, abs=1.0)
    assert rep["chord_deg"] == pytest.approx(slope, abs=1e-6)  # the chord is the surface here
    xs, ys = rep["surface_points_x"], rep["surface_points_y"]
    np.testing.assert_allclose(ys, y0 - t * xs, atol=0.3 * D)


# ----------------------------------------------------------------------------- 5. regimes
def ring(n_balls=60, revs=1.25, dt=0.02, w=W):
    t = np.arange(0.0, revs * 2 * math.pi / w, dt)
    phi0 = np.arange(n_balls) * 360.0 / n_balls
    phi = phi0[None, :] - np.degrees(w * t)[:, None]  # cw: the study angle decreases
    x = pt(phi % 360.0, RC)
    return t, to3(x), to3(cw_velocity(x, w))


def test_corotating_ring_is_all_centrifuging():
    t, x, v = ring()
    reg = L.regime_fractions(x, v, RB, R, W, "cw", time=t)
    assert reg["centrifuging"] == 1.0 and reg["cataracting"] == 0.0
    # the same ring seen for less than a revolution: going round cannot be established
    short = t < 0.9 * 2 * math.pi / W
    reg = L.regime_fractions(x[short], v[short], RB, R, W, "cw", time=t[short])
    assert reg["centrifuging"] == 0.0 and reg["en_masse"] == 1.0
    # inner layers ride on the outer one and rattle: they go round all the same
    t, x2, v2 = ring(n_balls=40, revs=1.25)
    x2 *= (RC - 2 * D) / RC
    v2 *= (RC - 2 * D) / RC * (1 + 0.3 * np.sin(np.arange(len(t)))[:, None, None])  # +-30 % speed jitter
    reg = L.regime_fractions(np.concatenate([x, x2], 1), np.concatenate([v, v2], 1), RB, R, W, "cw", time=t)
    assert reg["centrifuging"] == 1.0


def test_circulating_ball_is_not_centrifuging():
    # once round the axis per revolution, but on a circle off the axis (radius 0.1 m about
    # (0.05, 0)): its distance from the axis swings by 0.1 m >> d, like a ball that is carried
    # up and cataracts over the axis
    t = np.arange(0.0, 2.5 * 2 * math.pi / W, 0.02)
    a = -W * t
    x = np.stack([0.05 + 0.1 * np.cos(a), 0.1 * np.sin(a)], -1)[:, None, :]
    v = np.stack([-0.1 * W * np.sin(a) * -1, 0.1 * W * np.cos(a) * -1], -1)[:, None, :]
    reg = L.regime_fractions(to3(x), to3(v), RB, R, W, "cw", time=t)
    assert reg["centrifuging"] == 0.0
    st = L.shoulder_toe(x, v, RB, R, None, W, "cw", time=t)
    assert math.isnan(st["shoulder_deg"]) and math.isnan(st["toe_deg"])  # no edge on a full ring


def test_half_revolution_on_the_liner_is_not_centrifuging():
    t, x, v = ring(n_balls=10, revs=1.25)
    half = t > 0.5 * 2 * math.pi / W
    last = np.flatnonzero(~half)[-1]
    x[half] = x[last]  # the balls stop (e.g. slid off) after half a revolution
    v[half] = 0.0
    reg = L.regime_fractions(x, v, RB, R, W, "cw", time=t)
    assert reg["centrifuging"] == 0.0
    assert reg["en_masse"] == pytest.approx((~half).mean())  # with the liner, off it afterwards
    assert reg["cascading"] == pytest.approx(half.mean())


def parabolas(release=(30.0, 38.0, 46.0, 55.0), dt=0.01, direction="cw"):
    """Balls ride the liner, leave it at ``release`` (phi) with its velocity, fly a parabola and
    stop on the shell where the parabola meets the annulus (rho = R - 1.5 d). Returns frames and
    the exact landing angles (dense time sampling of each parabola)."""
    w = 0.65 * math.sqrt(G / RC)  # g cos(phi) > w^2 RC for phi < 65 deg: the balls leave the shell
    r_ann = R - 1.5 * D
    t = np.arange(0.0, 1.0, dt)
    n = len(release)
    x = np.zeros((len(t), n, 2))
    v = np.zeros_like(x)
    landing, flying = [], np.zeros((len(t), n), bool)
    g = np.array([0.0, -G])
    for i, phr in enumerate(release):
        t_rel = 0.1 + 0.013 * i  # between frames
        ride = t < t_rel
        ph = phr + np.degrees(w * (t_rel - t[ride]))
        x[ride, i] = pt(ph, RC)
        v[ride, i] = cw_velocity(x[ride, i], w)
        x0, v0 = pt(phr, RC), cw_velocity(pt(phr, RC), w)
        tau = np.arange(0.0, 1.0, 1e-6)
        path = x0 + v0 * tau[:, None] + 0.5 * g * tau[:, None] ** 2
        rho = np.hypot(path[:, 0], path[:, 1])
        inside = np.flatnonzero(rho < r_ann)
        k = inside[0] + np.flatnonzero(rho[inside[0]:] >= r_ann)[0]  # first return to the annulus
        assert rho[1:k].max() < RC  # a true flight: never outside the shell before landing
        t_land = t_rel + tau[k]
        landing.append(A.study_angle(*path[k]))
        fl = (t >= t_rel) & (t < t_land)
        tt = (t[fl] - t_rel)[:, None]
        x[fl, i] = x0 + v0 * tt + 0.5 * g * tt * tt
        v[fl, i] = v0 + g * tt
        flying[:, i] = fl
        after = t >= t_land
        x[after, i] = pt(landing[-1], RC)  # stopped on the shell
    s = A.sense(direction)
    x[..., 0] *= s
    v[..., 0] *= s
    return t, to3(x), to3(v), np.array(landing), flying, w


def test_ballistic_parabolas_are_cataracting_and_give_the_impact_toe():
    t, x, v, landing, flying, w = parabolas()
    reg = L.regime_fractions(x, v, RB, R, w, "cw", time=t)
    lab = reg["labels"]
    inner = flying & np.roll(flying, 1, 0) & np.roll(flying, -1, 0)  # frames with flight on both sides
    assert inner.sum() > 40
    assert np.all(lab[inner] == L.CATARACTING)
    assert np.all(lab[~flying] != L.CATARACTING)  # riding or resting balls are not in flight
    st = L.shoulder_toe(x, v, RB, R, None, w, "cw", time=t)
    assert st["n_impacts"] == len(landing)
    # the parabola from the last flight frame is solved to 1e-15 s: exact up to float rounding
    np.testing.assert_allclose(np.sort(st["impacts_deg"]), np.sort(landing), atol=1e-3)
    assert st["impact_toe_deg"] == pytest.approx(A.circ_mean_std(landing)[0], abs=1e-3)
    assert 180.0 < st["impact_toe_deg"] < 270.0  # they land on the falling side


def test_pure_free_flight_is_all_cataracting():
    t = np.arange(0.0, 0.1, 0.01)[:, None, None]
    x0, v0 = np.array([[-0.05, 0.1], [0.03, 0.0]]), np.array([[1.0, 0.5], [-0.3, 1.0]])
    x = x0 + v0 * t + 0.5 * np.array([0.0, -G]) * t * t
    v = v0 + np.array([0.0, -G]) * t
    reg = L.regime_fractions(to3(x), to3(v), RB, R, W, "cw", time=t[:, 0, 0])
    assert reg["cataracting"] == 1.0


# ----------------------------------------------------------------------------- mirror
def mirror(a):
    b = np.array(a, copy=True)
    b[..., 0] *= -1
    return b


def test_ccw_mirror_gives_the_same_rotation_sense_angles():
    x, v = segment_charge(TOE, SHOULDER, frames=4, packed=True)
    cw = L.shoulder_toe(x, v, RB, R, None, W, "cw")
    ccw = L.shoulder_toe(mirror(x), mirror(v), RB, R, None, W, "ccw")
    for k in ("toe", "shoulder"):
        assert ccw[k + "_rot_deg"] == pytest.approx(cw[k + "_rot_deg"], abs=1e-9)
        assert ccw[k + "_deg"] == pytest.approx(360.0 - cw[k + "_deg"], abs=1e-9)  # charge rises on the right
        assert ccw[k + "_std_deg"] == pytest.approx(cw[k + "_std_deg"], abs=1e-9)
    assert 270.0 < ccw["shoulder_deg"] < 360.0 and 90.0 < ccw["toe_deg"] < 180.0
    r_cw = L.dynamic_angle_of_repose(x, RB, R, cw["toe_deg"], cw["shoulder_deg"], "cw")
    r_ccw = L.dynamic_angle_of_repose(mirror(x), RB, R, ccw["toe_deg"], ccw["shoulder_deg"], "ccw")
    assert r_ccw["chord_deg"] == pytest.approx(r_cw["chord_deg"], abs=1e-9) and r_cw["chord_deg"] > 0
    assert r_ccw["surface_deg"] == pytest.approx(r_cw["surface_deg"], abs=1e-9) and r_cw["surface_deg"] > 0
    np.testing.assert_allclose(r_ccw["surface_points_x"], -r_cw["surface_points_x"])
    t, xp, vp, landing, _, w = parabolas(direction="ccw")
    st = L.shoulder_toe(xp, vp, RB, R, None, w, "ccw", time=t)
    assert st["impact_toe_rot_deg"] == pytest.approx(A.circ_mean_std(landing)[0], abs=1e-3)
    reg_ccw = L.regime_fractions(xp, vp, RB, R, w, "ccw", time=t)
    reg_cw = L.regime_fractions(mirror(xp), mirror(vp), RB, R, w, "cw", time=t)
    np.testing.assert_array_equal(reg_ccw["labels"], reg_cw["labels"])


# ----------------------------------------------------------------------------- a whole run
def test_analyse_run_on_a_synthetic_run():
    settle, dt_f = 0.3, 0.02
    period = 2 * math.pi / W
    t = np.arange(0.0, settle + 4.0 * period, dt_f)
    x, v = segment_charge(TOE, SHOULDER, frames=len(t), seed=5, packed=True)
    n = x.shape[1]
    run = {
        "scene": {"mill.radius": R, "mill.direction": "cw", "time.settle": settle, "mill.speed_rpm": "None",
                  "liner.kind": "plain", "time.revolutions": 4.0, "mill.gravity": G},
        "model": {"radii": np.full(2 * n, RB), "ball_world": np.repeat([0, 1], n)},
        "frames": {"time": t, "liner_angle": np.stack([-W * np.clip(t - settle, 0, None)] * 2, 1),
                   "positions": np.concatenate([x, x + 5.0], 1).astype(np.float32),
                   "velocities": np.concatenate([v, v], 1).astype(np.float32)},
    }
    res = L.analyse_run(run, world=0, start_rev=2)
    assert res["omega_rad_s"] == pytest.approx(-W, rel=1e-6) and res["direction"] == "cw"
    rev = (t[res["frames"]] - settle) / period
    assert rev.min() >= 2 - 1e-9 and rev.max() < 4 and res["n_frames"] == np.sum((rev >= 2) & (rev < 4))
    st = res["shoulder_toe"]
    assert st["toe_deg"] == pytest.approx(TOE, abs=1.0) and st["shoulder_deg"] == pytest.approx(SHOULDER, abs=1.0)
    assert st["n_groups"] == 2 and len(st["toe_per_group"]) == 2
    assert res["repose"]["chord_deg"] == pytest.approx(37.5, abs=1.0)
    assert res["regimes"]["centrifuging"] == 0.0
    assert res["position_density"]["H"].sum() == pytest.approx(n, rel=1e-6)  # n centres per frame
    assert len(res["paths"]["polylines"]) == 10
    with pytest.raises(ValueError, match="no frames"):
        L.analyse_run(run, start_rev=5)
