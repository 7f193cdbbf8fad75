"""warpmill: DEM engine for tumbling ball mills.

The Python API (each name's docstring has a runnable example; ``help(warpmill.run)``)::

    import warpmill
    scene = warpmill.load_scene(None, ["mill.speed_percent_critical=65"])  # or a scene TOML path
    res = warpmill.run(scene, out="run.h5")             # settle, turn, the three power routes
    res.steady[0]["power_torque_mill_W"]                # W, steady-state mean for the mill length
    a = warpmill.analyse_run(warpmill.read_run("run.h5"))   # toe, shoulder, repose, PDP, regimes
    rows = warpmill.sweep({"mill.speed_percent_critical": "50:90:10"}, "out")   # on Dask

Scenes: ``Scene``, ``load_scene``, ``default_scene``.  Runs: ``run``, ``Simulation`` (step the
engine yourself), ``read_run``.  Sweeps: ``sweep`` (callable; it is also the package of
``expand_grid``, ``run_sweep``, ...).  Analysis of a run file: ``analyse_run``, ``shoulder_toe``,
``dynamic_angle_of_repose``, ``position_density``, ``particle_paths``, ``regime_fractions``,
``spectrum``, ``spectra_by_group``, ``highest_impact_energy`` (more in ``warpmill.analysis``).

Names are imported on first use: ``import warpmill`` loads neither Warp (about 0.3 s) nor Dask.
``warpmill.run`` is the function; the module of the same name stays importable as before
(``from warpmill.run import SERIES``).
"""

import sys as _sys
import types as _types

__all__ = ["Scene", "load_scene", "default_scene", "run", "Simulation", "read_run", "sweep", "analyse_run",
           "shoulder_toe", "dynamic_angle_of_repose", "position_density", "particle_paths", "regime_fractions",
           "spectrum", "spectra_by_group", "highest_impact_energy"]


class _SweepPackage(_types.ModuleType):
    """``warpmill.sweep``: the sweep package, callable as ``warpmill.api.sweep``."""

    def __call__(self, *args, **kwargs):
        from .api import sweep

        return sweep(*args, **kwargs)


class _Package(_types.ModuleType):
    """The ``warpmill`` package.  Importing the submodule ``warpmill.run`` must not replace the
    function ``warpmill.run`` (the import system sets a package attribute per submodule), and the
    subpackage ``warpmill.sweep`` becomes callable as it is set."""

    def __setattr__(self, name, value):
        if isinstance(value, _types.ModuleType) and name == "run" and value.__name__ == f"{__name__}.run":
            return  # the module stays in sys.modules["warpmill.run"]
        if isinstance(value, _types.ModuleType) and name == "sweep" and type(value) is _types.ModuleType:
            from .api import sweep

            value.__class__ = _SweepPackage
            value.__doc__ = (sweep.__doc__ or "") + "\n\nThe package ``warpmill.sweep``\n" + "-" * 30 + "\n\n" + (
                value.__doc__ or "")
        super().__setattr__(name, value)


def __getattr__(name):
    if name == "sweep":
        import importlib

        return importlib.import_module(".sweep", __name__)  # the import sets it (callable) on the package
    if name in __all__:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))


_sys.modules[__name__].__class__ = _Package
