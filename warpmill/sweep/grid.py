"""Grid of a sweep: parsing axis values ("start:stop:step", comma lists, TOML arrays),
sweep TOML files, expanding a base scene times the axes and seeds, and run ids."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..scene import Scene, SceneError, default_scene
from ..scene_rules import SCHEMA, flatten, parse_value, read_toml, toml_value
from .common import MAX_POINTS

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib


def _rule(key):
    sec, _, name = key.rpartition(".")
    if sec not in SCHEMA or name not in SCHEMA[sec]:
        allowed = ", ".join(f"{s}.{k}" for s in SCHEMA for k in SCHEMA[s])
        raise SceneError(f"grid key {key!r}: unknown setting (use section.key); allowed: {allowed}")
    return SCHEMA[sec][name]


def _split_top(text):
    """Split at commas outside brackets and quotes."""
    out, depth, cur, quote = [], 0, [], None
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur))
    return [s.strip() for s in out]


def _as_number(s):
    try:
        v = tomllib.loads(f"v = {s.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return None
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def parse_range(key, spec):
    """Values of "start:stop:step" (inclusive; step defaults to 1), or None if spec is not a range."""
    parts = spec.split(":")
    if len(parts) not in (2, 3):
        return None
    nums = [_as_number(p) for p in parts]
    if any(n is None for n in nums):
        return None
    start, stop = nums[0], nums[1]
    step = nums[2] if len(nums) == 3 else 1
    if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(step)) or step <= 0 or stop < start:
        raise SceneError(f"grid {key}={spec}: a range is start:stop:step with start <= stop and step > 0")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > MAX_POINTS:
        raise SceneError(f"grid {key}={spec}: {n} values; at most {MAX_POINTS}")
    integer = all(isinstance(x, int) for x in (start, stop, step)) or _rule(key).kind == "int"
    vals = [start + i * step for i in range(n)]
    return [int(round(v)) for v in vals] if integer else [float(f"{v:.12g}") for v in vals]


def parse_values(key, spec):
    """Values of one axis from its command-line text: a range "start:stop:step", a comma
    list "45,75,90" (each item TOML, a bare word is a string) or a TOML array "[a, b]"."""
    rule = _rule(key)
    spec = str(spec).strip()
    if not spec:
        raise SceneError(f"grid {key}=: give values (a,b,c or start:stop:step)")
    rng = parse_range(key, spec)
    if rng is not None:
        return rng
    if spec.startswith("[") and rule.kind != "pairs":
        try:
            v = tomllib.loads(f"v = {spec}")["v"]
        except tomllib.TOMLDecodeError:
            v = None
        if isinstance(v, list):
            return v
    return [parse_value(item, rule) for item in _split_top(spec)]


def parse_grid_arg(text):
    """"key=values" (a --grid option) -> (key, [values])."""
    key, eq, spec = str(text).partition("=")
    key = key.strip()
    if not eq or not key:
        raise SceneError(f"--grid {text!r}: use --grid section.key=values (a,b,c or start:stop:step)")
    return key, parse_values(key, spec)


def _override(key, value):
    return f"{key}=none" if value is None else f"{key}={toml_value(value)}"


_flatten = flatten


def _base_scene(base) -> Scene:
    if base is None:
        return default_scene()
    if isinstance(base, Scene):
        return base.validate()
    if isinstance(base, Mapping):
        return Scene.from_dict(base)
    return Scene.from_toml(base)


def _axis_values(key, values):
    if isinstance(values, str):
        return parse_values(key, values)
    if isinstance(values, (list, tuple, range, np.ndarray)):
        vals = [v.item() if isinstance(v, np.generic) else v for v in values]
        rule = _rule(key)
        return [parse_value(v, rule) if isinstance(v, str) else v for v in vals]
    return [values]


def expand_grid(base=None, grid: Mapping | None = None, seeds: int | None = None) -> list[Scene]:
    """The scenes of a sweep: ``base`` (Scene, scene TOML path, nested dict or None = the
    reference mill) with every combination of ``grid`` (dotted key -> list of values, or a
    range/list string as on the command line), the last key varying fastest, and seeds
    innermost (``run.seed = 0 .. seeds-1``; None keeps the base seed).  Every point is
    validated first: a bad key or value raises SceneError naming it and its allowed range."""
    scene = _base_scene(base)
    axes = {}
    for key, values in (grid or {}).items():
        key = str(key).strip()
        vals = _axis_values(key, values)
        if not vals:
            raise SceneError(f"grid {key}: no values")
        for v in vals:
            try:
                scene.with_overrides([_override(key, v)])
            except SceneError as e:
                raise SceneError(f"grid {key}={v!r}: {e}") from None
        axes[key] = vals
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_POINTS:
            raise SceneError(f"seeds = {seeds!r}: must be an integer in [1, {MAX_POINTS}]")
        if "run.seed" in axes:
            raise SceneError("grid run.seed and seeds: give only one of them")
        axes["run.seed"] = list(range(seeds))
    n = math.prod(len(v) for v in axes.values())
    if n > MAX_POINTS:
        raise SceneError(f"grid: {n} points; at most {MAX_POINTS}")
    out = []
    for combo in itertools.product(*axes.values()):
        sets = [_override(k, v) for k, v in zip(axes, combo)]
        try:
            out.append(scene.with_overrides(sets) if sets else scene)
        except SceneError as e:
            point = ", ".join(f"{k}={v!r}" for k, v in zip(axes, combo))
            raise SceneError(f"grid point ({point}): {e}") from None
    return out


def load_sweep_file(path):
    """Read a sweep TOML file -> (base Scene, grid {key: values}, options {seeds, batch, retries}).

    Form::

        seeds = 3                 # optional; also batch, retries
        base = "scene.toml"       # optional base scene file (relative to this file) ...
        [base]                    # ... or a table of overrides (scene-file form), which may
        scene = "scene.toml"      #     name the base file with `scene`
        mill.length = 0.2
        [grid]
        "mill.speed_percent_critical" = "10:100:10"   # a range, or a list:
        liner.profile = ["45", "75", "90"]            # dotted keys nest; both forms work
    """
    p = Path(path)
    data = read_toml(p, "sweep")
    return _sweep_from_dict(data, p.parent, str(p))


def is_sweep_file(path) -> bool:
    """True for a TOML file with a [grid] or a base entry (a sweep file), not a scene file."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return "grid" in data or "base" in data


def _sweep_from_dict(data, root, where):
    allowed = ("base", "grid", "seeds", "batch", "retries")
    for k in data:
        if k not in allowed:
            raise SceneError(f"{where}: {k}: unknown entry of a sweep file; allowed: {', '.join(allowed)}")
    base_entry = data.get("base")
    scene_file, overrides = None, {}
    if isinstance(base_entry, str):
        scene_file = base_entry
    elif isinstance(base_entry, Mapping):
        overrides = dict(base_entry)
        scene_file = overrides.pop("scene", None)
        if scene_file is not None and not isinstance(scene_file, str):
            raise SceneError(f"{where}: base.scene = {scene_file!r}: must be a scene file path")
    elif base_entry is not None:
        raise SceneError(f"{where}: base = {base_entry!r}: must be a scene file path or a table of settings")
    try:
        if scene_file is not None:
            f = Path(scene_file)
            base = Scene.from_toml(f if f.is_absolute() else Path(root) / f)
        else:
            base = default_scene()
        if overrides:
            base = base.with_overrides([_override(k, v) for k, v in _flatten(overrides).items()])
        grid_tab = data.get("grid", {})
        if not isinstance(grid_tab, Mapping):
            raise SceneError(f"grid = {grid_tab!r}: must be a table of key = [values]")
        grid = {}
        for k, v in _flatten(grid_tab).items():
            _rule(k)
            grid[k] = v
    except SceneError as e:
        raise SceneError(f"{where}: {e}") from None
    opts = {}
    for k in ("seeds", "batch", "retries"):
        if k in data:
            v = data[k]
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "retries" else 1):
                raise SceneError(f"{where}: {k} = {v!r}: must be an integer >= {0 if k == 'retries' else 1}")
            opts[k] = v
    return base, grid, opts


# ----------------------------------------------------------------------------- ids
def canonical_toml(scene: Scene) -> str:
    return scene.to_toml()


def run_id(scene: Scene) -> str:
    """Stable id of a grid point: 16 hex digits of the SHA-256 of its canonical TOML."""
    return hashlib.sha256(canonical_toml(scene).encode("utf-8")).hexdigest()[:16]


def _grid_keys(scenes):
    """Dotted settings whose values differ between the scenes (run.seed excluded)."""
    flat = [_flatten(s.to_dict()) for s in scenes]
    keys = []
    for k in dict.fromkeys(k for f in flat for k in f):
        if k == "run.seed":
            continue
        vals = {json.dumps(f.get(k), sort_keys=True, default=str) for f in flat}
        if len(vals) > 1:
            keys.append(k)
    return keys
