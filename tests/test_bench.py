"""``warpmill bench`` machinery on a tiny mill: the settled charge is computed once and
then read from the cache, the timed steps start from it (the charge stays where it
settled, not on the fill lattice), and the report has what it promises."""

import json

import numpy as np
import pytest

import warpmill.bench as bench
from warpmill.cli import main


def _tiny(monkeypatch, tmp_path):
    monkeypatch.setenv("WARPMILL_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(bench, "TURN_REVOLUTIONS", 0.05)
    monkeypatch.setattr(bench, "WARM_STEPS", 20)
    case = bench.Case("2d tiny", ['domain.dimension="2d"', "media.count=30", "time.settle=0.15"], "dims")
    monkeypatch.setattr(bench, "CASES", [case])
    return case


def test_settled_charge_is_cached_and_settled(monkeypatch, tmp_path):
    case = _tiny(monkeypatch, tmp_path)
    scenes = bench.scenes_of(case, "cpu")
    first = bench.settled_charge(scenes, "cpu", log=lambda s: None)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    again = bench.settled_charge(scenes, "cpu", log=lambda s: (_ for _ in ()).throw(AssertionError(s)))
    np.testing.assert_array_equal(first["x"], again["x"])
    # settled: the charge sits in the bottom of the mill, far below the fill's top
    from warpmill.model import build_model

    x0 = build_model(scenes).x0
    assert first["x"][:, 1].mean() < x0[:, 1].mean()
    assert int(first["steps"]) > 0.15 / build_model(scenes).dt
    assert first["theta"][0] != 0.0  # it turned before it was cached


def test_bench_cli_json_and_plot(monkeypatch, tmp_path):
    _tiny(monkeypatch, tmp_path)
    out, png = tmp_path / "b.json", tmp_path / "b.png"
    assert main(["bench", "--steps", "50", "--threads", "1", "--groups", "dims", "--json", str(out),
                 "--plot", str(png)]) == 0
    res = json.loads(out.read_text())
    (row,) = res["cases"]
    assert row["balls"] == 30 and row["steps"] == 50 and row["threads"] == 1
    assert row["particle_steps_per_s"] == row["balls"] * row["steps"] / row["seconds"]
    ph = row["phases_us_per_step"]
    assert 0 <= ph["neighbor_build"] <= row["us_per_step"]
    assert row["bytes_per_ball"] > 100 and row["memory_bytes"]["total"] == row["bytes_per_ball"] * 30
    assert row["device_pool_bytes"] is None  # measured only in a GPU's memory pool
    assert row["engine"] == {"pair_list": "half", "device_loop": False, "list_layout": "rows",
                             "kernels": "2d-f32-friction-shell-segments-half-list"}
    assert res["machine"]["warp"] and res["command"]
    assert png.stat().st_size > 1000


def test_turn_before_timing_is_its_own_charge_and_is_checked(monkeypatch, tmp_path, capsys):
    """``--turn`` turns the settled charge that many revolutions of the slowest world before it
    is timed: its own cached charge, whose liner has turned that many revolutions (the still
    settle adds none), recorded in the JSON; a turn outside (0, 20] is refused by name."""
    import math

    case = _tiny(monkeypatch, tmp_path)
    scenes = bench.scenes_of(case, "cpu")
    short = bench.settled_charge(scenes, "cpu", log=lambda s: None)
    long = bench.settled_charge(scenes, "cpu", log=lambda s: None, turn=0.1)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2
    for ch, rev in ((short, 0.05), (long, 0.1)):  # |theta|: the drive's sense is the scene's
        assert abs(float(ch["theta"][0])) == pytest.approx(2 * math.pi * rev, rel=0.01)
    out = tmp_path / "b.json"
    assert main(["bench", "--steps", "20", "--threads", "1", "--groups", "dims", "--turn", "0.1",
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["turn_revolutions_before_timing"] == 0.1
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2  # the 0.1 charge, from the cache
    for bad in ("0", "-1", "25", "nan"):
        assert main(["bench", "--steps", "20", "--turn", bad]) != 0
        assert "--turn" in capsys.readouterr().err
    with pytest.raises(ValueError, match="turn"):
        bench.settled_charge(scenes, "cpu", turn=0.0)


def test_bench_times_the_engine_options(monkeypatch, tmp_path):
    """--pair-list, --device-loop and --list-layout reach the timed Simulation (one thread)."""
    _tiny(monkeypatch, tmp_path)
    out = tmp_path / "b.json"
    assert main(["bench", "--steps", "20", "--groups", "dims", "--pair-list", "lanes", "--device-loop",
                 "--list-layout", "columns", "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())["cases"]
    assert row["engine"] == {"pair_list": "lanes", "device_loop": True, "list_layout": "columns",
                             "kernels": "2d-f32-friction-shell-segments-rows-4"}
    assert row["threads"] == 1
    assert main(["bench", "--steps", "20", "--device-loop", "--threads", "1", "2"]) == 2


def test_step_traffic_is_bounded_by_the_memory_it_touches():
    """The bytes a step must move per ball lie between the state it must read and write
    (7 vectors in, 7 out) and twice everything the simulation holds; float64 moves more."""
    from helpers import scene
    from warpmill.engine import Simulation

    got = {}
    for prec in ("float32", "float64"):
        sim = Simulation(scene("3d", **{"run.precision": prec}), threads=1)
        sim.step(5)
        ft = 8 if prec == "float64" else 4
        t = sim.step_traffic_bytes()
        assert 2 * 7 * 3 * ft < t < 2 * sim.memory_bytes()["per_ball"]
        got[prec] = t
    assert got["float64"] > 1.5 * got["float32"]


def test_compiled_out_terms_are_out_and_the_rest_is_in():
    """The kernels the 'terms' benchmark times: without ball-ball contacts two overlapping balls
    feel only gravity; without the liner a ball pressed into the shell does; the full kernel
    pushes both (so the split measures what it names)."""
    from helpers import scene
    from warpmill.engine import Simulation

    s = scene("2d", **{"liner.kind": "plain"})
    r = 0.015
    pair = [[-r + 5e-4, 0.0, 0.0], [r - 5e-4, 0.0, 0.0]]  # 1 mm overlap, far from the shell
    wall = [[0.0, -0.2 + r - 5e-4, 0.0]]  # 0.5 mm into the shell
    weight = s.materials.ball_ball.kn * 1e-3  # k delta of the pair: far above m g
    for out, pushes_pair, pushes_wall in (((), True, True), (("ball_ball",), False, True), (("liner",), True, False)):
        for x, expect, k in ((pair, pushes_pair, "pair"), (wall, pushes_wall, "wall")):
            sim = Simulation(s, positions=x, threads=1, overlaps="allow", compile_out=out)
            sim.step(1)
            f = np.abs(sim.force.numpy()[:, :2]).max()
            assert (f > 0.1 * weight / (2 if k == "wall" else 1)) == expect, (out, k, f)
    with pytest.raises(ValueError, match="compile_out"):
        Simulation(s, compile_out=("gravity",))


def test_terms_group_runs(monkeypatch, tmp_path):
    case = _tiny(monkeypatch, tmp_path)
    monkeypatch.setattr(bench, "TERMS", [case])
    res = bench.run_bench("cpu", steps=30, groups=["terms"], log=lambda s: None)
    (t,) = res["terms"]
    assert set(t["variants_us"]) == {"full", "no_liner", "no_ball_ball", "neither"}
    assert set(t["kernels_us"]) == {"pairs", "step", "neighbor_build"}  # CPU: the half list's pair pass
    assert t["balls"] == 30 and all(v > 0 for v in t["kernels_us"].values())
    # the step is its kernels: the pair pass and the rest
    assert t["step_us"] == pytest.approx(t["kernels_us"]["pairs"] + t["kernels_us"]["step"])
    assert t["ball_ball_us"] == t["kernels_us"]["pairs"]


def test_batch_group_starts_each_world_from_its_settled_charge(monkeypatch, tmp_path):
    """The batch cases (worlds that differ in speed and lifter) time from their settled
    charge: positions go back to their own worlds (a crash before: explicit positions were
    for one world only)."""
    monkeypatch.setenv("WARPMILL_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(bench, "TURN_REVOLUTIONS", 0.05)
    monkeypatch.setattr(bench, "WARM_STEPS", 20)
    case = bench.Case("2d tiny, batch of 3", ['domain.dimension="2d"', "media.count=12", "time.settle=0.15"],
                      "batch", worlds=3)
    monkeypatch.setattr(bench, "CASES", [case])
    scenes = bench.scenes_of(case, "cpu")
    charge = bench.settled_charge(scenes, "cpu", log=lambda s: None)
    assert list(charge["counts"]) == [12, 12, 12]
    from warpmill.engine import Simulation

    sim = Simulation(scenes, positions=bench.charge_positions(charge), velocities=charge["v"], spins=charge["w"],
                     overlaps="allow")
    x, v, _ = sim.state_numpy()
    np.testing.assert_array_equal(x, charge["x"])
    np.testing.assert_array_equal(v, charge["v"])
    # every world has its 12 balls, settled in the bottom half of its mill (own frame)
    np.testing.assert_array_equal(np.bincount(sim.model.ball_world), [12, 12, 12])
    assert np.all(np.linalg.norm(x[:, :2], axis=1) < scenes[0].mill.radius)
    assert np.all(x[:, 1] < 0)
    sim.close()
    out = tmp_path / "b.json"
    assert main(["bench", "--steps", "30", "--threads", "1", "--groups", "batch", "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())["cases"]
    assert row["worlds"] == 3 and row["balls"] == 36
