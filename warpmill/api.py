"""warpmill's Python API: the names ``import warpmill`` gives (see ``warpmill.__doc__``).

Scenes (``Scene``, ``load_scene``, ``default_scene``), runs (``run``, ``Simulation``,
``read_run``), sweeps (``sweep``) and the analysis of a run file (load behaviour and impact
energy spectra).  Every name's docstring ends with an example; the examples build on one
another through the file ``run.h5`` that the ``run`` example writes (tests/test_api.py runs
them all, in the order of ``EXAMPLE_ORDER``).  Importing this module does not import Warp;
``run``, ``Simulation`` and ``sweep`` initialise it quietly (``warpmill.device``).
"""

from __future__ import annotations

import functools
import inspect
import os

from . import analysis as _analysis
from .analysis import spectra as _spectra
from .scene import Scene, SceneError
from .scene import default_scene as _default_scene

EXAMPLE_ORDER = ("Scene", "default_scene", "load_scene", "run", "read_run", "Simulation", "analyse_run",
                 "shoulder_toe", "dynamic_angle_of_repose", "position_density", "particle_paths",
                 "regime_fractions", "spectrum", "spectra_by_group", "highest_impact_energy", "sweep")
"""The exported names, in the order their examples run (later ones read ``run.h5``)."""


def _with_example(func, example: str, name: str | None = None):
    """``func`` under the API's name, its docstring followed by ``example`` (doctest lines)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        return func(*args, **kwargs)

    wrapper.__module__ = __name__
    wrapper.__name__ = wrapper.__qualname__ = name or func.__name__
    wrapper.__doc__ = inspect.cleandoc(func.__doc__ or "") + "\n\nExample::\n\n" + inspect.cleandoc(example)
    return wrapper


# ----------------------------------------------------------------------------- scenes
def default_scene() -> Scene:
    """The reference mill of the study (SPEC §1): D = 0.4 m, L = 0.4 m, 12 lifters of 45°,
    30 mm steel balls filling J = 30 %, 75 % of critical speed, Table-1 contacts, a 2d slice,
    5 revolutions with the steady state over revolutions 2–5.  A new ``Scene`` each call.

    Example::

        >>> import warpmill
        >>> scene = warpmill.default_scene()
        >>> scene.media.diameter, scene.liner.profile, round(scene.percent_critical())
        (0.03, '45', 75)
        >>> round(scene.speed_rpm()), scene.domain.dimension       # rpm: 75 % of N_c = 69.5 rpm
        (52, '2d')
    """
    return _default_scene()


def load_scene(path=None, overrides=(), *, text: str | None = None) -> Scene:
    """A validated ``Scene``: the scene TOML file ``path`` (None: the reference mill, or the TOML
    ``text``, e.g. ``read_run(...)["scene_toml"]``), with ``overrides`` ("section.key=value"
    strings, as ``warpmill run --set``) applied.  A bad field raises ``SceneError`` naming it,
    its value and the allowed range.

    Example::

        >>> import warpmill
        >>> with open("mill.toml", "w") as f:
        ...     _ = f.write(warpmill.default_scene().to_toml())
        >>> scene = warpmill.load_scene("mill.toml", ["mill.speed_percent_critical=65", "liner.profile=90"])
        >>> round(scene.percent_critical()), scene.liner.profile, scene.liner.face_angle
        (65, '90', 90.0)
        >>> warpmill.load_scene(text=scene.to_toml()) == scene
        True
        >>> warpmill.load_scene(None, ["mill.speed_percent_critical=500"])
        Traceback (most recent call last):
        ...
        warpmill.scene_rules.SceneError: mill.speed_percent_critical = 500...: must be in [0, 400] ...
    """
    if path is not None and text is not None:
        raise ValueError("give a scene file path or the TOML text, not both")
    if text is not None:
        try:
            import tomllib
        except ModuleNotFoundError:  # Python < 3.11
            import tomli as tomllib
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise SceneError(f"scene text: not valid TOML: {e}") from None
        scene = Scene.from_dict(data)
    elif path is not None:
        scene = Scene.from_toml(path)
    else:
        scene = _default_scene()
    if overrides:
        scene = scene.with_overrides(overrides)
    return scene.validate()


# ----------------------------------------------------------------------------- runs
def run(scene, out=None, *, overwrite: bool = False, progress=False):
    """Run a mill: settle the charge for ``time.settle`` s, turn the mill for ``time.revolutions``,
    sample the three power routes; return a ``warpmill.run.RunResult``.

    ``scene``: a Scene, or a list of Scenes run together as one batch of worlds (they must share a
    time step).  ``out``: also write the HDF5 run file there (as ``warpmill run --out``; one scene
    only; an existing file is refused unless ``overwrite``); a run that stops (Ctrl-C, a guard)
    closes it as "interrupted" or "unstable" with everything written so far.  ``progress``: True
    for a progress bar on stderr, or a callable(done_steps, total_steps).

    The result: ``series`` (name -> array (samples, worlds); ``time`` (samples,)), ``steady`` (per
    world: steady-state means and standard errors of the powers, ``*_mill_W`` for the mill length),
    ``summary`` (what ``warpmill run`` prints), ``events`` (collision events with ``run.events =
    true``), ``t_rotation_start``.

    Example (about 2 s on one core; later examples read its ``run.h5``)::

        >>> import warpmill
        >>> scene = warpmill.load_scene(None, ["time.revolutions=1", "time.steady_start_rev=0.5",
        ...                                    "run.events=true"])
        >>> res = warpmill.run(scene, out="run.h5", overwrite=True)
        >>> p = res.steady[0]["power_torque_mill_W"]          # W, mean over revolutions 0.5-1
        >>> bool(100 < p < 600), res.series["power_torque"].shape[1], len(res.events) > 100
        (True, 1, True)
        >>> res.summary["n_balls"], res.summary["dimension"], res.summary["device"]
        (44, '2d', 'cpu')
    """
    from .engine import Simulation as _Sim  # the engine starts Warp (quietly) itself
    from .run import SERIES
    from .run import run as _run

    scenes = [scene] if isinstance(scene, Scene) else list(scene)
    if out is not None and len(scenes) != 1:
        raise ValueError("out= writes the file of one scene; run a list of scenes without out=, or use warpmill.sweep")
    if out is not None:
        out = os.fspath(out)
        if os.path.exists(out) and not overwrite:
            raise FileExistsError(f"{out}: file exists; refusing to overwrite it (pass overwrite=True)")
    sim = _Sim(scenes)
    writer = None
    if out is not None:
        from .cli import _static_arrays
        from .io import RUN_FLUSH_SECONDS, RunWriter

        writer = RunWriter(out, scenes[0].to_toml(), scenes[0].to_dict(), _static_arrays(sim.model),
                           sim.model.n_worlds, series_names=SERIES, overwrite=overwrite,
                           flush_seconds=RUN_FLUSH_SECONDS)
    bar = None
    if progress is True:
        from .cli_common import ProgressBar

        bar = progress = ProgressBar("warpmill run")
    try:
        res = _run(scenes if len(scenes) > 1 else scenes[0], writer=writer, progress=progress or None, sim=sim)
    except BaseException as e:
        if writer is not None:
            from .guards import InstabilityError

            writer.close(status="unstable" if isinstance(e, InstabilityError) else "interrupted")
        raise
    finally:
        if bar is not None:
            bar.close()
        sim.close()
    if writer is not None:
        res.summary["out"] = out
        writer.write_summary(res.summary)
        writer.close()
    return res


def read_run(path) -> dict:
    """Read a run file (``warpmill run --out``, ``warpmill.run(..., out=...)``, a sweep's
    ``runs/<id>.h5``), complete or not: a file whose writer is still running or died is read to
    its last flush.  Returns a dict of numpy arrays and values: "status", "attrs",
    "scene_toml" (``load_scene(text=...)`` makes it a Scene again), "scene" (flattened settings),
    "model" (radii, masses, ball_world, liner polygons), "series" (name -> (samples, worlds)),
    "frames" (time, liner_angle, positions/velocities/spins (frames, balls, 3)), "events"
    (collision event columns), "units", "summary", "analysis".  Units are SI (``units``).

    Example (the file of the ``run`` example)::

        >>> import warpmill
        >>> r = warpmill.read_run("run.h5")
        >>> r["status"], r["frames"]["positions"].shape[1:], r["units"]["power_torque"]
        ('complete', (44, 3), 'W')
        >>> warpmill.load_scene(text=r["scene_toml"]).time.revolutions
        1.0
    """
    from .io import read_run as _read_run

    return _read_run(path)


# ----------------------------------------------------------------------------- sweeps
def sweep(grid, outdir, base=None, *, seeds=None, workers=None, batch: int = 16, retries: int = 2,
          scheduler=None, progress: bool = False):
    """Run a grid of scenes on Dask into ``outdir`` (one ``runs/<id>.h5`` per grid point and an
    ``index.csv``) and return the index rows: a list of dicts (grid keys, ``seed``, ``status``,
    the three powers ``power_torque_W`` ... with ``*_W_stderr``, ``file``) with the totals
    ``done``, ``skipped``, ``failed``, ``wall_time_s``, ``index_path``.

    ``grid``: dotted scene setting -> values (a list, or a range string "10:100:10" as on the
    command line); ``base``: the Scene (or scene file) every point starts from (None: the reference
    mill); ``seeds``: K seeds per point (``run.seed = 0 .. K-1``); ``workers``: local worker
    processes (default: the cores); ``scheduler``: an existing Dask scheduler ("tcp://host:port").
    Running it again skips finished runs and retries failed ones.  In a script, call it under
    ``if __name__ == "__main__":``: the local cluster's worker processes start by importing the
    main module again (Python's "spawn" start method).  This is
    ``warpmill.sweep.expand_grid`` then ``warpmill.sweep.run_sweep`` (see ``warpmill.sweep``).

    Example (two short runs in one batch, a few seconds)::

        >>> import warpmill
        >>> base = warpmill.load_scene(None, ["time.revolutions=1", "time.steady_start_rev=0.5"])
        >>> rows = warpmill.sweep({"liner.profile": ["45", "90"]}, "sweep_out", base=base, workers=1)
        >>> [(r["liner.profile"], r["status"]) for r in rows], rows.failed
        ([('45', 'complete'), ('90', 'complete')], 0)
        >>> all(r["power_torque_W"] > 0 for r in rows)
        True
        >>> warpmill.read_run("sweep_out/" + rows[0]["file"])["status"]
        'complete'
    """
    from .device import init_warp

    init_warp()
    from .sweep import expand_grid, run_sweep

    scenes = expand_grid(base, grid, seeds)
    return run_sweep(scenes, outdir, scheduler=scheduler, workers=workers, batch=batch, retries=retries,
                     progress=progress, keys=list(grid))


# ----------------------------------------------------------------------------- analysis
_RUN_FRAMES = """
    >>> import warpmill
    >>> r, scene = warpmill.read_run("run.h5"), warpmill.default_scene()   # the run example's file
    >>> x, v = r["frames"]["positions"][-25:], r["frames"]["velocities"][-25:]  # last ~half revolution
    >>> radii, R = r["model"]["radii"], scene.mill.radius
"""

analyse_run = _with_example(_analysis.analyse_run, """
    >>> import warpmill
    >>> a = warpmill.analyse_run(warpmill.read_run("run.h5"), start_rev=0.5)   # the run example's file
    >>> st = a["shoulder_toe"]
    >>> 0 < st["shoulder_deg"] < 90, 180 < st["toe_deg"] < 300, a["direction"]
    (True, True, 'cw')
    >>> 10 < a["repose"]["chord_deg"] < 70, a["position_density"]["H"].shape
    (True, (54, 54))
""")

shoulder_toe = _with_example(_analysis.shoulder_toe, _RUN_FRAMES + """
    >>> st = warpmill.shoulder_toe(x, v, radii, R, inner_radius=R - 0.015, omega=abs(scene.omega()))
    >>> 0 < st["shoulder_deg"] < 90, 180 < st["toe_deg"] < 300     # 12 o'clock = 0, 9 o'clock = 90
    (True, True)
""")

dynamic_angle_of_repose = _with_example(_analysis.dynamic_angle_of_repose, _RUN_FRAMES + """
    >>> st = warpmill.shoulder_toe(x, v, radii, R, inner_radius=R - 0.015, omega=abs(scene.omega()))
    >>> rep = warpmill.dynamic_angle_of_repose(x, radii, R, st["toe_deg"], st["shoulder_deg"])
    >>> 10 < rep["chord_deg"] < 70
    True
""")

position_density = _with_example(_analysis.position_density, _RUN_FRAMES + """
    >>> H, x_edges, y_edges = warpmill.position_density(x, R, ball_radius=radii[0])
    >>> H.shape, round(float(H.sum()))           # cells of d/4; the sum is the balls per frame
    ((54, 54), 44)
""")

particle_paths = _with_example(_analysis.particle_paths, _RUN_FRAMES + """
    >>> paths = warpmill.particle_paths(r["frames"]["positions"], slice(0, 40), balls=[0, 10, 20])
    >>> len(paths), paths[0].shape                # one (frames, 2) polyline of x, y [m] per ball
    (3, (40, 2))
""")

regime_fractions = _with_example(_analysis.regime_fractions, _RUN_FRAMES + """
    >>> reg = warpmill.regime_fractions(x, v, radii, R, abs(scene.omega()), time=r["frames"]["time"][-25:])
    >>> reg["regimes"], round(sum(reg[k] for k in reg["regimes"]), 6)      # fractions of ball-frames
    (('cascading', 'en_masse', 'cataracting', 'centrifuging'), 1.0)
    >>> reg["labels"].shape                       # a regime code per frame and ball
    (25, 44)
""")

_RUN_EVENTS = """
    >>> import warpmill
    >>> r = warpmill.read_run("run.h5")                       # the run example's file (run.events = true)
    >>> scene = warpmill.load_scene(text=r["scene_toml"])
    >>> t_a, t_b = (scene.time.settle + k * scene.revolution_period() for k in scene.steady_window())
"""

spectrum = _with_example(_spectra.spectrum, _RUN_EVENTS + """
    >>> s = warpmill.spectrum(r["events"], (t_a, t_b), quantity="impact", kinds="ball-ball")
    >>> s["units"]["f"], s["units"]["d"], bool(s["f"].sum() > 0)  # frequency f_i, density d_i = f_i I_i
    ('Hz', 'W', True)
    >>> d = warpmill.spectrum(r["events"], (t_a, t_b), quantity="dissipated", kinds="all")
    >>> p_slice = r["summary"]["power_dissipation_W_per_m"] * r["summary"]["slice_thickness_m"]
    >>> round(float(d["D"][-1] / p_slice), 1)     # cumulative D_j ends at the dissipated power of the slice
    1.0
""")

spectra_by_group = _with_example(_spectra.spectra_by_group, _RUN_EVENTS + """
    >>> sp = warpmill.spectra_by_group(r["events"], (t_a, t_b))
    >>> sorted(sp), sorted(sp["ball-liner"])
    (['ball-ball', 'ball-liner'], ['dissipated', 'impact'])
    >>> bool((sp["ball-ball"]["impact"]["edges"] == sp["ball-liner"]["impact"]["edges"]).all())
    True
""")

highest_impact_energy = _with_example(_spectra.highest_impact_energy, _RUN_EVENTS + """
    >>> h = warpmill.highest_impact_energy(r["events"], (t_a, t_b), q=0.99)
    >>> h["all"]["max"] >= h["all"]["quantile"] > 0, h["all"]["count"] > 100
    (True, True)
""")


def __getattr__(name):
    if name == "Simulation":  # imported on first use: ``import warpmill`` loads no Warp
        from .engine import Simulation

        return Simulation
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = list(EXAMPLE_ORDER)
