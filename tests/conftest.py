"""Shared options and fixtures of the test suite.

``--device`` (default ``cpu``): the Warp device of the device-parametrised tests, the ones that
take the ``device`` fixture; ``pytest --device cuda:0`` runs them on that GPU (they are then
marked ``cuda`` too, and skip where there is no such device).  Tests written for CUDA only keep
their own ``cuda`` mark and skip without a GPU whatever ``--device`` says.

Fixtures: ``device``; ``run_cli`` (the ``warpmill`` command as a subprocess, ``python -m
warpmill.cli``); ``short_run_file`` (one run file of a short run of the reference mill, written
once per session, read by the render and viewer tests).
"""

import os
import subprocess
import sys

import pytest

SHORT_RUN = ["time.settle=0.1", "time.revolutions=0.6", "time.steady_start_rev=0", "time.frame_interval=0.02"]
"""Settings of ``short_run_file``: a settled charge, 0.6 revolutions, a frame every 0.02 s."""


def pytest_addoption(parser):
    parser.addoption("--device", default="cpu", metavar="DEVICE",
                     help="Warp device of the tests that take the `device` fixture: cpu (default), cuda or cuda:N")


@pytest.hookimpl(tryfirst=True)  # before -m selects: `--device cuda:0 -m cuda` picks these tests too
def pytest_collection_modifyitems(config, items):
    if config.getoption("--device") != "cpu":
        for item in items:
            if "device" in getattr(item, "fixturenames", ()):
                item.add_marker(pytest.mark.cuda)


@pytest.fixture(scope="session")
def device(request):
    """The Warp device named by ``--device`` (default "cpu"); skips the test where it is missing."""
    name = request.config.getoption("--device")
    if name != "cpu":
        from warpmill.device import DeviceError, require_device

        try:
            require_device(name, what="pytest --device")
        except DeviceError as e:
            pytest.skip(str(e))
    return name


class Cli:
    """The ``warpmill`` command as a subprocess, ``python -m warpmill.cli``, unbuffered (a killed
    command keeps its last lines).  Arguments are str()-ed."""

    env = dict(os.environ, PYTHONUNBUFFERED="1")

    def argv(self, *args) -> list:
        return [sys.executable, "-m", "warpmill.cli", *map(str, args)]

    def __call__(self, *args, timeout=300, cwd=None) -> subprocess.CompletedProcess:
        """Run it to the end: the CompletedProcess (``returncode``, text ``stdout`` and ``stderr``)."""
        return subprocess.run(self.argv(*args), capture_output=True, text=True, timeout=timeout, cwd=cwd, env=self.env)

    def popen(self, *args, **kwargs) -> subprocess.Popen:
        """Start it (text pipes as given in ``kwargs``, e.g. ``stderr=subprocess.PIPE``); the caller stops it."""
        return subprocess.Popen(self.argv(*args), text=True, env=self.env, **kwargs)


@pytest.fixture(scope="session")
def run_cli():
    """``run_cli("run", "--set", ..., timeout=300, cwd=None)`` runs the ``warpmill`` command to the end;
    ``run_cli.popen(...)`` starts it (``Cli``)."""
    return Cli()


@pytest.fixture(scope="session")
def short_run_file(tmp_path_factory):
    """Path of the run file of the reference mill with ``SHORT_RUN`` (``warpmill.run(scene, out=...)``,
    as ``warpmill run --out`` writes it).  Shared: read it, never write to it."""
    import warpmill

    path = tmp_path_factory.mktemp("short_run") / "run.h5"
    warpmill.run(warpmill.load_scene(None, SHORT_RUN), out=path)
    return path
