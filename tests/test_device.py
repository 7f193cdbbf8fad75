"""Quiet on a CPU machine (warpmill/device.py): the CLI prints no Warp CUDA-driver warning for
``--device cpu``, and one clear error line for ``--device cuda`` where there is no CUDA (from every
command that takes --device)."""

import os
import subprocess
import sys

import pytest

from warpmill.device import DRIVER_WARNING

TINY = ["--set", "time.revolutions=0.05", "--set", "time.settle=0.01", "--set", "time.steady_start_rev=0",
        "--set", "time.steady_end_rev=0.05", "--no-progress"]
ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def _py(code):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=ENV)


@pytest.fixture(scope="module")
def has_cuda():
    p = _py("import warpmill.device as d; wp = d.init_warp(); print(wp.get_cuda_device_count())")
    assert p.returncode == 0, p.stderr
    return int(p.stdout.strip().splitlines()[-1]) > 0


@pytest.fixture(scope="module")
def warp_warns():
    """Does a plain ``wp.init()`` print the driver warning here?  (It does on a machine without an
    NVIDIA driver; then the tests below show that warpmill keeps it off.)"""
    p = _py("import warp as wp; wp.config.log_level = wp.LOG_WARNING; wp.init()")
    return DRIVER_WARNING in p.stderr


def test_init_warp_is_silent(warp_warns):
    p = _py("from warpmill.device import init_warp; wp = init_warp(); init_warp(); print(wp.get_devices())")
    assert p.returncode == 0, p.stderr
    assert p.stderr == "" and "cpu" in p.stdout, (p.stdout, p.stderr)
    if not warp_warns:
        pytest.skip("Warp prints no driver warning on this machine: nothing to hide")


def test_cli_run_on_cpu_says_nothing_about_cuda(run_cli, warp_warns):
    p = run_cli("run", "--device", "cpu", *TINY)
    assert p.returncode == 0, p.stderr
    assert DRIVER_WARNING not in p.stderr and "CUDA" not in p.stderr, p.stderr
    assert "warpmill run summary" in p.stderr


@pytest.mark.parametrize("command", [["run", *TINY], ["view", "--port", "0"],
                                     ["render", "--scene", "-o", "{tmp}/x.mp4", "--no-progress"]],
                         ids=["run", "view", "render"])
def test_cli_cuda_without_cuda_is_one_clear_line(run_cli, has_cuda, command, tmp_path):
    if has_cuda:
        pytest.skip("this machine has a CUDA device")
    p = run_cli(*[a.format(tmp=tmp_path) for a in command], "--device", "cuda")
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("warpmill: error: run.device = 'cuda': no CUDA device on this machine")
    assert "NVIDIA CUDA driver" in lines[0] and "--device cpu" in lines[0]
    assert "Warp CUDA warning" not in p.stderr and p.stdout == ""
