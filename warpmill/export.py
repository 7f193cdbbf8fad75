"""Run files for ParaView and other VTK tools: an XDMF description, or VTK XML files.

``write_xdmf("run.h5")`` writes ``run.xmf`` beside the run file and ``run.xmf.h5`` with the
data the run file does not hold as such; ParaView (Xdmf3 and XDMF readers) opens ``run.xmf``
as two time series, one step per frame:

* ``balls``: a point per ball (Polyvertex) at /frames/positions[i] of the run file, with the
  point arrays ``radius`` (m), ``velocity`` (m/s), ``speed`` (m/s), ``spin`` (rad/s) and
  ``world`` (the world of a batch);
* ``liner``: the liner outlines (lifters and, for a lifter or plain liner, the shell circle)
  rotated by the frame's liner angle: line segments at z = 0 in 2D, quadrilaterals from z = 0
  to the simulated length for slab and 3D runs.

The frames are read from the run file itself (HDF5 hyperslabs of /frames, no copy); the
speed (F, N) and the rotated liner points (F, V, 3) are precomputed into ``run.xmf.h5``
(/speed, /liner/points, /liner/cells, /balls/cells), so the run file is never written to:
exporting a killed run, a run still going on or a read-only file is safe. Keep the three
files together (the .xmf names the .h5 files relative to itself).

``write_vtk("run.h5", "DIR")`` writes ``DIR/balls_<i>.vtu`` and ``DIR/liner_<i>.vtu`` per
frame (VTK XML UnstructuredGrid, binary appended; the same arrays) and ``DIR/<run>.pvd``, the
time series (part 0 balls, part 1 liner), for tools without XDMF. VTK XML is written with
numpy alone. (UnstructuredGrid, not PolyData: it opens in the same tools, and meshio reads it too.)

A run of several worlds (a batch) stores the liners of all worlds in one list: they are all
drawn, turned by world 0's angle.
"""

from __future__ import annotations

import base64
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import h5py
import numpy as np

from .io import FORMAT, _open_read

SHELL_SEGMENTS = 180
"""Segments of the shell circle drawn for lifter and plain liners."""
BLOCK = 64
"""Frames read at a time (the file is opened for each block, so a live writer is held up briefly)."""
VTK_VERTEX, VTK_LINE, VTK_QUAD = 1, 3, 9


class ExportError(Exception):
    """Bad input for an export (missing or foreign file, existing output): one line for the user."""


@dataclass
class RunInfo:
    path: str
    n_frames: int  # frames present in every /frames dataset
    n_balls: int
    times: np.ndarray  # (F,) s
    angles: np.ndarray  # (F,) rad, world 0
    radii: np.ndarray  # (N,) m
    world: np.ndarray  # (N,) int32
    shapes: dict  # /frames and /model dataset -> (shape, dtype) in the run file
    liner_points: np.ndarray  # (V, 3) mill frame, liner angle 0
    liner_cells: np.ndarray  # (E, 2) segments in 2D, (E, 4) quads otherwise
    dimension: str


def xdmf_paths(run_path) -> tuple[str, str]:
    """(run.xmf, run.xmf.h5) beside a run file."""
    stem = os.path.splitext(os.fspath(run_path))[0]
    return stem + ".xmf", stem + ".xmf.h5"


# -- reading the run file ----------------------------------------------------------------
def _attr(attrs, key, default=None):
    v = attrs.get(key, default)
    return v.decode() if isinstance(v, bytes) else v


def _outlines(scene: dict, model) -> list[np.ndarray]:
    """Closed liner outlines (K, 2) in the mill frame: the stored polygons, plus the shell."""
    polys = []
    if "liner_vertices" in model and "liner_counts" in model:
        verts = np.asarray(model["liner_vertices"][()], float).reshape(-1, model["liner_vertices"].shape[-1])[:, :2]
        counts = np.asarray(model["liner_counts"][()], int)
        polys = [p for p in np.split(verts, np.cumsum(counts)[:-1]) if len(p) >= 2] if len(counts) else []
    radius = _attr(scene, "mill.radius")
    if radius is None and _attr(scene, "mill.diameter") is not None:
        radius = 0.5 * float(_attr(scene, "mill.diameter"))
    if radius is not None and _attr(scene, "liner.kind", "lifters") != "polyline":
        a = np.linspace(0.0, 2.0 * math.pi, SHELL_SEGMENTS, endpoint=False)
        polys.append(float(radius) * np.column_stack([np.cos(a), np.sin(a)]))
    return polys


def _liner_mesh(polys, dimension: str, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (V, 3) and cells of the liner: segments (E, 2) at z = 0 in 2D, else the outlines
    swept from z = 0 to ``length`` as quadrilaterals (E, 4)."""
    pts, cells, base = [], [], 0
    for p in polys:
        k = len(p)
        i = np.arange(k)
        seg = np.column_stack([i, (i + 1) % k])
        if dimension == "2d":
            pts.append(np.column_stack([p, np.zeros(k)]))
            cells.append(base + seg)
            base += k
        else:
            pts.append(np.column_stack([p, np.zeros(k)]))
            pts.append(np.column_stack([p, np.full(k, length)]))
            cells.append(base + np.column_stack([seg[:, 0], seg[:, 1], k + seg[:, 1], k + seg[:, 0]]))
            base += 2 * k
    width = 2 if dimension == "2d" else 4
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, width), np.int32)
    return np.concatenate(pts), np.concatenate(cells).astype(np.int32)


def read_info(path) -> RunInfo:
    """What an export needs from a run file, checked: ExportError names ``path`` if it is not
    there, not a warpmill run file, or has no frames."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ExportError(f"{path}: no such file")
    if os.path.isdir(path):
        raise ExportError(f"{path}: is a directory, not a run file")
    if not h5py.is_hdf5(path):
        raise ExportError(f"{path}: not an HDF5 file (want a warpmill run file, e.g. from warpmill run --out)")
    try:
        f = _open_read(path)
    except OSError as e:
        raise ExportError(f"{path}: cannot open it: {e}") from None
    with f:
        if _attr(f.attrs, "format") != FORMAT or "frames" not in f or "model/radii" not in f:
            raise ExportError(f"{path}: not a warpmill run file (no format = {FORMAT!r} with /frames and /model)")
        fr, model = f["frames"], f["model"]
        names = ("time", "liner_angle", "positions", "velocities", "spins")
        missing = [k for k in names if k not in fr]
        if missing:
            raise ExportError(f"{path}: /frames lacks {', '.join(missing)}")
        n = min(fr[k].shape[0] for k in names)
        if n == 0:
            raise ExportError(f"{path}: has no frames to export (the run stopped before its first frame, "
                              "or time.frame_interval is longer than the run)")
        scene = dict(f["scene"].attrs) if "scene" in f else {}
        radii = np.asarray(model["radii"][()], float)
        n_balls = fr["positions"].shape[1]
        world = np.asarray(model["ball_world"][()], np.int32) if "ball_world" in model else np.zeros(n_balls, np.int32)
        dimension = str(_attr(scene, "domain.dimension", "2d"))
        if dimension == "3d":
            length = float(_attr(scene, "mill.length", 0.0))
        else:
            length = float(_attr(scene, "domain.slab_thickness", None) or 6.0 * radii.max())
        pts, cells = _liner_mesh(_outlines(scene, model), dimension, length)
        shapes = {f"/frames/{k}": (fr[k].shape, fr[k].dtype) for k in names}
        shapes.update({f"/model/{k}": (model[k].shape, model[k].dtype) for k in ("radii", "ball_world") if k in model})
        ang = np.asarray(fr["liner_angle"][:n], float).reshape(n, -1)[:, 0]
        return RunInfo(path, n, n_balls, np.asarray(fr["time"][:n], float), ang, radii, world, shapes,
                       pts, cells, dimension)


def frame_blocks(info: RunInfo, names=("positions", "velocities", "spins")):
    """Yield (i0, {name: (k, N, 3) array}) over the frames, BLOCK frames at a time."""
    for i0 in range(0, info.n_frames, BLOCK):
        i1 = min(info.n_frames, i0 + BLOCK)
        with _open_read(info.path) as f:
            yield i0, {k: f["frames"][k][i0:i1] for k in names}


def rotated_liner(info: RunInfo, angle: float) -> np.ndarray:
    """Liner points (V, 3) turned by ``angle`` about +z (counter-clockwise), float32."""
    c, s = math.cos(angle), math.sin(angle)
    p = info.liner_points
    return np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]]).astype(np.float32)


# -- output files: checks and atomic replacement -----------------------------------------
def check_free(paths, overwrite: bool, what: str) -> None:
    """ExportError if an output exists (and not ``overwrite``) or cannot be written."""
    for p in paths:
        if os.path.isdir(p):
            raise ExportError(f"{what} {p}: is a directory")
        if os.path.exists(p) and not overwrite:
            raise ExportError(f"{what} {p}: exists; refusing to overwrite it (add --overwrite to replace it)")
        parent = os.path.dirname(os.path.abspath(p))
        if not os.path.isdir(parent):
            raise ExportError(f"{what} {p}: directory {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise ExportError(f"{what} {p}: directory {parent} is not writable")


def check_vtk_dir(outdir: str, overwrite: bool) -> None:
    """ExportError unless ``outdir`` is new (its parent existing), empty, or ``overwrite``."""
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise ExportError(f"--vtk {outdir}: exists and is not a directory")
    if os.path.isdir(outdir) and os.listdir(outdir) and not overwrite:
        raise ExportError(f"--vtk {outdir}: directory exists and is not empty; refusing to write into it "
                          "(add --overwrite to replace the files of the same names)")
    parent = os.path.dirname(os.path.abspath(outdir))
    if not os.path.isdir(parent):
        raise ExportError(f"--vtk {outdir}: directory {parent} does not exist")
    if not os.access(outdir if os.path.isdir(outdir) else parent, os.W_OK):
        raise ExportError(f"--vtk {outdir}: not writable")


def _tmp(path: str) -> str:
    d, name = os.path.split(path)
    return os.path.join(d, f".{name}.{os.getpid()}.tmp")


def _commit(pairs) -> None:
    """Move finished temporary files onto their names (each replacement atomic)."""
    for tmp, final in pairs:
        os.replace(tmp, final)


def _discard(pairs) -> None:
    for tmp, _ in pairs:
        if os.path.exists(tmp):
            os.remove(tmp)


# -- XDMF -----------------------------------------------------------------------------
_XDMF_TYPES = {"f": "Float", "i": "Int", "u": "UInt"}


def _hdf_item(parent, file: str, path: str, shape, dtype) -> ET.Element:
    dtype = np.dtype(dtype)
    item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(map(str, shape)),
                         NumberType=_XDMF_TYPES[dtype.kind], Precision=str(dtype.itemsize), Format="HDF")
    item.text = f"{file}:{path}"
    return item


def _slab(parent, i: int, file: str, path: str, shape, dtype) -> ET.Element:
    """DataItem of row ``i`` of the dataset ``path`` (shape (F, ...)): an HDF5 hyperslab."""
    rank = len(shape)
    count = (1,) + tuple(shape[1:])
    item = ET.SubElement(parent, "DataItem", ItemType="HyperSlab", Type="HyperSlab",
                         Dimensions=" ".join(map(str, count)))
    # The XDMF (2) reader keys its geometry cache on the text of the first DataItem's first
    # child: a comment naming the row keeps it from reporting an error (and from reusing a frame).
    item.append(ET.Comment(f" {file}:{path}[{i}] "))
    sel = [i] + [0] * (rank - 1), [1] * rank, list(count)
    ET.SubElement(item, "DataItem", Dimensions=f"3 {rank}", Format="XML").text = \
        "  ".join(" ".join(map(str, row)) for row in sel)
    _hdf_item(item, file, path, shape, dtype)
    return item


def _attribute(grid, name: str, kind: str) -> ET.Element:
    return ET.SubElement(grid, "Attribute", Name=name, AttributeType=kind, Center="Node")


def xdmf_tree(info: RunInfo, run_ref: str, side_ref: str) -> ET.ElementTree:
    """The XDMF document: the run file is ``run_ref``, the derived file ``side_ref`` (names
    relative to the .xmf)."""
    n, nf = info.n_balls, info.n_frames
    sh = info.shapes
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    ET.SubElement(domain, "Information", Name="warpmill",
                  Value=f"frames of {os.path.basename(info.path)}; see warpmill.export")
    balls = ET.SubElement(domain, "Grid", Name="balls", GridType="Collection", CollectionType="Temporal")
    liner = ET.SubElement(domain, "Grid", Name="liner", GridType="Collection", CollectionType="Temporal")
    lcells, lpts = info.liner_cells, len(info.liner_points)
    quads = lcells.shape[1] == 4
    for i in range(nf):
        t = repr(float(info.times[i]))
        g = ET.SubElement(balls, "Grid", Name=f"balls_{i:05d}", GridType="Uniform")
        ET.SubElement(g, "Time", Value=t)
        top = ET.SubElement(g, "Topology", TopologyType="Polyvertex", NumberOfElements=str(n), NodesPerElement="1")
        _hdf_item(top, side_ref, "/balls/cells", (n,), np.int32)
        geo = ET.SubElement(g, "Geometry", GeometryType="XYZ")
        _slab(geo, i, run_ref, "/frames/positions", *sh["/frames/positions"])
        _hdf_item(_attribute(g, "radius", "Scalar"), run_ref, "/model/radii", *sh["/model/radii"])
        _slab(_attribute(g, "velocity", "Vector"), i, run_ref, "/frames/velocities", *sh["/frames/velocities"])
        _slab(_attribute(g, "speed", "Scalar"), i, side_ref, "/speed", (nf, n), np.float32)
        _slab(_attribute(g, "spin", "Vector"), i, run_ref, "/frames/spins", *sh["/frames/spins"])
        _hdf_item(_attribute(g, "world", "Scalar"), side_ref, "/balls/world", (n,), np.int32)
        if len(lcells):
            g = ET.SubElement(liner, "Grid", Name=f"liner_{i:05d}", GridType="Uniform")
            ET.SubElement(g, "Time", Value=t)
            top = ET.SubElement(g, "Topology", TopologyType="Quadrilateral" if quads else "Polyline",
                                NumberOfElements=str(len(lcells)), NodesPerElement=str(lcells.shape[1]))
            _hdf_item(top, side_ref, "/liner/cells", lcells.shape, np.int32)
            geo = ET.SubElement(g, "Geometry", GeometryType="XYZ")
            _slab(geo, i, side_ref, "/liner/points", (nf, lpts, 3), np.float32)
    if not len(lcells):
        domain.remove(liner)
    ET.indent(root, " ")
    return ET.ElementTree(root)


def _write_side(info: RunInfo, path: str) -> None:
    """The derived data of the XDMF: speed per frame, rotated liner per frame, cells."""
    nf, n = info.n_frames, info.n_balls
    with h5py.File(path, "w") as f:
        f.attrs.update(format="warpmill-xdmf-data", run_file=os.path.basename(info.path), n_frames=nf)
        speed = f.create_dataset("speed", (nf, n), "f4", chunks=(max(1, min(nf, (1 << 18) // n)), n))
        speed.attrs["units"] = "m/s"
        for i0, block in frame_blocks(info, ("velocities",)):
            v = block["velocities"].astype(np.float64)
            speed[i0:i0 + len(v)] = np.sqrt((v * v).sum(axis=2))
        f.create_dataset("balls/cells", data=np.arange(n, dtype=np.int32))
        f.create_dataset("balls/world", data=info.world.astype(np.int32))
        f.create_dataset("liner/cells", data=info.liner_cells.astype(np.int32))
        pts = np.stack([rotated_liner(info, a) for a in info.angles]) if len(info.liner_points) else \
            np.zeros((nf, 0, 3), np.float32)
        f.create_dataset("liner/points", data=pts).attrs["units"] = "m"


def write_xdmf(run_path, xmf_path=None, overwrite: bool = False) -> tuple[str, str]:
    """Write ``run.xmf`` and ``run.xmf.h5`` beside the run file (or ``xmf_path`` and
    ``xmf_path + ".h5"``); returns their paths. Existing outputs are refused unless
    ``overwrite``; either output is replaced only once both are complete."""
    info = read_info(run_path)
    xmf, side = (xdmf_paths(run_path) if xmf_path is None else (os.fspath(xmf_path), os.fspath(xmf_path) + ".h5"))
    check_free((xmf, side), overwrite, "--xdmf")
    here = os.path.dirname(os.path.abspath(xmf))
    run_ref = os.path.relpath(os.path.abspath(info.path), here)
    side_ref = os.path.relpath(os.path.abspath(side), here)
    pairs = [(_tmp(side), side), (_tmp(xmf), xmf)]
    try:
        _write_side(info, pairs[0][0])
        with open(pairs[1][0], "wb") as fh:
            xdmf_tree(info, run_ref, side_ref).write(fh, encoding="utf-8", xml_declaration=True)
        _commit(pairs)
    finally:
        _discard(pairs)
    return xmf, side


# -- VTK XML --------------------------------------------------------------------------
_VTK_TYPES = {"f4": "Float32", "f8": "Float64", "i4": "Int32", "i8": "Int64", "u1": "UInt8"}


def vtu_bytes(points, cells, cell_type: int, point_data: dict, time: float | None = None) -> bytes:
    """A VTK XML UnstructuredGrid file as bytes: binary appended data, base64 encoded (each
    array its UInt64 byte count and data, encoded together), which every VTK XML reader takes
    (raw appended data trips meshio's reader)."""
    arrays: list[tuple[str, dict, np.ndarray]] = []  # (section, attrs, data)
    for name, a in point_data.items():
        arrays.append(("PointData", {"Name": name}, np.asarray(a)))
    arrays.append(("Points", {}, np.asarray(points, np.float32).reshape(-1, 3)))
    cells = np.asarray(cells, np.int64)
    k = cells.shape[1] if cells.ndim == 2 else 1
    arrays.append(("Cells", {"Name": "connectivity"}, cells.reshape(-1)))
    arrays.append(("Cells", {"Name": "offsets"}, np.arange(1, len(cells) + 1, dtype=np.int64) * k))
    arrays.append(("Cells", {"Name": "types"}, np.full(len(cells), cell_type, np.uint8)))
    xml, blob, offset = {"PointData": [], "Points": [], "Cells": []}, [], 0
    for section, attrs, a in arrays:
        a = np.ascontiguousarray(a.astype(a.dtype.newbyteorder("<")))
        comps = a.shape[1] if a.ndim == 2 else 1
        attrs = dict(type=_VTK_TYPES[a.dtype.str[1:]], **attrs, format="appended", offset=str(offset))
        if comps > 1:
            attrs["NumberOfComponents"] = str(comps)
        xml[section].append("<DataArray " + " ".join(f'{key}="{v}"' for key, v in attrs.items()) + "/>")
        blob.append(base64.b64encode(np.uint64(a.nbytes).tobytes() + a.tobytes()))
        offset += len(blob[-1])
    n_pts, n_cells = len(arrays[len(point_data)][2]), len(cells)
    field = "" if time is None else (f'<FieldData><DataArray type="Float64" Name="TimeValue" '
                                     f'NumberOfTuples="1" format="ascii">{time!r}</DataArray></FieldData>\n')
    scalars = next((n for n, a in point_data.items() if np.ndim(a) == 1), None)
    vectors = next((n for n, a in point_data.items() if np.ndim(a) == 2), None)
    pd_attrs = "".join(f' {k}="{v}"' for k, v in (("Scalars", scalars), ("Vectors", vectors)) if v)
    head = (f'<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
            f'header_type="UInt64">\n<UnstructuredGrid>\n{field}'
            f'<Piece NumberOfPoints="{n_pts}" NumberOfCells="{n_cells}">\n'
            f'<PointData{pd_attrs}>\n' + "\n".join(xml["PointData"]) + "\n</PointData>\n"
            "<Points>\n" + "\n".join(xml["Points"]) + "\n</Points>\n"
            "<Cells>\n" + "\n".join(xml["Cells"]) + "\n</Cells>\n"
            '</Piece>\n</UnstructuredGrid>\n<AppendedData encoding="base64">\n_')
    return head.encode() + b"".join(blob) + b"\n</AppendedData>\n</VTKFile>\n"


def _write_bytes(path: str, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)


def write_vtk(run_path, outdir, overwrite: bool = False) -> str:
    """Write the frames as VTK XML files into ``outdir`` (created; an existing non-empty folder
    is refused unless ``overwrite``, which replaces files of the same names and keeps the
    others); returns the .pvd path."""
    info = read_info(run_path)
    outdir = os.fspath(outdir)
    check_vtk_dir(outdir, overwrite)
    os.makedirs(outdir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(info.path))[0]
    pvd = os.path.join(outdir, stem + ".pvd")
    rows, pairs = [], []
    quads = info.liner_cells.shape[1] == 4
    try:
        for i0, block in frame_blocks(info):
            for j, (x, v, w) in enumerate(zip(block["positions"], block["velocities"], block["spins"])):
                i = i0 + j
                t = float(info.times[i])
                speed = np.sqrt((v.astype(np.float64) ** 2).sum(axis=1)).astype(np.float32)
                data = {"radius": info.radii, "speed": speed, "world": info.world, "velocity": v, "spin": w}
                name = f"balls_{i:05d}.vtu"
                pairs.append((_tmp(os.path.join(outdir, name)), os.path.join(outdir, name)))
                _write_bytes(pairs[-1][0], vtu_bytes(x, np.arange(info.n_balls)[:, None], VTK_VERTEX, data, t))
                rows.append(f'<DataSet timestep="{t!r}" part="0" name="balls" file="{name}"/>')
                if len(info.liner_cells):
                    name = f"liner_{i:05d}.vtu"
                    pairs.append((_tmp(os.path.join(outdir, name)), os.path.join(outdir, name)))
                    _write_bytes(pairs[-1][0], vtu_bytes(rotated_liner(info, info.angles[i]), info.liner_cells,
                                                         VTK_QUAD if quads else VTK_LINE, {}, t))
                    rows.append(f'<DataSet timestep="{t!r}" part="1" name="liner" file="{name}"/>')
        pairs.append((_tmp(pvd), pvd))
        _write_bytes(pairs[-1][0], ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" '
                                    'byte_order="LittleEndian">\n<Collection>\n' + "\n".join(rows)
                                    + "\n</Collection>\n</VTKFile>\n").encode())
        _commit(pairs)
    finally:
        _discard(pairs)
    return pvd


def export_run(run_path, xdmf: bool = False, vtk_dir=None, overwrite: bool = False) -> list[str]:
    """``warpmill export``: check the run file and every output first (so bad input writes
    nothing), then write the XDMF pair and/or the VTK folder; returns the files to open."""
    if not xdmf and vtk_dir is None:
        raise ExportError("nothing to export: give --xdmf and/or --vtk DIR")
    read_info(run_path)
    if xdmf:
        check_free(xdmf_paths(run_path), overwrite, "--xdmf")
    if vtk_dir is not None:
        check_vtk_dir(os.fspath(vtk_dir), overwrite)
    written = []
    if xdmf:
        written.append(write_xdmf(run_path, overwrite=overwrite)[0])
    if vtk_dir is not None:
        written.append(write_vtk(run_path, vtk_dir, overwrite=overwrite))
    return written
