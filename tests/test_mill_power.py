"""The reference mill: three routes to the power agree; energy bookkeeping closes;
above critical speed the charge centrifuges and the power falls (SPEC §2)."""

import math

import numpy as np
import pytest

from helpers import scene
from warpmill.engine import Simulation
from warpmill.run import run

ROUTES = ("power_torque", "power_balance", "power_dissipation")


@pytest.fixture(scope="module")
def reference_run():
    """The embedded reference mill (2D, 75 % critical), 5 revolutions, steady 2-5."""
    return run(scene("2d"))


def test_three_power_routes_agree(reference_run):
    """Tolerance: 3 combined standard errors of the per-revolution means (the routes
    differ by dE/dt and Omega dL/dt, whose window means are noise), plus 1 % for the
    integrator's energy error at dt = t_c/40 (bounded by the closure test)."""
    st = reference_run.steady[0]
    p = st["power_torque"]
    assert p > 0
    for a in ROUTES:
        for b in ROUTES:
            if a < b:
                tol = 3 * math.hypot(st[a + "_stderr"], st[b + "_stderr"]) + 0.01 * p
                assert abs(st[a] - st[b]) < tol, (a, st[a], b, st[b], tol)
    # the noise estimate is real, not zero
    assert 0 < st["power_torque_stderr"] < 0.2 * p


def test_energy_bookkeeping_closes(reference_run):
    """Work of the liner = energy dissipated in contacts + change of the charge's
    mechanical and elastic energy, over the steady window (to the integrator's error)."""
    s = reference_run.series
    rev = s["revolution"][:, 0]
    i0, i1 = np.searchsorted(rev, 2.0), len(rev) - 1
    e = s["kinetic_energy"][:, 0] + s["potential_energy"][:, 0] + s["elastic_energy"][:, 0]
    work = s["work_liner"][i1, 0] - s["work_liner"][i0, 0]
    diss = s["dissipated_energy"][i1, 0] - s["dissipated_energy"][i0, 0]
    de = e[i1] - e[i0]
    assert work > 10.0
    assert abs(work - diss - de) < 0.02 * work  # verlet at t_c/40: ~0.3 %; symplectic Euler ~3 %


def test_power_is_mill_scaled(reference_run):
    st = reference_run.steady[0]
    summ = reference_run.summary
    # 2D slice one ball diameter (30 mm) thick, mill length 0.4 m
    assert summ["power_torque_W"] == pytest.approx(st["power_torque"] * 0.4 / 0.03)
    assert summ["power_torque_W_per_m"] == pytest.approx(st["power_torque"] / 0.03)


def test_centrifuging_above_critical_power_falls(reference_run):
    s = scene("2d", **{"mill.speed_percent_critical": 150.0, "time.revolutions": 3.0,
                       "time.steady_start_rev": 1.0})
    sim = Simulation(s, threads=1)
    fast = run(s, sim=sim)
    p_ref = reference_run.steady[0]["power_torque"]
    p_fast = fast.steady[0]["power_torque"]
    assert p_fast < 0.35 * p_ref
    # the charge rides round with the liner: every ball turns at the mill's angular speed
    x, v, _ = sim.state_numpy()
    rho2 = x[:, 0] ** 2 + x[:, 1] ** 2
    ball_omega = (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]) / rho2
    assert np.mean(np.abs(ball_omega / s.omega() - 1.0) < 0.05) > 0.75  # pinned to the liner
    # as a whole it turns with the liner: its angular momentum about the axis is that of a rigid
    # body turning at the mill's speed (mass-weighted; a mean of the balls' own angular speeds
    # would weigh a loose ball near the axis by 1 / rho^2)
    m = sim.model.mass
    spin_ratio = np.sum(m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])) / (s.omega() * np.sum(m * rho2))
    assert spin_ratio == pytest.approx(1.0, abs=0.05)
    assert np.mean(np.sqrt(rho2) > 0.2 - 0.015 - 2.5 * 0.03) > 0.9  # on the liner: the outer two layers
