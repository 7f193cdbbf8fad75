"""``warpmill report``: the study's figures and a Markdown report from a sweep.

    from warpmill.report import make_report, run_study
    make_report("sweep_dir", "report_dir")       # reads sweep_dir/index.csv and runs/*.h5
    run_study("report_dir", quick=True)          # runs the reference study, then reports

Modules: ``data`` (reading the sweep, per-run analysis, torque-arm estimate), ``figures``
(matplotlib figures), ``sections`` (choosing the runs of each figure and table), ``document``
(report.md, results.csv), ``study`` (the reference study's grid).  See docs/report.md.  Names
are imported lazily, so that the analysis processes (``data``) do not load matplotlib.
"""

_NAMES = {"ReportError": "data", "load_sweep": "data", "FIGURES": "document", "make_report": "document",
          "run_study": "study", "study_scenes": "study"}

__all__ = sorted(_NAMES)


def __getattr__(name):
    if name in _NAMES:
        import importlib

        return getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
