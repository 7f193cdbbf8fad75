"""Impact and dissipated energy spectra of the collision events (SPEC §1, the study's Figure 7).

Pure numpy.  Input: the collision events of a run, as returned by
``warpmill.engine.Simulation.take_events()`` (a structured array) or as stored in a run file
(``warpmill.io.read_run(path)["events"]``, a dict of column arrays; the whole ``read_run``
dict is accepted too); the columns are those of ``warpmill.schema.EVENT_FIELDS``.  Fields used:
``kind`` (``warpmill.schema.KIND_NAMES``: ball-ball, ball-lifter, ball-shell, ball-endwall),
``world``, ``t0`` (first touch, s), ``t1`` (separation, s), ``e_imp``
(impact energy 1/2 m* v_n^2 at first touch, J), ``dn`` / ``dt`` (energy dissipated during the
event in the normal / tangential direction, J).

Definitions (all documented again in ``docs/spectra.md``)
--------------------------------------------------------
Window ``[t_a, t_b)`` of length T = t_b - t_a (s).  Every event k has an energy E_k (the
*classed* energy, J) and a weight w_k in [0, 1] (its share in the window):

* ``quantity="impact"``: E_k = e_imp; w_k = 1 when t_a <= t0 < t_b, else 0 (the impact
  happens at first touch, so this rule is exact).
* ``quantity="dissipated"`` (dn + dt), ``"dissipated_normal"`` (dn),
  ``"dissipated_tangential"`` (dt): E_k is the event's dissipation.  With
  ``clip_to_window=True`` (the default for these) w_k is the fraction of the event's duration
  [t0, t1] inside the window, |[t0, t1] ∩ [t_a, t_b)| / (t1 - t0) (a zero-duration event
  counts fully when t_a <= t0 < t_b): each event's dissipation is prorated as if it were
  spread evenly over its contact, so long-lasting contacts straddling the window edges
  (enduring contacts in the charge, balls resting on the lifters) give the window only
  their share.  Then Σ_i d_i = (dissipation of all contacts during the window) / T up to
  the proration approximation, and *exactly* for a window that covers the whole run
  (every t0 in [t_a, t_b) and every t1 <= t_b), i.e. the energy route to the power (SPEC §2).
  With ``clip_to_window=False`` the t0 rule of the impact spectrum is used (w_k = 0 or 1).

Classes: log-spaced edges e_0 < e_1 < ... < e_n (``energy_classes``; ``per_decade`` classes per
decade, aligned on whole decades so that spectra of different runs share classes), plus a
**bottom class** ``E < e_0`` that collects zero, negative and tiny energies (a frictionless
contact has dt = 0; an event closed in its first step may have e_imp > 0 but no dissipation)
and a **top class** ``E >= e_n`` (empty with the default edges, which cover the data).
So the spectrum arrays have n + 2 entries: index 0 is the bottom class, 1..n the regular
classes [e_{i-1}, e_i), n + 1 the top class (``result["regular"]`` is ``slice(1, -1)``).
Every selected event lands in exactly one class, so the sums over classes are the totals.

Per class i:

* ``f[i] = Σ_{k in i} w_k / T``  -- collision frequency (Hz);
* ``d[i] = Σ_{k in i} w_k E_k / T``  -- energy density, energy rate of the class (W);
* ``I[i] = d[i] / f[i]``  -- class energy: the (weighted) mean energy of the class's events,
  so that f_i · I_i = d_i (the study's d_i = f_i I_i) holds exactly rather than with a class
  centre; for an empty class I[i] is the geometric centre sqrt(e_{i-1} e_i) (0 for the
  bottom class, e_n for the top class), so f·I = 0 there;
* ``centre[i] = sqrt(e_{i-1} e_i)`` -- the geometric class centre (NaN for bottom / top);
* ``D[j] = Σ_{i<=j} d[i]`` -- cumulative energy density (W); D[-1] is the total power;
* ``counts[i]`` -- number of events with w_k > 0 in the class; ``weight[i] = Σ w_k``.

Groups of contact kinds (``GROUPS``): "ball-ball", "ball-liner" (lifters, shell and end walls
together, the study's "ball-lifter/shell"), "ball-lifter", "ball-shell", "ball-endwall", "all".

Worlds: ``world=None`` takes the events of every world together (rates add up); a batch of
different mills should be analysed one world at a time (``world=w``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ..schema import EVENT_FIELDS, KIND_BALL_BALL, KIND_BALL_ENDWALL, KIND_BALL_LIFTER, KIND_BALL_SHELL, KIND_NAMES

GROUPS: dict[str, tuple[int, ...]] = {
    "ball-ball": (KIND_BALL_BALL,),
    "ball-liner": (KIND_BALL_LIFTER, KIND_BALL_SHELL, KIND_BALL_ENDWALL),
    "ball-lifter": (KIND_BALL_LIFTER,),
    "ball-shell": (KIND_BALL_SHELL,),
    "ball-endwall": (KIND_BALL_ENDWALL,),
    "all": tuple(range(len(KIND_NAMES))),
}
"""Contact-kind groups: name -> event kinds (``warpmill.schema``)."""

QUANTITIES = ("impact", "dissipated", "dissipated_normal", "dissipated_tangential")
"""Energies a spectrum can class: impact energy e_imp, dissipation dn + dt, dn, dt."""

_FIELDS = tuple(name for name, *_ in EVENT_FIELDS if name not in ("i", "j"))
"""The event columns a spectrum reads: all but the partners."""
_FLOAT_FIELDS = tuple(name for name, typ, *_ in EVENT_FIELDS if typ == "f8")
"""Times and energies, read as float64."""


# ---------------------------------------------------------------------------- input
def _columns(events: Any) -> dict[str, np.ndarray]:
    """The event columns as 1-d numpy arrays (structured array, dict of columns, or a
    ``read_run`` dict with an "events" entry)."""
    if isinstance(events, Mapping) and "events" in events and "kind" not in events:
        events = events["events"]
    if isinstance(events, np.ndarray) and events.dtype.names is not None:
        names = events.dtype.names
        get = events.__getitem__
    elif isinstance(events, Mapping):
        names = tuple(events.keys())
        get = events.__getitem__
    else:
        raise TypeError("events: expected a structured numpy array or a dict of column arrays")
    missing = [f for f in _FIELDS if f not in names and f != "world"]
    if missing:
        raise ValueError(f"events: missing fields {missing}")
    n = len(np.asarray(get("kind")))
    cols = {f: np.asarray(get(f)).reshape(-1) for f in _FIELDS if f in names}
    cols.setdefault("world", np.zeros(n, dtype=np.int32))
    for f in _FLOAT_FIELDS:
        cols[f] = cols[f].astype(np.float64, copy=False)
    if any(len(c) != n for c in cols.values()):
        raise ValueError("events: columns of different lengths")
    return cols


def group_kinds(kinds: str | int | Iterable[int] | None) -> tuple[str, tuple[int, ...]]:
    """(label, kinds) for a group name, one kind, a sequence of kinds or None ("all")."""
    if kinds is None:
        return "all", GROUPS["all"]
    if isinstance(kinds, str):
        if kinds not in GROUPS:
            raise ValueError(f"unknown group {kinds!r}; expected one of {sorted(GROUPS)}")
        return kinds, GROUPS[kinds]
    ks = (int(kinds),) if np.isscalar(kinds) else tuple(int(k) for k in kinds)
    for name, g in GROUPS.items():
        if set(g) == set(ks):
            return name, g
    return "kinds " + ",".join(map(str, ks)), ks


def _energy(cols: Mapping[str, np.ndarray], quantity: str) -> np.ndarray:
    if quantity == "impact":
        return cols["e_imp"]
    if quantity == "dissipated":
        return cols["dn"] + cols["dt"]
    if quantity == "dissipated_normal":
        return cols["dn"]
    if quantity == "dissipated_tangential":
        return cols["dt"]
    raise ValueError(f"unknown quantity {quantity!r}; expected one of {QUANTITIES}")


def _select(cols, kinds, world) -> np.ndarray:
    m = np.isin(cols["kind"], kinds)
    if world is not None:
        m &= np.isin(cols["world"], np.atleast_1d(world))
    return m


def _window(cols, window) -> tuple[float, float]:
    if window is None:
        if len(cols["t0"]) == 0:
            raise ValueError("window=None needs events to infer it from; give window=(t_a, t_b)")
        return float(cols["t0"].min()), float(cols["t1"].max())
    t_a, t_b = (float(x) for x in window)
    if not t_b > t_a:
        raise ValueError(f"window: need t_a < t_b, got {window!r}")
    return t_a, t_b


def window_weights(t0: np.ndarray, t1: np.ndarray, window: tuple[float, float], clip: bool,
                   closed: bool = False) -> np.ndarray:
    """Share w_k in [0, 1] of each event in the window [t_a, t_b).

    ``clip=False``: 1 when t_a <= t0 < t_b, else 0.  ``clip=True``: the fraction of the
    event's duration [t0, t1] inside the window (zero-duration events: the t0 rule).
    ``closed=True`` makes the window [t_a, t_b] (used for ``window=None``, all events)."""
    t_a, t_b = window
    t0 = np.asarray(t0, dtype=np.float64)
    t1 = np.asarray(t1, dtype=np.float64)
    inside = (t0 >= t_a) & ((t0 <= t_b) if closed else (t0 < t_b))
    if not clip:
        return inside.astype(np.float64)
    dur = t1 - t0
    overlap = np.clip(np.minimum(t1, t_b) - np.maximum(t0, t_a), 0.0, None)
    pos = dur > 0
    w = np.where(pos, overlap / np.where(pos, dur, 1.0), inside.astype(np.float64))
    # events entirely inside: exactly 1 (no rounding of overlap / dur)
    w[pos & (t0 >= t_a) & (t1 <= t_b)] = 1.0
    return np.clip(w, 0.0, 1.0)


# ---------------------------------------------------------------------------- classes
def energy_classes(e_min: float, e_max: float, per_decade: int = 5) -> np.ndarray:
    """Log-spaced class edges from the decade at or below ``e_min`` to the decade at or
    above ``e_max`` (J), ``per_decade`` classes per decade.

    The edges are 10**(k / per_decade) for k = per_decade·floor(log10 e_min) ...
    per_decade·ceil(log10 e_max) (at least one decade): whole decades are edges, so the
    grid is the same for every run and spectra of different runs share classes.  Energies
    below the first edge belong to a spectrum's bottom class, those at or above the last edge
    to its top class.
    """
    per_decade = _check_per_decade(per_decade)
    if not (e_min > 0 and e_max > 0 and np.isfinite(e_min) and np.isfinite(e_max)):
        raise ValueError(f"energy classes need finite positive bounds, got {e_min!r}, {e_max!r}")
    if e_max < e_min:
        e_min, e_max = e_max, e_min
    lo = int(np.floor(np.log10(e_min)))
    hi = int(np.ceil(np.log10(e_max)))
    while 10.0 ** lo > e_min:  # guard the rounding of log10
        lo -= 1
    while 10.0 ** hi < e_max:
        hi += 1
    return _grid(lo, max(hi, lo + 1), per_decade)


def _check_per_decade(per_decade) -> int:
    if int(per_decade) != per_decade or per_decade < 1:
        raise ValueError(f"per_decade must be a positive integer, got {per_decade!r}")
    return int(per_decade)


def _grid(lo_decade: int, hi_decade: int, per_decade: int) -> np.ndarray:
    """10**(k / per_decade), k = per_decade·lo ... per_decade·hi (whole decades exact)."""
    k = np.arange(lo_decade * per_decade, hi_decade * per_decade + 1)
    return 10.0 ** (k / per_decade)


def classes_from_data(*energies: np.ndarray, per_decade: int = 5,
                      max_decades: float | None = None) -> np.ndarray:
    """Default class edges for one or more arrays of energies (J): whole decades from the
    floor decade of the smallest positive energy to the decade strictly above the largest
    (so the top class stays empty), ``per_decade`` classes per decade.  Zero and negative
    energies are ignored here (they go to the bottom class).  ``max_decades`` caps the range
    below the top edge (tinier energies then fall into the bottom class).  Without positive
    energies: the single decade [1, 10] J.
    """
    per_decade = _check_per_decade(per_decade)
    e = np.concatenate([np.asarray(x, dtype=np.float64).reshape(-1) for x in energies]) \
        if energies else np.zeros(0)
    e = e[np.isfinite(e) & (e > 0)]
    if len(e) == 0:
        return _grid(0, 1, per_decade)
    top = int(np.floor(np.log10(e.max()))) + 1
    while 10.0 ** top <= e.max():  # log10 rounding at an exact power of ten
        top += 1
    bottom = int(np.floor(np.log10(e.min())))
    while 10.0 ** bottom > e.min():
        bottom -= 1
    if max_decades is not None:
        bottom = max(bottom, top - max(1, int(np.ceil(max_decades))))
    return _grid(bottom, top, per_decade)


def class_index(energies: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Class of each energy: 0 bottom (E < edges[0], zero/negative included),
    i in 1..n for edges[i-1] <= E < edges[i], n + 1 top (E >= edges[-1])."""
    return np.searchsorted(np.asarray(edges, dtype=np.float64),
                           np.asarray(energies, dtype=np.float64), side="right")


# ---------------------------------------------------------------------------- spectra
def spectrum(
    events: Any,
    window: tuple[float, float] | None,
    quantity: str = "impact",
    kinds: str | int | Iterable[int] | None = None,
    edges: Sequence[float] | np.ndarray | None = None,
    world: int | Iterable[int] | None = None,
    clip_to_window: bool | None = None,
    per_decade: int = 5,
    by: str | None = None,
) -> dict[str, Any]:
    """Energy spectrum of the collision events in a time window.

    events: structured array or dict of columns (see the module docstring).
    window: (t_a, t_b) in s; an event belongs to it when t_a <= t0 < t_b (impact; dissipated
        without clipping) or by the share of its duration inside (dissipated, clipped).
        ``None``: every event, T = max(t1) - min(t0) (prefer an explicit window).
    quantity: "impact" (e_imp), "dissipated" (dn + dt), "dissipated_normal" (dn),
        "dissipated_tangential" (dt).
    kinds: group name of ``GROUPS``, a kind or kinds, or None for all.
    edges: class edges (J, increasing, positive); default ``classes_from_data`` of the
        selected events' classed energies with ``per_decade`` classes per decade.
    world: a world index or indices; None: all worlds together.
    clip_to_window: prorate dissipation by the event's share of the window (default True for
        the dissipated quantities; must not be True for "impact").
    by: the energy the events are classed by: None (the quantity itself) or "impact" (class
        the dissipation by the events' impact energies: which impacts dissipate the energy).

    Returns a dict (arrays of length n + 2: bottom class, n regular classes, top class):
        edges (n + 1,), lower, upper (class bounds; bottom lower = -inf, top upper = inf),
        centre (geometric, NaN for bottom/top), I (class energy J), f (Hz), d (W), D (W,
        cumulative), counts (events), weight (Σ w), energy (J, Σ w E), regular (slice(1, -1)),
        total {count, weight, rate (Hz), power (W), energy (J), duration (s)},
        and the arguments: quantity, by, group, kinds, window, duration, clip_to_window, world.
    """
    if quantity not in QUANTITIES:
        raise ValueError(f"unknown quantity {quantity!r}; expected one of {QUANTITIES}")
    if by not in (None, "impact"):
        raise ValueError(f"by must be None or 'impact', got {by!r}")
    if clip_to_window is None:
        clip_to_window = quantity != "impact"
    if clip_to_window and quantity == "impact":
        raise ValueError("clip_to_window is for the dissipated quantities; an impact happens at t0")
    cols = _columns(events)
    label, ks = group_kinds(kinds)
    win = _window(cols, window)
    duration = win[1] - win[0]
    if not duration > 0:
        raise ValueError("the window has zero length")

    sel = _select(cols, ks, world)
    t0, t1 = cols["t0"][sel], cols["t1"][sel]
    w = window_weights(t0, t1, win, clip_to_window, closed=window is None)
    keep = w > 0
    w = w[keep]
    value = _energy(cols, quantity)[sel][keep]
    key = value if by is None else cols["e_imp"][sel][keep]

    if edges is None:
        edges = classes_from_data(key, per_decade=per_decade)
    edges = np.asarray(edges, dtype=np.float64)
    if edges.ndim != 1 or len(edges) < 2 or not np.all(np.diff(edges) > 0) or edges[0] <= 0:
        raise ValueError("edges: need at least two increasing positive class edges")
    n = len(edges) - 1
    idx = class_index(key, edges)

    counts = np.bincount(idx, minlength=n + 2)
    weight = np.bincount(idx, weights=w, minlength=n + 2)
    energy = np.bincount(idx, weights=w * value, minlength=n + 2)
    f = weight / duration
    d = energy / duration
    lower = np.concatenate(([-np.inf], edges))
    upper = np.concatenate((edges, [np.inf]))
    centre = np.full(n + 2, np.nan)
    centre[1:-1] = np.sqrt(edges[:-1] * edges[1:])
    empty_I = centre.copy()
    empty_I[0], empty_I[-1] = 0.0, edges[-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        I = np.where(weight > 0, energy / np.where(weight > 0, weight, 1.0), empty_I)
    total_energy = float(np.sum(w * value))
    return {
        "quantity": quantity,
        "by": by or quantity,
        "group": label,
        "kinds": ks,
        "world": world,
        "window": win,
        "duration": duration,
        "clip_to_window": bool(clip_to_window),
        "edges": edges,
        "lower": lower,
        "upper": upper,
        "centre": centre,
        "I": I,
        "f": f,
        "d": d,
        "D": np.cumsum(d),
        "counts": counts,
        "weight": weight,
        "energy": energy,
        "regular": slice(1, -1),
        "total": {
            "count": int(keep.sum()),
            "weight": float(w.sum()),
            "rate": float(w.sum()) / duration,
            "energy": total_energy,
            "power": total_energy / duration,
            "duration": duration,
        },
        "units": {"edges": "J", "I": "J", "centre": "J", "f": "Hz", "d": "W", "D": "W",
                  "energy": "J", "counts": "1", "weight": "1"},
    }


def spectra_by_group(
    events: Any,
    window: tuple[float, float] | None,
    groups: Sequence[str] = ("ball-ball", "ball-liner"),
    quantities: Sequence[str] = ("impact", "dissipated"),
    edges: Mapping[str, Any] | Sequence[float] | np.ndarray | None = None,
    per_decade: int = 5,
    clip_to_window: bool = True,
    world: int | Iterable[int] | None = None,
) -> dict[str, dict[str, dict[str, Any]]]:
    """{group: {quantity: spectrum}} for the study's Figure 7 (frequency f, density d and
    cumulative D for ball-ball and ball-liner contacts).

    The groups share the classes of each quantity (default: ``classes_from_data`` of the
    events of all the groups in the window); ``edges`` may be one array for every quantity
    or a {quantity: edges} mapping (e.g. common edges of several runs, from
    ``classes_from_data``).  ``clip_to_window`` applies to the dissipated quantities only.
    """
    cols = _columns(events)
    win = _window(cols, window)
    out: dict[str, dict[str, dict[str, Any]]] = {g: {} for g in groups}
    all_kinds = tuple(sorted({k for g in groups for k in group_kinds(g)[1]}))
    for q in quantities:
        clip = clip_to_window and q != "impact"
        if isinstance(edges, Mapping):
            e = edges.get(q)
        else:
            e = edges
        if e is None:
            sel = _select(cols, all_kinds, world)
            w = window_weights(cols["t0"][sel], cols["t1"][sel], win, clip, closed=window is None)
            e = classes_from_data(_energy(cols, q)[sel][w > 0], per_decade=per_decade)
        for g in groups:
            out[g][q] = spectrum(cols, window, quantity=q, kinds=g, edges=e, world=world,
                                 clip_to_window=clip, per_decade=per_decade)
    return out


# ---------------------------------------------------------------------------- highest impacts
def highest_impact_energy(
    events: Any,
    window: tuple[float, float] | None,
    q: float = 0.999,
    groups: Sequence[str] = ("ball-ball", "ball-liner", "all"),
    world: int | Iterable[int] | None = None,
) -> dict[str, dict[str, float]]:
    """The highest impact energies per group: {group: {"q", "quantile", "max", "count"}}.

    Over the events with first touch t0 in the window [t_a, t_b): ``quantile`` is the q
    quantile of e_imp (J, numpy's linear interpolation), ``max`` the largest e_imp (J),
    ``count`` the number of events; NaN without events.  Both scale with the ball mass, so
    for geometrically similar motion the ratio for 20 vs 30 mm balls is about (20/30)^3
    (``highest_impact_ratio``).
    """
    if not 0.0 <= q <= 1.0:
        raise ValueError("q must be in [0, 1]")
    cols = _columns(events)
    win = _window(cols, window)
    out = {}
    for g in groups:
        label, ks = group_kinds(g)
        sel = _select(cols, ks, world)
        inside = window_weights(cols["t0"][sel], cols["t1"][sel], win, False, closed=window is None) > 0
        e = cols["e_imp"][sel][inside]
        out[label] = {
            "q": float(q),
            "quantile": float(np.quantile(e, q)) if len(e) else float("nan"),
            "max": float(e.max()) if len(e) else float("nan"),
            "count": int(len(e)),
        }
    return out


def highest_impact_ratio(a: Mapping[str, Mapping[str, float]],
                         b: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Ratios a / b of two ``highest_impact_energy`` results, per common group:
    {group: {"quantile": a_q / b_q, "max": a_max / b_max}} (e.g. a = 20 mm, b = 30 mm balls,
    to compare with (20/30)^3)."""
    out = {}
    for g in a:
        if g in b:
            out[g] = {k: (a[g][k] / b[g][k] if b[g][k] else float("nan")) for k in ("quantile", "max")}
    return out
