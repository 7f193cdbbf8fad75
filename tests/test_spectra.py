"""Impact / dissipated energy spectra: on the collision events of a ball bouncing on a plain
shell, whose impacts are known from the physics (impact energy m g h at first touch, the
dissipation of the linear law under gravity), and on synthetic events whose answers are known
by construction."""

import math

import numpy as np
import pytest

from helpers import bouncing_ball, scene, sphere_mass
from warpmill.engine import Simulation
from warpmill.schema import (EVENT_DTYPE, KIND_BALL_BALL, KIND_BALL_ENDWALL, KIND_BALL_LIFTER, KIND_BALL_SHELL,
                             KIND_NAMES)

from warpmill.analysis.spectra import (
    GROUPS,
    class_index,
    classes_from_data,
    energy_classes,
    highest_impact_energy,
    highest_impact_ratio,
    spectra_by_group,
    spectrum,
    window_weights,
)

def events(kind, t0, t1, e_imp, dn=None, dt=None, world=0):
    n = len(np.atleast_1d(t0))
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["kind"], ev["world"], ev["t0"], ev["t1"], ev["e_imp"] = kind, world, t0, t1, e_imp
    ev["dn"] = 0.0 if dn is None else dn
    ev["dt"] = 0.0 if dt is None else dt
    return ev


def test_energy_classes_per_decade():
    e = energy_classes(2e-4, 0.3, per_decade=5)
    assert e[0] == pytest.approx(1e-4, rel=1e-15) and e[-1] == pytest.approx(1.0, rel=1e-15)
    assert len(e) == 4 * 5 + 1  # 4 decades
    np.testing.assert_allclose(np.diff(np.log10(e)), 0.2, rtol=1e-12)
    # whole decades are edges, every 5th
    np.testing.assert_allclose(e[::5], [1e-4, 1e-3, 1e-2, 1e-1, 1.0], rtol=1e-15)
    assert len(energy_classes(1e-3, 1e-2, per_decade=10)) == 11
    assert len(energy_classes(0.5, 0.6, per_decade=3)) == 4  # at least one decade
    # default from data: floor decade of the smallest positive, decade above the largest
    d = classes_from_data(np.array([0.0, -1.0, 3e-5, 1e-2]), per_decade=2)
    np.testing.assert_allclose(d, 10.0 ** (np.arange(-10, -1) / 2), rtol=1e-15)  # 1e-5 .. 1e-1
    assert d[-1] > 1e-2  # exact power of ten lands in a regular class, not the top class
    assert class_index([1e-2], d)[0] == 7  # [1e-2, 10**-1.5): regular class 7 of 8
    with pytest.raises(ValueError):
        energy_classes(0.0, 1.0)


def test_uniform_energies_in_known_classes():
    """100 events at 1.5e-3 J, 30 at 2e-2 J, 5 at 0.5 J in T = 2 s (1 class per decade)."""
    T = 2.0
    e = np.r_[np.full(100, 1.5e-3), np.full(30, 2e-2), np.full(5, 0.5)]
    t0 = np.linspace(0.1, 1.9, len(e))
    ev = events(KIND_BALL_BALL, t0, t0 + 1e-4, e)
    edges = energy_classes(1e-3, 1.0, per_decade=1)  # 1e-3, 1e-2, 1e-1, 1
    s = spectrum(ev, (0.0, T), "impact", edges=edges)
    # arrays: bottom, [1e-3,1e-2), [1e-2,1e-1), [1e-1,1), top
    np.testing.assert_array_equal(s["counts"], [0, 100, 30, 5, 0])
    np.testing.assert_array_equal(s["f"], np.array([0, 100, 30, 5, 0]) / T)
    np.testing.assert_allclose(s["I"][1:4], [1.5e-3, 2e-2, 0.5], rtol=1e-14)
    d = np.array([0, 100 * 1.5e-3, 30 * 2e-2, 5 * 0.5, 0]) / T
    np.testing.assert_allclose(s["d"], d, rtol=1e-14)
    np.testing.assert_allclose(s["D"], np.cumsum(d), rtol=1e-14)
    assert s["D"][-1] == pytest.approx(s["total"]["power"], rel=1e-14)
    assert s["total"]["rate"] == 135 / T
    np.testing.assert_allclose(s["centre"][1:4], [10 ** -2.5, 10 ** -1.5, 10 ** -0.5], rtol=1e-14)
    assert np.isnan(s["centre"][0]) and np.isnan(s["centre"][-1])
    # class energy of the empty classes: 0 for the bottom class, the last edge for the top class
    assert s["I"][0] == 0.0 and s["I"][-1] == 1.0
    # the window rule: half of the events (by t0) are in [0, 1)
    h = spectrum(ev, (0.0, 1.0), "impact", edges=edges)
    assert h["total"]["count"] == np.sum(t0 < 1.0)
    # the default classes cover the data without a top class
    s2 = spectrum(ev, (0.0, T), "impact")
    assert s2["counts"][-1] == 0 and s2["counts"].sum() == 135
    # a read_run-like dict of columns gives the same
    cols = {k: ev[k] for k in EVENT_DTYPE.names}
    np.testing.assert_array_equal(spectrum(cols, (0.0, T), edges=edges)["f"], s["f"])
    np.testing.assert_array_equal(spectrum({"events": cols}, (0.0, T), edges=edges)["f"], s["f"])


def test_dissipated_sum_equals_total_when_window_covers_everything():
    rng = np.random.default_rng(1)
    n = 2000
    t0 = rng.uniform(0.0, 3.0, n)
    t1 = t0 + rng.exponential(0.05, n)  # some long contacts
    dn = rng.lognormal(-8, 2, n)
    dt = np.where(rng.random(n) < 0.2, 0.0, rng.lognormal(-9, 2, n))  # frictionless ones: 0
    ev = events(rng.integers(0, len(KIND_NAMES), n), t0, t1, rng.lognormal(-6, 2, n), dn, dt)
    T = (0.0, t1.max() + 1e-9)
    dur = T[1] - T[0]
    for q, total in [("dissipated", dn + dt), ("dissipated_normal", dn), ("dissipated_tangential", dt)]:
        s = spectrum(ev, T, q)
        assert s["clip_to_window"]
        assert s["d"].sum() == pytest.approx(total.sum() / dur, rel=1e-12)
        assert s["D"][-1] == pytest.approx(total.sum() / dur, rel=1e-12)
        assert s["counts"].sum() == n
    st = spectrum(ev, T, "dissipated_tangential")
    assert st["counts"][0] >= np.sum(dt == 0)  # zero-dissipation events in the bottom class
    # classing the dissipation by impact energy also sums to the total
    sb = spectrum(ev, T, "dissipated", by="impact")
    assert sb["d"].sum() == pytest.approx((dn + dt).sum() / dur, rel=1e-12)
    # groups partition the events
    parts = sum(spectrum(ev, T, "dissipated", kinds=g)["total"]["power"] for g in ("ball-ball", "ball-liner"))
    assert parts == pytest.approx((dn + dt).sum() / dur, rel=1e-12)


def test_bottom_class_collects_zero_energy_events():
    e = np.array([0.0, 0.0, 0.0, 1e-3, 5e-3, 2e-2])
    t0 = np.linspace(0.0, 0.9, 6)
    ev = events(KIND_BALL_LIFTER, t0, t0 + 0.01, e, dn=e * 0.5, dt=np.zeros(6))
    s = spectrum(ev, (0.0, 1.0), "impact")
    assert s["counts"][0] == 3 and s["I"][0] == 0.0 and s["lower"][0] == -np.inf
    assert s["counts"].sum() == 6
    np.testing.assert_allclose(s["f"].sum(), 6.0)
    sd = spectrum(ev, (0.0, 1.0), "dissipated")
    assert sd["counts"][0] == 3
    assert sd["d"].sum() == pytest.approx(0.5 * e.sum(), rel=1e-14)
    # user classes above some energies: they go to the bottom class, sum still holds
    sc = spectrum(ev, (0.0, 1.0), "dissipated", edges=energy_classes(1e-2, 1.0))
    assert sc["counts"][0] == 6 - 1 and sc["d"].sum() == pytest.approx(0.5 * e.sum(), rel=1e-14)
    # and energies above the last edge go to the top class
    st = spectrum(ev, (0.0, 1.0), "impact", edges=energy_classes(1e-4, 1e-2))
    assert st["counts"][-1] == 1 and st["f"].sum() == 6.0


def test_proration_of_a_long_event_straddling_the_window_edge():
    # a resting contact from 0.5 s to 2.5 s dissipating 4 J; window [1, 2): half of it, 1 s
    ev = events(np.array([KIND_BALL_LIFTER, KIND_BALL_BALL]), np.array([0.5, 1.2]), np.array([2.5, 1.21]),
                np.array([1e-3, 0.1]), dn=np.array([3.0, 0.2]), dt=np.array([1.0, 0.0]))
    w = window_weights(ev["t0"], ev["t1"], (1.0, 2.0), clip=True)
    np.testing.assert_allclose(w, [0.5, 1.0])
    s = spectrum(ev, (1.0, 2.0), "dissipated")
    assert s["total"]["power"] == pytest.approx(0.5 * 4.0 + 0.2)
    assert s["total"]["weight"] == pytest.approx(1.5)
    k = class_index([4.0], s["edges"])[0]  # classed by the event's full energy
    assert s["weight"][k] == pytest.approx(0.5) and s["I"][k] == pytest.approx(4.0)
    assert s["f"][k] == pytest.approx(0.5 / 1.0) and s["d"][k] == pytest.approx(0.5 * 4.0 / 1.0)
    sn = spectrum(ev, (1.0, 2.0), "dissipated_normal")
    assert sn["total"]["power"] == pytest.approx(1.5 + 0.2)
    # without clipping: the t0 rule drops the event that started before the window
    s0 = spectrum(ev, (1.0, 2.0), "dissipated", clip_to_window=False)
    assert s0["total"]["power"] == pytest.approx(0.2)
    # the event started in [0, 1): it counts fully there without clipping, by 1/4 with it
    assert spectrum(ev, (0.0, 1.0), "dissipated", clip_to_window=False)["total"]["power"] == 4.0
    assert spectrum(ev, (0.0, 1.0), "dissipated")["total"]["power"] == pytest.approx(1.0)
    # consecutive windows add up to the whole
    parts = [spectrum(ev, (a, a + 0.5), "dissipated")["total"]["energy"] for a in np.arange(0.0, 3.0, 0.5)]
    assert sum(parts) == pytest.approx(4.2)
    with pytest.raises(ValueError):
        spectrum(ev, (1.0, 2.0), "impact", clip_to_window=True)


def test_group_selection_and_worlds():
    kinds = np.repeat([KIND_BALL_BALL, KIND_BALL_LIFTER, KIND_BALL_SHELL, KIND_BALL_ENDWALL], [3, 1, 2, 4])
    t0 = np.linspace(0.0, 0.9, 10)
    ev = events(kinds, t0, t0 + 0.01, np.full(10, 1e-2), world=np.array([0] * 5 + [1] * 5))
    win = (0.0, 1.0)
    expect = {"ball-ball": 3, "ball-liner": 7, "ball-lifter": 1, "ball-shell": 2, "ball-endwall": 4, "all": 10}
    for g, n in expect.items():
        s = spectrum(ev, win, kinds=g)
        assert s["total"]["count"] == n and s["group"] == g and s["kinds"] == GROUPS[g]
    assert spectrum(ev, win, kinds=[KIND_BALL_LIFTER, KIND_BALL_SHELL, KIND_BALL_ENDWALL])["group"] == "ball-liner"
    assert spectrum(ev, win, kinds=KIND_BALL_SHELL)["total"]["count"] == 2
    assert spectrum(ev, win, world=1)["total"]["count"] == 5
    assert spectrum(ev, win, kinds="ball-shell", world=0)["total"]["count"] == 1
    with pytest.raises(ValueError):
        spectrum(ev, win, kinds="ball-wall")
    sg = spectra_by_group(ev, win)
    assert set(sg) == {"ball-ball", "ball-liner"} and set(sg["ball-ball"]) == {"impact", "dissipated"}
    assert sg["ball-ball"]["impact"]["total"]["count"] == 3
    assert sg["ball-liner"]["impact"]["total"]["count"] == 7
    # the groups share the classes
    np.testing.assert_array_equal(sg["ball-ball"]["impact"]["edges"], sg["ball-liner"]["impact"]["edges"])


# ----------------------------------------------------------------------------- a bouncing ball
G, K_N, E_WALL, R_SHELL = 9.81, 4e5, 0.5, 0.2
H = 10 ** -0.9 / (sphere_mass(0.03) * G)  # first impact m g h = 10^-0.9 J: mid-class of 5 per decade


def _drop(d, h, t_end, steps_per_contact):
    """One ball of diameter d released at rest, its lowest point h above the bottom of a still
    plain shell (ball-shell e = 0.5, k_n = 4e5); stepped to t_end.  Frictionless: the impacts
    are normal, and the kernel is that of test_events' head-on event."""
    s = scene("2d", **{"liner.kind": "plain", "run.events": True, "mill.speed_percent_critical": 0.0,
                       "materials.ball_ball.friction": 0.0, "materials.ball_liner.friction": 0.0,
                       "time.steps_per_contact": steps_per_contact, "media.diameter": d})
    sim = Simulation(s, positions=[[0.0, -(R_SHELL - d / 2) + h, 0.0]], diameters=[d], threads=1)
    assert sim.model.mass[0] == pytest.approx(sphere_mass(d), rel=1e-6)
    sim.step(int(round(t_end / sim.dt)))
    return sim


@pytest.fixture(scope="module")
def bounces():
    """The 30 mm ball's first three bounces (t_c / dt = 200), the analytic ones beside them,
    and the events after the first bounce alone."""
    m = sphere_mass(0.03)
    exact = bouncing_ball(H, 4, K_N, m, E_WALL, G)
    t_first = 0.5 * (exact[0, 1] + exact[1, 0])  # in flight after the first bounce
    t_end = 0.5 * (exact[2, 1] + exact[3, 0])  # in flight after the third
    sim = _drop(0.03, H, t_first, 200.0)
    first = sim.take_events(close_open=True)
    sim.step(int(round((t_end - sim.time) / sim.dt)))
    rest = sim.take_events(close_open=True)
    return {"m": m, "exact": exact[:3], "u3": exact[2, 4], "first": first, "events": np.concatenate([first, rest]),
            "T": sim.time, "dt": sim.dt}


def _phase_error(dt, m=sphere_mass(0.03)):
    """Bound on one contact's relative exit-speed error from the step that ends it: that step
    carries the whole (attractive) dashpot force, so the exit speed depends on the contact's
    phase between steps, by up to ~zeta omega_n dt (first order in dt)."""
    le = math.log(E_WALL)
    zeta = -le / math.sqrt(math.pi**2 + le * le)
    return zeta * math.sqrt(K_N / m) * dt


def test_drop_on_plain_shell_logs_one_impact_of_mgh(bounces):
    """The first bounce: one ball-shell event, impact energy 1/2 m v^2 = m g h at first touch
    (v = sqrt(2 g h)), dissipation m g h (1 - e^2) (gravity during the contact changes it by
    ~g / (omega_n v) = 0.3 %), at t0 = sqrt(2 h / g), lasting about t_c."""
    ev, m, dt, ex = bounces["first"], bounces["m"], bounces["dt"], bounces["exact"]
    mgh = m * G * H
    assert len(ev) == 1 and ev["kind"][0] == KIND_BALL_SHELL and ev["i"][0] == 0
    # first touch is within a step of the analytic one: the ball is up to v dt (8e-5 h) into the shell
    assert ev["e_imp"][0] == pytest.approx(mgh, rel=1e-3)
    assert ev["dn"][0] == pytest.approx(mgh * (1 - E_WALL**2), rel=1e-2)
    assert ev["dn"][0] == pytest.approx(ex[0, 3], rel=1.5 * _phase_error(dt))  # the law under gravity
    assert ev["dt"][0] == 0.0
    assert ev["t0"][0] == pytest.approx(math.sqrt(2 * H / G), abs=2 * dt)
    assert ev["t1"][0] - ev["t0"][0] == pytest.approx(ex[0, 1] - ex[0, 0], abs=2 * dt)


def test_bounces_follow_the_law_under_gravity(bounces):
    """Three bounces: each impact lands with the exit speed of the one before (v_k+1 ~ e v_k);
    impact energies m g h, ~e^2 m g h, ~e^4 m g h; the dissipation adds up to the potential
    energy lost, m g h - 1/2 m u_3^2.  Bounce k inherits the exit-speed errors of the k before it."""
    ev, ex, m, dt = bounces["events"], bounces["exact"], bounces["m"], bounces["dt"]
    eps = _phase_error(dt)
    assert len(ev) == 3 and np.all(ev["kind"] == KIND_BALL_SHELL)
    k = np.arange(3)
    assert np.all(np.abs(ev["e_imp"] / ex[:, 2] - 1) < 1e-3 + 2 * k * eps)
    assert np.all(np.abs(ev["dn"] / ex[:, 3] - 1) < (1.5 + 2 * k) * eps)
    # flight j lasts 2 u_j / g, u_j off by up to (j + 1) eps
    t_err = 2 * dt + np.concatenate([[0.0], np.cumsum(2 * ex[:2, 4] / G * (k[:2] + 1) * eps)])
    assert np.all(np.abs(ev["t0"] - ex[:, 0]) < t_err)
    lost = m * G * H - 0.5 * m * bounces["u3"] ** 2
    assert ev["dn"].sum() == pytest.approx(lost, rel=2e-3)


def test_impact_spectrum_of_the_bouncing_ball(bounces):
    """Spectra of the three physical impacts against hand sums over the events: f = count / T,
    I = the mean impact energy of the class's events, d = sum of energies / T, D its cumulative
    sum; the classes are those of the analytic energies."""
    ev, ex, T = bounces["events"], bounces["exact"], bounces["T"]
    edges = energy_classes(1e-3, 1.0, per_decade=5)
    s = spectrum(ev, (0.0, T), "impact", edges=edges)
    # analytic classes: m g h = 10^-0.9 J, then ~10^-1.5 and ~10^-2.1 J, mid-class each
    k = np.searchsorted(edges, ex[:, 2], side="right")  # index in the spectrum (0: bottom class)
    np.testing.assert_allclose(s["lower"][k], 10.0 ** np.array([-1.0, -1.6, -2.2]), rtol=1e-12)
    np.testing.assert_allclose(s["upper"][k], 10.0 ** np.array([-0.8, -1.4, -2.0]), rtol=1e-12)
    counts = np.zeros(len(edges) + 1)
    counts[k] = 1
    np.testing.assert_array_equal(s["counts"], counts)
    np.testing.assert_allclose(s["f"], counts / T, rtol=1e-12)
    np.testing.assert_allclose(s["I"][k], ev["e_imp"], rtol=1e-12)
    d = np.zeros(len(edges) + 1)
    d[k] = ev["e_imp"] / T
    np.testing.assert_allclose(s["d"], d, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(s["D"], np.cumsum(d), rtol=1e-12)
    assert s["total"]["rate"] == pytest.approx(3 / T, rel=1e-12)
    assert s["total"]["power"] == pytest.approx(ex[:, 2].sum() / T, rel=1e-3 + 4 * _phase_error(bounces["dt"]))
    # two impacts in one class: the class energy is their mean
    two = spectrum(ev, (0.0, T), "impact", edges=[1e-3, 0.05, 1.0])
    np.testing.assert_array_equal(two["counts"], [0, 2, 1, 0])
    assert two["I"][1] == pytest.approx(ev["e_imp"][1:].mean(), rel=1e-12)
    assert two["f"][1] == pytest.approx(2 / T, rel=1e-12) and two["d"][1] == pytest.approx(ev["e_imp"][1:].sum() / T)
    # a window holding the first bounce only
    t_a = 0.5 * (ex[0, 1] + ex[1, 0])
    one = spectrum(ev, (0.0, t_a), "impact", edges=edges)
    assert one["total"]["count"] == 1 and one["f"][k[0]] == pytest.approx(1 / t_a, rel=1e-12)
    # the dissipation, classed by impact energy: each bounce's dn in its impact's class, and
    # in all the potential energy lost over the window
    sd = spectrum(ev, (0.0, T), "dissipated", by="impact", edges=edges)
    np.testing.assert_allclose(sd["d"][k], ev["dn"] / T, rtol=1e-12)
    m = bounces["m"]
    assert sd["D"][-1] * T == pytest.approx(m * G * H - 0.5 * m * bounces["u3"] ** 2, rel=2e-3)
    # groups: no ball-ball contact, the shell's events are the ball-liner group
    g = spectra_by_group(ev, (0.0, T), edges=edges)
    assert g["ball-ball"]["impact"]["total"]["count"] == 0 and g["ball-ball"]["dissipated"]["D"][-1] == 0.0
    np.testing.assert_array_equal(g["ball-liner"]["impact"]["f"], s["f"])


def test_highest_impact_energy_scales_with_ball_mass(bounces):
    """Dropped from the same height, the highest impact is the first, m g h: a 20 mm ball's is
    (20/30)^3 of a 30 mm ball's.  The median of the three impacts is the second, ~e^2 m g h."""
    m20 = sphere_mass(0.02)
    t_first = math.sqrt(2 * H / G) + 0.02  # after the first bounce (t_c ~ 1 ms), before the next
    sim = _drop(0.02, H, t_first, 40.0)
    ev20 = sim.take_events(close_open=True)
    T = bounces["T"]
    a = highest_impact_energy(ev20, (0.0, t_first + 1e-9), q=0.5)
    b = highest_impact_energy(bounces["events"], (0.0, T), q=0.5)
    assert a["all"]["count"] == 1 and b["all"]["count"] == 3
    assert a["all"]["max"] == pytest.approx(m20 * G * H, rel=1e-3)
    assert b["all"]["max"] == pytest.approx(bounces["m"] * G * H, rel=1e-3)
    assert b["all"]["quantile"] == pytest.approx(bounces["exact"][1, 2], rel=1e-3 + 2 * _phase_error(bounces["dt"]))
    assert b["ball-liner"] == b["all"] and b["ball-ball"]["count"] == 0 and math.isnan(b["ball-ball"]["max"])
    r = highest_impact_ratio(a, b)
    assert r["all"]["max"] == pytest.approx((2 / 3) ** 3, rel=2e-3)
    empty = highest_impact_energy(bounces["events"], (5.0, 6.0))
    assert empty["all"]["count"] == 0 and np.isnan(empty["all"]["max"])
