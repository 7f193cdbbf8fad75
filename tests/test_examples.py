"""The scripts in examples/ run (their quick setting, as a subprocess) and print and draw what
they say; their default setting is the study-size run."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def script(name, tmp_path, *args, env=None):
    p = subprocess.run([sys.executable, str(EXAMPLES / f"{name}.py"), "--out", str(tmp_path / "out"), *args],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env or dict(os.environ))
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    return p.stdout


def png_ok(path):
    from matplotlib.image import imread

    img = imread(path)
    return img.shape[0] > 300 and img.shape[1] > 500 and len(set(map(tuple, img.reshape(-1, img.shape[2])[::97]))) > 20


def test_power_vs_speed_quick(tmp_path):
    out = script("power_vs_speed", tmp_path, "--quick", "--workers", "2")
    rows = {}
    for line in out.splitlines():
        tok = line.replace("±", " ± ").split()
        if tok and re.fullmatch(r"\d+", tok[0]):  # speed, then per lifter: power [± error]
            rows[float(tok[0])] = [float(t) for i, t in enumerate(tok[1:], 1) if "±" not in (t, tok[i - 1])]
    assert sorted(rows) == [50.0, 80.0], out
    for powers in rows.values():
        assert len(powers) == 3 and all(0 < p < 2000 for p in powers), out  # one power per lifter
    assert "0 failed runs" in out
    assert png_ok(tmp_path / "out" / "power_vs_speed.png")
    assert len(list((tmp_path / "out" / "sweep" / "runs").glob("*.h5"))) == 6


def test_spectra_two_sizes_quick(tmp_path):
    out = script("spectra_two_sizes", tmp_path, env=dict(os.environ, WARPMILL_EXAMPLE_QUICK="1"))
    for size in ("20 mm", "30 mm"):
        assert f"{size} balls:" in out, out
    assert out.count("ball-ball") == 2 and out.count("ball-liner") == 2
    impact = [float(v) for v in re.findall(r"impact energy\s+([\d.]+) W", out)]
    dissipated = [float(v) for v in re.findall(r"dissipated\s+([\d.]+) W", out)]
    assert len(impact) == len(dissipated) == 4 and all(v > 0 for v in impact + dissipated), out
    ratio = float(re.search(r"20 mm / 30 mm: ([\d.]+)", out).group(1))
    assert 0.1 < ratio < 0.8, out  # about (20/30)^3 = 0.296 (noisy in one revolution)
    assert png_ok(tmp_path / "out" / "spectra.png")


@pytest.mark.parametrize("name", ["power_vs_speed", "spectra_two_sizes"])
def test_the_default_is_the_study_size_run(name):
    import warpmill

    mod = load(name)
    full = mod.settings(False)
    overrides = full[0] if isinstance(full, tuple) else full
    scene = warpmill.load_scene(None, overrides)
    assert scene.time.revolutions == 5 and scene.steady_window() == (2.0, 5.0)
    if name == "power_vs_speed":
        grid = full[1]
        assert grid["liner.profile"] == ["45", "75", "90"] and grid["mill.speed_percent_critical"] == "10:100:10"
    else:
        assert scene.run.events and mod.SIZES_MM == (20, 30)
    quick = mod.settings(True)
    assert warpmill.load_scene(None, quick[0] if isinstance(quick, tuple) else quick).time.revolutions == 0.6
