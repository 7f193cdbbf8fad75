"""Scene-specialised kernels: a scene compiles and launches only the physics it uses."""

import pytest
import warp as wp

from helpers import scene
from warpmill.engine import Simulation
from warpmill.kernels.features import Features
from warpmill.kernels.step import make_step_kernel


def _frictionless_drum():
    return scene("3d", **{"liner.kind": "plain", "materials.ball_ball.friction": 0.0,
                          "materials.ball_liner.friction": 0.0, "media.count": 30})


@pytest.mark.parametrize("pair_list", ["half", "full"])
def test_plain_frictionless_drum_builds_and_launches_only_what_it_uses(pair_list):
    s = _frictionless_drum()
    sim = Simulation(s, threads=1, pair_list=pair_list)
    f = sim.features
    assert (f.dim, f.friction, f.shell, f.segments, f.endwalls, f.periodic, f.events) == (
        3, False, True, False, True, False, False)
    assert sim.n_slots == 1  # no liner contact slots: no history, no events to key
    sim.set_omega(s.omega())
    sim.step(300)
    kernels = sim.kernel_report()["kernels"]
    # a half list's steps (its pair pass, then the step) run several a launch in one kernel on one CPU thread
    # (and a rebuild cuts the half list's pair sums in two parts, ``pair_split``)
    stepping = {"solo_step", "pair_split"} if pair_list == "half" else {"step"}
    # the list built by testing every pair (a small mill's default, ``neighbor_build``) or by the hash grid
    builds = {"build_list_brute"} if sim.neighbor == "brute" else {"grid_points", "hash_grid_build", "build_list_grid"}
    assert set(kernels) == builds | stepping
    if pair_list == "half":
        assert 300 / sim.steps_per_launch <= kernels["solo_step"]["launches"] < 300 / 2
    else:
        assert kernels["step"]["launches"] == 300
    for name in builds | ({"pair_split"} if pair_list == "half" else set()):
        assert kernels[name]["launches"] == sim.n_rebuilds


@pytest.mark.parametrize("dim,expect", [
    ("2d", dict(dim=2, friction=True, segments=True, endwalls=False, periodic=False)),
    ("slab", dict(dim=3, friction=True, segments=True, endwalls=False, periodic=True)),
    ("3d", dict(dim=3, friction=True, segments=True, endwalls=True, periodic=False)),
])
def test_reference_mill_features(dim, expect):
    f = Simulation(scene(dim), threads=1).features
    for k, v in expect.items():
        assert getattr(f, k) == v, k
    assert not f.events and not f.clip_normal


def test_events_only_when_asked():
    assert Simulation(scene("2d", **{"run.events": True}), threads=1).features.events
    assert not Simulation(scene("2d"), threads=1).features.events


def test_absent_features_are_compiled_out():
    """The generated code of the plain frictionless drum leaves out what it does not use:
    Warp writes each Python source line into the generated C++ as a comment, so the terms of
    the lifter faces, the tangential spring and the event logging are in the code of a lifter
    mill with friction and events and not in the drum's, which is much smaller."""
    plain = make_step_kernel(Features(dim=3, friction=False, segments=False, endwalls=True))
    full = make_step_kernel(Features(dim=3, friction=True, segments=True, endwalls=True, events=True))
    if not hasattr(plain.module, "_run_codegen"):  # private Warp API: the one reason to skip
        pytest.skip(f"Warp {wp.__version__} has no Module._run_codegen")
    src = [k.module._run_codegen(dict(k.module.options), True)[0] for k in (plain, full)]
    for term in ("seg_param(", "h_new", "emit("):  # lifter faces, tangential spring, events
        assert term in src[1] and term not in src[0], term
    assert len(src[0]) < 0.7 * len(src[1])  # the rest is the shared preamble and the structs
