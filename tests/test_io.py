"""HDF5 run file (warpmill.io): round trip, units, no overwrite, crash and Ctrl-C safety."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from warpmill.io import UNITS, RunWriter, read_run

N_BALLS, N_WORLDS = 7, 2
SERIES = ["time", "torque", "power_torque", "kinetic_energy", "com_x"]
TOML = 'name = "test mill"\n[mill]\ndiameter = 0.4\n'
SCENE = {"name": "test mill", "mill": {"diameter": 0.4, "lifters": [1, 2, 3], "profile": None},
         "labels": ["a", "b"]}


def static():
    return {"radii": np.full(N_BALLS, 0.015), "masses": np.full(N_BALLS, 0.11),
            "ball_world": np.arange(N_BALLS) % N_WORLDS, "liner_vertices": np.zeros((48, 2)),
            "custom_thing": (np.ones(3), "kg")}


def row(i):
    return {"time": 0.01 * i, "torque": np.array([i, -i], float), "power_torque": 2.0 * i,
            "kinetic_energy": np.array([0.5 * i, 0.25 * i]), "com_x": np.array([1e-3 * i, 0.0])}


def frame(i):
    p = np.arange(N_BALLS * 3, dtype=np.float32).reshape(N_BALLS, 3) + i
    return 0.1 * i, np.array([0.2 * i, 0.2 * i]), p, -p, 2 * p


def writer(path, **kw):
    return RunWriter(path, TOML, SCENE, static(), N_WORLDS, series_names=SERIES, **kw)


def test_flushes_wait_for_flush_seconds(tmp_path):
    """With ``flush_seconds`` a flush waits until that long has passed since the last one (a
    run's file is written about once a second, not every few milliseconds); 0 flushes every
    ``flush_every`` appends; the rows are all in the file at close either way."""
    def rows_on_disk(path):
        with h5py.File(path, "r") as f:
            return f["series"]["time"].shape[0]

    late, now = tmp_path / "late.h5", tmp_path / "now.h5"
    with writer(late, flush_every=1, flush_seconds=0.4) as a, writer(now, flush_every=1) as b:
        for i in range(3):
            a.append_series(row(i))
            b.append_series(row(i))
        assert rows_on_disk(late) == 0 and rows_on_disk(now) == 3
        time.sleep(0.45)
        a.append_series(row(3))
        assert rows_on_disk(late) == 4
    assert rows_on_disk(late) == rows_on_disk(now) + 1 == 4
    with pytest.raises(ValueError, match="flush_seconds = -1.*>= 0"):
        writer(tmp_path / "bad.h5", flush_seconds=-1)
    assert not (tmp_path / "bad.h5").exists()


def test_round_trip(tmp_path):
    path = tmp_path / "run.h5"
    with writer(path, flush_every=3) as w:
        for i in range(10):
            w.append_series(row(i))
        for i in range(4):
            w.append_frame(*frame(i))
        w.write_summary({"power_W": 12.5, "name": "x", "nested": {"a": 1}, "lst": [1, 2]})
        w.write_group("pdp", {"counts": np.eye(3), "edges": (np.linspace(0, 1, 4), "m")},
                      {"revolutions": 3})
    r = read_run(path)
    assert r["status"] == "complete" and w.status == "complete"
    assert r["scene_toml"] == TOML
    assert r["scene"]["mill.diameter"] == 0.4 and list(r["scene"]["mill.lifters"]) == [1, 2, 3]
    assert r["scene"]["name"] == "test mill"
    s = r["series"]
    assert s["time"].shape == (10,) and s["torque"].shape == (10, N_WORLDS)
    assert s["time"].dtype == np.float64
    np.testing.assert_allclose(s["time"], 0.01 * np.arange(10))
    np.testing.assert_allclose(s["power_torque"][:, 1], 2.0 * np.arange(10))  # scalar broadcast
    np.testing.assert_allclose(s["torque"][:, 1], -np.arange(10))
    fr = r["frames"]
    assert fr["positions"].shape == (4, N_BALLS, 3) and fr["positions"].dtype == np.float32
    for i in range(4):
        t, ang, p, v, om = frame(i)
        assert fr["time"][i] == pytest.approx(t)
        np.testing.assert_allclose(fr["liner_angle"][i], ang, rtol=1e-6)
        np.testing.assert_array_equal(fr["positions"][i], p)
        np.testing.assert_array_equal(fr["velocities"][i], v)
        np.testing.assert_array_equal(fr["spins"][i], om)
    np.testing.assert_array_equal(r["model"]["radii"], static()["radii"])
    assert r["summary"] == {"power_W": 12.5, "name": "x", "nested": {"a": 1}, "lst": [1, 2]}
    assert r["analysis"]["pdp"]["attrs"]["revolutions"] == 3
    np.testing.assert_array_equal(r["analysis"]["pdp"]["arrays"]["counts"], np.eye(3))
    with h5py.File(path, "r") as f:
        assert f["summary"].attrs["power_W"] == 12.5
        assert f["analysis/pdp/edges"].attrs["units"] == "m"


def test_units_on_every_dataset(tmp_path):
    path = tmp_path / "run.h5"
    with writer(path) as w:
        w.append_series(row(0))
        w.append_frame(*frame(0))
    with h5py.File(path, "r") as f:
        for grp in ("series", "frames"):
            for name, ds in f[grp].items():
                assert ds.attrs["units"] == UNITS[name], name
        for name in ("radii", "masses", "ball_world", "liner_vertices"):
            assert f["model"][name].attrs["units"] == UNITS[name]
        assert f["model/custom_thing"].attrs["units"] == "kg"
    assert read_run(path)["units"]["power_torque"] == "W"


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "run.h5"
    with writer(path) as w:
        w.append_series(row(1))
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    mtime = os.stat(path).st_mtime_ns
    with pytest.raises(FileExistsError):
        writer(path)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest
    assert os.stat(path).st_mtime_ns == mtime
    with writer(path, overwrite=True) as w:  # explicit overwrite replaces it
        pass
    assert read_run(path)["series"]["time"].shape == (0,)


def test_sigint_handler_restored(tmp_path):
    before = signal.getsignal(signal.SIGINT)
    with writer(tmp_path / "a.h5") as w:
        assert signal.getsignal(signal.SIGINT) != before
        w.append_series(row(0))
    assert signal.getsignal(signal.SIGINT) is before
    with pytest.raises(KeyboardInterrupt):
        with writer(tmp_path / "b.h5") as w:
            w.append_series(row(0))
            raise KeyboardInterrupt
    assert signal.getsignal(signal.SIGINT) is before
    r = read_run(tmp_path / "b.h5")
    assert r["status"] == "interrupted" and r["series"]["time"].shape == (1,)


def test_unknown_series_name_raises(tmp_path):
    with writer(tmp_path / "a.h5") as w:
        with pytest.raises(KeyError, match="UNITS"):
            w.append_series({"time": 0.0, "not_a_quantity": 1.0})
        with pytest.raises(KeyError, match="series_names"):
            w.append_series({"potential_energy": 1.0})  # known unit, but not declared
        with pytest.raises(ValueError):
            w.append_series({"torque": np.zeros(5)})
        w.append_series({"time": 1.0})  # missing series get NaN
    s = read_run(tmp_path / "a.h5")["series"]
    assert s["time"].shape == (1,) and np.isnan(s["torque"]).all()
    with pytest.raises(KeyError, match="UNITS"):
        RunWriter(tmp_path / "b.h5", TOML, SCENE, static(), 1, series_names=["bogus"])
    assert not (tmp_path / "b.h5").exists()


CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    sys.path.insert(0, {testdir!r})
    from test_io import writer, row, frame
    n = 0
    try:
        with writer({path!r}, flush_every=10) as w:
            while True:
                print(n + 1, flush=True)  # announced before it is written
                w.append_series(row(n))
                w.append_frame(*frame(n))
                n += 1
    except KeyboardInterrupt:
        print("interrupted", w.n_series, w.n_frames, flush=True)
""")


def _start_child(path):
    code = CHILD.format(testdir=os.path.dirname(__file__), path=str(path))
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)


def _wait_for(proc, n):
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise AssertionError(f"child ended early, rc={proc.wait()}")
        if int(line) >= n:
            return
    raise AssertionError("child too slow")


def _check_rows(r, n_series, n_frames):
    for name, a in r["series"].items():
        assert a.shape[0] == n_series, name
    for name, a in r["frames"].items():
        assert a.shape[0] == n_frames, name
    for i in range(n_series):
        np.testing.assert_allclose(r["series"]["torque"][i], row(i)["torque"])
    for i in range(n_frames):
        np.testing.assert_array_equal(r["frames"]["positions"][i], frame(i)[2])


def test_sigkill_leaves_flushed_rows(tmp_path):
    path = tmp_path / "run.h5"
    proc = _start_child(path)
    _wait_for(proc, 200)
    live = read_run(path)  # a reader may open the file while the writer runs
    assert live["status"] == "running" and live["series"]["time"].shape[0] >= 190
    # plain h5py too: the file is closed between flushes (an open that meets a flush finds it
    # locked and tries again; the writer holds it for milliseconds)
    for _ in range(200):
        try:
            with h5py.File(path, "r") as f:
                assert f["series/time"].shape[0] >= 190
            break
        except BlockingIOError:
            time.sleep(0.01)
    else:
        raise AssertionError("the file stayed locked for 2 s while the writer ran")
    proc.send_signal(signal.SIGKILL)
    announced = max(int(x) for x in proc.stdout.read().split() or ["0"])
    proc.wait()
    announced = max(announced, 200)
    with h5py.File(path, "r") as f:  # opens as it is: no SWMR, no h5clear
        assert f.attrs["status"] == "running"  # the writer died: never closed
    r = read_run(path)
    assert r["status"] == "running"
    n = r["series"]["time"].shape[0]
    assert 0 < n <= announced
    assert r["frames"]["time"].shape[0] == n  # frames and series flushed together
    _check_rows(r, n, n)
    assert r["scene_toml"] == TOML


def test_sigint_gives_interrupted_and_all_rows(tmp_path):
    path = tmp_path / "run.h5"
    proc = _start_child(path)
    _wait_for(proc, 200)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    last = out.strip().splitlines()[-1].split()
    assert last[0] == "interrupted"
    n_series, n_frames = int(last[1]), int(last[2])
    assert n_series >= 199 and n_frames in (n_series, n_series - 1)
    r = read_run(path)
    assert r["status"] == "interrupted"
    _check_rows(r, n_series, n_frames)
    # plain (non-SWMR) readers open a properly closed file too
    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "interrupted"


def _h5_frames(path) -> int:
    try:
        with h5py.File(path, "r") as f:
            return f["frames/time"].shape[0]
    except (OSError, KeyError):  # not created yet, or the writer is appending right now
        return 0


def test_kill_9_run_opens_with_plain_h5py(tmp_path):
    """``kill -9`` of ``warpmill run --out``: plain h5py (so ParaView, a user's script) opens the
    file as it is, and it holds consistent frames and series up to the last flush."""
    out = tmp_path / "run.h5"
    args = [sys.executable, "-m", "warpmill.cli", "run", "--set", "time.revolutions=50", "--set",
            "time.settle=0.05", "--set", "time.frame_interval=0.005", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while _h5_frames(out) < 12:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "fewer than 12 frames within 120 s"
            time.sleep(0.05)
        time.sleep(0.3)  # kill at some moment between or during appends
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "running" and f.attrs["format"] == "warpmill-run"
        fr = {k: f["frames"][k][()] for k in f["frames"]}
        series = {k: f["series"][k][()] for k in f["series"]}
        radii, shell = f["model/radii"][()], f["scene"].attrs["mill.radius"]
    n = len(fr["time"])
    assert n >= 12 and {len(a) for a in fr.values()} == {n}  # frames flushed together
    assert fr["positions"].shape == (n, len(radii), 3) and np.isfinite(fr["positions"]).all()
    assert np.all(np.diff(fr["time"]) > 0) and np.all(np.isfinite(fr["liner_angle"]))
    assert np.all(np.linalg.norm(fr["positions"][:, :, :2], axis=2) < shell)  # inside the mill
    moved = np.any(fr["positions"][1:] != fr["positions"][:-1], axis=(1, 2))
    assert moved.all() and np.all(np.abs(fr["positions"][:, :, :2]).max(axis=(1, 2)) > 0)  # no fill values
    s_len = {len(a) for a in series.values()}
    assert len(s_len) == 1 and s_len.pop() >= n and np.all(np.diff(series["time"]) > 0)
    assert series["time"][-1] >= fr["time"][-1] - 0.005
    r = read_run(out)
    np.testing.assert_array_equal(r["frames"]["positions"], fr["positions"])


def test_writer_waits_for_a_reader_then_writes(tmp_path, monkeypatch):
    """A reader holding the file open (HDF5 file lock) delays a flush by at most LOCK_WAIT_S."""
    import warpmill.io as wio

    monkeypatch.setattr(wio, "LOCK_WAIT_S", 0.3)
    path = tmp_path / "run.h5"
    w = writer(path, flush_every=1000)
    code = f"import h5py, sys, time\nf = h5py.File({str(path)!r}, 'r')\nprint('open', flush=True)\ntime.sleep(30)"
    reader = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert reader.stdout.readline().strip() == "open"
        for i in range(5):
            w.append_series(row(i))
            w.append_frame(*frame(i))
        t0 = time.monotonic()
        w.flush()
        assert 0.25 < time.monotonic() - t0 < 5
    finally:
        reader.kill()
        reader.wait()
    w.close()
    _check_rows(read_run(path), 5, 5)
