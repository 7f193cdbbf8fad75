"""The physics a scene needs, as compile-time flags of the generated kernels."""


from dataclasses import dataclass

import warp as wp


@dataclass(frozen=True)
class Features:
    """Which terms a kernel is built with (each False compiles the term out)."""

    dim: int = 2
    """2: planar discs (x, y translation, z spin); 3: spheres."""
    float64: bool = False
    """Scalar type of positions, velocities and forces."""
    friction: bool = True
    """Tangential spring, dashpot and Coulomb slider with contact history."""
    clip_normal: bool = False
    """Clip the normal force at zero (no attraction)."""
    shell: bool = True
    """A circular shell of radius R about the mill axis."""
    segments: bool = True
    """Lifter faces / polyline edges and their convex corners."""
    endwalls: bool = False
    """Flat end walls at z = 0 and z = L (full 3D mill)."""
    periodic: bool = False
    """Periodic along z with period T (slab)."""
    integrator: str = "verlet"
    """"symplectic_euler" or "verlet" (velocity Verlet with predicted contact velocities)."""
    events: bool = False
    """Log every collision event (first touch to separation) for impact energy spectra."""
    ball_ball: bool = True
    """Ball-ball contacts; off only in the benchmark's kernels that time what each term costs."""
    half_list: bool = False
    """Each ball-ball pair computed once (the CPU's way): a list row holds only the partners
    j > i, a pair pass adds each pair's force to both balls (``PairSums``), the step reads
    the sums.  False: full rows, each pair computed from both sides, gather only (the GPU's
    way: no write to another ball, no atomics)."""
    row_lanes: int = 0
    """With a full list: 0 gathers a ball's row in the step kernel; L >= 2 splits each row over
    L threads of a row pass before the step (``ball_ball.make_row_pass``), whose L parts of
    the ``PairSums`` the step adds up."""

    lane_sum: bool = False
    """With row lanes on a GPU: the L lanes of a row add their sums up through warp shuffles
    (``ball_ball.lane_value``) and lane 0 writes them, one part of the PairSums instead of L
    (less memory traffic: written once, read once).  The sums are added in the order the step
    adds L parts, so the run is bit for bit the one without it.  The CPU (no warps) ignores it."""

    liner_pass: bool = False
    """On a GPU: the liner contacts of the balls near the liner in a pass of their own before
    the step kernel (``step.make_liner_pass``), which gives those balls their whole forces, so
    the step kernel, built without the liner's code, needs far fewer registers (3D: 48 against
    228, ptxas).  The run is the fused step's bit for bit.  Not with a half list (the CPU's
    default).  Measured slower on a GPU, so off by default (``warpmill.gpu_defaults``)."""

    register_caps: bool = False
    """On a GPU, a grid of many balls: the step and row-pass kernels compiled under a register
    cap, so more threads fit a multiprocessor (``kernels/launch_shape.py``;
    chosen by ``warpmill.gpu_defaults.gpu_register_caps``).  The CPU ignores it."""

    @property
    def liner_slots(self) -> bool:
        """Liner contacts need per-ball slots keyed by element (history or events)."""
        return self.friction or self.events

    @property
    def liner(self) -> bool:
        """Ball-liner contacts of some kind: the shell, lifter faces and corners, or end walls."""
        return self.shell or self.segments or self.endwalls

    @property
    def sum_parts(self) -> int:
        """Parts of the PairSums the step adds up: 2 for a half list's pair pass, L for a row
        pass over L lanes (1 with ``lane_sum``), 0 for a full list gathered in the step."""
        if self.half_list:
            return 2
        if self.row_lanes:
            return 1 if self.lane_sum else self.row_lanes
        return 0

    @property
    def float_t(self):
        return wp.float64 if self.float64 else wp.float32

    @property
    def vec3(self):
        return wp.types.vector(3, dtype=self.float_t)

    def label(self) -> str:
        parts = [f"{self.dim}d", "f64" if self.float64 else "f32"]
        for name in ("friction", "clip_normal", "shell", "segments", "endwalls", "periodic", "events"):
            if getattr(self, name):
                parts.append(name)
        if self.integrator != "verlet":
            parts.append(self.integrator)
        if self.half_list:
            parts.append("half-list")
        if self.row_lanes:
            parts.append(f"rows-{self.row_lanes}")
        if self.lane_sum:
            parts.append("lane-sum")
        if self.liner_pass:
            parts.append("liner-pass")
        if not self.ball_ball:
            parts.append("no-ball-ball")
        if self.register_caps:
            parts.append("capped")
        return "-".join(parts)
