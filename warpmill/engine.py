"""The engine: a batch of mills stepped by Warp kernels, and the power probes.

``Simulation`` owns the state (double-buffered positions, velocities, spins;
the Verlet list with its tangential histories; the liner contact slots; the
per-ball energy and torque accumulators) and advances it with one fused launch
per step (``kernels/step.py``).  On the CPU the launch is split over two ball
ranges run by two threads (Warp releases the GIL during a CPU launch); every
kernel is gather-only, so the result does not depend on the split.
"""

from __future__ import annotations

import dataclasses
import os
from collections import Counter

import numpy as np
import warp as wp

from warpmill.kernels.ball_ball import ROW_LANES, make_pair_kernel, make_row_pass
from warpmill.kernels.features import Features
from warpmill.kernels.launch_shape import CAPPED_BLOCKS, launch_blocks
from warpmill.kernels.loop import LOOP_CONTROL
from warpmill.kernels.neighbors import make_neighbor_kernels, make_pair_split
from warpmill.kernels.step import make_liner_pass, make_step_kernel
from warpmill.kernels.two_threads import STEPS_PER_LAUNCH, make_thread_step_kernel
from warpmill.kernels.types import make_types
from warpmill.kernels.walls import make_liner_rotation

from . import state as st
from .device import init_warp
from .event_log import EventLog
from .threads import Split
from .model import Model, build_model, neighbor_build, per_world, rows_of_three
from .flags import DRAIN_EVERY, LOOP_STEPS, FlagLooks
from .gpu_defaults import GPU_DEFAULTS, gpu_engine_defaults, gpu_lane_sum, gpu_pair_list, gpu_register_caps
from .launches import Launches
from .rebuild import Rebuilds, make_cell_grid
from .readout import ReadOut
from .scene import Scene


SMALL_MILL_BALLS = 1000
"""One CPU thread on a half list makes up to ``SMALL_MILL_STEPS`` steps a launch below this many
balls, ``STEPS_PER_LAUNCH`` (8) at or above it: a small mill's step takes microseconds, so the
hand-off from Python is its cost, while a large mill's event buffer (sized for the steps of a
launch) would grow for nothing."""
SMALL_MILL_STEPS = 32
"""Steps a launch of one CPU thread below ``SMALL_MILL_BALLS`` balls (the default 2D mill: 7.7
-> 6.3 us a step from 8 to 32, benchmarks of 2026-12-20 in the README)."""

PIPELINE_DEFAULT = False
"""Whether a GPU run looks at its flags pipelined (``Simulation(pipeline=...)``) by default: off
until it has run on a GPU (tested on the CPU; tests/test_cuda.py has its GPU test)."""

TWO_THREAD_MIN_BALLS = 6000
"""Below this many balls a second CPU thread costs more than it saves: a hand-off
between threads costs ~100-150 us per step on the 2-core machine (benchmarks/bench_engine.py)."""


class Simulation(ReadOut, FlagLooks, Launches, Rebuilds):
    """A batch of mills on one device.

    Parameters: ``scenes`` (one Scene or a list: one world each), optional
    explicit ``positions``/``velocities``/``spins``/``diameters`` (for a batch: a list of
    arrays, one per world; velocities and spins also as one array of all balls),
    ``threads`` (CPU: 1 or 2; default from the scene, 0 = auto), ``neighbor``
    ("grid" = hash grid, "brute" = every pair of a world, the oracle build; "auto" = the
    cheaper for the batch, ``warpmill.model.neighbor_build``), ``nbr_capacity`` (initial
    Verlet-list row capacity; it grows on overflow), ``overlaps`` ("resolve": given
    positions whose balls overlap by more than 1 % of a diameter are pushed apart
    quasi-statically before the run, velocities held at zero so no energy is released;
    "refuse": raise ValueError instead; "allow": take them as they are — the contact law
    then releases the stored elastic energy, as tests of the law want), ``lazy_flags``
    (look at the rebuild flags every K steps with a lowered trigger; default: on for
    GPUs and for CPU graphs, off for the CPU where the flags are host memory), ``liner_slots`` (initial
    number of liner contacts a ball keeps with their histories, >= 1; a ball rarely
    touches more than the shell, a lifter face and its corner at once, so 4 is seldom
    exceeded, and a full row grows x2 after the step that overflowed it), ``graphs``
    (replay the K steps between two flag checks as one recorded graph — a CUDA graph
    on a GPU, Warp's CPU graph on the CPU — instead of K launches from Python;
    needs lazy flags and one thread; default: on for GPUs, off for the CPU, where one
    launch makes several steps and stops after the step that sets a flag, so the list is
    rebuilt without the lowered trigger's extra rebuilds), ``steps_per_launch`` (CPU, half
    list: the most steps one launch makes; default ``SMALL_MILL_STEPS`` on one thread below
    ``SMALL_MILL_BALLS`` balls, else ``STEPS_PER_LAUNCH``; 1 launches the pair pass and the
    step kernel once a step from Python, the oracle of the tests), ``pair_list`` ("half":
    each pair listed once, the CPU default; "full": each ball's row holds all its partners,
    gathered in the step; "lanes": full rows split over ``kernels.ball_ball.ROW_LANES`` threads
    each in a row pass before the step, one thread only, the GPU default), ``device_loop`` (one
    thread: the device repeats iterations of a few steps, a GPU in one graph with conditional
    nodes, and rebuilds the list itself (``rebuild_in_loop``: a full list with the hash grid),
    until a flag asks the host for row or slot growth or a drain, so the host waits once a call instead of
    every K steps; the trigger is lowered by an iteration's travel; the GPU default, unless
    ``graphs``, ``pipeline`` or ``lazy_flags`` is given: options of the host's look every K
    steps), ``loop_steps`` (the device loop's steps an iteration, one of
    ``warpmill.flags.LOOP_STEPS``; default: the most the lazy flags' K allows), ``list_layout``
    ("rows": the list rows and liner slots stored row by row; "columns":
    column by column, read coalesced by a GPU), ``register_caps`` (a GPU compiles the step and
    row-pass kernels under register caps, ``kernels/launch_shape.py``; default: from
    ``GPU_CAPPED_MIN_BALLS`` balls up; the CPU ignores it), ``lane_sum`` (a GPU's row pass
    adds its lanes' sums through warp shuffles, ``Features.lane_sum``: the same run bit for bit
    with less traffic; default ``GPU_DEFAULTS["lane_sum"]``; the CPU and the other pair lists
    ignore it), ``liner_pass`` (a GPU gives the balls near the liner their forces in a pass of
    their own before the step, ``Features.liner_pass``: the same run bit for bit, a step kernel
    of fewer registers; default ``GPU_DEFAULTS["liner_pass"]`` (off: measured slower), off on the CPU, where it runs when asked
    with a full list or lanes; a half list ignores it).  The GPU's defaults
    (``warpmill/gpu_defaults.py``, measured) of the last six can be set by the environment
    (``GPU_ENGINE_ENV``).

    ``warpmill.Simulation`` is this class.  Build the engine, step it yourself, read the
    state as numpy arrays (``warpmill.run`` does this with sampling, frames and the power
    routes)::

        >>> import numpy as np, warpmill
        >>> sim = warpmill.Simulation(warpmill.default_scene())    # one world; a list gives a batch
        >>> sim.step(200)                                          # 200 steps of sim.dt seconds
        >>> x, v, w = sim.state_numpy()                            # positions, velocities, spins (n, 3)
        >>> x.shape, bool(np.all(np.hypot(x[:, 0], x[:, 1]) < 0.2))
        ((44, 3), True)
        >>> sim.set_omega(warpmill.default_scene().omega())        # start the drive (rad/s about +z)
        >>> sim.step(100); round(sim.time / sim.dt)
        300
        >>> kinetic, potential, elastic = sim.energies()           # J per world
        >>> sim.close()
    """

    def __init__(
        self,
        scenes: Scene | list[Scene],
        positions=None,
        velocities=None,
        spins=None,
        diameters=None,
        threads: int | None = None,
        neighbor: str = "auto",
        device: str | None = None,
        nbr_capacity: int | None = None,
        overlaps: str = "resolve",
        lazy_flags: bool | None = None,
        liner_slots: int = st.LINER_SLOTS,
        graphs: bool | None = None,
        compile_out: tuple = (),
        pair_list: str | None = None,
        pipeline: bool | None = None,
        steps_per_launch: int | None = None,
        device_loop: bool | None = None,
        list_layout: str | None = None,
        loop_steps: int | None = None,
        register_caps: bool | None = None,
        lane_sum: bool | None = None,
        liner_pass: bool | None = None,
    ):
        init_warp()
        self.model: Model = build_model(scenes, positions, diameters)
        m = self.model
        self.scenes = m.scenes
        unknown = set(compile_out) - {"ball_ball", "liner"}
        if unknown:
            raise ValueError(f"compile_out = {sorted(unknown)}: allowed 'ball_ball', 'liner'")
        off = {"ball_ball": False} if "ball_ball" in compile_out else {}
        if "liner" in compile_out:
            off.update(shell=False, segments=False, endwalls=False)
        self.device = wp.get_device(device or self.scenes[0].run.device)
        env = {} if self.device.is_cpu else gpu_engine_defaults()
        if pair_list is None:
            pair_list = "half" if self.device.is_cpu else gpu_pair_list(
                m.n_balls, env, 2 if self.scenes[0].domain.dimension == "2d" else 3)
        if device_loop is None:
            # the GPU's default, unless the caller chose an option of the host's look every K steps
            k_look = graphs is not None or pipeline is not None or lazy_flags is not None
            device_loop = not (self.device.is_cpu or k_look) and env.get("device_loop", GPU_DEFAULTS["device_loop"])
        if list_layout is None:
            list_layout = env.get("list_layout", GPU_DEFAULTS["list_layout"])
        if loop_steps is None:
            loop_steps = env.get("loop_steps")
        if loop_steps is not None and (isinstance(loop_steps, bool) or loop_steps not in LOOP_STEPS):
            raise ValueError(f"loop_steps = {loop_steps!r}: allowed {', '.join(map(str, LOOP_STEPS))}")
        self.loop_steps_asked = loop_steps
        """The caller's steps a device-loop iteration (None: ``loop_steps`` chooses)."""
        self.loop_steps = 2
        """Steps an iteration of the device loop makes (set with the flag-check interval)."""
        if pair_list not in ("half", "full", "lanes"):
            raise ValueError(f"pair_list = {pair_list!r}: allowed 'half', 'full', 'lanes'")
        self.pair_list = pair_list
        """How ball-ball pairs are listed and computed ("half", "full", "lanes")."""
        if register_caps is None:
            register_caps = gpu_register_caps(m.n_balls, env)
        off["register_caps"] = bool(register_caps) and not self.device.is_cpu  # the CPU has no register file
        off["half_list"] = pair_list == "half"
        off["row_lanes"] = ROW_LANES if pair_list == "lanes" else 0
        if lane_sum is None:
            lane_sum = gpu_lane_sum(env, m.features.events)
        # a warp's shuffles add the lanes' sums: a GPU's row pass only (the CPU has no warps)
        off["lane_sum"] = bool(lane_sum) and not self.device.is_cpu and pair_list == "lanes"
        if liner_pass is None:
            liner_pass = not self.device.is_cpu and env.get("liner_pass", GPU_DEFAULTS["liner_pass"])
        feat = dataclasses.replace(m.features, **off)  # (compile_out's liner already taken out)
        # a pass of its own for the liner's contacts (a GPU's, to keep the step kernel's registers
        # few; on the CPU when asked, as its oracle): not with a half list, whose CPU launches of
        # several steps (kernels/two_threads.py) have no place for it
        self.features: Features = dataclasses.replace(
            feat, liner_pass=bool(liner_pass) and feat.liner and pair_list != "half")
        self.float_t = self.features.float_t
        self.vec3 = self.features.vec3
        if neighbor not in ("auto", "grid", "brute"):
            raise ValueError(f"neighbor = {neighbor!r}: allowed 'auto', 'grid', 'brute'")
        self.neighbor = (neighbor_build(m.ball_world, self.device.is_cpu and not device_loop) if neighbor == "auto"
                         else neighbor)
        """The list build: "grid" (hash grid) or "brute" (every pair of a world; "auto" picks
        the cheaper, ``warpmill.model.neighbor_build``)."""
        n = m.n_balls
        if threads is None:
            threads = self.scenes[0].run.threads
        if not self.device.is_cpu:
            threads = 1
        elif threads == 0:  # auto; the row pass over lanes and the device loop run on one thread
            one = pair_list == "lanes" or bool(device_loop)
            threads = 2 if (n >= TWO_THREAD_MIN_BALLS and (os.cpu_count() or 1) >= 2 and not one) else 1
        self.threads = int(threads)
        if pair_list == "lanes" and self.threads != 1:
            raise ValueError(f"pair_list = 'lanes' runs on one thread (threads = {self.threads} given)")
        self.split = Split(self.threads, n)
        """Where two CPU threads split the balls (warpmill/threads.py)."""
        self.n_active = n
        """Balls stepped: those of the active worlds, 0 .. n_active - 1 (``set_active_worlds``)."""
        self.dt = m.dt
        self.step_index = 0

        dev = self.device
        ft, v3 = self.float_t, self.vec3
        T = self.types = make_types(self.features)
        self.omega_np = np.zeros(m.n_worlds)  # mills start at rest (settling)
        self.theta0_np = np.zeros(m.n_worlds)
        self.dmodel = st.device_model(T, m, self.omega_np, self.theta0_np, ft, v3, dev)
        """The model on the device (``kernels/types.py`` Model)."""
        self.gravity = self.dmodel.gravity
        self.world_origin = wp.array(m.world_origin, dtype=wp.vec3, device=dev)

        x0 = m.x0
        # velocities and spins: one (n, 3) array for all balls, or a list per world as positions
        v0, w0 = (np.zeros((n, 3)) if a is None else np.concatenate(
            [rows_of_three(p, name) for p in per_world(a, m.n_worlds if isinstance(a, (list, tuple)) else 1, name)])
            for a, name in ((velocities, "velocities"), (spins, "spins")))
        for a, name in ((v0, "velocities"), (w0, "spins")):
            if len(a) != n:
                raise ValueError(f"{name}: {len(a)} given for {n} balls")
            if not np.isfinite(a).all():
                raise ValueError(f"{name}: ball {int(np.flatnonzero(~np.isfinite(a).all(1))[0])} has a non-finite value")
        self.state = st.new_state(T, v3, x0, v0, w0, m.n_worlds, dev)
        """The balls now (``kernels/types.py`` State)."""
        self.state_next = st.new_state(T, v3, x0, v0, w0, m.n_worlds, dev)
        """The State the next step writes (then the two swap)."""
        if not 1 <= int(liner_slots) <= st.MAX_LINER_SLOTS:
            raise ValueError(f"liner_slots = {liner_slots}: allowed 1 to {st.MAX_LINER_SLOTS}")
        self.n_slots = int(liner_slots) if self.features.liner_slots else 1
        ev = self.features.events
        if list_layout not in ("rows", "columns"):
            raise ValueError(f"list_layout = {list_layout!r}: allowed 'rows', 'columns'")
        self.list_layout = list_layout
        """How the per-ball tables (list rows, liner slots) are stored: row by row, or column by
        column (a GPU's threads then read them coalesced; ``state._table``)."""
        cols = list_layout == "columns"
        self.walls = st.new_wall_contacts(T, v3, n, self.n_slots, ev, dev, cols, self.features.liner_pass)
        """Liner contact slots and the positions of the last list build (WallContacts)."""
        self.nbr_cap = nbr_capacity or st.NEIGHBOR_CAPACITY[self.features.dim]
        self.lists = [st.new_neighbor_list(T, v3, n, self.nbr_cap, ev, dev, cols) for _ in range(2)]
        """Two Verlet lists (NeighborList): a rebuild reads one and writes the other."""
        self.nlist = 0
        """Index of the current list in ``lists``."""
        self.acc, self._flags = st.new_accumulators(T, ft, n, dev)
        """Accumulators, flags and the ended-event buffer (Accumulators)."""
        self.half_list = self.features.half_list
        self.sums = st.new_pair_sums(T, v3, n, self.features.sum_parts, dev)
        """The pair sums of a half list's pair pass or a full list's row pass (PairSums)."""
        self._set_pair_order(n)
        self.k_pair_split = make_pair_split(self.float_t, self.features.periodic) if self.half_list else None
        self._pair_weight = wp.zeros(n if self.half_list else 0, dtype=wp.int32, device=dev)
        """Each row's weight at the last cut (``pair_split``'s scratch)."""
        self._pair_meet = wp.zeros(1, dtype=wp.int32, device=dev)
        self._pair_meet_np = self._pair_meet.numpy() if dev.is_cpu else None
        """Where the parts meet after the last rebuild (``_split_pairs``; a view on the CPU)."""
        self.drain_every = DRAIN_EVERY
        self.event_log = EventLog(self)
        self._size_event_buffer()
        self.n_rebuilds = 0
        self.launch_counts = Counter()
        self.n_slot_overflows = 0
        self.r_max = float(m.radius.max())
        self.grid = make_cell_grid(n, m.grid_dims, 2.0 * self.r_max + m.skin, dev)  # cell = the cut-off
        self.grid_pts = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.k_grid_points, self.k_build_grid, self.k_build_brute = make_neighbor_kernels(self.features)
        self.k_step = make_step_kernel(self.features)
        self.k_liner = make_liner_pass(self.features) if self.features.liner_pass else None
        """The liner pass (``Features.liner_pass``): the forces of the balls near the liner, before the step."""
        self.k_pairs = make_pair_kernel(self.features) if (self.half_list and self.features.ball_ball) else None
        self.k_rows = make_row_pass(self.features) if (self.features.row_lanes and self.features.ball_ball) else None
        """The row pass of a full list split over lanes (``pair_list="lanes"``), before each step."""
        self.k_thread = make_thread_step_kernel(self.features) if (self.k_pairs and self.threads == 2) else None
        """Two CPU threads on a half list: one launch a step each, meeting inside it (two_threads.py);
        one thread without graphs builds it at its first step (``_solo_step``)."""
        if steps_per_launch is None:
            steps_per_launch = SMALL_MILL_STEPS if (self.threads == 1 and n < SMALL_MILL_BALLS) else STEPS_PER_LAUNCH
        elif isinstance(steps_per_launch, bool) or not isinstance(steps_per_launch, int) or steps_per_launch < 1:
            raise ValueError(f"steps_per_launch = {steps_per_launch!r}: must be an integer >= 1")
        self.steps_per_launch = int(steps_per_launch) if (self.k_pairs and dev.is_cpu) else 1
        """Most steps one launch makes (a half list on the CPU; the event buffer holds them)."""
        self.barrier = wp.zeros(3, dtype=wp.int32, device="cpu")
        self.k_rotation = make_liner_rotation(self.features)[1] if self.features.segments else None
        """Writes State.liner_cs, which only the lifter faces and corners read."""
        self.rotate_liners()
        self._barrier_np = self.barrier.numpy()
        self._done = wp.zeros(2, dtype=wp.int32, device="cpu")
        self._done_np = self._done.numpy()
        self._work = wp.zeros(2, dtype=wp.float64, device="cpu")
        self._work_np = self._work.numpy()
        self.ball_world_np = m.ball_world
        self.mass_world = np.bincount(m.ball_world, weights=m.mass, minlength=m.n_worlds)
        self._forget_launches()
        self._move_np = self.acc.move_flag.numpy() if self.device.is_cpu else None
        self._overflow_np = self.acc.overflow.numpy() if self.device.is_cpu else None
        self._ev_count_np = self.acc.ev_count.numpy() if self.device.is_cpu else None
        self._since_check = 0
        cpu = self.device.is_cpu
        if lazy_flags is None:
            # the schedule of flag checks depends on the scene (and the device) only, not on the
            # threads: one and two threads give the same result
            lazy_flags = (not cpu) or bool(graphs)
        self.lazy_flags = bool(lazy_flags)
        if graphs is None:
            graphs = self.lazy_flags
        if graphs and not self.lazy_flags:
            raise ValueError("graphs=True needs lazy_flags (the flags are looked at once per graph)")
        self.graphs = bool(graphs) and self.threads == 1
        """Steps between flag checks run as one recorded graph (one thread only)."""
        self.device_loop = bool(device_loop)
        """The device repeats iterations of ``loop_steps`` steps until a flag asks the host for
        work (``kernels/loop.py``)."""
        self.rebuild_in_loop = self.device_loop and not self.half_list and self.neighbor == "grid"
        """The device loop rebuilds the list itself (``Launches._loop_rebuild``); a half list's
        pair order, or the brute-force build, are the host's."""
        self.loop_stops = 0
        """Times a device loop stopped for the host (a call's end, a drain, growth, a rebuild
        the loop could not make)."""
        self.loop_rebuilds = 0
        """List rebuilds the device loop made itself (counted in ``n_rebuilds`` too)."""
        self._loop_graphs = True
        """Whether a GPU's device loop runs as a graph (off after a failed capture)."""
        if self.device_loop:
            if self.threads != 1:
                raise ValueError(f"device_loop=True runs on one thread (threads = {self.threads} given)")
            if pipeline:
                raise ValueError("device_loop=True looks at the flags on the device: no pipelined look")
            pipeline = False
            self.graphs = False  # its own graph (``_loop_run``), not the K-step graphs
            self.steps_per_launch = 1
        if pipeline is None:
            pipeline = PIPELINE_DEFAULT and (not cpu) and self.lazy_flags
        if pipeline and not self.lazy_flags:
            raise ValueError("pipeline=True needs lazy_flags")
        self.pipeline = bool(pipeline)
        """Look at the flags of an interval while the device runs the next (``_post_check``)."""
        self._pending = None
        self._ck = 0
        self._graphs = {}
        self.block_dim = None
        """Threads per block of a graph's launches (None: Warp's default, 256)."""
        self.launch_blocks = {} if cpu else {**(CAPPED_BLOCKS if self.features.register_caps else {}), **launch_blocks()}
        """Threads a block of the step's launches by name (``kernels/launch_shape.py``: with the register
        caps ``CAPPED_BLOCKS``; ``WARPMILL_CUDA_BLOCKS`` first; Warp's 256 for the rest)."""
        self.graph_replays = 0
        self.graph_steps = 0
        """Steps run inside replayed graphs (the rest were launched one by one)."""
        n_flags = self._flags.shape[0]
        if not cpu:  # the flags and event counts come back in one wait to pinned host memory
            self._flags_host = wp.zeros(n_flags, dtype=wp.int32, device="cpu", pinned=True)
            self._flags_np = self._flags_host.numpy()
            self._loop_host = wp.zeros(LOOP_CONTROL, dtype=wp.int32, device="cpu", pinned=True)
            """The device loop's control words as the host sets them before a replay."""
        # two more such buffers for the pipeline's looks (``_post_check``), with their events
        self._ck_host = [wp.zeros(n_flags, dtype=wp.int32, device="cpu", pinned=not cpu) for _ in range(2)]
        self._ck_events = [None if cpu else wp.Event(dev) for _ in range(2)]
        self._set_check_interval()
        self.build_neighbors()
        if positions is not None and overlaps != "allow":
            worst = self.max_overlap()
            if worst > 0.01:
                if overlaps == "refuse":
                    raise ValueError(f"positions: balls overlap by {100 * worst:.3g} % of a diameter "
                                     "(allowed 1 %); move them apart or pass overlaps='resolve'")
                self.relax_overlaps()

    def relax_overlaps(self, target: float = 0.002, max_steps: int = 200000) -> int:
        """Push overlapping balls apart without releasing their elastic energy: step with
        the mill still and every velocity and spin reset to zero after each step."""
        omega, theta0 = self.omega_np.copy(), self.theta0_np.copy()
        self.set_omega(0.0)
        zero = np.zeros((self.model.n_balls, 3))
        steps = 0
        while steps < max_steps:
            self.step(10)
            steps += 10
            for a in (self.state.v, self.state.w, self.state.vc, self.state.wc):
                a.assign(zero)
            if steps % 200 == 0 and self.max_overlap() < target:
                break
        self.take_accumulators()
        if self.features.events:
            self.take_events()
        self.set_omega(omega)
        self.step_index = 0
        self.state.clock.zero_()  # the step index lives in the State (kernels/types.py)
        self.walls.pass_step.fill_(-1)  # the liner pass's marks name steps of the old count
        self.theta0_np = theta0
        self.dmodel.world_theta0.assign(theta0)
        self.rotate_liners()
        return steps

    @property
    def time(self) -> float:
        """Simulated time [s]: steps done times dt."""
        return self.step_index * self.dt

    # ------------------------------------------------------------------ events
    def _size_event_buffer(self):
        if self.features.events and self.event_log.size_buffer():
            self._forget_launches()

    def drain_events(self):
        """Move the events ended since the last drain to the host (``take_events`` returns them)."""
        if self.features.events:
            self.event_log.drain()

    def take_events(self, close_open: bool = False) -> np.ndarray:
        """Events recorded so far (structured array: the columns of warpmill.schema.EVENT_FIELDS),
        then cleared.  ``close_open`` also returns the events still open now, with t1 = now and
        the dissipation so far (so totals balance)."""
        return self.event_log.take(close_open and self.features.events)

    def step(self, n_steps: int = 1, overlap=None):
        """Advance n_steps time steps.  ``overlap``: a callable of host work to do while the
        device steps (a GPU's first graph of the call is queued, not waited for, when it is
        called; on the CPU, or without a graph, it is called at the end): ``warpmill.run`` runs
        the last sample's job so.  An exception it raises leaves the call at once."""
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
            raise ValueError(f"n_steps = {n_steps!r}: must be a whole number >= 0")
        n_steps = int(n_steps)
        if self.device_loop:
            self._loop_steps(n_steps, overlap)
        else:
            self._k_steps(n_steps, overlap)

    def _k_steps(self, n_steps: int, overlap=None):
        """``step`` with the host's look at the flags every ``check_every`` steps."""
        done = 0
        while done < n_steps:
            # a graph of the steps to the next flag check (or the end of this call); only
            # after one plain step: every kernel is loaded before a capture
            k = min(self.check_every - self._since_check, n_steps - done)
            graph = self._graph(k) if self.graphs and self.launch_counts["step"] else None
            if graph is not None:
                wp.capture_launch(graph)
                overlap = self._overlap_now(overlap)  # while the device runs the graph
                self.launch_counts["step"] += k
                if self.k_pairs is not None:
                    self.launch_counts["pairs"] += k
                if self.k_rows is not None:
                    self.launch_counts["rows"] += k
                if self.k_liner is not None:
                    self.launch_counts["liner"] += k
                self.graph_replays += 1
                self.graph_steps += k
                if k % 2:
                    self.state, self.state_next = self.state_next, self.state
            else:
                lst = self.nlist
                # several steps a launch: to the next look at the flags (lazy), or up to
                # STEPS_PER_LAUNCH, stopping after a step that set one (every-step look)
                eager = self.check_every == 1
                most = min(self.steps_per_launch, n_steps - done,
                           self.steps_per_launch if eager else self.check_every - self._since_check)
                if self.threads == 2 and self.k_thread is not None and 0 < self.pair_at < self.n_active:
                    k = self._two_thread_step(lst, most, int(eager))
                elif self.threads == 1 and self.steps_per_launch > 1 and not self.graphs and self.n_active >= 1:
                    # (a graph run's first step is a plain launch of each kernel: loaded before a capture)
                    k = self._solo_step(lst, most, int(eager))
                else:
                    if self.k_rows is not None:
                        self._rows_launch(lst)
                    if self.k_liner is not None:
                        self._liner_launch(lst)
                    if self.k_pairs is not None:
                        self.split.run(lambda off, cnt, slot: self._pair_launch(lst, off, cnt, slot), self.k_pairs,
                                       at=self.pair_at)
                    self.split.run(lambda off, cnt, slot: self._step_launch(lst, off, cnt, slot), self.k_step,
                                   timed=True)
                    k = 1
                if k % 2:  # the states alternate every step
                    self.state, self.state_next = self.state_next, self.state
            done += k
            self.step_index += k
            self._since_check += k
            if self._since_check >= self.check_every:
                self._since_check = 0
                if self.pipeline:
                    self._post_check()
                else:
                    self._check_flags()
        if self.pipeline:
            self._resolve_pending()  # on return every flag has been acted on
        if overlap is not None:
            overlap()

    # ------------------------------------------------------------------ control
    def set_active_worlds(self, k: int):
        """Step only worlds 0 .. k-1 from now on (k <= n_worlds); the others keep their state,
        and their open collision events are closed now (``take_events`` returns them).  A
        batch whose worlds are ordered by their end step, longest first, retires each world
        when it is done, so no step is spent on a finished mill.  Worlds never act on each
        other, so the active ones step as they would alone."""
        m = self.model
        if not 0 <= k <= m.n_worlds:
            raise ValueError(f"active worlds = {k}: must be in [0, {m.n_worlds}]")
        n_active = int(np.searchsorted(m.ball_world, k))  # balls are stored world by world
        if n_active == self.n_active:
            return
        if n_active > self.n_active:
            raise ValueError(f"active worlds = {k}: a retired world cannot come back")
        if self.features.events:
            self.event_log.retire(n_active)
        self.n_active = n_active
        self.split.reset(n_active)
        self._forget_launches()
        if self.half_list:
            self.pair_order = wp.zeros(n_active, dtype=wp.int32, device=self.device)
            self._split_pairs(self.lists[self.nlist])

    def set_omega(self, omega: np.ndarray | float):
        """Set the liner's angular velocity about +z [rad/s] per world, keeping the
        liner angle continuous."""
        omega = self._per_world(omega, "omega")
        theta_now = self.liner_angle()
        self.theta0_np = theta_now - omega * self.dt * self.step_index
        self.omega_np = omega
        self.dmodel.world_omega.assign(self.omega_np)
        if self.lazy_flags:
            self._set_check_interval()
        self.dmodel.world_theta0.assign(self.theta0_np)
        self.rotate_liners()

    def set_liner_angle(self, theta: np.ndarray | float):
        """Put the liner at angle ``theta`` [rad] per world now (e.g. to resume a saved charge)."""
        theta = self._per_world(theta, "theta")
        self.theta0_np = theta - self.omega_np * self.dt * self.step_index
        self.dmodel.world_theta0.assign(self.theta0_np)
        self.rotate_liners()

    def _per_world(self, value, name: str) -> np.ndarray:
        """One finite value for every world, or one for each (n_worlds,), as a float64 array."""
        a = np.asarray(value, dtype=np.float64)
        k = self.model.n_worlds
        if a.ndim > 1 or (a.ndim == 1 and len(a) != k):
            raise ValueError(f"{name}: {a.shape} given; one value, or one per world ({k})")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} = {value!r}: must be finite")
        return np.broadcast_to(a, self.omega_np.shape).copy()

    def rotate_liners(self):
        """Write the cosine and sine of each world's liner angle at the current step into the
        State (``State.liner_cs``; each step then writes the next step's): after any change of
        the liner's angle or speed from the host."""
        if self.k_rotation is not None:
            wp.launch(self.k_rotation, dim=self.model.n_worlds, device=self.device, inputs=[self.dmodel, self.state])

    def liner_angle(self) -> np.ndarray:
        """Liner angle about +z [rad] per world at the current step."""
        return self.theta0_np + self.omega_np * self.dt * self.step_index

    def close(self):
        self.split.close()
