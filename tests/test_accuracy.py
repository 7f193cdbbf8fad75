"""``warpmill accuracy``: the work-precision benchmarks measure what they claim (known
convergence orders, known inputs), record an unstable forced step instead of crashing,
and the command writes its JSON, tables and plot."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from warpmill import accuracy as A
from warpmill.accuracy_report import mean_value

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


# ----------------------------------------------------------------------------- head-on impact
def test_head_on_verlet_second_order():
    """Verlet's phase-averaged restitution bias falls ~4x per halving of dt and is ~0 at t_c/200;
    the contact duration agrees with t_c = pi / (omega_n sqrt(1 - zeta^2))."""
    rows = {s: A.head_on(s, "verlet", "float32", repeats=1) for s in (20.0, 40.0, 80.0, 200.0)}
    for r in rows.values():
        assert r["status"] == "ok", r["message"]
        assert r["restitution_exact"] == 0.4
    err = {s: r["restitution_error"] for s, r in rows.items()}
    assert err[20.0] > err[40.0] > err[80.0] > err[200.0]
    assert 3.0 < err[20.0] / err[40.0] < 5.0 and 3.0 < err[40.0] / err[80.0] < 5.0
    assert err[200.0] < 5e-4
    assert rows[40.0]["restitution"] == pytest.approx(0.4, rel=6e-3)
    # one impact can be off by the jump at the phase threshold: first order, larger than the mean
    assert rows[40.0]["restitution_error_worst"] > 5 * err[40.0]
    ct = {s: r["contact_time_error"] for s, r in rows.items()}
    assert ct[20.0] > ct[40.0] > ct[80.0] and ct[200.0] < 1e-4
    m = math.pi * 0.03**3 / 6 * 7800.0
    le = math.log(0.4)
    zeta = -le / math.sqrt(math.pi**2 + le * le)
    tc = math.pi / (math.sqrt(4e5 / (m / 2)) * math.sqrt(1 - zeta**2))
    assert rows[200.0]["contact_time_s"] == pytest.approx(tc, rel=1e-4)
    assert rows[200.0]["contact_time_exact_s"] == pytest.approx(tc, rel=1e-12)


def test_head_on_symplectic_euler_first_order():
    """Symplectic Euler's dashpot sees the half-step lagged velocity: halving dt halves the error."""
    err = {s: A.head_on(s, "symplectic_euler", "float32", repeats=1)["restitution_error"] for s in (40.0, 80.0, 160.0)}
    assert 1.6 < err[40.0] / err[80.0] < 2.5
    assert 1.6 < err[80.0] / err[160.0] < 2.5
    assert err[40.0] > 2 * A.head_on(40.0, "verlet", "float32", repeats=1)["restitution_error"]


# ----------------------------------------------------------------------------- other micro benchmarks
def test_energy_and_incline_errors():
    e = A.energy_drift(20.0, "verlet", "float32", duration=0.1)
    assert e["status"] == "ok" and e["collisions_seen"] > 50
    assert 0 < e["energy_error"] < 0.05 and e["energy_error_end"] <= e["energy_error"]
    roll = A.incline(10.0, "verlet", "float64", tilt=20.0, duration=0.05)
    assert roll["benchmark"] == "incline_roll" and roll["rolls"]
    assert roll["acceleration_exact"] == pytest.approx(9.81 * math.sin(math.radians(20)) / 1.5)
    # the soft contact rolls on r - overlap, the static overlap m g cos(theta) / k_n: the only
    # difference from the rigid value, a = g sin(theta) / (1 + 1/2 (r / (r - overlap))^2)
    th, r = math.radians(20), 0.015
    overlap = 7800.0 * math.pi * 0.03**3 / 6 * 9.81 * math.cos(th) / 4e5
    soft = 9.81 * math.sin(th) / (1 + 0.5 * (r / (r - overlap)) ** 2)
    rigid = 9.81 * math.sin(th) / 1.5
    assert roll["acceleration"] == pytest.approx(soft, rel=1e-8)
    assert roll["acceleration_soft"] == pytest.approx(soft, rel=1e-12) and roll["acceleration_error_soft"] < 1e-8
    assert roll["acceleration_error"] == pytest.approx((rigid - soft) / rigid, rel=1e-3)
    slide = A.incline(10.0, "verlet", "float64", tilt=60.0, duration=0.05)
    assert slide["benchmark"] == "incline_slide" and not slide["rolls"]
    th = math.radians(60)
    assert slide["acceleration_exact"] == pytest.approx(9.81 * (math.sin(th) - 0.3 * math.cos(th)))
    assert slide["acceleration_error"] < 1e-9


# ----------------------------------------------------------------------------- mill error functions
def _series(work, diss, energy, revs):
    n = len(revs)
    return {"revolution": np.array(revs)[:, None], "work_liner": np.array(work)[:, None],
            "dissipated_energy": np.array(diss)[:, None], "kinetic_energy": np.array(energy)[:, None],
            "potential_energy": np.zeros((n, 1)), "elastic_energy": np.zeros((n, 1))}


def test_energy_closure_known_input():
    s = _series(work=[0, 10, 110, 210], diss=[0, 9, 104, 200], energy=[1, 2, 3, 5], revs=[0, 1, 2, 3])
    # steady window from revolution 1: W = 200, D = 191, dE = 3 -> (200 - 191 - 3) / 200
    assert A.energy_closure(s, 1.0) == pytest.approx(6 / 200)


def _fake_run(seed, spc, power, toe, shoulder):
    return {"benchmark": "mill_run", "integrator": "verlet", "precision": "float32", "steps_per_contact": spc,
            "dt_s": 1e-5, "status": "ok", "message": "", "wall_s": 2.0, "cpu_s": 1.0, "steps": 100, "seed": seed,
            "balls": 44, "particle_steps_per_s": 1.0, "power_balance_W": 1.0, "power_dissipation_W": 1.0,
            "energy_closure": -0.01, "power_W": float(np.mean(power)), "power_per_revolution_W": list(power),
            "toe_deg": mean_value(toe, True), "toe_per_revolution_deg": list(toe),
            "shoulder_deg": mean_value(shoulder, True), "shoulder_per_revolution_deg": list(shoulder)}


def test_mill_noise_and_errors_known_input():
    """Pooled spreads, standard errors and errors against the reference, on made-up runs."""
    ref = [_fake_run(0, 200, [99, 101], [359, 1], [40, 42]), _fake_run(1, 200, [101, 103], [1, 3], [42, 44])]
    case = [_fake_run(0, 40, [104, 106], [4, 6], [50, 52]), _fake_run(1, 40, [106, 108], [6, 8], [52, 54])]
    pooled = A.pooled_noise([ref, case])
    # every revolution is 1 from its run's mean (angles across 0/360 too); run means 1 from the case mean
    for name in ("power", "toe", "shoulder"):
        assert pooled[name]["rev_std"] == pytest.approx(math.sqrt(2.0))
        assert pooled[name]["seed_std"] == pytest.approx(math.sqrt(2.0))
        assert (pooled[name]["rev_dof"], pooled[name]["seed_dof"]) == (4, 2)
    r = A.aggregate_mill(ref, pooled)
    c = A.mill_errors(A.aggregate_mill(case, pooled), r)
    assert r["power_W"] == pytest.approx(101.0) and r["toe_deg"] == pytest.approx(1.0)
    assert c["power_W"] == pytest.approx(106.0)
    assert c["power_error"] == pytest.approx(5 / 101)
    assert c["toe_error"] == pytest.approx(5.0) and c["shoulder_error"] == pytest.approx(10.0)
    se = max(math.sqrt(2.0) / math.sqrt(4), math.sqrt(2.0) / math.sqrt(2))  # rev: /sqrt(4 revs), seed: /sqrt(2)
    assert c["power_noise_W"] == pytest.approx(se)
    assert c["power_error_noise"] == pytest.approx(math.sqrt(2) * se / 101)
    assert c["energy_closure_error"] == pytest.approx(0.01)
    assert c["cpu_s"] == 1.0 and c["wall_s"] == 2.0


# ----------------------------------------------------------------------------- unstable points
def test_unstable_forced_points_are_recorded():
    """dt = 2 t_c (forced): each benchmark returns status 'unstable' with the cause, no exception."""
    r = A.head_on(0.5, "verlet", "float32", repeats=1)
    assert r["status"] == "unstable" and "restitution" in r["message"]
    assert "restitution_error" not in r
    e = A.energy_drift(0.5, "verlet", "float32", duration=0.2)
    assert e["status"] == "unstable" and e["message"]
    m = A.mill_case(0.67, "verlet", "float32", 0, ['domain.dimension="2d"', "time.settle=0.3",
                                                    "time.revolutions=1.0", "time.steady_start_rev=0.0"])
    assert m["status"] == "unstable" and "t_c/10" in m["message"]
    agg = A.aggregate_mill([m])
    assert agg["status"] == "unstable" and "power_error" not in A.mill_errors(agg, agg)


def test_report_of_an_unstable_point_renders(tmp_path):
    rows = [A.head_on(s, "verlet", "float32", repeats=1) for s in (0.5, 20.0)]
    report = {"command": "test", "quick": True, "machine": A.machine_info(), "total_wall_s": 1.0,
              "settings": {"clock": "cpu"}, "benchmarks": {"head_on": {"settings": {}, "cases": rows}},
              "quantities": [{"benchmark": b, "key": k, "label": lab, "definition": d, "unit": u}
                             for b, k, lab, d, u in A.QUANTITIES if b == "head_on"],
              "default": {}}
    md = A.markdown(report)
    assert "| unstable |" in md and "- unstable verlet float32 t_c/0.5" in md
    A.plot(report, tmp_path / "a.png")
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    json.loads(A.to_json(report))


# ----------------------------------------------------------------------------- the command
def test_cli_quick_no_mill(tmp_path):
    out = tmp_path / "acc"
    p = subprocess.run([sys.executable, "-m", "warpmill.cli", "accuracy", "--quick", "--no-mill", "-o", str(out)],
                       capture_output=True, text=True, timeout=300, env=ENV)
    assert p.returncode == 0, p.stderr
    rep = json.loads((out / "accuracy.json").read_text())
    assert rep["format"] == "warpmill-accuracy" and rep["quick"] is True
    assert set(rep["benchmarks"]) == {"head_on", "energy", "incline_roll", "incline_slide"}
    assert rep["settings"]["steps_per_contact"] == [5.0, 10.0, 20.0, 40.0]
    assert {q["key"] for q in rep["quantities"]} == {"restitution_error", "restitution_error_worst",
                                                     "contact_time_error", "energy_error", "acceleration_error"}
    for name, b in rep["benchmarks"].items():
        assert len(b["cases"]) == 2 * 2 * 4
        for r in b["cases"]:
            assert {"integrator", "precision", "steps_per_contact", "dt_s", "status", "wall_s", "cpu_s",
                    "steps"} <= set(r)
            assert r["status"] == "ok" and r["cpu_s"] > 0
    for r in rep["benchmarks"]["head_on"]["cases"]:
        assert {"restitution", "restitution_error", "contact_time_s", "contact_time_error"} <= set(r)
    assert rep["default"]["head_on.restitution_error"] < 0.01
    assert "machine" in rep and rep["machine"]["cores"] >= 1
    md = (out / "accuracy.md").read_text()
    assert "# warpmill accuracy report" in md and "| integrator | precision | steps/t_c |" in md
    assert "Head-on impact" in md and "Reference mill" not in md
    assert (out / "accuracy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_bad_option():
    p = subprocess.run([sys.executable, "-m", "warpmill.cli", "accuracy", "--precisions", "float16"],
                       capture_output=True, text=True, timeout=60, env=ENV)
    assert p.returncode == 2 and "float16" in p.stderr
