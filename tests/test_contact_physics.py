"""The contact law against its analytic facts (SPEC §2): head-on restitution and
contact time, rolling and sliding on an incline, energy with e = 1 and mu = 0,
a ball at rest on the shell."""

import math

import numpy as np
import pytest
import warp as wp

from helpers import analytic_contact_time, box_polyline, head_on_impact, scene, sphere_mass
from warpmill.engine import Simulation

wp.init()
D = 0.03
R = D / 2


def _impact(sim, i_ball, axis, touching, n_max=20000):
    """Step until ball i_ball has made one contact, judged from its position by
    ``touching(x)`` (the geometry of the wall); returns (v_before, v_after, contact_steps)
    with the velocities along ``axis``."""
    v_before = sim.state_numpy()[1][i_ball] @ axis
    in_contact = 0
    for _ in range(n_max):
        sim.step(1)
        if touching(sim.state_numpy()[0][i_ball]):
            in_contact += 1
        elif in_contact:
            break
    assert in_contact, "no contact"
    return v_before, sim.state_numpy()[1][i_ball] @ axis, in_contact


def _on_shell(x, shell=0.2):
    return math.hypot(x[0], x[1]) > shell - R


@pytest.mark.parametrize("dim,integrator", [("2d", "verlet"), ("3d", "verlet"), ("2d", "symplectic_euler")])
@pytest.mark.parametrize("e", [0.1, 0.4, 0.9])
def test_head_on_ball_ball(device, dim, integrator, e):
    """Restitution e and contact time t_c = pi / (omega_n sqrt(1 - zeta^2)), omega_n = sqrt(k_n / m*),
    m* = m / 2, measured from the positions: the steps with the centres closer than d; on the
    ``--device`` of the run (conftest.py: cpu unless ``pytest --device cuda:0``)."""
    r = head_on_impact(device, dim, e, integrator)
    # one impact: the step that ends the contact carries the full dashpot force, so the
    # restitution jumps by O(2 zeta omega_n dt) (~0.3 % at e = 0.1, t_c / dt = 1000) with the
    # phase of the contact between steps; symplectic Euler's dashpot also lags half a step
    assert r["restitution"] == pytest.approx(e, rel=1e-2 if integrator == "symplectic_euler" else 5e-3)
    tc = analytic_contact_time(4e5, sphere_mass(D) / 2, e)
    assert r["steps"] * r["dt"] == pytest.approx(tc, abs=2 * r["dt"])


@pytest.mark.parametrize("dim", ["2d", "3d"])
@pytest.mark.parametrize("e", [0.1, 0.5, 0.9])
def test_head_on_ball_shell(dim, e):
    s = scene(dim, **{"mill.gravity": 0.0, "liner.kind": "plain", "materials.ball_liner.restitution": e,
                      "materials.ball_ball.friction": 0.0, "materials.ball_liner.friction": 0.0,
                      "time.steps_per_contact": 1000.0})
    z = 0.2 if dim == "3d" else 0.0
    x = [[0.0, -(0.2 - R - 0.002), z]]
    v = [[0.0, -1.0, 0.0]]
    sim = Simulation(s, positions=x, velocities=v, threads=1)
    v0, v1, n = _impact(sim, 0, np.array([0, 1.0, 0]), _on_shell)
    assert v1 / v0 == pytest.approx(-e, rel=5e-3)  # one impact: O(zeta omega_n dt), see above
    tc = analytic_contact_time(4e5, sphere_mass(D), e)
    assert n * sim.dt == pytest.approx(tc, abs=2 * sim.dt)


def test_head_on_end_wall_3d():
    """The end walls of a 3D mill obey the same law."""
    e = 0.5
    s = scene("3d", **{"mill.gravity": 0.0, "liner.kind": "plain", "materials.ball_liner.restitution": e,
                       "materials.ball_liner.friction": 0.0, "time.steps_per_contact": 1000.0})
    sim = Simulation(s, positions=[[0.0, 0.0, R + 0.002]], velocities=[[0.0, 0.0, -1.0]], threads=1)
    v0, v1, n = _impact(sim, 0, np.array([0, 0, 1.0]), lambda x: x[2] < R)
    assert v1 / v0 == pytest.approx(-e, rel=5e-3)  # one impact: O(zeta omega_n dt), see above
    tc = analytic_contact_time(4e5, sphere_mass(D), e)
    assert n * sim.dt == pytest.approx(tc, abs=2 * sim.dt)


@pytest.mark.parametrize("dim,k_rot", [("2d", 0.5), ("3d", 0.4)])
@pytest.mark.parametrize("tilt", [20.0, 60.0])
def test_incline_roll_or_slide(dim, k_rot, tilt):
    """Rolling when tan(theta) <= mu (1 + 1/k), k = I/(m r^2): a = g sin / (1 + k);
    sliding otherwise: a = g (sin - mu cos)."""
    mu, g = 0.3, 9.81
    th = math.radians(tilt)
    s = scene(dim, **{"liner.kind": "polyline", "liner.polyline": box_polyline(0.5, tilt),
                      "materials.ball_liner.friction": mu, "materials.ball_liner.restitution": 0.5, "mill.radius": 0.8,
                      "mill.speed_percent_critical": 0.0001})
    # ball resting on the tilted floor at its static overlap
    m = sphere_mass(D)
    overlap = m * g * math.cos(th) / 4e5
    normal = np.array([-math.sin(th), math.cos(th), 0.0])  # floor normal (floor turned by +tilt)
    along = np.array([-math.cos(th), -math.sin(th), 0.0])  # downhill
    floor_pt = np.array([0.0, -0.5, 0.0]) @ np.array([[math.cos(th), math.sin(th), 0],
                                                      [-math.sin(th), math.cos(th), 0], [0, 0, 1]])
    x0 = floor_pt + normal * (R - overlap)
    if dim == "3d":
        x0[2] = 0.2
    sim = Simulation(s, positions=[x0], threads=1)
    n = int(0.1 / sim.dt)
    ts, vs, slips = [], [], []
    for k in range(n):
        sim.step(1)
        if k % 20 == 0:
            x, v, w = sim.state_numpy()
            ts.append(sim.time)
            vs.append(v[0] @ along)
            # contact point velocity along the slope: v + w x (-R n)
            vc = v[0] + np.cross(w[0], -R * normal)
            slips.append(vc @ along)
    ts, vs = np.array(ts), np.array(vs)
    sel = ts > 0.02
    a = np.polyfit(ts[sel], vs[sel], 1)[0]
    rolls = math.tan(th) <= mu * (1 + 1 / k_rot)
    expected = g * math.sin(th) / (1 + k_rot) if rolls else g * (math.sin(th) - mu * math.cos(th))
    assert a == pytest.approx(expected, rel=0.01)
    slip = abs(slips[-1])
    if rolls:
        assert slip < 0.002 * abs(vs[-1])
    else:
        assert slip > 0.1 * abs(vs[-1])


def test_energy_conserved_elastic_frictionless():
    """e = 1, mu = 0: kinetic + potential + elastic energy stays within 0.5 % of the kinetic
    energy given to the balls, over hundreds of collisions counted from the geometry
    (a pair or a ball and the shell coming into overlap)."""
    s = scene("2d", **{"liner.kind": "plain", "materials.ball_ball.restitution": 1.0,
                       "materials.ball_liner.restitution": 1.0, "materials.ball_ball.friction": 0.0,
                       "materials.ball_liner.friction": 0.0, "media.count": 40,
                       "mill.speed_percent_critical": 0.0001})
    rng = np.random.default_rng(1)
    sim0 = Simulation(s, threads=1)
    x = sim0.model.x0
    v = np.zeros_like(x)
    v[:, :2] = rng.normal(0, 1.0, size=(len(x), 2))
    sim = Simulation(s, positions=x, velocities=v, threads=1)
    m = sphere_mass(D)
    ke_given = 0.5 * m * np.sum(v**2)  # the energy scale: what the dashpots would take away
    iu = np.triu_indices(len(x), 1)

    def total():
        ke, pe, el = sim.energies()
        return float(ke[0] + pe[0] + el[0])

    def touching():
        p = sim.state_numpy()[0][:, :2]
        pairs = np.linalg.norm(p[:, None] - p[None], axis=-1)[iu] < D
        return np.concatenate([pairs, np.hypot(p[:, 0], p[:, 1]) > 0.2 - R])

    e0 = total()
    collisions, prev, worst = 0, touching(), 0.0
    # a contact lasts t_c = 40 steps: looking every 10 steps sees every collision
    for k in range(2000):
        sim.step(10)
        now = touching()
        collisions += int(np.count_nonzero(now & ~prev))
        prev = now
        if k % 20 == 0:
            worst = max(worst, abs(total() - e0) / ke_given)
    assert worst < 5e-3
    assert collisions > 100


def test_ball_at_rest_on_shell_stays_at_rest():
    s = scene("2d", **{"liner.kind": "plain", "mill.speed_percent_critical": 0.0001})
    m = sphere_mass(D)
    overlap = m * 9.81 / 4e5
    x0 = [[0.0, -(0.2 - R + overlap), 0.0]]
    sim = Simulation(s, positions=x0, threads=1)
    sim.step(int(1.0 / sim.dt))
    x, v, w = sim.state_numpy()
    assert np.linalg.norm(x[0] - np.array(x0[0])) < 1e-6
    assert np.linalg.norm(v[0]) < 1e-4
    assert abs(w[0, 2]) < 1e-2


def _clipped_restitution(e, k, m_eff):
    """Analytic restitution of the linear law when F_n is clipped at zero: the contact
    ends when k x + c x' first reaches 0; the balls leave with x' at that instant."""
    le = math.log(e)
    zeta = -le / math.sqrt(math.pi**2 + le * le)
    wn = math.sqrt(k / m_eff)
    wd = wn * math.sqrt(1 - zeta**2)
    t = np.linspace(1e-9, math.pi / wd, 200001)
    x = np.exp(-zeta * wn * t) * np.sin(wd * t) / wd  # unit approach speed
    xd = np.exp(-zeta * wn * t) * (np.cos(wd * t) - zeta * wn / wd * np.sin(wd * t))
    f = k * x + 2 * zeta * math.sqrt(m_eff * k) * xd
    i = np.argmax(f < 0)
    return -xd[i]


def test_clipped_normal_force_restitution():
    e = 0.1
    s = scene("2d", **{"mill.gravity": 0.0, "liner.kind": "plain", "materials.ball_ball.restitution": e,
                       "materials.ball_ball.friction": 0.0, "materials.ball_liner.friction": 0.0,
                       "materials.ball_ball.clip_normal": True, "time.steps_per_contact": 1000.0})
    sim = Simulation(s, positions=[[-R - 0.002, 0, 0], [R + 0.002, 0, 0]],
                     velocities=[[1.0, 0, 0], [-1.0, 0, 0]], threads=1)
    assert sim.features.clip_normal
    v0, v1, n = _impact(sim, 0, np.array([1.0, 0, 0]), lambda x: x[0] > -R)  # ball 1 mirrors ball 0
    expected = _clipped_restitution(e, 4e5, sphere_mass(D) / 2)
    assert expected > 1.3 * e  # clipping matters at low e
    assert -v1 / v0 == pytest.approx(expected, rel=5e-3)
