"""The Python API (``import warpmill``): every exported name has a docstring whose example runs
(doctest, in one folder, in the order of ``warpmill.api.EXAMPLE_ORDER``: the ``run`` example writes
the ``run.h5`` that the analysis examples read); ``import warpmill`` loads no Warp; the function
``warpmill.run`` survives an import of the module ``warpmill.run``; ``warpmill.sweep`` is both the
sweep package and callable."""

import doctest
import inspect
import subprocess
import sys

import pytest

import warpmill
from warpmill.api import EXAMPLE_ORDER

FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def run_example(name):
    """(failures, tried, output) of the doctest in the docstring of ``warpmill.<name>``."""
    doc = inspect.getdoc(getattr(warpmill, name)) or ""
    test = doctest.DocTestParser().get_doctest(doc, {}, f"warpmill.{name}", None, 0)
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    out = []
    res = runner.run(test, out=out.append, clear_globs=True)
    return res.failed, res.attempted, "".join(out)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("api")


@pytest.fixture(scope="module")
def run_file(folder):
    """The ``run`` example, run once in ``folder`` (it writes run.h5)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(folder)
        return run_example("run")


def test_the_order_names_every_export():
    assert list(EXAMPLE_ORDER) == sorted(warpmill.__all__, key=EXAMPLE_ORDER.index)
    assert set(EXAMPLE_ORDER) == set(warpmill.__all__)


@pytest.mark.parametrize("name", EXAMPLE_ORDER)
def test_docstring_example_runs(name, folder, run_file, monkeypatch):
    monkeypatch.chdir(folder)
    failed, tried, out = run_file if name == "run" else run_example(name)
    assert tried >= 2, f"warpmill.{name}: its docstring has no example"
    assert failed == 0, out


def test_import_is_light_and_run_survives_its_module():
    code = ("import sys, warpmill; assert 'warp' not in sys.modules and 'dask' not in sys.modules; "
            "warpmill.load_scene; assert 'warp' not in sys.modules; import warpmill.run; from warpmill.run import SERIES; assert callable(warpmill.run); "
            "assert warpmill.run.__module__ == 'warpmill.api' and 'torque' in SERIES; "
            "from warpmill import sweep; assert callable(sweep) and sweep.expand_grid and sweep.run_sweep; "
            "import warpmill.sweep.worker; assert warpmill.sweep is sweep and callable(warpmill.sweep); "
            "assert '>>>' in warpmill.sweep.__doc__ and 'run_sweep' in warpmill.sweep.__doc__")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


def test_run_refuses_an_existing_file(folder, run_file):
    with pytest.raises(FileExistsError, match="overwrite"):
        warpmill.run(warpmill.default_scene(), out=folder / "run.h5")
    with pytest.raises(ValueError, match="one scene"):
        warpmill.run([warpmill.default_scene()] * 2, out=folder / "two.h5")
