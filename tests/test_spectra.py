"""Impact / dissipated energy spectra on synthetic events whose answers are known by
construction (no simulation)."""

import numpy as np
import pytest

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

DTYPE = np.dtype([("kind", "i4"), ("world", "i4"), ("i", "i4"), ("j", "i4"), ("t0", "f8"),
                  ("t1", "f8"), ("e_imp", "f8"), ("dn", "f8"), ("dt", "f8")])


def events(kind, t0, t1, e_imp, dn=None, dt=None, world=0):
    n = len(np.atleast_1d(t0))
    ev = np.zeros(n, dtype=DTYPE)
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
    ev = events(0, t0, t0 + 1e-4, e)
    edges = energy_classes(1e-3, 1.0, per_decade=1)  # 1e-3, 1e-2, 1e-1, 1
    s = spectrum(ev, (0.0, T), "impact", edges=edges)
    # arrays: bottom, [1e-3,1e-2), [1e-2,1e-1), [1e-1,1), top
    np.testing.assert_array_equal(s["counts"], [0, 100, 30, 5, 0])
    np.testing.assert_array_equal(s["f"], np.array([0, 100, 30, 5, 0]) / T)
    np.testing.assert_allclose(s["I"][1:4], [1.5e-3, 2e-2, 0.5], rtol=1e-14)
    d = np.array([0, 100 * 1.5e-3, 30 * 2e-2, 5 * 0.5, 0]) / T
    np.testing.assert_allclose(s["d"], d, rtol=1e-14)
    np.testing.assert_allclose(s["f"] * s["I"], s["d"], rtol=1e-14)
    np.testing.assert_allclose(s["D"], np.cumsum(d), rtol=1e-14)
    assert s["D"][-1] == pytest.approx(s["total"]["power"], rel=1e-14)
    assert s["total"]["rate"] == 135 / T
    np.testing.assert_allclose(s["centre"][1:4], [10 ** -2.5, 10 ** -1.5, 10 ** -0.5], rtol=1e-14)
    assert np.isnan(s["centre"][0]) and np.isnan(s["centre"][-1])
    # class energy of the empty classes: f·I = 0
    assert s["f"][0] * s["I"][0] == 0.0 and s["f"][-1] * s["I"][-1] == 0.0
    # the window rule: half of the events (by t0) are in [0, 1)
    h = spectrum(ev, (0.0, 1.0), "impact", edges=edges)
    assert h["total"]["count"] == np.sum(t0 < 1.0)
    # the default classes cover the data without a top class
    s2 = spectrum(ev, (0.0, T), "impact")
    assert s2["counts"][-1] == 0 and s2["counts"].sum() == 135
    # a read_run-like dict of columns gives the same
    cols = {k: ev[k] for k in DTYPE.names}
    np.testing.assert_array_equal(spectrum(cols, (0.0, T), edges=edges)["f"], s["f"])
    np.testing.assert_array_equal(spectrum({"events": cols}, (0.0, T), edges=edges)["f"], s["f"])


def test_dissipated_sum_equals_total_when_window_covers_everything():
    rng = np.random.default_rng(1)
    n = 2000
    t0 = rng.uniform(0.0, 3.0, n)
    t1 = t0 + rng.exponential(0.05, n)  # some long contacts
    dn = rng.lognormal(-8, 2, n)
    dt = np.where(rng.random(n) < 0.2, 0.0, rng.lognormal(-9, 2, n))  # frictionless ones: 0
    ev = events(rng.integers(0, 4, n), t0, t1, rng.lognormal(-6, 2, n), dn, dt)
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
    ev = events(1, t0, t0 + 0.01, e, dn=e * 0.5, dt=np.zeros(6))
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
    ev = events(np.array([1, 0]), np.array([0.5, 1.2]), np.array([2.5, 1.21]),
                np.array([1e-3, 0.1]), dn=np.array([3.0, 0.2]), dt=np.array([1.0, 0.0]))
    w = window_weights(ev["t0"], ev["t1"], (1.0, 2.0), clip=True)
    np.testing.assert_allclose(w, [0.5, 1.0])
    s = spectrum(ev, (1.0, 2.0), "dissipated")
    assert s["total"]["power"] == pytest.approx(0.5 * 4.0 + 0.2)
    assert s["total"]["weight"] == pytest.approx(1.5)
    k = class_index([4.0], s["edges"])[0]  # classed by the event's full energy
    assert s["weight"][k] == pytest.approx(0.5) and s["I"][k] == pytest.approx(4.0)
    assert s["f"][k] * s["I"][k] == pytest.approx(s["d"][k])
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
    kinds = np.array([0, 0, 0, 1, 2, 2, 3, 3, 3, 3])
    t0 = np.linspace(0.0, 0.9, 10)
    ev = events(kinds, t0, t0 + 0.01, np.full(10, 1e-2), world=np.array([0] * 5 + [1] * 5))
    win = (0.0, 1.0)
    expect = {"ball-ball": 3, "ball-liner": 7, "ball-lifter": 1, "ball-shell": 2, "ball-endwall": 4, "all": 10}
    for g, n in expect.items():
        s = spectrum(ev, win, kinds=g)
        assert s["total"]["count"] == n and s["group"] == g and s["kinds"] == GROUPS[g]
    assert spectrum(ev, win, kinds=[1, 2, 3])["group"] == "ball-liner"
    assert spectrum(ev, win, kinds=2)["total"]["count"] == 2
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


def test_highest_impact_ratio_scales_with_ball_mass():
    rng = np.random.default_rng(7)
    n = 5000
    t0 = rng.uniform(0.0, 2.0, n)
    kinds = rng.integers(0, 4, n)
    e30 = rng.lognormal(-5, 1.5, n)
    scale = (2 / 3) ** 3
    a = highest_impact_energy(events(kinds, t0, t0 + 1e-4, e30 * scale), (0.0, 2.0), q=0.999)
    b = highest_impact_energy(events(kinds, t0, t0 + 1e-4, e30), (0.0, 2.0), q=0.999)
    assert set(a) == {"ball-ball", "ball-liner", "all"}
    for g in a:
        assert a[g]["quantile"] == pytest.approx(scale * b[g]["quantile"], rel=1e-12)
        assert a[g]["max"] == pytest.approx(scale * b[g]["max"], rel=1e-12)
    assert b["all"]["max"] == e30.max() and b["all"]["count"] == n
    assert b["ball-ball"]["max"] == e30[kinds == 0].max()
    r = highest_impact_ratio(a, b)
    for g in r:
        assert r[g]["quantile"] == pytest.approx(scale, rel=1e-12)
        assert r[g]["max"] == pytest.approx(scale, rel=1e-12)
    empty = highest_impact_energy(events(kinds, t0, t0, e30), (5.0, 6.0))
    assert empty["all"]["count"] == 0 and np.isnan(empty["all"]["max"])
