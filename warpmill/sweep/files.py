"""Files of a sweep folder: run-file state, index.csv (atomic rewrite), the driver's lock,
the grid points with their ids and paths, index rows, and the listings (--dry-run table,
summary)."""

from __future__ import annotations

import csv
import json
import math
import os
import socket
from pathlib import Path

from ..scene import Scene, SceneError
from ..scene_rules import get_field
from .common import RESULT_COLUMNS, ROUTES, SweepError
from .grid import run_id

def _file_state(path):
    """(status, summary dict or None) of a run file; (None, None) if missing or unreadable."""
    if not os.path.exists(path):
        return None, None
    try:
        import h5py

        with h5py.File(path, "r") as f:
            status = f.attrs.get("status", "unknown")
            status = status.decode() if isinstance(status, bytes) else str(status)
            summary = json.loads(f["summary/json"].asstr()[()]) if "summary/json" in f else None
        return status, summary
    except (OSError, KeyError, ValueError):
        return "unreadable", None


def is_complete(path) -> bool:
    return _file_state(path)[0] == "complete"


class _Point:
    __slots__ = ("scene", "id", "path", "n_balls", "row", "attempts")

    def __init__(self, scene, rid, path, n_balls):
        self.scene, self.id, self.path, self.n_balls = scene, rid, path, n_balls
        self.row: dict = {}
        self.attempts = 0


# ----------------------------------------------------------------------------- index
def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    if isinstance(v, (list, tuple)):
        return json.dumps(v)
    return str(v)


def write_index(path, rows, keys):
    """Write index.csv atomically (temporary file, fsync, rename)."""
    cols = ["id", "status", *keys, "seed", *RESULT_COLUMNS]
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: _cell(r.get(c)) for c in cols})
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_index(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


class SweepResult(list):
    """The index rows (dicts, one per run, in grid order) with the sweep's totals:
    done, skipped, failed, pending, wall_time_s, index_path, outdir."""

    done = skipped = failed = pending = 0
    wall_time_s = 0.0
    index_path = outdir = ""


def _lock(outdir):
    path = os.path.join(outdir, ".sweep.lock")
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                other = json.loads(Path(path).read_text())
                alive = other.get("host") == me["host"] and _pid_alive(int(other["pid"]))
            except (OSError, ValueError, KeyError, TypeError):
                alive = False
            if alive:
                raise SweepError(f"{outdir}: in use by another sweep (pid {other['pid']}); "
                                 f"remove {path} if that process is gone") from None
            os.remove(path)  # stale: its sweep was killed
            continue
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        return path
    raise SweepError(f"{outdir}: cannot take the lock {path}")


def _pid_alive(pid):
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def prepare(scenes, outdir) -> list[_Point]:
    """Validate the scenes, give each an id and a file path (duplicates dropped)."""
    from ..fill import ball_count

    points, seen = [], set()
    for s in scenes:
        if not isinstance(s, Scene):
            raise SceneError(f"sweep scene {s!r}: must be a Scene")
        s.validate()
        rid = run_id(s)
        if rid in seen:
            continue
        seen.add(rid)
        points.append(_Point(s, rid, os.path.join(outdir, "runs", f"{rid}.h5"), ball_count(s)))
    return points


def _base_row(pt, keys, status):
    row = {"id": pt.id, "status": status, "seed": pt.scene.run.seed, "n_balls": pt.n_balls,
           "dt_s": pt.scene.time_step(), "file": os.path.join("runs", f"{pt.id}.h5"), "error": "",
           "attempts": pt.attempts, "device": pt.scene.run.device}
    for k in keys:
        try:
            row[k] = get_field(pt.scene, k)
        except AttributeError:
            row[k] = None
    return row


def _fill_result(row, summary):
    if not summary:
        return
    for c in ("n_balls", "dt_s", "batch_size", "device"):
        if summary.get(c) is not None:
            row[c] = summary[c]
    row["wall_time_s"] = summary.get("batch_wall_time_s", summary.get("wall_time_s"))
    for r in ROUTES:
        for s in ("_W", "_W_stderr", "_W_per_m"):
            row[r + s] = summary.get(r + s)


# ----------------------------------------------------------------------------- reporting
def format_grid(points, keys, batches=None) -> str:
    """A table of the runs of a sweep (the --dry-run listing)."""
    bnum = {}
    for i, b in enumerate(batches or []):
        for p in b:
            bnum[p.id] = i
    head = ["#", "id", *keys, "seed", "balls", "dt [us]", "batch", "state"]
    rows = []
    for i, p in enumerate(points):
        state = "done" if is_complete(p.path) else "to run"
        rows.append([str(i), p.id, *(_cell(get_field(p.scene, k)) for k in keys), str(p.scene.run.seed),
                     str(p.n_balls), f"{p.scene.time_step() * 1e6:.3f}",
                     "-" if p.id not in bnum else str(bnum[p.id]), state])
    widths = [max(len(r[c]) for r in [head, *rows]) for c in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [head, *rows]]
    return "\n".join(lines)


def format_summary(res: SweepResult) -> str:
    lines = ["", "warpmill sweep summary",
             f"  runs      {len(res)}: {res.done} done, {res.skipped} skipped (already complete), "
             f"{res.failed} failed" + (f", {res.pending} not run" if res.pending else ""),
             f"  wall time {res.wall_time_s:.1f} s",
             f"  index     {res.index_path}",
             f"  run files {os.path.join(res.outdir, 'runs')}"]
    for r in res:
        if r["status"] == "failed":
            lines.append(f"  failed    {r['id']} after {r.get('attempts', 0)} attempt(s): {r.get('error', '')}")
    return "\n".join(lines)
