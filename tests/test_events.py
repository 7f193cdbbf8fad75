"""Collision events: every contact from first touch to separation, with energies
that add up to the run's dissipation (the balance behind the spectra)."""

import numpy as np
import pytest

from helpers import analytic_contact_time, scene
from warpmill.engine import Simulation
from warpmill.io import RunWriter, read_run
from warpmill.schema import KIND_BALL_BALL, KIND_BALL_ENDWALL, KIND_BALL_LIFTER, KIND_BALL_SHELL, KIND_NAMES
from warpmill.run import SERIES, run


@pytest.mark.parametrize("dim", ["2d", "3d"])
def test_event_dissipation_equals_contact_dissipation(dim):
    s = scene(dim, **{"run.events": True, "run.precision": "float64"})
    sim = Simulation(s, threads=1)
    assert sim.features.events
    sim.set_omega(s.omega())
    sim.step(6000)
    _, dn, dt = sim.take_accumulators()
    ev = sim.take_events(close_open=True)
    kinds = np.bincount(ev["kind"], minlength=len(KIND_NAMES))
    assert kinds[KIND_BALL_BALL] > 0 and kinds[KIND_BALL_LIFTER] + kinds[KIND_BALL_SHELL] > 0
    if dim == "3d":
        assert kinds[KIND_BALL_ENDWALL] > 0
    np.testing.assert_allclose(ev["dn"].sum(), dn.sum(), rtol=1e-9)
    np.testing.assert_allclose(ev["dt"].sum(), dt.sum(), rtol=1e-9)
    assert np.all(ev["t1"] >= ev["t0"]) and np.all(ev["e_imp"] >= 0)
    bb = ev[ev["kind"] == KIND_BALL_BALL]
    assert np.all(bb["i"] < bb["j"])  # each pair event once


def test_events_come_in_the_order_of_their_end():
    """Taken events are ordered by their end t1, then world, kind, ball, partner, whatever order
    the kernels appended them in: here two CPU threads, each appending to its own buffer row
    (a GPU's atomic counter orders them differently each run); no two share all five."""
    s = scene("slab", **{"run.events": True})
    sim = Simulation(s, threads=2)
    sim.set_omega(s.omega())
    sim.step(4000)
    ev = sim.take_events(close_open=True)
    assert len(ev) > 200
    keys = np.stack([ev[f].astype(float) for f in ("t1", "world", "kind", "i", "j")], axis=1)
    later = [tuple(b) > tuple(a) for a, b in zip(keys[:-1], keys[1:])]
    assert all(later)


def test_event_buffer_drained_when_it_could_fill(monkeypatch):
    """The ended-event buffer is looked at every flag check and drained only when the next
    interval could overflow it (EventLog.drain_if_full), not every few steps: with the
    sizing's worst case cut down (so that it fills in a few hundred steps), the buffer is
    drained many times between two takes, and every event arrives, as with the true sizing."""
    from warpmill.event_log import EventLog

    s = scene("2d", **{"run.events": True})
    ref = Simulation(s, threads=1)
    real = EventLog._most
    monkeypatch.setattr(EventLog, "_most", lambda self, steps: steps + 1)
    small = Simulation(s, threads=1)
    assert small.acc.ev_buf.shape[1] < real(small.event_log, max(small.check_every, small.steps_per_launch)) / 10
    for sim in (ref, small):
        sim.set_omega(s.omega())
        sim.step(3000)
    assert small.event_log.n_drains >= 5 and ref.event_log.n_drains == 0
    from helpers import assert_same_run

    assert_same_run(ref, small)


def test_head_on_event_energy():
    """One head-on impact: one event, impact energy 1/2 m* v^2, dissipation (1 - e^2) of it."""
    e = 0.4
    s = scene("2d", **{"run.events": True, "mill.gravity": 0.0, "liner.kind": "plain",
                       "materials.ball_ball.restitution": e, "materials.ball_ball.friction": 0.0,
                       "materials.ball_liner.friction": 0.0, "time.steps_per_contact": 1000.0})
    r = 0.015
    sim = Simulation(s, positions=[[-r - 0.001, 0, 0], [r + 0.001, 0, 0]],
                     velocities=[[1.0, 0, 0], [-1.0, 0, 0]], threads=1)
    sim.step(int(0.004 / sim.dt))
    ev = sim.take_events()
    assert len(ev) == 1
    m = 7800 * np.pi * 0.03**3 / 6
    m_eff = m / 2
    e_imp = 0.5 * m_eff * 2.0**2
    assert ev["e_imp"][0] == pytest.approx(e_imp, rel=1e-3)
    assert ev["dn"][0] == pytest.approx(e_imp * (1 - e * e), rel=1e-2)
    assert ev["dt"][0] == 0.0  # frictionless
    # from first touch to separation: the contact time of the law
    assert ev["t1"][0] - ev["t0"][0] == pytest.approx(analytic_contact_time(4e5, m_eff, e), abs=2 * sim.dt)


def test_run_records_events_in_file(tmp_path):
    s = scene("2d", **{"run.events": True, "time.revolutions": 1.0, "time.steady_start_rev": 0.0,
                       "time.settle": 0.1})
    path = tmp_path / "ev.h5"
    from warpmill.engine import Simulation as Sim

    sim = Sim(s)
    m = sim.model
    with RunWriter(path, s.to_toml(), s.to_dict(), {"radii": m.radius}, 1, series_names=SERIES) as w:
        res = run(s, writer=w, sim=sim)
    data = read_run(path)
    assert len(data["events"]["t0"]) == len(res.events) > 0
    total = res.series["dissipated_energy"][-1, 0]
    np.testing.assert_allclose(data["events"]["dn"].sum() + data["events"]["dt"].sum(), total, rtol=1e-4)
    assert (data["events"]["kind"] == KIND_BALL_SHELL).any() or (data["events"]["kind"] == KIND_BALL_LIFTER).any()
