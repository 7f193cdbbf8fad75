"""How scene fields are checked and written: the rule of every field (type, range,
choices), the schema of all sections, and the TOML text helpers (reading a file,
writing a value, parsing a ``--set`` value, flattening to dotted keys).

``warpmill.scene`` uses these; other modules (the sweep) import them from here.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import re
from collections.abc import Mapping
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib


class SceneError(ValueError):
    """A bad scene; the message names the field as a dotted path, its value and the allowed range."""


# ----------------------------------------------------------------------------- field rules
def fmt_g(x):
    return f"{x:g}"


def _is_num(v, integer=False):
    return isinstance(v, numbers.Integral if integer else numbers.Real) and not isinstance(v, bool)


class _Rule:
    """How one field is checked: kind "float" | "int" (range lo..hi, bounds "[]", "(]", ...),
    "str" (one of options), "bool", "device", "path" (file path or None) or "pairs" (list of 2-lists)."""

    def __init__(self, kind, lo=0, hi=0, bounds="[]", unit="", optional=False, inf_ok=False, options=()):
        self.kind, self.lo, self.hi, self.bounds, self.unit = kind, lo, hi, bounds, unit
        self.optional, self.inf_ok, self.options = optional, inf_ok, options

    def range(self):
        s = f"{self.bounds[0]}{fmt_g(self.lo)}, {fmt_g(self.hi)}{self.bounds[1]}"
        return s + (" or inf" if self.inf_ok else "") + (f" {self.unit}" if self.unit else "")

    def coerce(self, v):  # TOML / dict values to the field's Python type
        if self.kind == "int" and isinstance(v, float) and v.is_integer():
            return int(v)
        if self.kind == "float" and _is_num(v, integer=True):
            return float(v)
        if self.kind == "str" and _is_num(v, integer=True) and str(v) in self.options:
            return str(v)  # profile = 45
        return v

    def check(self, path, v):
        k = self.kind
        if v is None and (self.optional or k in ("path", "pairs")):
            return
        bad = f"{path} = {v!r}: must be "
        if k in ("float", "int"):
            if not _is_num(v, integer=k == "int"):
                raise SceneError(bad + f"{'an integer' if k == 'int' else 'a number'} in {self.range()}")
            if self.inf_ok and v == math.inf:
                return
            lo_ok = v > self.lo if self.bounds[0] == "(" else v >= self.lo
            hi_ok = v < self.hi if self.bounds[1] == ")" else v <= self.hi
            if not (lo_ok and hi_ok):
                raise SceneError(bad + f"in {self.range()}")
        elif k == "bool" and not isinstance(v, bool):
            raise SceneError(bad + "true or false")
        elif k == "str" and (not isinstance(v, str) or v not in self.options):
            raise SceneError(bad + f"one of {', '.join(map(repr, self.options))}")
        elif k == "device" and (not isinstance(v, str) or not re.fullmatch(r"cpu|cuda(:\d+)?", v)):
            raise SceneError(bad + "'cpu', 'cuda' or 'cuda:N'")
        elif k == "path" and (not isinstance(v, (str, os.PathLike)) or not str(v)):
            raise SceneError(bad + "a file path (string) or unset")
        elif k == "pairs":
            try:
                rows = [list(r) for r in v]
                ok = rows and all(len(r) == 2 and all(_is_num(x) and math.isfinite(x) for x in r) for r in rows)
            except TypeError:
                ok = False
            if not ok:
                raise SceneError(bad + f"a non-empty list of [{self.unit}] pairs of numbers")


def _num(lo, hi, bounds="[]", unit="", **kw):
    return _Rule("float", lo, hi, bounds, unit, **kw)


def _int(lo, hi, **kw):
    return _Rule("int", lo, hi, **kw)


def _choice(*options):
    return _Rule("str", options=options)


PAIR_RULES = {"kn": _num(1, 1e12, unit="N/m"), "ks": _num(0, 1e12, unit="N/m"),
         "restitution": _num(0, 1, "(]"), "friction": _num(0, 1e6, inf_ok=True),
         "clip_normal": _Rule("bool")}
SCHEMA = {
    "mill": {"radius": _num(0.01, 20, "(]", "m"), "length": _num(0, 100, "(]", "m"),
             "direction": _choice("cw", "ccw"),
             "speed_percent_critical": _num(0, 400, "[]", "% of critical", optional=True),
             "speed_rpm": _num(0, 1e4, "[]", "rpm", optional=True), "gravity": _num(0, 100, unit="m/s^2")},
    "liner": {"kind": _choice("lifters", "plain", "polyline"), "profile": _choice("45", "75", "90", "custom"),
              "count": _int(1, 200), "height": _num(0, 20, "(]", "m"), "top_width": _num(0, 40, unit="m"),
              "bottom_width": _num(0, 40, "(]", "m"), "face_angle": _num(0, 180, "()", "deg"),
              "polyline_csv": _Rule("path"), "polyline": _Rule("pairs", unit="x, y")},
    "media": {"diameter": _num(0, 20, "(]", "m"), "sizes": _Rule("pairs", unit="diameter, number_fraction"),
              "density": _num(0, 1e5, "(]", "kg/m^3"), "filling_percent": _num(0, 60, "(]", "%", optional=True),
              "count": _int(1, 10_000_000, optional=True)},
    "materials.ball_ball": PAIR_RULES,
    "materials.ball_liner": PAIR_RULES,
    "domain": {"dimension": _choice("2d", "slab", "3d"), "slab_thickness": _num(0, 100, "(]", "m", optional=True)},
    "time": {"settle": _num(0, 100, unit="s"), "revolutions": _num(0, 1e4, "(]"),
             "dt": _num(0, 1, "(]", "s", optional=True), "steps_per_contact": _num(10, 1e4),
             "steady_start_rev": _num(0, 1e4), "steady_end_rev": _num(0, 1e4, "(]", optional=True),
             "sample_interval": _num(0, 1e3, "(]", "s"), "frame_interval": _num(0, 1e3, "(]", "s"),
             "integrator": _choice("verlet", "symplectic_euler"), "force_dt": _Rule("bool")},
    "run": {"device": _Rule("device"), "precision": _choice("float32", "float64"),
            "seed": _int(0, 2**63 - 1), "threads": _int(0, 2), "events": _Rule("bool")},
}

def get_field(obj, dotted):
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def coerce_table(sec, val, rules):
    if not isinstance(val, Mapping):
        raise SceneError(f"{sec} = {val!r}: must be a table of settings")
    out = {}
    for k, v in val.items():
        if k not in rules:
            raise SceneError(f"{sec}.{k}: unknown key; allowed keys: {', '.join(rules)}")
        out[k] = rules[k].coerce(v)
    return out


def parse_value(raw, rule):
    if raw.lower() in ("none", "null"):
        return None
    try:
        v = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw
    if rule.kind in ("str", "device", "path") and not isinstance(v, str):
        return raw
    return v


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, (str, os.PathLike)):
        return json.dumps(str(v), ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def emit_table(d, prefix, lines):
    scalars = [(k, v) for k, v in d.items() if not isinstance(v, Mapping)]
    tables = [(k, v) for k, v in d.items() if isinstance(v, Mapping)]
    if prefix and (scalars or not tables):
        lines.append(f"\n[{prefix}]")
    lines.extend(f"{k} = {toml_value(v)}" for k, v in scalars)
    for k, v in tables:
        emit_table(v, f"{prefix}.{k}" if prefix else k, lines)


def read_toml(path, what: str = "scene") -> dict:
    """Parse a TOML file; a missing, unreadable or malformed file is a SceneError naming it."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SceneError(f"{p}: {what} file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(f"{p}: cannot read the {what} file: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{p}: invalid TOML: {e}") from None


def flatten(d: Mapping, prefix: str = "") -> dict:
    """Nested dict -> {"a.b.c": value} (the dotted keys of --set and --grid)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out
