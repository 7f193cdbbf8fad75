"""The engine's data on the device (the structs of ``kernels/types.py``): the model, and the
allocation and growth of the evolving data.

``State`` (positions, velocities, spins, forces), ``NeighborList`` (Verlet list
with its tangential springs and open events), ``WallContacts`` (the liner
contact slots) and ``Accumulators`` (sums the host reads back).  Growing a
list or the slots keeps every row's contacts and histories.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warpmill.kernels.events import Event, EventState
from warpmill.kernels.loop import EVENT_COUNTS, FLAG_WORDS, MOVE_FLAGS, OVERFLOW_FLAGS
from warpmill.kernels.types import Types

NEIGHBOR_CAPACITY = {2: 8, 3: 16}
"""Initial Verlet-list row capacity by dimension: a disc of a dense mono-size charge has
6 touching neighbours and a sphere 12, plus the few within the skin; a row that
overflows is grown (never dropped), so this is a starting size, not a limit."""

LINER_SLOTS = 4
"""Initial liner contacts a ball keeps with their histories: rarely more than the shell,
a lifter face and an end wall at once; a full row grows x2 after the step that overflowed it."""

MAX_LINER_SLOTS = 31
"""Most liner slots a ball may keep: the kernels hold a ball's slots as the bits of an int32
(``WallContacts.held``; ``kernels/walls.py``'s touched slots)."""


def _table(data: np.ndarray, dtype, device, columns: bool) -> wp.array:
    """A per-ball table (n rows of slots: list partners, springs, events, liner slots) from
    ``data`` (n, cols, ...): stored row by row, or with ``columns`` column by column (cols, n)
    and viewed transposed, so that on a GPU the threads of consecutive balls read consecutive
    words of a column (coalesced).  The kernels index it [i, k] either way."""
    if columns:
        return wp.array(np.ascontiguousarray(np.swapaxes(data, 0, 1)), dtype=dtype, device=device).transpose()
    return wp.array(np.ascontiguousarray(data), dtype=dtype, device=device)


def _closed_events(shape, device, columns: bool = False):
    a = np.zeros(shape, dtype=EventState.numpy_dtype())
    a["t0"] = -1.0
    return _table(a, EventState, device, columns)


def _padded(a: wp.array, cols: int, fill, dtype):
    """Copy of a 2D table with its rows padded to ``cols`` (old columns kept), in its layout
    (a table stored by columns is a transposed, non-contiguous view)."""
    old = a.numpy()
    pad = np.full((old.shape[0], cols) + old.shape[2:], fill, dtype=old.dtype)
    if old.dtype.names:
        pad[:] = fill
    pad[:, : old.shape[1]] = old
    return _table(pad, dtype, a.device, not a.is_contiguous)


def new_state(T: Types, vec3, x, v, w, n_worlds: int, device):
    s = T.State()
    n = len(x)
    s.x = wp.array(np.ascontiguousarray(x), dtype=vec3, device=device)
    s.v = wp.array(np.ascontiguousarray(v), dtype=vec3, device=device)
    s.w = wp.array(np.ascontiguousarray(w), dtype=vec3, device=device)
    s.f = wp.zeros(n, dtype=vec3, device=device)
    s.t = wp.zeros(n, dtype=vec3, device=device)
    s.vc = wp.clone(s.v)  # no force yet: the contact velocity is the velocity
    s.wc = wp.clone(s.w)
    s.clock = wp.zeros(1, dtype=wp.int32, device=device)
    s.liner_cs = wp.zeros(n_worlds, dtype=vec3, device=device)  # set by Simulation.rotate_liners
    return s


def new_neighbor_list(T: Types, vec3, n: int, cap: int, events: bool, device, columns: bool = False):
    """A Verlet list of n rows of ``cap`` partners (``columns``: stored column by column, ``_table``)."""
    lst = T.NeighborList()
    lst.nbr = _table(np.zeros((n, cap), np.int32), wp.int32, device, columns)
    lst.count = wp.zeros(n, dtype=wp.int32, device=device)
    lst.hist = _table(np.zeros((n, cap, 3), _np_float(vec3)), vec3, device, columns)
    lst.events = _closed_events((n, cap) if events else (1, 1), device, columns and events)
    return lst


def _np_float(vec3):
    return np.float64 if vec3._wp_scalar_type_ is wp.float64 else np.float32


def grow_neighbor_list(lst, cap: int, vec3, events: bool):
    """Rows widened to ``cap``, partners, springs and open events kept."""
    lst.nbr = _padded(lst.nbr, cap, 0, wp.int32)
    lst.hist = _padded(lst.hist, cap, 0.0, vec3)
    if events:
        closed = np.zeros((), dtype=EventState.numpy_dtype())
        closed["t0"] = -1.0
        lst.events = _padded(lst.events, cap, closed, EventState)


def new_wall_contacts(T: Types, vec3, n: int, slots: int, events: bool, device, columns: bool = False,
                      liner_pass: bool = False):
    """The liner contact slots of n balls (``columns``: stored column by column, ``_table``), and
    the forces a liner pass hands the step (``liner_pass``; else (1,), never read)."""
    walls = T.WallContacts()
    m = n if liner_pass else 1
    vec4 = wp.types.vector(4, dtype=vec3._wp_scalar_type_)
    walls.pass_step = wp.full(m, -1, dtype=wp.int32, device=device)
    walls.pass_force = wp.zeros(m, dtype=vec3, device=device)
    walls.pass_torque = wp.zeros(m, dtype=vec3, device=device)
    walls.pass_energy = wp.zeros(m, dtype=vec4, device=device)
    walls.wall_id = _table(np.full((n, slots), -1, np.int32), wp.int32, device, columns)
    walls.wall_hist = _table(np.zeros((n, slots, 3), _np_float(vec3)), vec3, device, columns)
    walls.events = _closed_events((n, slots) if events else (1, 1), device, columns and events)
    walls.x_build = wp.zeros(n, dtype=vec3, device=device)
    walls.held = wp.zeros(n, dtype=wp.int32, device=device)
    return walls


def grow_wall_contacts(walls, slots: int, vec3, events: bool):
    """Slots widened to ``slots``, elements, springs and open events kept (the new slots free, so
    ``held`` stays right)."""
    walls.wall_id = _padded(walls.wall_id, slots, -1, wp.int32)
    walls.wall_hist = _padded(walls.wall_hist, slots, 0.0, vec3)
    if events:
        closed = np.zeros((), dtype=EventState.numpy_dtype())
        closed["t0"] = -1.0
        walls.events = _padded(walls.events, slots, closed, EventState)


def new_accumulators(T: Types, float_t, n: int, device):
    """The accumulators, and the one int32 array that holds their flags: the rebuild flags,
    the slot-overflow flags and the event buffer's fill (two thread slots each) are views of
    it, so the host reads all three in one copy (``FlagLooks``), with the device loop's control
    words behind them (``kernels/loop.py``)."""
    acc = T.Accumulators()
    flags = wp.zeros(FLAG_WORDS, dtype=wp.int32, device=device)
    acc.torque = wp.zeros(n, dtype=wp.float64, device=device)
    acc.diss_n = wp.zeros(n, dtype=wp.float64, device=device)
    acc.diss_t = wp.zeros(n, dtype=wp.float64, device=device)
    acc.elastic = wp.zeros(n, dtype=float_t, device=device)
    acc.move_flag = flags[MOVE_FLAGS]
    acc.overflow = flags[OVERFLOW_FLAGS]
    acc.ev_count = flags[EVENT_COUNTS]
    acc.ev_buf = wp.zeros((2, 1), dtype=Event, device=device)
    return acc, flags


def new_pair_sums(T: Types, vec3, n: int, parts: int, device):
    """The pair sums: ``parts`` parts of n balls (2 for a half list's pair pass, L for a full
    list's row pass over L lanes); (1, 1), never read, for a full list gathered in the step."""
    sums = T.PairSums()
    shape = (parts, n) if parts else (1, 1)
    sums.force = wp.zeros(shape, dtype=vec3, device=device)
    sums.torque = wp.zeros(shape, dtype=vec3, device=device)
    sums.energy = wp.zeros(shape, dtype=vec3, device=device)
    return sums


def pair_parts(ball_world: np.ndarray) -> np.ndarray:
    """The pair-sum part of each ball: 0 in the first half of its world's balls (by index,
    the larger half when the count is odd), 1 in the second (balls are stored world by world).
    The part depends on the world alone, so a world sums its pairs as it does alone, in one
    thread or two; and each CPU thread's share of the pairs (one part) lies in one block of
    indices, so the sums and balls it writes are mostly its own, not every other ball's as
    with a split by parity (less data moves between the two cores' caches each step)."""
    bw = np.asarray(ball_world)
    if not len(bw):
        return np.zeros(0, dtype=np.int32)
    first = np.searchsorted(bw, bw, side="left")
    last = np.searchsorted(bw, bw, side="right")
    return ((np.arange(len(bw)) - first) >= (last - first + 1) // 2).astype(np.int32)


def balanced_parts(ball_world: np.ndarray, weights: np.ndarray, n_active: int) -> np.ndarray:
    """The pair-sum parts with each world cut where its rows' ``weights`` split in two equal
    shares: part 1 from the first ball whose world's rows before it weigh half the world's or
    more.  Worlds that weigh nothing keep the halves by index (``pair_parts``); balls past
    ``n_active`` keep those too.  The host's rules of the device's cut after a rebuild
    (``kernels/neighbors.py`` ``pair_split``, whose rows weigh their listed pairs plus
    ``TOUCH_WEIGHT`` times the touching ones), and its test oracle.  The cut depends on the
    list and the positions only, so one and two threads cut alike (and sum alike); the pair
    pass, one part a thread, then costs the two threads the same (a settling bed holds more
    pairs, and more touching ones, at the bottom)."""
    parts = pair_parts(ball_world)
    bw = np.asarray(ball_world)[:n_active]
    if not n_active:
        return parts
    c = np.asarray(weights[:n_active], dtype=np.int64)
    first = np.searchsorted(bw, bw, side="left")
    last = np.searchsorted(bw, bw, side="right")
    before = np.cumsum(c) - c  # pairs in the rows before each ball, over the whole batch
    before = before - before[first]  # ... within its world
    total = np.add.reduceat(c, np.unique(first))[np.searchsorted(np.unique(first), first)]
    cut = (2 * before >= total) & (np.arange(n_active) > first)  # the world's first ball stays in part 0
    parts[:n_active] = np.where(total > 0, cut, parts[:n_active]).astype(np.int32)
    return parts


def pair_order(parts: np.ndarray, n_active: int) -> tuple[np.ndarray, int]:
    """The active balls ordered part 0 then part 1 (each ascending), and how many are in part 0:
    the pair pass runs them in this order, one part per CPU thread."""
    p = parts[:n_active]
    zero, one = np.flatnonzero(p == 0), np.flatnonzero(p == 1)
    return np.concatenate([zero, one]).astype(np.int32), len(zero)


def device_model(T: Types, m, omega, theta0, float_t, vec3, device):
    """The Model struct on the device from the numpy model ``m`` (warpmill.model.Model), with
    the liners' speeds ``omega`` [rad/s] and angles at step 0 ``theta0`` [rad] per world."""
    def arr(a, dtype):
        return wp.array(np.ascontiguousarray(a), dtype=dtype, device=device)

    d = T.Model()
    d.dt = float_t(m.dt)
    d.gravity = vec3(*m.gravity)
    d.radius = arr(m.radius, float_t)
    d.mass = arr(m.mass, float_t)
    d.inv_mass = arr(1.0 / m.mass, float_t)
    d.inv_inertia = arr(1.0 / m.inertia, float_t)
    d.ball_world = arr(m.ball_world.astype(np.int32), wp.int32)
    d.pair_part = arr(pair_parts(m.ball_world), wp.int32)
    d.world_omega = arr(omega, wp.float64)
    d.world_theta0 = arr(theta0, wp.float64)
    d.world_shell_r = arr(m.world_shell_r, float_t)
    d.world_inner_r = arr(m.world_inner_r, float_t)
    d.world_length = arr(m.world_length, float_t)
    mats = np.zeros(len(m.mat), dtype=T.Material.numpy_dtype())
    mats["k_n"], mats["k_s"], zeta, mats["mu"], mats["clip"] = m.mat.T  # the columns of Model.mat
    mats["damp_n"] = 2.0 * zeta * np.sqrt(m.mat[:, 0])
    mats["damp_t"] = 2.0 * zeta * np.sqrt(m.mat[:, 1])
    d.material = wp.array(mats, dtype=T.Material, device=device)
    d.seg_a = arr(m.seg_a if len(m.seg_a) else np.zeros((1, 3)), vec3)
    d.seg_b = arr(m.seg_b if len(m.seg_b) else np.ones((1, 3)), vec3)
    d.seg_start = arr(m.seg_start, wp.int32)
    d.pts = arr(m.pts if len(m.pts) else np.zeros((1, 3)), vec3)
    d.pt_start = arr(m.pt_start, wp.int32)
    d.sectors = int(m.sectors)
    d.sec_seg_start = arr(m.sec_seg_start, wp.int32)
    d.sec_seg = arr(m.sec_seg, wp.int32)
    d.sec_pt_start = arr(m.sec_pt_start, wp.int32)
    d.sec_pt = arr(m.sec_pt, wp.int32)
    d.pt_seg_start = arr(m.pt_seg_start, wp.int32)
    d.pt_seg = arr(m.pt_seg, wp.int32)
    return d
