"""``warpmill bench`` machinery on a tiny mill: the settled charge is computed once and
then read from the cache, the timed steps start from it (the charge stays where it
settled, not on the fill lattice), and the report has what it promises."""

import json

import numpy as np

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
    assert res["machine"]["warp"] and res["command"]
    assert png.stat().st_size > 1000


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
