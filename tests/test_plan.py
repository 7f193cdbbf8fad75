"""The step plan and the batch invariants (warpmill.plan): step counts against hand computation,
the still mill (0 % critical) in a sweep, gravity as a batch invariant (a gravity sweep equals
single runs), the critical speed from physics for any gravity, and the viewer stepping by the plan."""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpmill import physics
from warpmill.io import read_run
from warpmill.model import build_model
from warpmill.plan import plan
from warpmill.run import run
from warpmill.scene import SceneError, default_scene
from warpmill.sweep import batch_key, expand_grid, run_id, run_sweep

DT = 1e-4  # s; below t_c/10 = 1.2e-4 s of the 30 mm balls (ball-ball contact)
SHORT = [f"time.dt={DT}", "time.settle=0.05", "time.revolutions=0.3", "time.steady_start_rev=0",
         "media.count=20", "time.sample_interval=0.01", "time.frame_interval=0.05"]


def short(*extra):
    return default_scene().with_overrides(SHORT + list(extra))


def critical_rpm(D, d, g):
    """N_c from the 1 g condition omega_c^2 (R - r) = g."""
    return math.sqrt(g / ((D - d) / 2.0)) * 60.0 / (2.0 * math.pi)


# ----------------------------------------------------------------------------- critical speed
@pytest.mark.parametrize("D, d", [(0.4, 0.03), (0.4, 0.01), (1.2, 0.02), (5.0, 0.1)])
def test_critical_speed_at_standard_gravity_is_the_studys(D, d):
    nc = physics.critical_speed_rpm(D, d)
    assert nc == pytest.approx(42.3 / math.sqrt(D - d), rel=1e-3)  # the study's constant, g = 9.81
    w = nc * 2 * math.pi / 60
    assert w * w * (D - d) / 2 == pytest.approx(9.81, rel=1e-12)  # a ball centre on the shell feels 1 g


def test_critical_speed_scales_with_sqrt_gravity():
    for g in (1.62, 4.0, 9.81, 24.8):
        s = default_scene().with_overrides([f"mill.gravity={g}"])
        nc = s.critical_speed_rpm()
        assert nc == pytest.approx(critical_rpm(0.4, 0.03, g), rel=1e-12)
        assert physics.critical_speed_rpm(0.4, 0.03, g) == pytest.approx(nc, rel=1e-15)
        assert nc / default_scene().critical_speed_rpm() == pytest.approx(math.sqrt(g / 9.81), rel=1e-12)
        # % critical is of this gravity's N_c: the same 75 % is a slower mill on the Moon
        assert s.speed_rpm() == pytest.approx(0.75 * critical_rpm(0.4, 0.03, g), rel=1e-12)
        assert s.percent_critical() == pytest.approx(75.0, rel=1e-12)
    assert physics.critical_speed_rpm(0.4, 0.03, 0.0) == 0.0


# ----------------------------------------------------------------------------- step plan
def test_step_counts_against_hand_computation():
    a = short("time.settle=0.051", "mill.speed_rpm=60", "time.revolutions=0.5",  # period 1 s
              "time.sample_interval=0.002", "time.frame_interval=0.02")
    b = a.with_overrides(["mill.speed_rpm=30", "time.revolutions=1.0", "time.steady_start_rev=0.5"])  # period 2 s
    still = a.with_overrides(["mill.speed_percent_critical=0"])
    p = plan([a, b, still])
    assert p.dt == DT and p.settle_steps == 510 and p.sample_every == 20 and p.frame_every == 200
    t_c = 2 * math.pi * math.sqrt((0.2 - 0.015) / 9.81)  # a still mill's "revolution": one at 100 % critical
    assert [w.rotation_steps for w in p.worlds] == [5000, 20000, math.ceil(0.5 * t_c / DT)]
    assert [w.end_step for w in p.worlds] == [5510, 20510, 510 + math.ceil(0.5 * t_c / DT)]
    assert p.worlds[2].still and p.worlds[2].period == pytest.approx(t_c, rel=1e-12)
    assert p.rotation_steps == 20000 and p.total_steps == 20510  # the longest world's budget
    assert p.end_time(0) == pytest.approx(0.551, rel=1e-12)
    # stops of the run loop: samples every 20 steps from 0 while settling, then from step 510
    stops, k = [], 0
    while k < p.total_steps:
        k += p.chunk(k, p.total_steps)
        stops.append(k)
    want_settle = list(range(20, 510, 20)) + [510]
    assert stops[:len(want_settle)] == want_settle
    assert stops[len(want_settle):] == list(range(530, 20511, 20))
    assert [k for k in stops if p.is_sample(k)] == list(range(20, 501, 20)) + list(range(530, 20511, 20))
    assert [k for k in stops if p.is_frame(k)] == [200, 400] + list(range(710, 20511, 200))
    assert p.chunk(500, None) == 10 and p.chunk(510, None) == 20  # no end: the live viewer
    assert plan(short("time.settle=0.05")).settle_steps == 500  # 0.05 / 1e-4 = 500, not 501


def test_run_steps_by_the_plan():
    s = short("time.settle=0.0203", "mill.speed_rpm=100", "time.revolutions=0.25",  # 0.15 s
              "time.sample_interval=0.004", "time.frame_interval=0.02")
    res = run(s)
    settle, rot = 203, 1500  # 0.0203 s and 0.25 x 0.6 s at 1e-4 s a step
    assert res.summary["steps"] == settle + rot
    k = np.round(res.series["time"] / DT).astype(int)
    want = list(range(40, settle, 40)) + [settle] + list(range(settle + 40, settle + rot + 1, 40))
    if rot % 40:
        want.append(settle + rot)  # the last, partial interval is closed
    assert k.tolist() == want
    # a batch turns for its longest world: 0.25 revolutions at 100 rpm and 0.125 at 50 rpm both take 0.15 s
    slow = s.with_overrides(["mill.speed_rpm=50", "time.revolutions=0.125"])
    both = run([s, slow])
    assert both.summary["steps"] == settle + rot
    assert both.series["revolution"][-1].tolist() == pytest.approx([0.25, 0.125], rel=1e-9)


def test_batch_refuses_what_it_cannot_share():
    with pytest.raises(SceneError, match=r"mill\.gravity.*world 1.*share mill\.gravity"):
        build_model([short(), short("mill.gravity=4.0")])
    with pytest.raises(SceneError, match=r"time\.settle"):
        run([short(), short("time.settle=0.1")])
    with pytest.raises(SceneError, match=r"time\.sample_interval"):
        plan([short(), short("time.sample_interval=0.02")])
    with pytest.raises(SceneError, match=r"time step.*world 1"):
        plan([short(), short("time.dt=5e-5")])
    assert batch_key(short()) != batch_key(short("mill.gravity=4.0"))
    plan([short(), short("mill.speed_rpm=20", "liner.profile=90", "run.seed=3", "time.revolutions=1")])


def test_no_gravity_needs_a_speed_in_rpm():
    with pytest.raises(SceneError, match=r"mill\.speed_percent_critical = 75.*mill\.gravity = 0.*mill\.speed_rpm"):
        plan(short("mill.gravity=0"))
    with pytest.raises(SceneError, match=r"mill\.speed_rpm = 0 at mill\.gravity = 0"):
        plan(short("mill.gravity=0", "mill.speed_rpm=0"))
    p = plan(short("mill.gravity=0", "mill.speed_rpm=30"))  # 2 s a revolution
    assert p.worlds[0].rotation_steps == round(0.3 * 2.0 / DT)


# ----------------------------------------------------------------------------- sweeps
def test_gravity_sweep_equals_single_runs(tmp_path):
    base = short('run.precision="float64"', "mill.speed_rpm=40")  # same speed and steps at every g
    scenes = expand_grid(base, {"mill.gravity": [4.0, 9.81]})
    rows = run_sweep(scenes, tmp_path, workers=1, batch=16, progress=False)
    assert rows.done == 2 and rows.failed == 0
    for s in scenes:
        alone = run(s)
        f = read_run(tmp_path / "runs" / f"{run_id(s)}.h5")
        assert f["summary"]["batch_worlds"] == 1  # gravity is a batch invariant
        for route in ("power_torque", "power_balance", "power_dissipation"):
            assert f["summary"][route + "_W"] == pytest.approx(alone.summary[route + "_W"], rel=1e-6), route
        for k in ("potential_energy", "kinetic_energy"):  # the end state
            assert np.ravel(f["series"][k])[-1] == pytest.approx(alone.series[k][-1, 0], rel=1e-6), k
    p4, p9 = (read_run(tmp_path / "runs" / f"{run_id(s)}.h5")["summary"]["power_balance_W"] for s in scenes)
    assert p9 > 1.5 * p4  # P = omega M g xbar: the heavier mill draws more


def test_still_mill_grid_point_runs_through_a_sweep(tmp_path):
    scenes = expand_grid(short(), {"mill.speed_percent_critical": [0, 60]})
    rows = run_sweep(scenes, tmp_path, workers=1, progress=False)
    assert rows.done == 2 and rows.failed == 0, [r["error"] for r in rows]
    f = read_run(tmp_path / "runs" / f"{run_id(scenes[0])}.h5")
    t_c = 2 * math.pi * math.sqrt((0.2 - 0.015) / 9.81)  # s; 0.3 revolutions at 100 % critical
    steps = 500 + math.ceil(0.3 * t_c / DT)
    assert f["summary"]["steps"] == steps
    assert f["series"]["time"][-1] == pytest.approx(steps * DT, rel=1e-9)
    assert f["summary"]["power_torque_W"] == 0.0 and f["summary"]["power_balance_W"] == 0.0  # omega = 0
    assert np.all(f["frames"]["liner_angle"] == 0.0)


# ----------------------------------------------------------------------------- viewer
def test_live_viewer_steps_by_the_plan():
    from viewer.frames import LiveSource

    s = short("time.settle=0.0203", "time.sample_interval=0.004", "time.frame_interval=0.008")
    src = LiveSource(s)
    try:
        stops = []
        for _ in range(10):
            src.advance()
            stops.append(src.sim.step_index)
        assert stops == [40, 80, 120, 160, 200, 203, 243, 283, 323, 363]
        assert src.rotating and src.n_power_samples == 4 and src.n_window_frames == 2  # frames at 283, 363
    finally:
        src.sim.close()
    with pytest.raises(SceneError, match=r"mill\.gravity = 0: the live viewer"):  # its speed control is in % of N_c
        LiveSource(short("mill.gravity=0", "mill.speed_rpm=30"))
