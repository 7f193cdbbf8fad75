"""Stiff and extreme cases: each either stays physical (finite, inside the mill,
bounded energy, the expected regime) or stops with a clear message.  The fast
subset runs by default; the full matrix is ``pytest -m slow``."""

import math

import numpy as np
import pytest

from helpers import scene
from warpmill.engine import Simulation
from warpmill.guards import check
from warpmill.run import run

SHORT = {"time.settle": 0.15, "time.revolutions": 0.5, "time.steady_start_rev": 0.0}


def _physical(dim="2d", **fields):
    """Run a short case through the guarded run loop and return (sim, result)."""
    s = scene(dim, **{**SHORT, **fields})
    sim = Simulation(s, threads=1)
    res = run(s, sim=sim)  # guards.check runs at every sample; raises if unphysical
    x, v, _ = sim.state_numpy()
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v))
    check(sim)
    return sim, res


FAST = [
    ("stiffness 1e3", {"materials.ball_ball.kn": 1e3, "materials.ball_liner.kn": 1e3,
                       "materials.ball_ball.ks": 750.0, "materials.ball_liner.ks": 750.0}),
    ("stiffness 1e6", {"materials.ball_ball.kn": 1e6, "materials.ball_liner.kn": 1e6}),
    ("restitution 0.01", {"materials.ball_ball.restitution": 0.01, "materials.ball_liner.restitution": 0.01}),
    ("restitution 1.0", {"materials.ball_ball.restitution": 1.0, "materials.ball_liner.restitution": 1.0}),
    ("friction 0", {"materials.ball_ball.friction": 0.0, "materials.ball_liner.friction": 0.0}),
    ("friction inf", {"materials.ball_ball.friction": math.inf, "materials.ball_liner.friction": math.inf}),
    ("single ball", {"media.count": 1}),
    ("J = 50 %", {"media.filling_percent": 50.0}),
    ("balls 10 mm, lifters 15 mm", {"media.diameter": 0.01, "media.count": 60}),
    ("balls 60 mm, lifters 15 mm", {"media.diameter": 0.06}),
    ("mixed sizes 2:1", {"media.sizes": [[0.03, 0.5], [0.015, 0.5]], "media.count": 60}),
]
SLOW = [
    ("mixed sizes 10:1", {"media.sizes": [[0.03, 0.2], [0.003, 0.8]], "media.count": 150}),
    ("balls 5 mm, lifters 15 mm", {"media.diameter": 0.005, "media.filling_percent": 10.0}),
    ("stiffness 1e7", {"materials.ball_ball.kn": 1e7, "materials.ball_liner.kn": 1e7}),
    ("stiffness 1e9", {"materials.ball_ball.kn": 1e9, "materials.ball_liner.kn": 1e9,
                       "materials.ball_ball.ks": 7.5e8, "materials.ball_liner.ks": 7.5e8}),
    ("stiffness 1e5", {"materials.ball_ball.kn": 1e5, "materials.ball_liner.kn": 1e5}),
    ("restitution 0.1", {"materials.ball_ball.restitution": 0.1}),
    ("friction 1", {"materials.ball_ball.friction": 1.0, "materials.ball_liner.friction": 1.0}),
    ("3d J = 50 %", {"domain.dimension": "3d", "media.filling_percent": 50.0}),
    ("slab mixed 10:1", {"domain.dimension": "slab", "media.sizes": [[0.03, 0.1], [0.003, 0.9]],
                         "media.count": 600}),
]


@pytest.mark.parametrize("name,fields", FAST, ids=[c[0] for c in FAST])
def test_extreme_case_stays_physical(name, fields):
    fields = dict(fields)
    dim = fields.pop("domain.dimension", "2d")
    sim, res = _physical(dim, **fields)
    st = res.steady[0]
    assert np.isfinite(st["power_torque"])
    assert st["power_torque"] > -0.1 * abs(st["power_torque"]) - 1e-9  # the mill drives the charge


@pytest.mark.slow
@pytest.mark.parametrize("name,fields", SLOW, ids=[c[0] for c in SLOW])
def test_extreme_case_stays_physical_slow(name, fields):
    fields = dict(fields)
    dim = fields.pop("domain.dimension", "2d")
    _physical(dim, **fields)


def test_still_mill_settles_and_stays_at_rest():
    """At 0 % critical the charge comes to rest in static equilibrium: the liner's torque on it
    balances that of its weight, T = M g x_com (its power, omega T, is 0 whatever T is)."""
    sim, res = _physical(**{"mill.speed_percent_critical": 0.0, "time.settle": 0.6})
    mg = sim.model.mass.sum() * 9.81
    x_com = sim.centre_of_mass()[0, 0]
    assert abs(x_com) > 1e-3  # a pile off the axis: the torque is not 0
    assert res.steady[0]["torque"] == pytest.approx(mg * x_com, rel=1e-3)
    ke, pe, _ = sim.energies()
    assert ke[0] < 1e-6 * mg * 2 * sim.model.radius.max()  # no motion left: < 1e-6 x lifting the charge by d
    x0 = sim.state_numpy()[0]
    sim.step(5000)
    assert np.abs(sim.state_numpy()[0] - x0).max() < 1e-5


def test_200_percent_critical_centrifuges():
    sim, res = _physical(**{"mill.speed_percent_critical": 200.0, "time.revolutions": 2.0})
    x, v, _ = sim.state_numpy()
    w = (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]) / (x[:, 0] ** 2 + x[:, 1] ** 2)
    assert np.mean(np.abs(w / sim.scenes[0].omega() - 1) < 0.05) > 0.8


def _overlapping_cluster(d=0.03):
    return np.array([[x, -0.12 + 0.8 * d * k, 0.0] for k in range(4) for x in (-0.8 * d, 0.0, 0.8 * d)])


def test_overlapping_placement_is_resolved_without_explosion():
    """Balls placed 20 % into each other are pushed apart quasi-statically (no energy
    released), then fall and settle as a normal charge."""
    s = scene("2d", **{"time.settle": 0.0})
    sim = Simulation(s, positions=_overlapping_cluster(), threads=1)
    assert sim.max_overlap() < 0.01
    x, v, _ = sim.state_numpy()
    assert np.abs(v).max() == 0.0
    sim.step(int(0.3 / sim.dt))
    check(sim)
    assert np.abs(sim.state_numpy()[1]).max() < 2.0  # a fall of ~6 cm, no explosion


def test_overlapping_placement_can_be_refused():
    with pytest.raises(ValueError, match="overlap by"):
        Simulation(scene("2d"), positions=_overlapping_cluster(), threads=1, overlaps="refuse")
