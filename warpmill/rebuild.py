"""How a Simulation rebuilds its Verlet list (a part of ``warpmill.engine.Simulation``): the
hash grid or the every-pair build of small worlds (``neighbor``), the rows built into the other
list with their histories carried, the half list's pair-sum parts cut on the device after each
rebuild (``kernels/neighbors.py`` ``pair_split``), and the growth of the rows and liner slots.
On the CPU the rebuild's launches are recorded once and replayed (``Launches._recorded``)."""

from __future__ import annotations

import numpy as np
import warp as wp

from warpmill.kernels.neighbors import CellGrid, cell_starts

from . import state as st
from . import streams


def make_cell_grid(n_points: int, dims, cell_width: float, device) -> CellGrid:
    """An empty hashed cell grid (``kernels/neighbors.py``) for ``n_points`` points, of
    ``dims`` cells (x, y, z) of ``cell_width`` [m]; ``Rebuilds._hash_grid`` builds it."""
    g = CellGrid()
    g.keys = wp.zeros(2 * n_points, dtype=wp.int32, device=device)  # the radix sort's room: twice the points
    g.ids = wp.zeros(2 * n_points, dtype=wp.int32, device=device)
    g.start = wp.zeros(int(np.prod(dims)), dtype=wp.int32, device=device)
    g.n_points = n_points
    g.inv_width = 1.0 / cell_width
    g.dims = wp.vec3i(*(int(d) for d in dims))
    return g


class Rebuilds:
    """The list rebuild of a Simulation (see the module docstring)."""

    def build_neighbors(self):
        """Rebuild the Verlet list from the current positions, carrying histories."""
        m = self.model
        ft = self.float_t
        x = self.state.x
        while True:
            old, new = self.lists[self.nlist], self.lists[1 - self.nlist]
            if self.neighbor == "grid":
                self._hash_grid(x)
                kernel = self.k_build_grid

                def launch(off, cnt, slot):
                    self._grid_rows(x, old, new, off, cnt, slot)
            else:
                kernel = self.k_build_brute

                def launch(off, cnt, slot):
                    self._host_launch("build_list_brute", kernel,
                                      [off, self.dmodel, ft(m.skin), x, old, new, self.walls.x_build],
                                      ("build_list_brute", id(x), id(old), id(new), slot), off, cnt)
            self.split.run(launch, kernel)
            streams.quiet(self.device)
            counts = new.count.numpy()
            max_count = int(counts[: self.n_active].max()) if self.n_active else 0
            if max_count <= self.nbr_cap:
                self.split.balance()
                if self.half_list:
                    self._split_pairs(new)
                break
            # overflow: grow both lists (the old keeps its rows), then build again
            self._grow_neighbors(max_count + 4)
        self.nlist = 1 - self.nlist
        self.n_rebuilds += 1

    def _hash_grid(self, x, capture: bool = False):
        """The hash grid of positions ``x`` (each world at its offset in the grid's space);
        ``capture``: in the device loop's rebuild (``Launches._host_launch``)."""
        g, n = self.grid, self.model.n_balls
        self._host_launch("grid_points", self.k_grid_points,
                          [x, self.dmodel.ball_world, self.world_origin, g, self.grid_pts],
                          ("grid_points", id(x)), 0, n, capture=capture)
        wp.utils.radix_sort_pairs(g.keys, g.ids, n)
        self._host_launch("hash_grid_build", cell_starts, [g], ("cell_starts",), 0, n, capture=capture)

    def _grid_rows(self, x, old, new, off: int, cnt: int, slot: int = 0, capture: bool = False):
        """Rows off .. off + cnt - 1 of list ``new`` from the hash grid of ``x``, histories
        carried from list ``old``, and those balls' build positions (``slot``: the CPU thread's;
        ``capture``: as ``_hash_grid``)."""
        ft = self.float_t
        inputs = [self.grid, off, self.dmodel, ft(self.r_max), ft(self.model.skin), x, self.grid_pts, old, new,
                  self.walls.x_build]
        self._host_launch("build_list_grid", self.k_build_grid, inputs,
                          ("build_list_grid", id(x), id(old), id(new), slot), off, cnt, off_index=1, capture=capture)

    def _split_pairs(self, lst):
        """Each ball's pair-sum part, the pair pass's order and where the parts meet (one CPU
        thread each), from the half list's rows in ``lst`` and the current positions: each world
        cut where its rows' weight (listed pairs, touching ones counted ``TOUCH_WEIGHT`` times)
        splits in two (``kernels/neighbors.py`` ``pair_split``, one recorded launch; the host's
        ``st.balanced_parts`` is its oracle).  Called after each rebuild and when worlds retire,
        while the sums are all zero (between steps); the order array is rewritten in place, so
        recorded launches keep it, and the threads' launches see the new meeting point
        (``_thread_launch``)."""
        x, m = self.state.x, self.dmodel
        self._host_launch("pair_split", self.k_pair_split,
                          [self.n_active, m.ball_world, lst.count, lst.nbr, x, m.radius, m.world_length,
                           self._pair_weight, m.pair_part, self.pair_order, self._pair_meet],
                          ("pair_split", id(lst), id(x), id(self.pair_order), self.n_active), 0, 1)
        meet = self._pair_meet_np if self._pair_meet_np is not None else self._pair_meet.numpy()
        self.pair_at = int(meet[0])

    def _set_pair_order(self, n_active: int):
        """Before the first list: each world's halves by index as the pair-sum parts
        (``st.pair_parts``), the pair pass's order (part 0, then part 1) and where they meet."""
        parts = st.pair_parts(self.model.ball_world)
        order, self.pair_at = st.pair_order(parts, n_active)
        self.pair_order = wp.array(order, dtype=wp.int32, device=self.device)
        self.dmodel.pair_part.assign(parts)

    def _grow_neighbors(self, cap: int):
        for lst in self.lists:
            st.grow_neighbor_list(lst, cap, self.vec3, self.features.events)
        self.nbr_cap = cap
        self._size_event_buffer()
        self._forget_launches()

    def _grow_slots(self):
        if self.n_slots >= st.MAX_LINER_SLOTS:
            raise RuntimeError(f"a ball touches more than {st.MAX_LINER_SLOTS} liner elements at once "
                               f"(liner slots = {self.n_slots}, the most allowed)")
        self.n_slots = min(2 * self.n_slots, st.MAX_LINER_SLOTS)
        st.grow_wall_contacts(self.walls, self.n_slots, self.vec3, self.features.events)
        self._size_event_buffer()
        self._forget_launches()
