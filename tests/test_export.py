"""ParaView files of a run (warpmill.export, ``warpmill export``, run.xmf beside ``warpmill run
--out``): the XDMF matches the run file, meshio (and VTK's own readers, where installed) read
the frames back, and bad input writes nothing."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest

from warpmill.export import write_vtk, write_xdmf
from warpmill.io import RunWriter

SHORT = ["--set", "time.revolutions=0.3", "--set", "time.steady_start_rev=0", "--set", "time.settle=0.05",
         "--no-progress"]
def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def tree_digest(d: Path) -> dict:
    return {p.name: digest(p) for p in sorted(d.iterdir())}


@pytest.fixture(scope="module")
def run_file(run_cli, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "run.h5"
    p = run_cli("run", *SHORT, "--out", out)
    assert p.returncode == 0, p.stderr
    assert f"ParaView: {out.with_suffix('.xmf')}" in p.stderr
    return out


def frames(path) -> dict:
    with h5py.File(path, "r") as f:
        out = {k: f["frames"][k][()] for k in f["frames"]}
        out.update(radii=f["model/radii"][()], ball_world=f["model/ball_world"][()],
                   liner_vertices=f["model/liner_vertices"][()], liner_counts=f["model/liner_counts"][()],
                   radius=f["scene"].attrs["mill.radius"])
    return out


# -- an XDMF reader for the checks: plain HDF items and hyperslabs ------------------------
def resolve(item: ET.Element, base: Path) -> np.ndarray:
    """The array a DataItem stands for; asserts that its Dimensions and type match the HDF5 data."""
    if item.get("ItemType") == "HyperSlab":
        sel, src = [c for c in item if c.tag == "DataItem"]
        start, stride, count = np.array(sel.text.split(), int).reshape(3, -1)
        assert tuple(count) == tuple(int(x) for x in item.get("Dimensions").split())
        data = resolve(src, base)
        return data[tuple(slice(s, s + c * st, st) for s, st, c in zip(start, stride, count))]
    assert item.get("Format") == "HDF"
    name, path = item.text.strip().split(":")
    with h5py.File(base / name, "r") as f:
        ds = f[path]
        assert tuple(int(x) for x in item.get("Dimensions").split()) == ds.shape, path
        kind = {"Float": "f", "Int": "i", "UInt": "u"}[item.get("NumberType")]
        assert (ds.dtype.kind, ds.dtype.itemsize) == (kind, int(item.get("Precision"))), path
        return ds[()]


def grids(xmf: Path) -> dict:
    root = ET.parse(xmf).getroot()
    assert root.tag == "Xdmf" and root.get("Version").startswith("3")
    (domain,) = list(root)
    out = {}
    for g in domain.findall("Grid"):
        assert g.get("GridType") == "Collection" and g.get("CollectionType") == "Temporal"
        out[g.get("Name")] = g.findall("Grid")
    return out


def grid_arrays(g: ET.Element, base: Path) -> dict:
    out = {"time": float(g.find("Time").get("Value")),
           "points": resolve(g.find("Geometry/DataItem"), base).reshape(-1, 3),
           "cells": resolve(g.find("Topology/DataItem"), base)}
    for a in g.findall("Attribute"):
        out[a.get("Name")] = resolve(a.find("DataItem"), base).reshape((-1, 3) if a.get("AttributeType") == "Vector"
                                                                        else (-1,))
    return out


def expected_liner(fr: dict, k: int) -> np.ndarray:
    """The liner polygons of /model turned by frame k's angle (as the viewer turns them)."""
    a = float(fr["liner_angle"][k, 0])
    c, s = np.cos(a), np.sin(a)
    return fr["liner_vertices"][:, :2] @ np.array([[c, s], [-s, c]])


# -- XDMF ---------------------------------------------------------------------------
def test_xdmf_dataset_paths_and_shapes_match_the_run_file(run_file):
    xmf, side = run_file.with_suffix(".xmf"), Path(str(run_file.with_suffix(".xmf")) + ".h5")
    assert xmf.exists() and side.exists()
    fr = frames(run_file)
    n_frames, n_balls = fr["positions"].shape[:2]
    g = grids(xmf)
    assert set(g) == {"balls", "liner"}
    assert len(g["balls"]) == len(g["liner"]) == n_frames >= 5
    items = 0
    for name in ("balls", "liner"):
        for i, grid in enumerate(g[name]):
            assert float(grid.find("Time").get("Value")) == fr["time"][i]
            for slab in grid.iter("DataItem"):
                if slab.get("ItemType") == "HyperSlab":  # row i of a (F, ...) dataset, every column
                    sel = np.array(slab.find("DataItem").text.split(), int).reshape(3, -1)
                    shape = tuple(int(x) for x in slab.findall("DataItem")[1].get("Dimensions").split())
                    assert shape[0] == n_frames and sel[0, 0] == i and not sel[0, 1:].any()
                    assert (sel[1] == 1).all() and tuple(sel[2]) == (1,) + shape[1:]
            for item in grid.iter("DataItem"):
                if item.get("Format") == "HDF":
                    resolve(item, xmf.parent)  # file, path, Dimensions and type checked there
                    items += 1
    assert items >= n_frames * 8
    balls0 = g["balls"][0]
    assert {a.get("Name") for a in balls0.findall("Attribute")} == {"radius", "velocity", "speed", "spin", "world"}
    assert balls0.find("Topology").get("TopologyType") == "Polyvertex"
    assert int(balls0.find("Topology").get("NumberOfElements")) == n_balls


@pytest.mark.parametrize("k", [0, 3, -1])
def test_xdmf_frame_reads_back_the_run_file(run_file, k):
    fr = frames(run_file)
    xmf = run_file.with_suffix(".xmf")
    g = grids(xmf)
    k = k % len(g["balls"])
    b = grid_arrays(g["balls"][k], xmf.parent)
    np.testing.assert_array_equal(b["points"], fr["positions"][k])
    np.testing.assert_array_equal(b["velocity"], fr["velocities"][k])
    np.testing.assert_array_equal(b["spin"], fr["spins"][k])
    np.testing.assert_allclose(b["speed"], np.linalg.norm(fr["velocities"][k].astype(float), axis=1), rtol=1e-6)
    np.testing.assert_array_equal(b["radius"], fr["radii"])
    np.testing.assert_array_equal(b["world"], fr["ball_world"])
    np.testing.assert_array_equal(np.sort(b["cells"]), np.arange(len(fr["radii"])))
    liner = grid_arrays(g["liner"][k], xmf.parent)
    pts, cells = liner["points"], liner["cells"]
    n_lift = len(fr["liner_vertices"])
    assert n_lift == fr["liner_counts"].sum() > 0
    np.testing.assert_allclose(pts[:n_lift, :2], expected_liner(fr, k), atol=1e-6)  # turned lifters
    np.testing.assert_allclose(np.linalg.norm(pts[n_lift:, :2], axis=1), fr["radius"], rtol=1e-6)  # shell
    assert not pts[:, 2].any()  # 2D: the liner lies in z = 0
    assert cells.shape[1] == 2 and np.array_equal(np.bincount(cells.ravel()), np.full(len(pts), 2))  # closed loops


def test_vtk_readers_read_the_xdmf_and_vtu_files(run_file, tmp_path):
    """VTK's own readers (the ones ParaView uses), where the vtk package is installed."""
    pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

    fr = frames(run_file)
    r = vtkXdmfReader()
    r.SetFileName(str(run_file.with_suffix(".xmf")))
    r.UpdateInformation()
    steps = r.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    np.testing.assert_array_equal(steps, fr["time"])
    for k in (0, 4, 2):  # not in order: no frame's geometry may be reused
        r.UpdateTimeStep(steps[k])
        out = r.GetOutputDataObject(0)
        balls, liner = out.GetBlock(0), out.GetBlock(1)
        np.testing.assert_array_equal(vtk_to_numpy(balls.GetPoints().GetData()), fr["positions"][k])
        np.testing.assert_array_equal(vtk_to_numpy(balls.GetPointData().GetArray("velocity")), fr["velocities"][k])
        np.testing.assert_allclose(vtk_to_numpy(liner.GetPoints().GetData())[:len(fr["liner_vertices"]), :2],
                                   expected_liner(fr, k), atol=1e-6)
    write_vtk(run_file, tmp_path / "vtk")
    u = vtkXMLUnstructuredGridReader()
    u.SetFileName(str(tmp_path / "vtk" / "balls_00004.vtu"))
    u.Update()
    np.testing.assert_array_equal(vtk_to_numpy(u.GetOutput().GetPoints().GetData()), fr["positions"][4])
    np.testing.assert_array_equal(vtk_to_numpy(u.GetOutput().GetPointData().GetArray("world")), fr["ball_world"])


# -- VTK ----------------------------------------------------------------------------
def test_vtk_export_reads_back_with_meshio(run_cli, run_file, tmp_path):
    out = tmp_path / "vtk"
    before = digest(run_file)
    p = run_cli("export", run_file, "--vtk", out)
    assert p.returncode == 0, p.stderr
    assert digest(run_file) == before  # the run file is only read
    fr = frames(run_file)
    n = len(fr["time"])
    pvd = ET.parse(out / "run.pvd").getroot()
    assert pvd.get("type") == "Collection"
    sets = pvd.findall("Collection/DataSet")
    assert [d.get("part") for d in sets] == ["0", "1"] * n
    np.testing.assert_array_equal([float(d.get("timestep")) for d in sets[::2]], fr["time"])
    for k in (0, n - 1):
        m = meshio.read(out / sets[2 * k].get("file"))
        np.testing.assert_array_equal(m.points, fr["positions"][k])
        np.testing.assert_array_equal(m.point_data["velocity"], fr["velocities"][k])
        np.testing.assert_array_equal(m.point_data["radius"], fr["radii"])
        np.testing.assert_array_equal(m.point_data["world"], fr["ball_world"])
        np.testing.assert_allclose(m.point_data["speed"], np.linalg.norm(fr["velocities"][k].astype(float), axis=1),
                                   rtol=1e-6)
        assert m.cells[0].type == "vertex" and len(m.cells[0].data) == len(fr["radii"])
        assert m.field_data["TimeValue"][0] == fr["time"][k]
        liner = meshio.read(out / sets[2 * k + 1].get("file"))
        assert liner.cells[0].type == "line"
        np.testing.assert_allclose(liner.points[:len(fr["liner_vertices"]), :2], expected_liner(fr, k), atol=1e-6)


# -- slab / 3D liners, files of killed runs: made with RunWriter ------------------------
def synthetic(path, scene: dict, n_frames=4, n_balls=5, close=True):
    square = np.array([[0.0, 0.2], [0.02, 0.2], [0.02, 0.18], [0.0, 0.18]])
    static = {"radii": np.full(n_balls, 0.01), "ball_world": np.zeros(n_balls, np.int32),
              "liner_vertices": square, "liner_counts": np.array([4])}
    w = RunWriter(path, "", scene, static, 1, series_names=["time"])
    rng = np.random.default_rng(1)
    for i in range(n_frames):
        x = rng.random((n_balls, 3)).astype(np.float32)
        w.append_frame(0.1 * i, 0.3 * i, x, -x, 2 * x)
    if close:
        w.close()
    else:
        w.flush()
    return w


@pytest.mark.parametrize("dimension, length", [("slab", 0.05), ("3d", 0.4)])
def test_slab_and_3d_liner_is_a_swept_surface(tmp_path, dimension, length):
    path = tmp_path / "run.h5"
    scene = {"domain": {"dimension": dimension, "slab_thickness": 0.05 if dimension == "slab" else None},
             "mill": {"radius": 0.2, "length": 0.4}, "liner": {"kind": "lifters"}}
    synthetic(path, scene)
    xmf, _ = write_xdmf(path)
    liner = grids(Path(xmf))["liner"][2]
    assert liner.find("Topology").get("TopologyType") == "Quadrilateral"
    a = grid_arrays(liner, path.parent)
    assert set(np.unique(a["points"][:, 2])) == {0.0, np.float32(length)}
    assert len(a["cells"]) == 4 + 180 and a["cells"].shape[1] == 4  # the square's 4 faces, the shell's 180
    c, s = np.cos(0.6), np.sin(0.6)
    np.testing.assert_allclose(a["points"][:4, :2], np.array([[0.0, 0.2], [0.02, 0.2], [0.02, 0.18], [0.0, 0.18]])
                               @ np.array([[c, s], [-s, c]]), atol=1e-6)
    write_vtk(path, tmp_path / "vtk")
    m = meshio.read(tmp_path / "vtk" / "liner_00002.vtu")
    assert m.cells[0].type == "quad"
    np.testing.assert_allclose(m.points, a["points"])


def test_polyline_liner_has_no_shell_circle(tmp_path):
    path = tmp_path / "run.h5"
    synthetic(path, {"mill": {"radius": 0.2}, "liner": {"kind": "polyline"}, "domain": {"dimension": "2d"}})
    xmf, _ = write_xdmf(path)
    a = grid_arrays(grids(Path(xmf))["liner"][0], path.parent)
    assert a["points"].shape == (4, 3) and a["cells"].shape == (4, 2)


KILLED = textwrap.dedent("""
    import os, sys
    sys.path.insert(0, {testdir!r})
    from test_export import synthetic
    synthetic({path!r}, {{"mill": {{"radius": 0.2}}}}, n_frames=6, close=False)
    os._exit(0)  # as a kill: no close, status stays "running"
""")


def test_export_of_a_killed_run(run_cli, tmp_path):
    path = tmp_path / "run.h5"
    code = KILLED.format(testdir=os.path.dirname(__file__), path=str(path))
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "running" and f["frames/positions"].shape[0] == 6
    before = digest(path)
    p = run_cli("export", path, "--xdmf", "--vtk", tmp_path / "vtk")
    assert p.returncode == 0, p.stderr
    assert digest(path) == before
    assert len(grids(tmp_path / "run.xmf")["balls"]) == 6
    assert len(list((tmp_path / "vtk").glob("balls_*.vtu"))) == 6


# -- bad input: a clear error naming the argument, nothing written or changed ---------------
def test_bad_input(run_cli, tmp_path, run_file):
    p = run_cli("export", tmp_path / "nope.h5", "--xdmf")
    assert p.returncode == 2 and f"{tmp_path / 'nope.h5'}: no such file" in p.stderr
    assert list(tmp_path.iterdir()) == []
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    p = run_cli("export", text, "--xdmf")
    assert p.returncode == 2 and f"{text}: not an HDF5 file" in p.stderr
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    p = run_cli("export", other, "--vtk", tmp_path / "v")
    assert p.returncode == 2 and f"{other}: not a warpmill run file" in p.stderr
    empty = tmp_path / "empty.h5"
    synthetic(empty, {}, n_frames=0)
    p = run_cli("export", empty, "--xdmf")
    assert p.returncode == 2 and "has no frames" in p.stderr
    p = run_cli("export", run_file)
    assert p.returncode == 2 and "--xdmf" in p.stderr and "--vtk" in p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["empty.h5", "notes.h5", "other.h5"]


def test_existing_outputs_are_refused(run_cli, tmp_path, run_file):
    run = tmp_path / "run.h5"
    run.write_bytes(run_file.read_bytes())
    old = tmp_path / "vtk"
    old.mkdir()
    (old / "mine.txt").write_text("keep me")
    (old / "run.pvd").write_text("an older export")
    xmf = tmp_path / "run.xmf"
    xmf.write_text("my own file")
    p = run_cli("export", run, "--vtk", old)
    assert p.returncode == 2 and f"--vtk {old}: directory exists and is not empty" in p.stderr
    p = run_cli("export", run, "--xdmf", "--vtk", tmp_path / "new")
    assert p.returncode == 2 and f"--xdmf {xmf}: exists" in p.stderr and "--overwrite" in p.stderr
    assert xmf.read_text() == "my own file" and not (tmp_path / "new").exists()  # checked before writing
    assert (old / "run.pvd").read_text() == "an older export"
    (tmp_path / "run4.xmf").write_text("mine")
    p = run_cli("run", *SHORT, "--out", tmp_path / "run4.h5")
    assert p.returncode == 2 and "run4.xmf: exists" in p.stderr and not (tmp_path / "run4.h5").exists()
    assert (tmp_path / "run4.xmf").read_text() == "mine"
    p = run_cli("export", run, "--xdmf", "--vtk", old, "--overwrite")
    assert p.returncode == 0, p.stderr
    assert (old / "mine.txt").read_text() == "keep me" and "balls_00000.vtu" in (old / "run.pvd").read_text()
    assert len(grids(xmf)["balls"]) == len(frames(run)["time"])
