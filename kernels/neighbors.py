"""Neighbour search: a hashed cell grid plus a Verlet list with a skin.

The grid (``CellGrid``) is built from kernels and one radix sort only, so that the device
loop can rebuild it inside a conditional branch of a CUDA graph (``kernels/loop.py``): Warp's
``wp.HashGrid.build`` copies its descriptor from pageable host memory, which a conditional
body may not hold (the graph then fails to instantiate; ``benchmarks/gpu_capture_probe.py``).
A point's cell is its cell coordinates wrapped by the grid's dims (so distant cells share a
bucket, and a candidate is taken only within the cut-off and from the ball's own world); the
points are sorted by cell, and ``start[c]`` is where cell c's run begins.  ``start`` is never
cleared: a query reads cell c's run from ``start[c]`` while the sorted key is c, so an empty
cell's stale entry (from an earlier build) yields nothing, and a build costs no pass over the
cells.

A pair (i, j) of one world enters ball i's list when |x_i - x_j| < r_i + r_j + skin
(in a half list, ``Features.half_list``, only when j > i: each pair is listed once).
The list is rebuilt when a ball has moved more than skin / 2 since the last build
(then no pair can come into contact unseen).  Each row has a fixed capacity;
``nbr_count`` holds the true count even past the capacity, so the host sees an
overflow, re-allocates and rebuilds: no contact is ever dropped.

The tangential history of a pair is carried from the old list to the new one,
so a rebuild does not reset a lasting contact.

Worlds (independent mills of one batch) are tiled side by side in the grid's
space by a per-world offset (``model.py``), so that few of their cells share a
hash bucket; the grid wraps, so with many worlds buckets are shared, and a
candidate is taken only from the ball's own world: balls of two worlds never meet,
whatever the number of worlds.  In a periodic slab the
query is repeated at the ball's image one period up or down; the slab thickness
is at least twice the cut-off, so a pair is found through one image at most.
"""


import functools

import warp as wp

from .contacts import make_min_image
from .events import make_event_funcs
from .features import Features
from .launch_shape import kernel_options
from .types import make_types


@wp.struct
class CellGrid:
    """The hashed cell grid of the list build (see the module docstring); ``warpmill.rebuild``
    allocates and builds it."""

    keys: wp.array(dtype=wp.int32)
    """Each point's cell, sorted after a build (the first ``n_points``; the sort's room after)."""
    ids: wp.array(dtype=wp.int32)
    """The points in cell order (as ``keys``)."""
    start: wp.array(dtype=wp.int32)
    """Where each cell's run begins in ``keys`` (stale for a cell empty now: its key is not there)."""
    n_points: int
    inv_width: float
    dims: wp.vec3i


@wp.func
def cell_coord(v: float, inv_width: float) -> int:
    return int(wp.floor(v * inv_width))


@wp.func
def wrap_cell(c: int, n: int) -> int:
    """Grid coordinate c wrapped into 0 .. n - 1."""
    return ((c % n) + n) % n


@wp.func
def cell_key(grid: CellGrid, cx: int, cy: int, cz: int) -> int:
    """The cell of grid coordinates (cx, cy, cz), each wrapped by the grid's dims."""
    nx = grid.dims[0]
    ny = grid.dims[1]
    return (wrap_cell(cz, grid.dims[2]) * ny + wrap_cell(cy, ny)) * nx + wrap_cell(cx, nx)


@wp.kernel
def cell_starts(grid: CellGrid):
    """After the sort: where each occupied cell's run begins."""
    i = wp.tid()
    c = grid.keys[i]
    first = True
    if i > 0:
        if grid.keys[i - 1] == c:
            first = False
    if first:
        grid.start[c] = i


@functools.cache
def make_neighbor_kernels(feat: Features):
    float_t = feat.float_t
    vec3 = feat.vec3
    closed_state = make_event_funcs().closed_state
    T = make_types(feat)

    @wp.kernel(module="unique")
    def grid_points(
        x_in: wp.array(dtype=vec3),
        ball_world: wp.array(dtype=int),
        world_origin: wp.array(dtype=wp.vec3),
        grid: CellGrid,
        pts_out: wp.array(dtype=wp.vec3),
    ):
        """Each ball's point in the grid's space (its world at its offset) and its cell."""
        i = wp.tid()
        p = x_in[i]
        q = wp.vec3(float(p[0]), float(p[1]), float(p[2])) + world_origin[ball_world[i]]
        pts_out[i] = q
        inv = grid.inv_width
        grid.keys[i] = cell_key(grid, cell_coord(q[0], inv), cell_coord(q[1], inv), cell_coord(q[2], inv))
        grid.ids[i] = i

    @wp.func
    def partner(i: int, j: int) -> bool:
        """Whether j may enter ball i's row: any other ball, or in a half list only j > i."""
        if wp.static(feat.half_list):
            return j > i
        return j != i

    @wp.func
    def add_candidate(
        i: int,
        j: int,
        shift: float_t,
        xi: vec3,
        ri: float_t,
        skin: float_t,
        count: int,
        cursor: int,
        x_in: wp.array(dtype=vec3),
        radius: wp.array(dtype=float_t),
        list_old: T.NeighborList,
        old_count: int,
        list_new: T.NeighborList,
    ):
        """Append j (of ball i's world) to i's list when within cut-off, with the spring (and
        event) of j's entry in the old row; returns (the new count, the search's next start).
        The old row is searched from ``cursor`` (just after the last partner found there),
        wrapping round: old and new rows come from the same scan of the cells, so a pair that
        lasts is found at once or soon, where a search from the start walks the row.  A partner
        is in a row at most once, so where the search starts changes nothing it finds."""
        d = xi - x_in[j]
        d = vec3(d[0], d[1], d[2] + shift)
        cut = ri + radius[j] + skin
        if wp.dot(d, d) < cut * cut:
            if count < list_new.nbr.shape[1]:
                list_new.nbr[i, count] = j
                zero = float_t(0.0)
                h = vec3(zero, zero, zero)
                ev = closed_state()
                if wp.static(feat.friction or feat.events):
                    k = cursor
                    for _probe in range(old_count):
                        if k >= old_count:
                            k = 0
                        if list_old.nbr[i, k] == j:
                            if wp.static(feat.friction):
                                h = list_old.hist[i, k]
                            if wp.static(feat.events):
                                ev = list_old.events[i, k]
                            cursor = k + 1
                            break
                        k += 1
                list_new.hist[i, count] = h
                if wp.static(feat.events):
                    list_new.events[i, count] = ev
            return count + 1, cursor
        return count, cursor

    @wp.func
    def grid_candidates(
        i: int,
        w: int,
        p: wp.vec3,
        query_r: float,
        shift: float_t,
        xi: vec3,
        ri: float_t,
        skin: float_t,
        count: int,
        cursor: int,
        grid: CellGrid,
        model: T.Model,
        x_in: wp.array(dtype=vec3),
        list_old: T.NeighborList,
        old_count: int,
        list_new: T.NeighborList,
    ):
        """Ball i's candidates from the cells its query box (p +- query_r) meets, each cell
        once (a box wider than the grid is cut to its dims); returns the new count and the old
        row's search start (``add_candidate``).  The box's
        first cell is wrapped once (``cell_key``'s rule) and the others from it by one
        subtraction: integer division is the dearest part of a query on the CPU."""
        inv = grid.inv_width
        nx = grid.dims[0]
        ny = grid.dims[1]
        nz = grid.dims[2]
        x0 = cell_coord(p[0] - query_r, inv)
        y0 = cell_coord(p[1] - query_r, inv)
        z0 = cell_coord(p[2] - query_r, inv)
        span_x = wp.min(cell_coord(p[0] + query_r, inv) - x0, nx - 1)
        span_y = wp.min(cell_coord(p[1] + query_r, inv) - y0, ny - 1)
        span_z = wp.min(cell_coord(p[2] + query_r, inv) - z0, nz - 1)
        wx = wrap_cell(x0, nx)
        wy = wrap_cell(y0, ny)
        wz = wrap_cell(z0, nz)
        for kz in range(span_z + 1):
            z = wz + kz
            if z >= nz:
                z -= nz
            for ky in range(span_y + 1):
                y = wy + ky
                if y >= ny:
                    y -= ny
                row = (z * ny + y) * nx
                for kx in range(span_x + 1):
                    x = wx + kx
                    if x >= nx:
                        x -= nx
                    c = row + x
                    s = grid.start[c]  # stale when c is empty now: then keys[s] is another cell's
                    while s < grid.n_points:
                        if grid.keys[s] != c:
                            break
                        j = grid.ids[s]
                        if partner(i, j) and model.ball_world[j] == w:
                            count, cursor = add_candidate(i, j, shift, xi, ri, skin, count, cursor, x_in,
                                                          model.radius, list_old, old_count, list_new)
                        s += 1
        return count, cursor

    @wp.kernel(**kernel_options("build", feat.register_caps))
    def build_list_grid(
        grid: CellGrid,
        offset: int,
        model: T.Model,
        r_max: float_t,
        skin: float_t,
        x_in: wp.array(dtype=vec3),
        pts: wp.array(dtype=wp.vec3),
        list_old: T.NeighborList,
        list_new: T.NeighborList,
        x_build: wp.array(dtype=vec3),
    ):
        i = wp.tid() + offset
        xi = x_in[i]
        ri = model.radius[i]
        zero = float_t(0.0)
        old_count = wp.min(list_old.count[i], list_old.nbr.shape[1])
        query_r = float(ri + r_max + skin)
        count = int(0)
        cursor = int(0)
        p = pts[i]
        w = model.ball_world[i]
        count, cursor = grid_candidates(i, w, p, query_r, zero, xi, ri, skin, count, cursor, grid, model, x_in,
                                        list_old, old_count, list_new)
        if wp.static(feat.periodic):
            period = model.world_length[w]
            reach = ri + r_max + skin
            if xi[2] < reach:
                count, cursor = grid_candidates(i, w, p + wp.vec3(0.0, 0.0, float(period)), query_r, period, xi, ri,
                                                skin, count, cursor, grid, model, x_in, list_old, old_count, list_new)
            if xi[2] > period - reach:
                count, cursor = grid_candidates(i, w, p - wp.vec3(0.0, 0.0, float(period)), query_r, -period, xi, ri,
                                                skin, count, cursor, grid, model, x_in, list_old, old_count, list_new)
        list_new.count[i] = count
        x_build[i] = xi

    @wp.kernel(module="unique")
    def build_list_brute(
        offset: int,
        model: T.Model,
        skin: float_t,
        x_in: wp.array(dtype=vec3),
        list_old: T.NeighborList,
        list_new: T.NeighborList,
        x_build: wp.array(dtype=vec3),
    ):
        """The list build that tests every pair of a world, ball i against the balls of its world
        in index order (balls are stored world by world; a half list's partners j > i only):
        the oracle for the hash-grid build, and the faster build for small worlds, whose grid
        costs more to build than all their pairs."""
        i = wp.tid() + offset
        xi = x_in[i]
        ri = model.radius[i]
        w = model.ball_world[i]
        old_count = wp.min(list_old.count[i], list_old.nbr.shape[1])
        count = int(0)
        cursor = int(0)
        start = i + 1
        if wp.static(not feat.half_list):
            start = i
            while start > 0 and model.ball_world[start - 1] == w:
                start -= 1
        end = i + 1
        while end < x_in.shape[0] and model.ball_world[end] == w:
            end += 1
        for j in range(start, end):
            if partner(i, j):
                shift = float_t(0.0)
                if wp.static(feat.periodic):
                    period = model.world_length[w]
                    dz = xi[2] - x_in[j][2]
                    shift = -period * wp.floor(dz / period + float_t(0.5))
                count, cursor = add_candidate(i, j, shift, xi, ri, skin, count, cursor, x_in, model.radius, list_old,
                                              old_count, list_new)
        list_new.count[i] = count
        x_build[i] = xi

    return grid_points, build_list_grid, build_list_brute


@functools.cache
def make_list_commit(feat: Features):
    """The device loop's rebuild (``kernels/loop.py``) writes the new rows into the other list;
    ``list_max`` finds the longest row, and ``list_commit`` copies the rows back into the current
    list (the one the loop's steps read) when none overflowed its capacity, so the recorded
    steps keep their arguments.  ``flags``: the flags array, its ``LOOP_BUILD_MAX`` word."""
    from .loop import LOOP_BUILD_MAX

    T = make_types(feat)

    @wp.kernel(module="unique")
    def list_max(built: T.NeighborList, flags: wp.array(dtype=wp.int32)):
        wp.atomic_max(flags, LOOP_BUILD_MAX, built.count[wp.tid()])

    @wp.kernel(module="unique")
    def list_commit(built: T.NeighborList, cur: T.NeighborList, flags: wp.array(dtype=wp.int32)):
        i = wp.tid()
        if flags[LOOP_BUILD_MAX] > built.nbr.shape[1]:
            return
        c = built.count[i]
        cur.count[i] = c
        for k in range(c):
            cur.nbr[i, k] = built.nbr[i, k]
            cur.hist[i, k] = built.hist[i, k]
            if wp.static(feat.events):
                cur.events[i, k] = built.events[i, k]

    return list_max, list_commit



TOUCH_WEIGHT = 4
"""What a touching pair costs the pair pass against a listed pair apart (the law and its
writes against a distance test).  The headline slab's settled, turning charge (2026-12-22, one
thread, the pair pass over ten ranges of balls timed alone, 57-947 us): a least-squares fit
gives 16 ns a listed pair and 55 ns more a touching one (3.4x).  Cut by listed pairs alone,
the two parts took 487 and 373 us; weighing a touching pair 6 times, 401 and 446 us: 4 is
where the two meet."""


@functools.cache
def make_pair_split(float_t, periodic: bool):
    """``pair_split`` (dim 1): after a rebuild of a half list, the pair-sum part of each active
    ball, the order the pair pass runs them in and where the parts meet, from the new rows, on
    the device instead of the host.  A row weighs its listed pairs plus ``TOUCH_WEIGHT`` times
    those touching now; each world is cut where its rows' weight splits in two equal shares
    (part 1 from the first ball whose world's rows before it weigh half the world's or more;
    the world's first ball stays in part 0; a world with no pairs is cut in halves by index),
    so the two CPU threads' pair passes take as long (a turning charge touches more in its
    bed than in its cascade); then the active balls part 0 then part 1, each
    ascending.  ``warpmill.state.balanced_parts`` and ``pair_order`` are the host's same rules
    (the test oracle).  Active balls are whole worlds, stored world by world."""
    vec3 = wp.types.vector(3, dtype=float_t)
    min_image = make_min_image(float_t, periodic)

    @wp.func
    def row_weight(i: int, x: wp.array(dtype=vec3), radius: wp.array(dtype=float_t),
                   nbr: wp.array2d(dtype=wp.int32), count: int, period: float_t) -> int:
        touching = int(0)
        for k in range(wp.min(count, nbr.shape[1])):
            j = nbr[i, k]
            d = min_image(x[i] - x[j], period)
            rsum = radius[i] + radius[j]
            if wp.dot(d, d) < rsum * rsum:
                touching += 1
        return count + TOUCH_WEIGHT * touching

    @wp.kernel(module="unique")
    def pair_split(
        n_active: int,
        ball_world: wp.array(dtype=wp.int32),
        counts: wp.array(dtype=wp.int32),
        nbr: wp.array2d(dtype=wp.int32),
        x: wp.array(dtype=vec3),
        radius: wp.array(dtype=float_t),
        world_length: wp.array(dtype=float_t),
        weight: wp.array(dtype=wp.int32),
        parts: wp.array(dtype=wp.int32),
        order: wp.array(dtype=wp.int32),
        meet: wp.array(dtype=wp.int32),
    ):
        first = int(0)
        while first < n_active:
            w = ball_world[first]
            last = first
            total = int(0)
            while last < n_active and ball_world[last] == w:
                weight[last] = row_weight(last, x, radius, nbr, counts[last], world_length[w])
                total += weight[last]
                last += 1
            before = int(0)
            for i in range(first, last):
                p = int(0)
                if total > 0:
                    if 2 * before >= total and i > first:
                        p = 1
                elif i - first >= (last - first + 1) // 2:
                    p = 1
                parts[i] = p
                before += weight[i]
            first = last
        n0 = int(0)
        for i in range(n_active):
            if parts[i] == 0:
                order[n0] = i
                n0 += 1
        k = n0
        for i in range(n_active):
            if parts[i] != 0:
                order[k] = i
                k += 1
        meet[0] = n0

    return pair_split
