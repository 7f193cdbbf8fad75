"""Scene dataclasses, validation, TOML and overrides (no Warp needed)."""

import math
import os
from dataclasses import replace

import numpy as np
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

from warpmill.scene import (PROFILES, Domain, Liner, Materials, Media, Mill, PairMaterial, Run, Scene,
                            SceneError, Time, default_scene)


def _tc(kn, m_eff, e):
    """t_c = pi / (sqrt(k/m*) sqrt(1 - zeta^2)), zeta = -ln e / sqrt(pi^2 + ln^2 e), by hand."""
    zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
    return math.pi / (math.sqrt(kn / m_eff) * math.sqrt(1.0 - zeta**2))


def _mass(d, rho=7800.0):
    return rho * math.pi * d**3 / 6.0


# ----------------------------------------------------------------------------- defaults
def test_defaults_are_the_reference_mill():
    s = default_scene().validate()
    assert s == Scene()
    assert s.mill.radius == 0.2 and s.mill.length == 0.4 and s.mill.gravity == 9.81
    assert s.mill.speed_percent_critical == 75.0 and s.mill.speed_rpm is None
    assert s.liner.kind == "lifters" and s.liner.count == 12 and s.liner.profile == "45"
    assert s.liner.dimensions() == (0.015, 0.003, 0.033, 45.0)
    assert s.media.diameter == 0.03 and s.media.density == 7800.0 and s.media.filling_percent == 30.0
    assert s.materials.ball_ball == PairMaterial(4e5, 3e5, 0.4, 0.4)
    assert s.materials.ball_liner == PairMaterial(4e5, 3e5, 0.5, 0.5)
    assert s.domain.dimension == "2d"
    assert s.ball_diameters() == ([0.03], [1.0])
    assert s.max_diameter() == s.min_diameter() == 0.03


def _nc(D=0.4, d=0.03, g=9.81):
    """Critical speed [rpm] from omega_c^2 (R - r) = g (42.3 / sqrt(D - d) at g = 9.81, to 0.01 %)."""
    return math.sqrt(g / ((D - d) / 2)) * 60 / (2 * math.pi)


def test_critical_speed_and_drive():
    s = default_scene()
    nc = _nc()
    assert nc == pytest.approx(42.3 / math.sqrt(0.4 - 0.03), rel=1e-3)
    assert s.critical_speed_rpm() == pytest.approx(nc, rel=1e-12)
    assert s.speed_rpm() == pytest.approx(0.75 * nc, rel=1e-12)
    assert s.percent_critical() == pytest.approx(75.0, rel=1e-12)
    w = 0.75 * nc * 2 * math.pi / 60
    assert s.omega() == pytest.approx(-w, rel=1e-12)  # cw: negative about +z
    assert s.revolution_period() == pytest.approx(60.0 / (0.75 * nc), rel=1e-12)
    ccw = replace(s, mill=replace(s.mill, direction="ccw"))
    assert ccw.omega() == pytest.approx(w, rel=1e-12)


def test_rpm_takes_precedence_and_percent_follows():
    s = Scene(mill=Mill(speed_rpm=40.0)).validate()
    assert s.speed_rpm() == 40.0
    assert s.percent_critical() == pytest.approx(100 * 40.0 / _nc())
    assert "speed_percent_critical" not in s.to_dict()["mill"]


def test_contact_time_and_time_step():
    s = default_scene()
    m = _mass(0.03)
    tc = min(_tc(4e5, m / 2, 0.4), _tc(4e5, m, 0.5))
    assert s.contact_time() == pytest.approx(tc, rel=1e-12)
    assert s.time_step() == pytest.approx(tc / 40.0, rel=1e-12)
    s2 = replace(s, time=replace(s.time, dt=1e-5))
    assert s2.time_step() == 1e-5


def test_mixed_sizes():
    s = Scene(media=Media(sizes=[[0.02, 0.25], [0.03, 0.75]])).validate()
    assert s.ball_diameters() == ([0.02, 0.03], [0.25, 0.75])
    assert s.max_diameter() == 0.03 and s.min_diameter() == 0.02
    m = _mass(0.02)
    assert s.contact_time() == pytest.approx(min(_tc(4e5, m / 2, 0.4), _tc(4e5, m, 0.5)), rel=1e-12)


def test_named_profiles_fill_dimensions():
    for name, dims in PROFILES.items():
        ln = Liner(profile=name, height=0.5, face_angle=10.0)
        assert (ln.height, ln.top_width, ln.bottom_width, ln.face_angle) == dims
    assert PROFILES["75"] == (0.015, 0.003, 0.020, 75.0) and PROFILES["90"] == (0.015, 0.020, 0.020, 90.0)
    c = Liner(profile="custom", height=0.01, top_width=0.0, bottom_width=0.02, face_angle=60.0)
    assert c.dimensions() == (0.01, 0.0, 0.02, 60.0)


@pytest.mark.parametrize("liner, field", [
    ('profile = "45"\nheight = 0.02', "height"),
    ('profile = "75"\nface_angle = 60.0', "face_angle"),
    ('profile = "90"\ntop_width = 0.01\nbottom_width = 0.02', "top_width"),
    ("face_angle = 60.0", "face_angle"),  # the default profile is "45"
])
def test_scene_file_refuses_a_named_profile_with_other_dimensions(tmp_path, liner, field):
    p = tmp_path / "scene.toml"
    p.write_text(f"[liner]\n{liner}\n")
    with pytest.raises(SceneError) as e:
        Scene.from_toml(p)
    msg = str(e.value)
    assert f"liner.{field} = " in msg and "liner.profile = " in msg and "custom" in msg, msg
    with pytest.raises(SceneError, match=f"liner.{field}"):
        Scene.from_dict({"liner": tomllib.loads(liner)})


def test_scene_file_with_a_profile_and_its_own_dimensions_loads(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_text('[liner]\nprofile = "75"\nheight = 0.015\ntop_width = 0.003\nbottom_width = 0.02\n'
                 "face_angle = 75\n")  # what to_toml writes: the profile's own values
    assert Scene.from_toml(p).liner.dimensions() == PROFILES["75"]
    p.write_text('[liner]\nprofile = "custom"\nheight = 0.02\nface_angle = 60.0\n')
    assert Scene.from_toml(p).liner.dimensions() == (0.02, 0.003, 0.033, 60.0)


def test_slab_thickness_default():
    s = Scene(domain=Domain(dimension="slab")).validate()
    assert s.slab_thickness() == pytest.approx(0.09)


# ----------------------------------------------------------------------------- TOML
def _roundtrip(scene, tmp_path):
    p = tmp_path / "scene.toml"
    p.write_text(scene.to_toml())
    return Scene.from_toml(p)


def test_toml_roundtrip_default(tmp_path):
    s = default_scene()
    assert _roundtrip(s, tmp_path) == s
    assert Scene.from_dict(s.to_dict()) == s


def test_toml_roundtrip_nondefault(tmp_path):
    s = Scene(
        mill=Mill(radius=0.5, length=1.0, direction="ccw", speed_rpm=33.5, gravity=0.0),
        liner=Liner(profile="custom", count=8, height=0.03, top_width=0.0, bottom_width=0.05, face_angle=70.0),
        media=Media(sizes=[[0.02, 0.5], [0.04, 0.5]], density=2500.0, filling_percent=None, count=500),
        materials=Materials(ball_ball=PairMaterial(1e6, 0.0, 1.0, float("inf")),
                            ball_liner=PairMaterial(2e6, 1e5, 0.9, 0.0)),
        domain=Domain(dimension="slab", slab_thickness=0.12),
        time=Time(settle=0.0, revolutions=3.0, dt=1e-5, steady_start_rev=1.0, steady_end_rev=2.5),
        run=Run(device="cuda:1", precision="float64", seed=12345, threads=2),
    ).validate()
    back = _roundtrip(s, tmp_path)
    assert back == s
    assert back.materials.ball_ball.friction == math.inf
    text = s.to_toml()
    assert "[materials.ball_ball]" in text and "speed_percent_critical" not in text


def test_toml_roundtrip_polyline_inline(tmp_path):
    square = [[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]]
    s = Scene(liner=Liner(kind="polyline", polyline=square)).validate()
    assert _roundtrip(s, tmp_path) == s


def test_toml_strings_are_escaped(tmp_path):
    csv = tmp_path / 'we"ird\\dir'
    csv.mkdir()
    f = csv / "liner.csv"
    f.write_text("x,y\n-0.2,-0.2\n0.2,-0.2\n0.2,0.2\n-0.2,0.2\n")
    s = Scene(liner=Liner(kind="polyline", polyline_csv=str(f))).validate()
    assert _roundtrip(s, tmp_path).liner.polyline_csv == str(f)


def test_toml_partial_file_and_relative_csv(tmp_path):
    (tmp_path / "sq.csv").write_text("-0.2,-0.2\n0.2,-0.2\n0.2,0.2\n-0.2,0.2\n")
    p = tmp_path / "s.toml"
    p.write_text('[mill]\nspeed_rpm = 50\n[liner]\nkind = "polyline"\npolyline_csv = "sq.csv"\n'
                 "[materials.ball_liner]\nfriction = 0.3\n[media]\ncount = 100\n")
    s = Scene.from_toml(p)
    assert s.mill.speed_rpm == 50.0 and isinstance(s.mill.speed_rpm, float) and s.mill.speed_percent_critical is None
    assert s.materials.ball_liner == PairMaterial(4e5, 3e5, 0.5, 0.3)
    assert s.media.count == 100 and s.liner.polyline_csv == str(tmp_path / "sq.csv")


def test_toml_integer_profile_is_accepted(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[liner]\nprofile = 75\n")
    assert Scene.from_toml(p).liner.dimensions() == PROFILES["75"]


def test_both_speeds_in_a_file_is_an_error():
    with pytest.raises(SceneError, match="mill.speed_rpm"):
        Scene.from_dict({"mill": {"speed_rpm": 30.0, "speed_percent_critical": 50.0}})


def test_unknown_key_and_section():
    with pytest.raises(SceneError) as e:
        Scene.from_dict({"mill": {"radiu": 0.2}})
    assert "mill.radiu" in str(e.value) and "radius" in str(e.value) and "speed_rpm" in str(e.value)
    with pytest.raises(SceneError, match="lifter") as e:
        Scene.from_dict({"lifter": {}})
    assert "allowed sections" in str(e.value)
    with pytest.raises(SceneError, match="materials.ball_wall"):
        Scene.from_dict({"materials": {"ball_wall": {"kn": 1e5}}})
    with pytest.raises(SceneError, match=r"materials.ball_ball.mu.*friction"):
        Scene.from_dict({"materials": {"ball_ball": {"mu": 0.3}}})
    with pytest.raises(SceneError, match="mill"):
        Scene.from_dict({"mill": 3})


def test_invalid_toml_leaves_no_file(tmp_path, monkeypatch):
    src = tmp_path / "src"
    src.mkdir()
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    (src / "bad.toml").write_text("[mill\nradius = = 3\n")
    (src / "badval.toml").write_text("[mill]\nradius = -1.0\n")

    def snapshot():
        return sorted(os.path.relpath(os.path.join(r, f), tmp_path) for r, _, fs in os.walk(tmp_path) for f in fs)

    before = snapshot()
    with pytest.raises(SceneError, match="invalid TOML"):
        Scene.from_toml(src / "bad.toml")
    with pytest.raises(SceneError, match=r"mill.radius = -1.0: must be in \(0.01, 20\] m"):
        Scene.from_toml(src / "badval.toml")
    with pytest.raises(SceneError, match="not found"):
        Scene.from_toml(src / "missing.toml")
    assert snapshot() == before


# ----------------------------------------------------------------------------- overrides
def test_overrides():
    s = default_scene()
    o = s.with_overrides(["mill.speed_rpm=40", "mill.direction=ccw", "media.diameter=0.02",
                          "materials.ball_ball.friction=inf", "liner.profile=75", "run.device=cuda:0",
                          "time.revolutions=3", "time.steady_start_rev=1"])
    assert s == default_scene()  # unchanged
    assert o.mill.speed_rpm == 40.0 and o.mill.speed_percent_critical is None and o.speed_rpm() == 40.0
    assert o.mill.direction == "ccw" and o.omega() > 0
    assert o.media.diameter == 0.02 and o.materials.ball_ball.friction == math.inf
    assert o.liner.profile == "75" and o.liner.dimensions() == PROFILES["75"]
    assert (o.liner.height, o.liner.bottom_width, o.liner.face_angle) == (0.015, 0.020, 75.0)
    assert o.run.device == "cuda:0" and o.time.revolutions == 3.0
    back = o.with_overrides(["mill.speed_percent_critical=60"])
    assert back.mill.speed_rpm is None and back.percent_critical() == pytest.approx(60.0)
    c = s.with_overrides(["liner.profile=custom", "liner.face_angle=60"])
    assert c.liner.dimensions() == (0.015, 0.003, 0.033, 60.0)
    assert s.with_overrides(["time.dt=1e-5"]).with_overrides(["time.dt=none"]).time.dt is None
    assert s.with_overrides(["media.sizes=[[0.02, 0.5], [0.03, 0.5]]"]).max_diameter() == 0.03
    assert s.with_overrides("materials.ball_liner.kn=1e6").materials.ball_liner.kn == 1e6
    assert s.with_overrides(["liner.polyline_csv=none", "media.count=100.0"]).media.count == 100


@pytest.mark.parametrize("item,name", [
    ("mill.radiuss=0.3", "mill.radiuss"), ("mills.radius=0.3", "mills.radius"), ("radius=0.3", "radius"),
    ("mill.radius", "mill.radius"), ("materials.ball_ball=3", "materials.ball_ball"),
    ("materials.ball_ball.k=3", "materials.ball_ball.k"),
])
def test_override_bad_path(item, name):
    with pytest.raises(SceneError) as e:
        default_scene().with_overrides([item])
    assert name in str(e.value)


def test_override_bad_value_and_conflicts():
    with pytest.raises(SceneError, match="mill.radius"):
        default_scene().with_overrides(["mill.radius=big"])
    with pytest.raises(SceneError, match=r"liner.height.*profile=custom"):
        default_scene().with_overrides(["liner.height=0.02"])
    with pytest.raises(SceneError, match="mill.speed_rpm"):
        default_scene().with_overrides(["mill.speed_rpm=30", "mill.speed_percent_critical=50"])


# ----------------------------------------------------------------------------- validation, field by field
def _set(scene, dotted, value):
    *parents, key = dotted.split(".")
    objs = [scene]
    for p in parents:
        objs.append(getattr(objs[-1], p))
    new = replace(objs[-1], **{key: value})
    for obj, p in zip(reversed(objs[:-1]), reversed(parents)):
        new = replace(obj, **{p: new})
    return new


BAD = [
    ("mill.radius", -1.0), ("mill.radius", 0.01), ("mill.radius", 25.0), ("mill.radius", float("nan")),
    ("mill.length", 0.0), ("mill.length", 101.0), ("mill.direction", "up"), ("mill.direction", 1),
    ("mill.speed_percent_critical", -1.0), ("mill.speed_percent_critical", 401.0),
    ("mill.speed_rpm", -5.0), ("mill.speed_rpm", 2e4), ("mill.gravity", -1.0), ("mill.gravity", 200.0),
    ("liner.kind", "spiral"), ("liner.profile", "60"), ("liner.count", 0), ("liner.count", 201),
    ("liner.count", 2.5), ("liner.count", True), ("liner.height", 0.0), ("liner.top_width", -0.001),
    ("liner.bottom_width", 0.0), ("liner.face_angle", 0.0), ("liner.face_angle", 180.0),
    ("liner.polyline_csv", 5), ("liner.polyline", [[1.0, 2.0, 3.0]]), ("liner.polyline", "abc"),
    ("media.diameter", 0.0), ("media.diameter", 0.2), ("media.sizes", [[0.03, 0.5]]),
    ("media.sizes", [[0.03, -1.0], [0.02, 2.0]]), ("media.sizes", [[0.5, 1.0]]), ("media.sizes", [0.03]),
    ("media.density", 0.0), ("media.density", 2e5), ("media.filling_percent", 0.0),
    ("media.filling_percent", 61.0), ("media.count", 0), ("media.count", 20_000_000), ("media.count", 1.5),
    ("materials.ball_ball.kn", 0.5), ("materials.ball_ball.kn", 1e13), ("materials.ball_ball.ks", -1.0),
    ("materials.ball_ball.restitution", 0.0), ("materials.ball_ball.restitution", 1.5),
    ("materials.ball_ball.friction", -0.1), ("materials.ball_ball.friction", float("nan")),
    ("materials.ball_liner.kn", 0.0), ("materials.ball_liner.ks", 2e12),
    ("materials.ball_liner.restitution", -0.5), ("materials.ball_liner.friction", -1.0),
    ("run.events", "yes"), ("time.integrator", "rk4"), ("time.force_dt", 3), ("materials.ball_ball.clip_normal", 1), ("materials.ball_liner.clip_normal", "yes"),
    ("domain.dimension", "4d"), ("domain.slab_thickness", -1.0),
    ("time.settle", -1.0), ("time.settle", 101.0), ("time.revolutions", 0.0), ("time.dt", 0.0),
    ("time.dt", 1e-3), ("time.steps_per_contact", 5.0), ("time.steady_start_rev", -1.0),
    ("time.steady_start_rev", 5.0), ("time.steady_end_rev", 6.0), ("time.steady_end_rev", 1.0),
    ("time.sample_interval", 0.0), ("time.frame_interval", 0.0),
    ("run.device", "gpu"), ("run.device", "cuda:x"), ("run.precision", "float16"), ("run.seed", -1),
    ("run.seed", 1.5), ("run.threads", 3), ("run.threads", -1),
]
NUMERIC = [f"{s}.{k}" for s, keys in {
    "mill": ["radius", "length", "speed_percent_critical", "speed_rpm", "gravity"],
    "liner": ["count", "height", "top_width", "bottom_width", "face_angle"],
    "media": ["diameter", "density", "filling_percent", "count"],
    "materials.ball_ball": ["kn", "ks", "restitution", "friction", "clip_normal"],
    "materials.ball_liner": ["kn", "ks", "restitution", "friction", "clip_normal"],
    "domain": ["slab_thickness"],
    "time": ["settle", "revolutions", "dt", "steps_per_contact", "steady_start_rev", "steady_end_rev",
             "sample_interval", "frame_interval"],
    "run": ["seed", "threads"],
}.items() for k in keys]


@pytest.mark.parametrize("dotted,value", BAD + [(n, "abc") for n in NUMERIC], ids=str)
def test_bad_field_names_itself(dotted, value):
    base = default_scene()
    if dotted in ("liner.height", "liner.top_width", "liner.bottom_width", "liner.face_angle"):
        base = _set(base, "liner.profile", "custom")  # a named profile refills them from its table
    s = _set(base, dotted, value)
    with pytest.raises(SceneError) as e:
        s.validate()
    assert dotted in str(e.value)


def test_every_field_is_covered():
    covered = {d for d, _ in BAD} | set(NUMERIC)
    scene = default_scene().to_dict()
    fields = {"liner.polyline", "liner.polyline_csv", "media.sizes", "mill.speed_rpm", "media.count",
              "time.dt", "time.steady_end_rev", "domain.slab_thickness"}
    for sec, table in scene.items():
        for k, v in table.items():
            if isinstance(v, dict):
                fields |= {f"{sec}.{k}.{kk}" for kk in v}
            else:
                fields.add(f"{sec}.{k}")
    assert fields <= covered, fields - covered


def test_message_format():
    with pytest.raises(SceneError) as e:
        _set(default_scene(), "mill.radius", -1.0).validate()
    assert str(e.value) == "mill.radius = -1.0: must be in (0.01, 20] m"
    with pytest.raises(SceneError, match=r"mill.radius = 'abc': must be a number in \(0.01, 20\] m"):
        _set(default_scene(), "mill.radius", "abc").validate()


def test_cross_field_checks():
    s = default_scene()
    with pytest.raises(SceneError, match="mill.speed_percent_critical"):
        _set(s, "mill.speed_percent_critical", None).validate()
    with pytest.raises(SceneError, match="media.filling_percent"):
        _set(s, "media.filling_percent", None).validate()
    assert _set(_set(s, "media.filling_percent", None), "media.count", 100).validate()
    slab = _set(s, "domain.dimension", "slab")
    with pytest.raises(SceneError, match=r"domain.slab_thickness.*minimum image"):
        _set(slab, "domain.slab_thickness", 0.07).validate()
    assert _set(slab, "domain.slab_thickness", 0.075).validate()
    with pytest.raises(SceneError, match="domain.slab_thickness"):
        _set(slab, "domain.slab_thickness", 0.5).validate()  # longer than the mill
    with pytest.raises(SceneError, match="liner.count"):
        _set(s, "liner.count", 40).validate()  # 33 mm lifters overlap at 40 on a 0.2 m shell
    with pytest.raises(SceneError, match="liner.height"):
        Scene(liner=Liner(profile="custom", height=0.15)).validate()
    with pytest.raises(SceneError, match="liner.polyline"):
        _set(s, "liner.kind", "polyline").validate()
    with pytest.raises(SceneError, match="liner.polyline_csv"):
        Scene(liner=Liner(kind="polyline", polyline_csv="/nonexistent/liner.csv")).validate()
    with pytest.raises(SceneError, match="mill.length"):
        _set(_set(s, "domain.dimension", "3d"), "mill.length", 0.02).validate()
    assert _set(s, "materials.ball_ball.friction", float("inf")).validate()
    assert _set(s, "liner.kind", "plain").validate()


def test_dt_above_tc_over_10_refused():
    m = _mass(0.03)
    tc = min(_tc(4e5, m / 2, 0.4), _tc(4e5, m, 0.5))
    assert _set(default_scene(), "time.dt", 0.99 * tc / 10).validate()
    with pytest.raises(SceneError) as e:
        _set(default_scene(), "time.dt", 1.01 * tc / 10).validate()
    msg = str(e.value)
    assert "time.dt" in msg and f"{tc:.4g}" in msg and f"{tc / 10:.4g}" in msg
    # stiffer wall: the ball-liner pair now sets t_c
    stiff = _set(default_scene(), "materials.ball_liner.kn", 4e7)
    tc2 = min(_tc(4e5, m / 2, 0.4), _tc(4e7, m, 0.5))
    assert tc2 < tc and stiff.contact_time() == pytest.approx(tc2, rel=1e-12)
    with pytest.raises(SceneError, match="time.dt"):
        _set(stiff, "time.dt", 1.01 * tc2 / 10).validate()


# ----------------------------------------------------------------------------- CSV polylines
def test_csv_polyline(tmp_path):
    f = tmp_path / "liner.csv"
    f.write_text("x,y\n-0.2,-0.2\n0.2,-0.2\n\n0.2,0.2\n-0.2,0.2\n-0.2,-0.2\n")
    s = Scene(liner=Liner(kind="polyline", polyline_csv=str(f))).validate()
    g = s.geometry()
    assert g.shell_radius is None and g.segments.shape == (4, 2, 2) and len(g.points) == 0
    assert g.inner_radius == pytest.approx(0.2) and g.outer_radius == pytest.approx(0.2 * math.sqrt(2))
    np.testing.assert_allclose(g.polygons[0], [[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]])


@pytest.mark.parametrize("text,match", [
    ("x,y,z\n0,0,0\n1,1,1\n2,2,2\n", "columns"),
    ("x,y\n-0.2,-0.2\n0.2,abc\n0.2,0.2\n", "not numeric"),
    ("x,y\n-0.2,-0.2\n0.2,-0.2\n", "at least 3"),
    ("", "at least 3"),
    ("-0.2,-0.2\n0.2,-0.2\n0.3,0.1,5\n", "columns"),
])
def test_csv_polyline_errors(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(SceneError, match=match) as e:
        Scene(liner=Liner(kind="polyline", polyline_csv=str(f))).validate()
    assert "liner.polyline_csv" in str(e.value)
