"""The `warpmill` command line, run as a subprocess (``python -m warpmill.cli``)."""

import json
import math
import re
import signal
import subprocess
import time

import pytest

from warpmill import cli
from warpmill.io import UNITS, read_run
from warpmill.scene import Scene, default_scene

SHORT = ["--set", "time.revolutions=1", "--set", "time.steady_start_rev=0", "--set", "time.settle=0.1"]


def documented_keys():
    doc = cli.__doc__
    block = doc[doc.index("JSON summary keys"):doc.index("plus out")]
    names = re.findall(r"\b[a-z][a-z_]*[a-z]\b", block.split(":", 1)[1])
    keys = [n for n in names if n not in ("for", "each", "route", "in", "and", "whole", "mill", "length",
                                           "start", "end", "r_w", "r")]
    routes = ("power_torque", "power_balance", "power_dissipation")
    keys = [k for k in keys if k not in routes]
    keys += [r + s for r in routes for s in ("_W", "_W_stderr", "_W_per_m")] + ["out"]
    return keys


def test_documented_keys_match_summary_keys():
    assert set(documented_keys()) == set(cli.SUMMARY_KEYS)


@pytest.fixture(scope="module")
def short_run(run_cli, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run.h5"
    p = run_cli("run", *SHORT, "--out", str(out), "--json", "--no-progress")
    return p, out


def test_short_run_json_and_file(short_run):
    p, out = short_run
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)  # stdout holds nothing but the JSON summary
    assert set(s) == set(cli.SUMMARY_KEYS)
    for key in ("power_torque_W", "power_balance_W", "power_dissipation_W"):
        assert math.isfinite(s[key]) and s[key] > 0, (key, s[key])
        assert math.isfinite(s[key + "_per_m"]) and s[key + "_per_m"] > 0
    assert s["out"] == str(out) and s["n_balls"] > 0 and s["steps"] > 0 and s["dimension"] == "2d"
    assert s["steady_revolutions"] == [0, 1]

    r = read_run(out)
    assert r["status"] == "complete"
    scene = default_scene().with_overrides([a for a in SHORT if a != "--set"])
    toml = out.parent / "scene.toml"
    toml.write_text(r["scene_toml"])
    assert Scene.from_toml(toml).to_dict() == scene.to_dict()
    assert r["series"] and all(len(v) > 0 for v in r["series"].values())
    for name in ("time", "torque", "power_torque", "power_balance", "power_dissipation", "kinetic_energy"):
        assert r["units"][name] == UNITS[name]
    pos = r["frames"]["positions"]
    assert pos.ndim == 3 and pos.shape[0] >= 1 and pos.shape[1:] == (s["n_balls"], 3)
    assert cli.json_safe(r["summary"]) == s


def test_human_summary(short_run):
    p, _ = short_run
    err = p.stderr
    assert "warpmill run summary" in err
    for route in ("torque", "balance", "dissipation"):
        line = next(ln for ln in err.splitlines() if f"power, {route} route" in ln)
        assert re.search(r"[\d.]+ \+/- \S+ W for the mill length \([\d.]+ W/m\)", line), line
    assert "Traceback" not in err


BAD_SETS = [
    ("mill.radius=-1", ["mill.radius", "(0.01, 20]"]),
    ("materials.ball_ball.restitution=2", ["materials.ball_ball.restitution", "(0, 1]"]),
    ('domain.dimension="4d"', ["domain.dimension", "'2d', 'slab', '3d'"]),
    ("time.dt=1.0", ["time.dt", "t_c/10"]),
    ("mill.colour=3", ["mill.colour", "unknown setting", "mill.radius"]),
]


@pytest.mark.parametrize("setting, words", BAD_SETS, ids=[s for s, _ in BAD_SETS])
def test_bad_setting(run_cli, tmp_path, setting, words):
    new, old = tmp_path / "new.h5", tmp_path / "old.h5"
    old.write_bytes(b"not touched \x00\x01")
    for out, extra in ((new, []), (old, ["--overwrite"])):
        p = run_cli("run", "--set", setting, "--out", str(out), *extra, "--no-progress", "--json")
        assert p.returncode == 2, p.stderr
        assert p.stdout == ""
        assert "Traceback" not in p.stderr and p.stderr.startswith("warpmill: error:")
        for w in words:
            assert w in p.stderr, (w, p.stderr)
    assert not new.exists()
    assert old.read_bytes() == b"not touched \x00\x01"


def test_bad_scene_files(run_cli, tmp_path):
    old = tmp_path / "old.h5"
    old.write_bytes(b"keep")
    bad = tmp_path / "bad.toml"
    bad.write_text("[mill]\nradius = -1\n")
    broken = tmp_path / "broken.toml"
    broken.write_text("[mill\nradius = 0.2\n")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[mill]\nradius = 0.2\nspeed = 3\n")
    cases = [(bad, ["bad.toml", "mill.radius", "(0.01, 20]"]), (broken, ["broken.toml", "invalid TOML"]),
             (unknown, ["mill.speed", "unknown key"]), (tmp_path / "missing.toml", ["missing.toml", "not found"]),
             (tmp_path, ["is a directory"])]
    for path, words in cases:
        for out, extra in ((tmp_path / "new.h5", []), (old, ["--overwrite"])):
            p = run_cli("run", str(path), "--out", str(out), *extra, "--no-progress")
            assert p.returncode == 2, p.stderr
            assert "Traceback" not in p.stderr
            for w in words:
                assert w in p.stderr, (w, p.stderr)
    assert not (tmp_path / "new.h5").exists()
    assert old.read_bytes() == b"keep"


def test_existing_out_refused(run_cli, tmp_path):
    out = tmp_path / "run.h5"
    out.write_bytes(b"an earlier run")
    p = run_cli("run", *SHORT, "--out", str(out), "--no-progress")
    assert p.returncode == 2
    assert "exists" in p.stderr and "--overwrite" in p.stderr and "Traceback" not in p.stderr
    assert out.read_bytes() == b"an earlier run"
    p = run_cli("run", *SHORT, "--out", str(tmp_path / "no" / "such" / "dir.h5"), "--no-progress")
    assert p.returncode == 2 and "does not exist" in p.stderr


def test_bad_device(run_cli):
    p = run_cli("run", *SHORT, "--device", "gpu", "--no-progress")
    assert p.returncode == 2 and "run.device" in p.stderr and "cuda:N" in p.stderr


SCENE_COMMANDS = {  # every command that loads a scene with --set / --device (warpmill.cli_common.load_scene)
    "run": ["run", "--no-progress"],
    "sweep": ["sweep", "--dry-run"],
    "view": ["view", "--port", "0"],
    "render": ["render", "--scene", "-o", "{tmp}/x.mp4", "--no-progress"],
}


@pytest.mark.parametrize("command", list(SCENE_COMMANDS))
def test_every_command_loads_its_scene_alike(run_cli, tmp_path, command):
    """The same one-line errors (exit status 2) from run, sweep, view and render --scene: a folder for the
    scene file, a bad --set, a bad --device.  Nothing runs, nothing is written."""
    (tmp_path / "adir").mkdir()
    args = [a.format(tmp=tmp_path) for a in SCENE_COMMANDS[command]]
    what = "a scene or sweep file" if command == "sweep" else "a scene file"
    k = 2 if command == "render" else 1  # where the scene file goes: render --scene SCENE
    cases = [(args[:k] + [str(tmp_path / "adir")] + args[k:], f"{tmp_path / 'adir'}: is a directory, not {what}"),
             (args + ["--set", "mill.radius=-1"], "mill.radius = -1.0: must be in (0.01, 20] m"),
             (args + ["--device", "gpu"], "run.device = 'gpu': must be 'cpu', 'cuda' or 'cuda:N'")]
    for argv, message in cases:
        p = run_cli(*argv)
        assert (p.returncode, p.stdout, p.stderr) == (2, "", f"warpmill: error: {message}\n"), argv
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir"]


def _frames(path):
    try:
        r = read_run(path)
    except Exception:  # not created yet, or not yet in SWMR mode
        return 0
    return len(r["frames"].get("positions", []))


def test_sigint_leaves_interrupted_file(run_cli, tmp_path):
    out = tmp_path / "long.h5"
    # a child of a shell's background job inherits SIGINT ignored: give it the default back
    proc = run_cli.popen("run", "--set", "time.revolutions=20", "--set", "time.settle=0.1", "--out", out,
                         "--no-progress", stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while _frames(out) < 1:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no frame written within 60 s"
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "warpmill: interrupted" in err and "Traceback" not in err
    assert f"{out} closed with status 'interrupted'" in err
    r = read_run(out)
    assert r["status"] == "interrupted"
    assert len(r["frames"]["positions"]) >= 1
    assert r["series"] and all(len(v) >= 1 for v in r["series"].values())


def test_module_entry_point_help(run_cli):
    p = run_cli("run", "--help")
    assert p.returncode == 0 and "--out" in p.stdout and "--overwrite" in p.stdout
