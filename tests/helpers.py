"""Scenes, measurements and checks shared by the physics tests (analytic setups, batches of worlds,
bit-identical runs)."""

import math

import numpy as np

from warpmill.scene import default_scene


def scene(dim="2d", **fields):
    """The reference scene with dotted-path overrides, e.g. scene("3d", **{"mill.gravity": 0})."""
    sets = [f"domain.dimension={dim!r}".replace("'", '"')]
    for k, v in fields.items():
        if isinstance(v, str):
            sets.append(f'{k}="{v}"')
        elif isinstance(v, bool):
            sets.append(f"{k}={'true' if v else 'false'}")
        elif isinstance(v, (list, tuple)):
            sets.append(f"{k}={list(v)!r}")
        else:
            sets.append(f"{k}={v!r}")
    return default_scene().with_overrides(sets)


def box_polyline(half: float, tilt_deg: float = 0.0):
    """A closed square box of half-width ``half`` centred on the axis, turned by tilt."""
    c, s = math.cos(math.radians(tilt_deg)), math.sin(math.radians(tilt_deg))
    pts = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return (pts @ np.array([[c, s], [-s, c]])).tolist()


def sphere_mass(d, rho=7800.0):
    return rho * math.pi * d**3 / 6.0


def analytic_contact_time(k, m_eff, e):
    le = math.log(e)
    zeta = -le / math.sqrt(math.pi**2 + le * le)
    return math.pi / (math.sqrt(k / m_eff) * math.sqrt(1.0 - zeta * zeta))


def untracked_touching_pairs(sim):
    """Pairs of balls that touch now but are missing from the Verlet list (should be none)."""
    x = sim.state_numpy()[0]
    r = sim.model.radius
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    touching = (d < r[:, None] + r[None, :]) & ~np.eye(len(x), dtype=bool)
    ii, jj = sim.neighbor_pairs()
    listed = np.zeros_like(touching)
    listed[ii, jj] = True
    return touching & ~listed


def watch_late_looks(sim) -> list:
    """Wrap a pipelined Simulation's late look at the flags (``_resolve``): before each acts,
    assert that no ball has moved half the skin since the list was built and that the list
    holds every touching pair.  Returns the list the largest moves are appended to."""
    looks = []
    resolve = sim._resolve

    def checked(slot):
        x = sim.state_numpy()[0]
        looks.append(np.linalg.norm(x - sim.walls.x_build.numpy(), axis=1).max())
        assert looks[-1] <= 0.5 * sim.model.skin
        assert not untracked_touching_pairs(sim).any()
        resolve(slot)

    sim._resolve = checked
    return looks


def head_on_impact(device="cpu", dim="2d", e=0.4, integrator="verlet", steps_per_contact=1000.0,
                   speed=1.0, gap=0.004, d=0.03, max_steps=100000):
    """Two balls of diameter d meet head-on at closing speed 2 ``speed`` (no gravity, no
    friction, plain drum) on ``device``.  Measured from the positions after every step:
    ``steps`` = number of steps with overlap > 0 (ball centres closer than d), ``restitution``
    = -(velocity of ball 0 after) / (before).  Compare with e and with
    ``analytic_contact_time(k_n, m/2, e)`` (``tc``)."""
    from warpmill.engine import Simulation

    s = scene(dim, **{"run.device": device, "mill.gravity": 0.0, "liner.kind": "plain",
                      "materials.ball_ball.restitution": e, "time.integrator": integrator,
                      "materials.ball_ball.friction": 0.0, "materials.ball_liner.friction": 0.0,
                      "time.steps_per_contact": steps_per_contact})
    r = d / 2
    z = 0.2 if dim == "3d" else 0.0
    sim = Simulation(s, positions=[[-r - gap / 2, 0.0, z], [r + gap / 2, 0.0, z]],
                     velocities=[[speed, 0.0, 0.0], [-speed, 0.0, 0.0]], threads=1)
    v_before = sim.state_numpy()[1][0, 0]
    steps, n = 0, 0
    while n < max_steps:
        sim.step(1)
        n += 1
        x, v, _ = sim.state_numpy()
        if np.linalg.norm(x[1] - x[0]) < d:
            steps += 1
        elif steps:
            break
    else:
        raise AssertionError(f"no complete contact in {max_steps} steps")
    sim.close()
    return {"restitution": -v[0, 0] / v_before, "steps": steps, "dt": sim.dt,
            "tc": analytic_contact_time(s.materials.ball_ball.kn, sphere_mass(d, s.media.density) / 2, e)}


def contact_under_gravity(v0, k, m, e, g):
    """A ball landing at speed v0 on a fixed wall with weight m g pressing it in: the exact
    solution of m x'' = -k x - c x' + m g (x the overlap, c = 2 zeta sqrt(m k)) from x = 0,
    x' = v0 to the next x = 0.  Returns (duration [s], exit speed [m/s]); without gravity
    these are t_c and e v0."""
    le = math.log(e)
    zeta = -le / math.sqrt(math.pi**2 + le * le)
    wn = math.sqrt(k / m)
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    xs = g / wn**2  # static overlap
    a, b = -xs, (v0 - zeta * wn * xs) / wd  # x = xs + exp(-zeta wn t) (a cos wd t + b sin wd t)

    def x(t):
        return xs + math.exp(-zeta * wn * t) * (a * math.cos(wd * t) + b * math.sin(wd * t))

    lo, hi = 0.5 * math.pi / wd, 1.5 * math.pi / wd
    assert x(lo) > 0 > x(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if x(mid) > 0 else (lo, mid)
    t = lo
    xd = math.exp(-zeta * wn * t) * ((wd * b - zeta * wn * a) * math.cos(wd * t)
                                     - (wd * a + zeta * wn * b) * math.sin(wd * t))
    return t, -xd


def bouncing_ball(h, n, k, m, e, g=9.81):
    """A ball released at rest with its lowest point h above a fixed floor, bouncing n times
    (free flight between the contacts, ``contact_under_gravity`` in them).  Returns one row
    per impact: (t0 first touch [s], t1 separation [s], impact energy 1/2 m v^2 [J],
    energy dissipated in the contact [J], exit speed [m/s])."""
    v, t, rows = math.sqrt(2 * g * h), math.sqrt(2 * h / g), []
    for _ in range(n):
        tc, u = contact_under_gravity(v, k, m, e, g)
        rows.append((t, t + tc, 0.5 * m * v * v, 0.5 * m * (v * v - u * u), u))
        t, v = t + tc + 2 * u / g, u
    return np.array(rows)


def liner_springs(sim):
    """The liner contacts each ball keeps in its slots, with their tangential springs [m]:
    {(ball, liner element id): spring} (the liner counterpart of ``Simulation.pair_springs``)."""
    ids = sim.walls.wall_id.numpy()
    hist = sim.walls.wall_hist.numpy().astype(np.float64)
    ii, kk = np.nonzero(ids >= 0)
    return {(int(i), int(ids[i, k])): hist[i, k] for i, k in zip(ii, kk)}


# ----------------------------------------------------------------------------- batches and graphs
BATCH_SMALL = {"mill.radius": 0.1, "media.diameter": 0.02, "run.precision": "float64"}


def check_worlds_apart(sim):
    """Per-world brute force over a batch: no list pair crosses worlds; every touching pair of one world is
    listed.  Returns the number of touching pairs."""
    bw = sim.model.ball_world
    ii, jj = sim.neighbor_pairs()
    assert np.all(bw[ii] == bw[jj]), f"{int(np.sum(bw[ii] != bw[jj]))} list pairs join two worlds"
    listed = set(zip(ii.tolist(), jj.tolist()))
    x = sim.state_numpy()[0]
    r = sim.model.radius
    n_touch = 0
    for w in range(sim.model.n_worlds):
        idx = np.flatnonzero(bw == w)
        d = np.linalg.norm(x[idx, None, :] - x[None, idx, :], axis=2)
        a, b = np.nonzero((d < r[idx, None] + r[None, idx]) & ~np.eye(len(idx), dtype=bool))
        missing = [(int(idx[p]), int(idx[q])) for p, q in zip(a, b) if (int(idx[p]), int(idx[q])) not in listed]
        assert not missing, f"world {w}: touching pairs missing from the list: {missing[:5]}"
        n_touch += len(a)
    return n_touch


def turn_and_check_worlds_apart(sim, scenes, settle_steps, looks, every):
    """Turn every world at its speed, step ``settle_steps`` (the balls land on each other), then
    ``looks`` times ``every`` steps, checking the worlds apart after each; returns the touching
    pairs checked in all."""
    sim.set_omega([s.omega() for s in scenes])
    sim.step(settle_steps)
    touching = 0
    for _ in range(looks):
        sim.step(every)
        touching += check_worlds_apart(sim)
    return touching


def _speeds(n):
    return [40.0 + 50.0 * k / max(1, n - 1) for k in range(n)]


def batch_scenes(n, **fields):
    """n small 2d mills (float64) of one time step, seeds 0..n-1, speeds 40-90 % of N_c, profiles 45/75/90 in turn."""
    return [scene("2d", **{**BATCH_SMALL, **fields, "run.seed": k, "mill.speed_percent_critical": p,
                           "liner.profile": ("45", "75", "90")[k % 3]})
            for k, p in enumerate(_speeds(n))]


def assert_same_run(a, b):
    """Two Simulations are bit-identical: state, accumulators, events (sorted), time and step index."""
    for u, v in zip(a.state_numpy(), b.state_numpy()):
        np.testing.assert_array_equal(u, v)
    for u, v in zip(a.take_accumulators(), b.take_accumulators()):
        np.testing.assert_array_equal(u, v)
    ea, eb = a.take_events(close_open=True), b.take_events(close_open=True)
    assert len(ea) == len(eb)
    ea, eb = np.sort(ea, order=["kind", "i", "j", "t0"]), np.sort(eb, order=["kind", "i", "j", "t0"])
    for f in ea.dtype.names:
        np.testing.assert_array_equal(ea[f], eb[f], err_msg=f)
    assert a.time == b.time and a.step_index == b.step_index
