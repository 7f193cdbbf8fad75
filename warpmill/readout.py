"""What a Simulation lets you read: the state as numpy arrays, the energies and
accumulators, the Verlet list's pairs and springs, and what the engine costs (memory,
the memory traffic of a step, its kernels).  ``Simulation`` (``engine.py``) inherits it."""

from __future__ import annotations

import numpy as np
import warp as wp

from warpmill.kernels.sample import CHUNK, SUMS, make_sample_kernel

from . import guards, streams


class ReadOut:
    """Read-outs of ``warpmill.engine.Simulation`` (see there for the attributes)."""

    def _rows(self):
        """(i, j, k) of the entries of the list's rows: ball j in ball i's row at column k
        (balls of the active worlds; a retired world's rows are no longer kept)."""
        lst = self.lists[self.nlist]
        nb = lst.nbr.numpy()[: self.n_active]
        cnt = np.minimum(lst.count.numpy()[: self.n_active], nb.shape[1])
        ii, kk = np.nonzero(np.arange(nb.shape[1])[None, :] < cnt[:, None])
        return ii, nb[ii, kk], kk

    def neighbor_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The Verlet list now as two index arrays (i, j), each listed pair in both orders
        (a half list's rows hold each pair once, a full list's twice)."""
        ii, jj, _ = self._rows()
        if self.half_list:
            ii, jj = np.concatenate([ii, jj]), np.concatenate([jj, ii])
        return ii, jj

    def pair_springs(self) -> dict:
        """Tangential springs of the listed pairs [m]: {(i, j): spring on ball i's side}, both
        orders (a half list keeps the i < j side; ball j's is its mirror image, -spring)."""
        ii, jj, kk = self._rows()
        h = self.lists[self.nlist].hist.numpy().astype(np.float64)[ii, kk]
        out = {(int(i), int(j)): hk for i, j, hk in zip(ii, jj, h)}
        if self.half_list:
            out.update({(int(j), int(i)): -hk for i, j, hk in zip(ii, jj, h)})
        return out

    def max_overlap(self) -> float:
        """Largest ball-ball overlap now, as a fraction of the pair's mean diameter."""
        x = self.state_numpy()[0]
        ii, jj = self.neighbor_pairs()
        if not len(ii):
            return 0.0
        d = x[ii] - x[jj]
        if self.features.periodic:
            per = self.model.world_length[self.ball_world_np[ii]]
            d[:, 2] -= per * np.round(d[:, 2] / per)
        r = self.model.radius
        return float(np.max((r[ii] + r[jj] - np.linalg.norm(d, axis=1)) / (r[ii] + r[jj])))

    def memory_bytes(self) -> dict:
        """Device memory held by the simulation's arrays [bytes], by part, with ``total`` and
        ``per_ball`` (the hash grid's cell tables included)."""
        def size(struct):
            return sum(a.capacity for a in vars(struct).values() if isinstance(a, wp.array))

        parts = {"model": size(self.dmodel), "states": size(self.state) + size(self.state_next),
                 "neighbor_lists": sum(size(lst) for lst in self.lists), "liner_slots": size(self.walls),
                 "accumulators": size(self.acc), "pair_sums": size(self.sums),
                 "hash_grid": self.grid_pts.capacity + size(self.grid)}
        parts["total"] = sum(parts.values())
        parts["per_ball"] = parts["total"] / max(1, self.model.n_balls)
        return parts

    def step_traffic_bytes(self) -> float:
        """The fewest bytes one step must move through device memory, per ball: each per-ball
        array the step kernel reads read once and each it writes written once (the state in
        and out, the model's per-ball arrays, the accumulators, the liner slots), and of the
        Verlet list the entries its rows hold now (partner index and spring read, spring
        written; a partner's position and contact velocities come from the state read once),
        and a half list's pair sums.
        Over the card's bandwidth this is the memory floor of a step (``warpmill bench``)."""
        ft = 8 if self.features.float64 else 4
        v3 = 3 * ft
        n = max(1, self.n_active)
        entries = float(np.minimum(self.lists[self.nlist].count.numpy()[:n], self.nbr_cap).mean())
        spring = v3 if self.features.friction else 0
        state = 7 * v3  # x, v, w, f, t, vc, wc
        model = 4 * ft + 4  # radius, mass, 1/m, 1/I, world
        acc = 3 * 8 + ft  # torque, normal and tangential dissipation (float64), elastic energy
        slots = self.n_slots * (4 + spring) if self.features.liner_slots else 0
        read = state + model + 3 * 8 + slots + v3 + entries * (4 + spring)  # + x_build
        write = state + acc + slots + entries * spring
        if self.features.liner_pass:  # the step reads the liner pass's mark of each ball
            read += 4
        if self.half_list:  # the pair sums (two parts): written by the pair pass, read and cleared by the step
            read += 2 * 3 * v3
            write += 2 * 2 * 3 * v3
        elif self.features.row_lanes:  # a row pass's parts (L, or 1 with a lane sum): written by it, read by
            lanes = self.features.row_lanes  # the step; each lane reads ball i
            parts = self.features.sum_parts
            read += parts * 3 * v3 + (lanes - 1) * (3 * v3 + model)
            write += parts * 3 * v3
        return read + write

    def kernel_report(self) -> dict:
        """The kernels this simulation built, with the features they were built for,
        and how often each was launched."""
        return {"features": self.features, "label": self.features.label(),
                "kernels": {k: {"launches": n} for k, n in sorted(self.launch_counts.items())}}

    @property
    def force(self):
        """Total force on each ball in the last step [N] (contacts and gravity)."""
        return self.state.f

    @property
    def torque(self):
        """Contact torque on each ball in the last step [N m]."""
        return self.state.t

    def state_numpy(self):
        """(positions, velocities, spins) as float64 numpy arrays, shape (n, 3)."""
        s = self.state
        streams.quiet(self.device)
        return (s.x.numpy().astype(np.float64), s.v.numpy().astype(np.float64), s.w.numpy().astype(np.float64))

    def take_accumulators(self):
        """Per-world sums of the accumulators since the last call, then reset:
        (liner torque impulse [N m s], normal dissipation [J], tangential dissipation [J])."""
        nw = self.model.n_worlds
        bw = self.ball_world_np
        arrays = (self.acc.torque, self.acc.diss_n, self.acc.diss_t)
        streams.quiet(self.device)
        out = tuple(np.bincount(bw, weights=a.numpy(), minlength=nw) for a in arrays)
        for a in arrays:
            a.zero_()
        return out

    def sample_sums(self) -> dict:
        """What a sample needs, summed per world on the device (``kernels/sample.py``): name ->
        (w,) float64 for each of ``kernels.sample.SUMS`` (the accumulators since the last call,
        then set back to zero, as ``take_accumulators``; the energies of ``energies``; the mass
        moments, the centre of mass times the world's mass; the balls failing a guard's test).
        One launch and one copy of a few numbers per ``CHUNK`` balls, however many balls."""
        sm = getattr(self, "_sample", None)
        if sm is None:
            m, dev = self.model, self.device
            starts, worlds = [], []
            edges = np.searchsorted(m.ball_world, np.arange(m.n_worlds + 1))  # balls are stored world by world
            for w in range(m.n_worlds):
                for b in range(int(edges[w]), int(edges[w + 1]), CHUNK):
                    starts.append(b)
                    worlds.append(w)
            starts.append(m.n_balls)
            _, bound, _, limit, _ = guards.limits(self)
            f64 = wp.float64
            out = wp.zeros((len(worlds), len(SUMS)), dtype=f64, device=dev)
            sm = self._sample = {
                "kernel": make_sample_kernel(self.features), "worlds": np.array(worlds),
                "inputs": [wp.array(np.array(starts, np.int32), dtype=wp.int32, device=dev), self.dmodel],
                "tables": [wp.vec3d(*m.gravity), wp.array(m.mass, dtype=f64, device=dev),
                           wp.array(m.inertia, dtype=f64, device=dev), wp.array(bound, dtype=f64, device=dev),
                           wp.array(limit, dtype=f64, device=dev), int(m.features.endwalls)],
                "out": out, "host": out if dev.is_cpu else wp.zeros(out.shape, dtype=f64, device="cpu", pinned=True)}
        inputs = sm["inputs"] + [self.state, self.acc] + sm["tables"] + [sm["out"]]
        if self.device.is_cpu:  # recorded once per State (packing the arguments costs more than the sums)
            self._recorded("sample_sums", sm["kernel"], inputs, ("sample_sums", id(self.state)), 0, len(sm["worlds"]))
        else:
            wp.launch(sm["kernel"], dim=len(sm["worlds"]), device=self.device, inputs=inputs)
        if not self.device.is_cpu:
            wp.copy(sm["host"], sm["out"])
            streams.wait_stream(self.device)  # the one wait of a sample
        part = sm["host"].numpy()
        nw = self.model.n_worlds
        return {name: np.bincount(sm["worlds"], weights=part[:, k], minlength=nw) for k, name in enumerate(SUMS)}

    def elastic_numpy(self):
        """Elastic energy stored in each ball's contacts [J], (n,) float64."""
        streams.quiet(self.device)
        return self.acc.elastic.numpy().astype(np.float64)

    def energies(self, state=None, elastic=None):
        """Per-world kinetic, potential (relative to y = 0) and elastic energy [J];
        ``state``, ``elastic``: a ``state_numpy()`` and an ``elastic_numpy()`` already read."""
        m = self.model
        x, v, w = state if state is not None else self.state_numpy()
        bw = self.ball_world_np
        nw = m.n_worlds
        ke = 0.5 * m.mass * np.einsum("ij,ij->i", v, v) + 0.5 * m.inertia * np.einsum("ij,ij->i", w, w)
        pe = -m.mass * (x @ m.gravity)
        el = self.elastic_numpy() if elastic is None else elastic
        return (np.bincount(bw, weights=ke, minlength=nw), np.bincount(bw, weights=pe, minlength=nw),
                np.bincount(bw, weights=el, minlength=nw))

    def centre_of_mass(self, x=None):
        """Per-world centre of mass of the charge [m], shape (w, 3); ``x``: positions
        already read (``state_numpy()[0]``)."""
        m = self.model
        x = self.state_numpy()[0] if x is None else x
        bw = self.ball_world_np
        com = np.stack([np.bincount(bw, weights=m.mass * x[:, k], minlength=m.n_worlds) for k in range(3)], 1)
        return com / self.mass_world[:, None]

    def kernel_times(self, repeats: int = 100) -> dict:
        """Seconds per launch of each kernel of a step, timed on the current state without
        advancing it (each launch reads the same State and overwrites the other), one thread,
        best of three runs of ``repeats``: ``pairs`` (a half list's ball-ball pair pass),
        ``step`` (the rest: a full list's ball-ball gather, the liner, integration) and
        ``neighbor_build`` (one list rebuild).  The springs, liner slots and accumulators
        are left perturbed: time a Simulation made for it (``warpmill bench --groups terms``)."""
        import time

        def best(fn, reps):
            out = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                for _ in range(reps):
                    fn()
                if not self.device.is_cpu:
                    wp.synchronize_device(self.device)
                out = min(out, (time.perf_counter() - t0) / reps)
            return out

        n, lst = self.n_active, self.nlist
        times = {}
        if self.k_pairs is not None:
            inputs = self._pair_inputs(lst, 0, 0, self.state)
            times["pairs"] = best(lambda: wp.launch(self.k_pairs, dim=n, device=self.device, inputs=inputs), repeats)
        if self.k_liner is not None:
            inputs = self._liner_inputs(lst, self.state)
            times["liner"] = best(lambda: wp.launch(self.k_liner, dim=n, device=self.device, inputs=inputs), repeats)
        if self.k_rows is not None:
            inputs = self._rows_inputs(lst, self.state)
            dim = self.features.row_lanes * n
            times["rows"] = best(lambda: wp.launch(self.k_rows, dim=dim, device=self.device, inputs=inputs), repeats)
        inputs = self._step_inputs(lst, 0, 0, self.state, self.state_next)
        times["step"] = best(lambda: wp.launch(self.k_step, dim=n, device=self.device, inputs=inputs), repeats)
        times["neighbor_build"] = best(self.build_neighbors, max(1, repeats // 10))
        return times
