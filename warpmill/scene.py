"""The scene: everything a warpmill run simulates (SPEC section 1), its validation and TOML form.

All quantities are SI (m, s, kg, N, rad) unless a field says otherwise (rpm, %, degrees).
The mill frame: axis = z, x right, y up; the cross-section is the x-y plane, seen from +z
(the feed end) looking along -z.  ``default_scene()`` is the reference mill of the study.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

from . import physics
from .geometry import LinerGeometry, build_liner
from .scene_rules import (  # noqa: F401  (SceneError, flatten and read_toml are re-exported)
    PAIR_RULES, SCHEMA, SceneError, coerce_table, emit_table, flatten, fmt_g, get_field, parse_value, read_toml,
)


PROFILES = {  # name: (height, top_width, bottom_width, face_angle) [m, m, m, deg]  (SPEC table)
    "45": (0.015, 0.003, 0.033, 45.0),
    "75": (0.015, 0.003, 0.020, 75.0),
    "90": (0.015, 0.020, 0.020, 90.0),
}


@dataclass
class Mill:
    """Shell and drive.

    radius (0.01, 20] m; length (0, 100] m; direction "cw" | "ccw" (seen from +z);
    speed_percent_critical [0, 400] % of N_c, or speed_rpm [0, 1e4] rpm (0 = a still mill); the percent value is
    used only when speed_rpm is None (setting speed_rpm clears it; a scene file must not set both);
    gravity [0, 100] m/s^2, along -y; N_c = 60/(2 pi) sqrt(gravity / (R - r)) depends on it
    (42.3 / sqrt(D - d) at 9.81; none at 0, where a run needs speed_rpm: see warpmill.plan).
    """

    radius: float = 0.2
    length: float = 0.4
    direction: str = "cw"
    speed_percent_critical: float | None = 75.0
    speed_rpm: float | None = None
    gravity: float = 9.81

    def __post_init__(self):
        if self.speed_rpm is not None:  # rpm wins; the percent (default) is then unused
            self.speed_percent_critical = None


@dataclass
class PairMaterial:
    """Linear spring-dashpot-slider of one contact pair: kn [1, 1e12] N/m, ks [0, 1e12] N/m,
    restitution (0, 1], friction [0, 1e6] or inf (inf = no sliding); clip_normal: clip the
    normal force at zero (no attraction at the end of a damped contact; restitution is
    then a little above e)."""

    kn: float
    ks: float
    restitution: float
    friction: float
    clip_normal: bool = False


@dataclass
class Materials:
    """Contact pairs; defaults are Table 1 of the study."""

    ball_ball: PairMaterial = field(default_factory=lambda: PairMaterial(4e5, 3e5, 0.4, 0.4))
    ball_liner: PairMaterial = field(default_factory=lambda: PairMaterial(4e5, 3e5, 0.5, 0.5))


@dataclass
class Liner:
    """The liner: "lifters" (count lifters on a circular shell), "plain" (shell only) or "polyline".

    profile "45" | "75" | "90" | "custom"; a named profile fixes height, top_width, bottom_width
    and face_angle from ``PROFILES`` (the fields are refilled from the table; a scene file or
    ``--set`` that gives one of them another value is refused); "custom" uses them:
    height (0, R/2] m, top_width >= 0 m, bottom_width > 0 m, face_angle (0, 180) deg (leading face
    against the shell; the trailing face follows, see warpmill.geometry). count [1, 200].
    polyline_csv: CSV of x,y points [m] in the mill frame (closed, optional header line), or
    polyline: the points inline; exactly one of the two for kind "polyline".
    """

    kind: str = "lifters"
    profile: str = "45"
    count: int = 12
    height: float = 0.015
    top_width: float = 0.003
    bottom_width: float = 0.033
    face_angle: float = 45.0
    polyline_csv: str | None = None
    polyline: list | None = None

    def __post_init__(self):
        if isinstance(self.profile, str) and self.profile in PROFILES:
            self.height, self.top_width, self.bottom_width, self.face_angle = PROFILES[self.profile]

    def dimensions(self) -> tuple[float, float, float, float]:
        """(height, top_width, bottom_width, face_angle) that the geometry uses."""
        if isinstance(self.profile, str) and self.profile in PROFILES:
            return PROFILES[self.profile]
        return (self.height, self.top_width, self.bottom_width, self.face_angle)


@dataclass
class Media:
    """Grinding balls: diameter (0, mill radius) m, or sizes = [[diameter, number_fraction], ...]
    (fractions > 0 summing to 1); density (0, 1e5] kg/m^3; filling_percent (0, 60] % of the mill
    volume (bulk, voids included); count [1, 1e7] balls, which overrides filling_percent."""

    diameter: float = 0.03
    sizes: list | None = None
    density: float = 7800.0
    filling_percent: float | None = 30.0
    count: int | None = None


@dataclass
class Domain:
    """dimension "2d" | "slab" | "3d"; slab_thickness [m] of the periodic slab (default 3 x the
    largest ball diameter, at least 2.5 x for the periodic minimum image, at most the mill length)."""

    dimension: str = "2d"
    slab_thickness: float | None = None


@dataclass
class Time:
    """settle [0, 100] s before the drive starts; revolutions (0, 1e4]; dt [s] (None = automatic
    t_c / steps_per_contact, steps_per_contact [10, 1e4]; a given dt must be <= t_c / 10);
    steady state from steady_start_rev to steady_end_rev (None = revolutions), 0 <= start < end;
    sample_interval (0, 1e3] s of the time series; frame_interval (0, 1e3] s of saved frames;
    integrator "verlet" (default: velocity Verlet with on-step contact velocities) |
    "symplectic_euler" (first order; see kernels/integrate.py); force_dt: run a dt above t_c/10
    anyway, watched by the energy and speed guards (warpmill/guards.py)."""

    settle: float = 0.5
    revolutions: float = 5.0
    dt: float | None = None
    steps_per_contact: float = 40.0
    steady_start_rev: float = 2.0
    steady_end_rev: float | None = None
    sample_interval: float = 0.002
    frame_interval: float = 0.02
    integrator: str = "verlet"
    force_dt: bool = False


@dataclass
class Run:
    """device "cpu" | "cuda" | "cuda:N"; precision "float32" | "float64"; seed >= 0;
    threads 0 (auto), 1 or 2; events: record every collision event (first touch to
    separation) for the impact energy spectra (compiled in only when true)."""

    device: str = "cpu"
    precision: str = "float32"
    seed: int = 0
    threads: int = 0
    events: bool = False


_SECTIONS = ("mill", "liner", "media", "materials", "domain", "time", "run")
_TYPES = {"mill": Mill, "liner": Liner, "media": Media, "materials": Materials,
          "domain": Domain, "time": Time, "run": Run}
_DIMS = ("height", "top_width", "bottom_width", "face_angle")


# ----------------------------------------------------------------------------- the scene
@dataclass
class Scene:
    """A whole mill run; see the section dataclasses for fields, units and ranges.

    Example::

        >>> import warpmill
        >>> scene = warpmill.Scene()                 # every field at its default: the reference mill
        >>> scene == warpmill.default_scene()
        True
        >>> scene.mill.speed_percent_critical = 90   # the sections are dataclasses; validate() checks them
        >>> scene.media.diameter = 0.02
        >>> round(scene.validate().percent_critical()), scene.time_step() < scene.contact_time() / 10
        (90, True)
        >>> scene.with_overrides(["domain.dimension=3d"]).domain.dimension    # a changed, validated copy
        '3d'
        >>> print(scene.to_toml().splitlines()[2])   # its scene file: warpmill.load_scene(path) reads it
        [mill]
    """

    mill: Mill = field(default_factory=Mill)
    liner: Liner = field(default_factory=Liner)
    media: Media = field(default_factory=Media)
    materials: Materials = field(default_factory=Materials)
    domain: Domain = field(default_factory=Domain)
    time: Time = field(default_factory=Time)
    run: Run = field(default_factory=Run)

    # ---- derived quantities
    def ball_diameters(self) -> tuple[list[float], list[float]]:
        """(diameters [m], number fractions); mono-size: ([d], [1.0])."""
        if self.media.sizes is not None:
            rows = [list(r) for r in self.media.sizes]
            return [float(r[0]) for r in rows], [float(r[1]) for r in rows]
        return [float(self.media.diameter)], [1.0]

    def max_diameter(self) -> float:
        return max(self.ball_diameters()[0])

    def min_diameter(self) -> float:
        return min(self.ball_diameters()[0])

    def critical_speed_rpm(self) -> float:
        """N_c = 60/(2 pi) sqrt(g / (R - r)) rpm, R = mill.radius, r the largest ball's radius,
        g = mill.gravity (= 42.3 / sqrt(D - d) at g = 9.81; 0 without gravity)."""
        return physics.critical_speed_rpm(2.0 * self.mill.radius, self.max_diameter(), self.mill.gravity)

    def speed_rpm(self) -> float:
        """Mill speed [rpm]: mill.speed_rpm, else mill.speed_percent_critical of N_c."""
        if self.mill.speed_rpm is not None:
            return float(self.mill.speed_rpm)
        return self.mill.speed_percent_critical / 100.0 * self.critical_speed_rpm()

    def percent_critical(self) -> float:
        """Speed in % of N_c (at mill.gravity = 0, where N_c = 0: inf for a turning mill, 0 for a still one)."""
        nc, rpm = self.critical_speed_rpm(), self.speed_rpm()
        if nc == 0.0:
            return math.inf if rpm > 0 else 0.0
        return 100.0 * rpm / nc

    def omega(self) -> float:
        """Signed angular velocity of the mill about +z [rad/s]; "cw" is negative."""
        w = physics.rpm_to_rad_s(self.speed_rpm())
        return -w if self.mill.direction == "cw" else w

    def revolution_period(self) -> float:
        """One revolution [s]; a still mill counts "revolutions" in periods at critical speed,
        2 pi sqrt((R - r) / g) (inf for a still mill without gravity: see warpmill.plan)."""
        rpm = self.speed_rpm()
        if rpm > 0:
            return 60.0 / rpm
        nc = self.critical_speed_rpm()
        return 60.0 / nc if nc > 0 else math.inf

    def slab_thickness(self) -> float:
        t = self.domain.slab_thickness
        return 3.0 * self.max_diameter() if t is None else float(t)

    def steady_window(self) -> tuple[float, float]:
        """(start, end) of the steady state, in revolutions."""
        end = self.time.steady_end_rev
        return float(self.time.steady_start_rev), float(self.time.revolutions if end is None else end)

    def contact_time(self) -> float:
        """Smallest head-on contact duration t_c over the pairs [s], for the smallest ball:
        ball-ball with m* = m/2, ball-liner with m* = m, each with its own k_n and e."""
        m = physics.sphere_mass(self.min_diameter(), self.media.density)
        bb, bl = self.materials.ball_ball, self.materials.ball_liner
        return min(physics.contact_time(bb.kn, m / 2.0, bb.restitution),
                   physics.contact_time(bl.kn, m, bl.restitution))

    def time_step(self) -> float:
        if self.time.dt is not None:
            return float(self.time.dt)
        return self.contact_time() / self.time.steps_per_contact

    def geometry(self) -> LinerGeometry:
        """The liner geometry (warpmill.geometry.LinerGeometry)."""
        return build_liner(self)

    # ---- validation
    def validate(self) -> "Scene":
        """Raise SceneError for the first bad field; return self. Reads a polyline CSV, writes nothing."""
        for sec in _SECTIONS:
            if not isinstance(getattr(self, sec), _TYPES[sec]):
                raise SceneError(f"{sec} = {getattr(self, sec)!r}: must be a {_TYPES[sec].__name__}")
        for pair in ("ball_ball", "ball_liner"):
            if not isinstance(getattr(self.materials, pair), PairMaterial):
                raise SceneError(f"materials.{pair}: must be a PairMaterial")
        for sec, rules in SCHEMA.items():
            obj = get_field(self, sec)
            for key, rule in rules.items():
                rule.check(f"{sec}.{key}", getattr(obj, key))
        m, ln, me, tm = self.mill, self.liner, self.media, self.time
        if m.speed_percent_critical is None and m.speed_rpm is None:
            raise SceneError("mill.speed_percent_critical = None: set mill.speed_percent_critical or mill.speed_rpm")
        if not me.diameter < m.radius:
            raise SceneError(f"media.diameter = {me.diameter!r}: must be in (0, {fmt_g(m.radius)}) m (below the mill radius)")
        if me.sizes is not None:
            for i, (d, f) in enumerate(me.sizes):
                if not 0 < d < m.radius:
                    raise SceneError(f"media.sizes[{i}] diameter = {d!r}: must be in (0, {fmt_g(m.radius)}) m")
                if not f > 0:
                    raise SceneError(f"media.sizes[{i}] fraction = {f!r}: must be > 0")
            total = sum(float(r[1]) for r in me.sizes)
            if abs(total - 1.0) > 1e-6:
                raise SceneError(f"media.sizes fractions sum to {total!r}: must sum to 1 (within 1e-6)")
        if me.filling_percent is None and me.count is None:
            raise SceneError("media.filling_percent = None: set media.filling_percent or media.count")
        if ln.kind == "lifters":
            h = ln.dimensions()[0]
            if h > 0.5 * m.radius:
                raise SceneError(f"liner.height = {h!r}: must be in (0, {fmt_g(0.5 * m.radius)}] m (half the mill radius)")
        if ln.kind == "polyline" and (ln.polyline is None) == (ln.polyline_csv is None):
            raise SceneError(f"liner.polyline = {ln.polyline!r}: for liner.kind = 'polyline' set exactly one "
                             "of liner.polyline and liner.polyline_csv")
        if ln.kind != "plain":
            self.geometry()  # lifter polygon / polyline checks (overlap, simple, contains the axis)
        if self.domain.dimension == "slab":
            th, dmax = self.slab_thickness(), self.max_diameter()
            if not 2.5 * dmax <= th <= m.length:
                raise SceneError(f"domain.slab_thickness = {th!r}: must be in [{fmt_g(2.5 * dmax)}, {fmt_g(m.length)}] m: "
                                 "at least 2.5 x the largest ball diameter (the periodic minimum image needs it) "
                                 "and at most mill.length")
        if self.domain.dimension == "3d" and not m.length > self.max_diameter():
            raise SceneError(f"mill.length = {m.length!r}: must exceed the largest ball diameter for a 3d mill")
        start, end = self.steady_window()
        if not 0 <= start < end <= tm.revolutions:
            raise SceneError(f"time.steady_start_rev = {start!r}, time.steady_end_rev = {end!r}: "
                             f"need 0 <= start < end <= time.revolutions = {tm.revolutions!r}")
        if tm.dt is not None:
            tc = self.contact_time()
            if tm.dt > tc / 10.0 and not tm.force_dt:
                raise SceneError(f"time.dt = {tm.dt!r}: too large; the shortest contact lasts t_c = {tc:.4g} s, "
                                 f"the largest allowed step is t_c/10 = {tc / 10.0:.4g} s (leave time.dt unset for "
                                 f"t_c/steps_per_contact, or set time.force_dt = true to run it watched)")
        return self

    # ---- dict / TOML
    def to_dict(self) -> dict:
        """Nested plain dict (None values omitted; the unused speed field is left out)."""
        out = {}
        for sec in _SECTIONS:
            if sec == "materials":
                out[sec] = {p: asdict(getattr(self.materials, p)) for p in ("ball_ball", "ball_liner")}
                continue
            d = asdict(getattr(self, sec))
            if sec == "mill" and d["speed_rpm"] is not None:
                d["speed_percent_critical"] = None
            if sec == "liner":
                d.update(zip(_DIMS, self.liner.dimensions()))
                if d["polyline"] is not None:
                    d["polyline"] = [[float(x) for x in r] for r in d["polyline"]]
                if d["polyline_csv"] is not None:
                    d["polyline_csv"] = str(d["polyline_csv"])
            if sec == "media" and d["sizes"] is not None:
                d["sizes"] = [[float(x) for x in r] for r in d["sizes"]]
            out[sec] = {k: v for k, v in d.items() if v is not None}
        return out

    @classmethod
    def from_dict(cls, d: Mapping) -> "Scene":
        """Build and validate a scene from a nested dict (missing keys take defaults)."""
        if not isinstance(d, Mapping):
            raise SceneError(f"scene = {d!r}: must be a table of sections")
        parts = {}
        for sec, val in d.items():
            if sec not in _SECTIONS:
                raise SceneError(f"{sec}: unknown section; allowed sections: {', '.join(_SECTIONS)}")
            if sec == "materials":
                if not isinstance(val, Mapping):
                    raise SceneError(f"materials = {val!r}: must be a table with ball_ball, ball_liner")
                mats = {}
                for pair, pv in val.items():
                    if pair not in ("ball_ball", "ball_liner"):
                        raise SceneError(f"materials.{pair}: unknown section; allowed: ball_ball, ball_liner")
                    base = asdict(getattr(Materials(), pair))
                    base.update(coerce_table(f"materials.{pair}", pv, PAIR_RULES))
                    mats[pair] = PairMaterial(**base)
                parts[sec] = Materials(**mats)
                continue
            kw = coerce_table(sec, val, SCHEMA[sec])
            if sec == "mill" and kw.get("speed_rpm") is not None:
                if kw.get("speed_percent_critical") is not None:
                    raise SceneError(f"mill.speed_rpm = {kw['speed_rpm']!r}: set only one of mill.speed_rpm "
                                     "and mill.speed_percent_critical")
                kw["speed_percent_critical"] = None
            if sec == "media" and kw.get("count") is not None:
                kw.setdefault("filling_percent", None)  # count overrides the filling default
            if sec == "liner":
                _check_profile_dims(kw)
            parts[sec] = _TYPES[sec](**kw)
        return cls(**parts).validate()

    @classmethod
    def from_toml(cls, path) -> "Scene":
        """Load and validate a scene file; a relative liner.polyline_csv is relative to the file."""
        p = Path(path)
        data = read_toml(p, "scene")
        liner = data.get("liner")
        if isinstance(liner, dict) and isinstance(liner.get("polyline_csv"), str):
            csv = Path(liner["polyline_csv"])
            if not csv.is_absolute():
                liner["polyline_csv"] = str(p.parent / csv)
        try:
            return cls.from_dict(data)
        except SceneError as e:
            raise SceneError(f"{p}: {e}") from None

    def to_toml(self) -> str:
        lines = ["# warpmill scene (SI units: m, s, kg, N; speeds in rpm or % of critical)"]
        emit_table(self.to_dict(), "", lines)
        return "\n".join(lines).rstrip() + "\n"

    def with_overrides(self, overrides) -> "Scene":
        """New validated scene with "section.key=value" settings applied (value parsed as TOML,
        else taken as a string; "none" unsets an optional field)."""
        d, touched = self.to_dict(), set()
        for item in [overrides] if isinstance(overrides, str) else overrides:
            path, eq, raw = str(item).partition("=")
            path, raw = path.strip(), raw.strip()
            parts = path.split(".")
            sec, key = ".".join(parts[:-1]), parts[-1]
            if not eq or sec not in SCHEMA or key not in SCHEMA[sec]:
                allowed = ", ".join(f"{s}.{k}" for s in SCHEMA for k in SCHEMA[s])
                raise SceneError(f"{path or item!r}: unknown setting (use section.key=value); allowed: {allowed}")
            value = parse_value(raw, SCHEMA[sec][key])
            table = d
            for part in parts[:-1]:
                table = table.setdefault(part, {})
            table[key] = value
            touched.add(path)
            other = {"speed_rpm": "speed_percent_critical", "speed_percent_critical": "speed_rpm"}.get(key)
            if sec == "mill" and other and value is not None and f"mill.{other}" not in touched:
                table.pop(other, None)
        liner = d.get("liner", {})
        if liner.get("profile") in PROFILES:
            bad = [k for k in _DIMS if f"liner.{k}" in touched]
            if bad:
                raise SceneError(f"liner.{bad[0]} = {liner[bad[0]]!r}: liner.profile = {liner['profile']!r} fixes the "
                                 "lifter dimensions; add liner.profile=custom to set them")
            if "liner.profile" in touched:
                for k in _DIMS:
                    liner.pop(k, None)
        return Scene.from_dict(d)


def _check_profile_dims(kw: dict) -> None:
    """A named liner.profile fixes the lifter dimensions: a table that also gives one of them with
    another value is refused (the profile would silently win), as ``--set`` refuses it."""
    profile = kw.get("profile", Liner.profile)
    if not (isinstance(profile, str) and profile in PROFILES):
        return
    for k, ref in zip(_DIMS, PROFILES[profile]):
        if k not in kw:
            continue
        v = kw[k]
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isclose(v, ref, rel_tol=1e-9)):
            given = "" if "profile" in kw else " (the default)"
            raise SceneError(f"liner.{k} = {v!r}: liner.profile = {profile!r}{given} fixes the lifter dimensions "
                             f"(liner.{k} = {ref:g}); set liner.profile = \"custom\" to use liner.{k}, or leave "
                             f"liner.{k} out")


def default_scene() -> Scene:
    """The reference mill: D = 0.4 m, 12 lifters of 45 deg, 30 mm balls, J = 30 %, 75 % critical,
    Table-1 materials, 2d."""
    return Scene()


__all__ = ["SceneError", "Mill", "PairMaterial", "Materials", "Liner", "Media", "Domain", "Time",
           "Run", "Scene", "PROFILES", "default_scene"]
