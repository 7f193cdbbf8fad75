"""The step plan of a run and the invariants of a batch of worlds, in one place.

A run (``warpmill.run.run``), a sweep batch (``warpmill.sweep``) and the live viewer
(``viewer.frames.LiveSource``) step a ``Simulation`` by this plan; nothing else counts steps.

**Phases.** After ``k`` steps of a run (k = 0 at the start):

- settling: steps 1 .. ``settle_steps``, the mill still; ``settle_steps`` = time.settle / dt;
- rotation: steps ``settle_steps`` + 1 .. ``total_steps``, every world turning at its own omega.

**Counting.** A duration T is ``steps(T, dt)`` = ceil(T / dt) steps, except that a duration
that is a whole number of steps up to round-off (T / dt within 1e-9 of an integer) is that
number (0.05 s at dt = 1e-4 s is 500 steps, not 501).  Sample and frame intervals are
round(interval / dt) steps, at least one.  Samples fall every ``sample_every`` steps counted
from the start of each phase: k = sample_every, 2 sample_every, ... while settling, and
k = settle_steps + sample_every, ... while turning (frames likewise with ``frame_every``);
k = settle_steps belongs to settling.  ``chunk(k)`` is the number of steps to the next stop: a
sample or frame point, the start of rotation or the end.  ``run`` adds one sample after
settling (closing the settling interval) and one at the end when the last interval is partial.

**Worlds.** Each world has its omega, its revolution period, its revolution budget
(time.revolutions) and its own end step ``settle_steps + steps(revolutions * period, dt)``.  A
batch turns every world as long as its longest budget (``rotation_steps`` = the largest);
what a world records after its own end step is not part of its run (the sweep's files leave
it out, the steady window ends before it), and ``warpmill.run.run`` stops stepping it there
(``Simulation.set_active_worlds``) once the worlds after it are done too: the sweep orders
a batch by end step, longest first, so no world is stepped past its end.

**A still mill** (mill.speed_percent_critical = 0 or mill.speed_rpm = 0) has no revolution: its
"revolution" is the period of the same mill at 100 % critical speed, T_c = 60 / N_c =
2 pi sqrt((R - r) / g) (``Scene.revolution_period``).  It settles, then stays still for
time.revolutions such periods, the time a 100 % mill takes for its revolutions, and its
``revolution`` series and steady window count them.  Without gravity (mill.gravity = 0) N_c = 0:
a still mill has no time budget and a speed in % of critical means no speed; the plan refuses
both, naming the fields (set mill.speed_rpm).

**Batch invariants.** One engine steps all worlds of a batch with one kernel and one clock, so
the worlds must share the fields of ``SHARED`` (and the time step, ``Scene.time_step()``: one dt
for all); they may differ in everything else: speed and direction, mill radius and length,
liner, media, filling, materials, seed, slab thickness, revolutions and steady window.
``build_model`` refuses a batch that mixes the kernel's fields (``KERNEL_SHARED``); ``plan``
refuses any mix of ``SHARED`` or of time steps, with a message naming the field.
"""

from __future__ import annotations

import math

import numpy as np
from dataclasses import dataclass

from .scene import Scene, SceneError
from .scene_rules import get_field

SHARED = {
    "domain.dimension": "the kernel is built for one dimension",
    "run.precision": "the kernel is built for one float type",
    "time.integrator": "the kernel is built for one integrator",
    "mill.gravity": "the step kernel has one gravity vector for all worlds",
    "run.events": "collision events are compiled in for all worlds or for none",
    "run.device": "one engine runs on one device",
    "run.threads": "one engine has one launch schedule",
    "time.settle": "the drive starts at the same step in every world",
    "time.sample_interval": "one sample clock for all worlds",
    "time.frame_interval": "one frame clock for all worlds",
}
"""Fields every world of a batch shares, with the reason."""

KERNEL_SHARED = ("domain.dimension", "run.precision", "time.integrator", "mill.gravity")
"""The fields the kernel is built for (``warpmill.model.build_model`` refuses a mix)."""

ROUND_OFF = 1e-9
"""Steps within this of a whole number are that number (see ``steps``)."""


def steps(duration: float, dt: float) -> int:
    """Steps that cover ``duration`` [s] at step ``dt`` [s]: ceil(duration / dt), a whole number
    of steps up to round-off counting as that number."""
    return max(0, int(math.ceil(duration / dt - ROUND_OFF)))


def interval_steps(interval: float, dt: float) -> int:
    """A sample or frame interval in steps: round(interval / dt), at least 1."""
    return max(1, int(round(interval / dt)))


def sample_spans(times) -> np.ndarray:
    """The interval each sample stands for [s]: the time since the sample before (the first:
    as long as the second)."""
    t = np.asarray(times, dtype=float)
    return np.diff(t, prepend=t[0] - (t[1] - t[0] if len(t) > 1 else 1.0))


def check_batch(scenes, fields=tuple(SHARED), time_step: bool = True) -> None:
    """Raise SceneError naming the first of ``fields`` (dotted) that differs between the worlds
    of a batch, or the time step when ``time_step``."""
    scenes = list(scenes)
    s0 = scenes[0]
    for key in fields:
        v0 = get_field(s0, key)
        for w, s in enumerate(scenes[1:], 1):
            v = get_field(s, key)
            if v != v0:
                why = SHARED.get(key, "")
                raise SceneError(f"{key} = {v!r} in world {w}, {v0!r} in world 0: all worlds of a batch must "
                                 f"share {key}{' (' + why + ')' if why else ''}; run them as separate batches")
    if time_step:
        dt0 = s0.time_step()
        for w, s in enumerate(scenes[1:], 1):
            if s.time_step() != dt0:
                raise SceneError(f"time step = {s.time_step():.6g} s in world {w}, {dt0:.6g} s in world 0 "
                                 "(Scene.time_step(): time.dt, or the contact time of the smallest ball over "
                                 "time.steps_per_contact): all worlds of a batch step at one dt; run them as "
                                 "separate batches")


def revolution_period(scene: Scene) -> float:
    """One revolution of ``scene`` [s] (a still mill: the period at 100 % critical speed); a scene
    whose speed or budget has no meaning is refused with a SceneError naming the fields."""
    m = scene.mill
    if scene.critical_speed_rpm() == 0.0:  # no gravity: no critical speed
        if m.speed_rpm is None and m.speed_percent_critical:
            raise SceneError(f"mill.speed_percent_critical = {m.speed_percent_critical!r}: at mill.gravity = 0 "
                             "there is no critical speed (N_c = 0); set mill.speed_rpm in [0, 1e4] rpm instead")
        if scene.speed_rpm() == 0.0:
            raise SceneError("mill.speed_rpm = 0 at mill.gravity = 0: a still mill counts time.revolutions in "
                             "periods at critical speed, and without gravity there is none; set mill.speed_rpm "
                             "in (0, 1e4] rpm or mill.gravity in (0, 100] m/s^2")
    return scene.revolution_period()


@dataclass(frozen=True)
class WorldPlan:
    """What one world of a batch runs."""

    omega: float
    """Signed angular velocity about +z while turning [rad/s] (0: a still mill)."""
    period: float
    """One revolution [s]; a still mill: the period at 100 % critical speed."""
    revolutions: float
    """Its budget, time.revolutions (periods of ``period``)."""
    rotation_steps: int
    """steps(revolutions * period, dt)."""
    end_step: int
    """Its last step: settle_steps + rotation_steps."""

    @property
    def still(self) -> bool:
        return self.omega == 0.0


@dataclass(frozen=True)
class StepPlan:
    """The steps of a run of a batch (see the module doc)."""

    dt: float
    settle_steps: int
    sample_every: int
    frame_every: int
    worlds: tuple

    @property
    def rotation_steps(self) -> int:
        """The batch turns for its longest world's budget."""
        return max(w.rotation_steps for w in self.worlds)

    @property
    def total_steps(self) -> int:
        return self.settle_steps + self.rotation_steps

    def end_time(self, w: int) -> float:
        """Simulated time [s] at the end of world w's own run."""
        return self.worlds[w].end_step * self.dt

    def _since(self, k: int) -> int:
        return k if k <= self.settle_steps else k - self.settle_steps

    def is_sample(self, k: int) -> bool:
        """Whether step count k (steps done) is a sample point."""
        return k > 0 and self._since(k) % self.sample_every == 0

    def is_frame(self, k: int) -> bool:
        """Whether step count k is a frame point."""
        return k > 0 and self._since(k) % self.frame_every == 0

    def chunk(self, k: int, end: int | None) -> int:
        """Steps from step count k to the next stop: a sample or frame point, the start of rotation,
        or ``end`` (a run: ``total_steps``; None: no end, as in the live viewer)."""
        if k < self.settle_steps:
            since, stop = k, self.settle_steps
        else:
            since, stop = k - self.settle_steps, math.inf if end is None else end
        n = min(self.sample_every - since % self.sample_every, self.frame_every - since % self.frame_every, stop - k)
        if n <= 0:
            raise ValueError(f"step {k}: past the end of the plan ({end})")
        return int(n)


def plan(scenes: Scene | list, dt: float | None = None) -> StepPlan:
    """The step plan of a batch of scenes (one scene: a batch of one), checking the batch
    invariants; ``dt``: the engine's step (default: the scenes' common time step)."""
    scenes = [scenes] if isinstance(scenes, Scene) else list(scenes)
    check_batch(scenes)
    s0 = scenes[0]
    dt = float(s0.time_step() if dt is None else dt)
    settle = steps(s0.time.settle, dt)
    worlds = []
    for s in scenes:
        period = revolution_period(s)
        rot = steps(s.time.revolutions * period, dt)
        worlds.append(WorldPlan(omega=s.omega(), period=period, revolutions=float(s.time.revolutions),
                                rotation_steps=rot, end_step=settle + rot))
    return StepPlan(dt=dt, settle_steps=settle, sample_every=interval_steps(s0.time.sample_interval, dt),
                    frame_every=interval_steps(s0.time.frame_interval, dt), worlds=tuple(worlds))


def batch_key(scene: Scene) -> tuple:
    """Scenes with equal keys can run as one batch and each give what it gives alone: the
    ``SHARED`` fields and the time step.  Their end steps may differ: ``warpmill.run.run``
    retires each world at its own end (the sweep orders a batch longest run first), so
    mills of one ball size at any speed and lifter share a batch (None where the plan
    refuses the scene: its run fails with the plan's message)."""
    try:
        plan(scene)
    except SceneError:
        return None
    return (*(repr(get_field(scene, k)) for k in SHARED), repr(scene.time_step()))


def end_step(scene: Scene) -> int:
    """The step at which the scene's own run ends (settling and its revolutions)."""
    return plan(scene).worlds[0].end_step


__all__ = ["sample_spans", "SHARED", "KERNEL_SHARED", "StepPlan", "WorldPlan", "plan", "batch_key", "end_step", "check_batch", "steps",
           "interval_steps", "revolution_period"]
