"""Load behaviour of the charge from saved frames: PDP, paths, toe/shoulder, repose, regimes.

Pure numpy functions of frame arrays (positions (F, N, 3) m, velocities (F, N, 3) m/s,
time (F,) s); a single frame (N, 3) is accepted where it makes sense. Angles are in degrees.
Every angle is returned twice (see ``warpmill.analysis.angles``):

* ``*_deg``: the study convention, theta = atan2(-x, y) in [0, 360) (12 o'clock 0,
  9 o'clock 90), whatever the sense of rotation;
* ``*_rot_deg``: the rotation-sense convention, the study angle of the mirror-image cw mill
  (= ``*_deg`` for "cw", 360 - ``*_deg`` for "ccw"), measured from 12 o'clock towards the side
  where the charge rises; these agree between a cw charge and its ccw mirror image.

The definitions, with formulas, are in docs/analysis_load.md.
"""

from __future__ import annotations

import math

import numpy as np

from ..physics import STANDARD_GRAVITY, critical_speed_rpm
from . import angles as A

CASCADING, EN_MASSE, CATARACTING, CENTRIFUGING = 0, 1, 2, 3
REGIMES = ("cascading", "en_masse", "cataracting", "centrifuging")
"""Regime label codes of ``regime_fractions(...)["labels"]`` (index = code)."""


def _frames(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return a[None] if a.ndim == 2 else a


def _state(positions, velocities, radii, mill_radius, inner_radius, omega, direction,
           band=1.5, bound_fraction=0.5):
    """Kinematics in the cw-equivalent frame: x, v (F, N, 2), rho, phi (rotation-sense angle),
    v_t (along the liner's motion), v_r (outward), annulus and liner-bound masks."""
    x = A.cw_frame(_frames(positions)[..., :2], direction)
    f_, n = x.shape[:2]
    r = np.broadcast_to(np.asarray(radii, float).reshape(-1) if np.ndim(radii) else float(radii), (n,))
    d = 2.0 * float(np.median(r))
    r_in = float(mill_radius if inner_radius is None else inner_radius)
    rho = np.hypot(x[..., 0], x[..., 1])
    s = dict(x=x, r=r, d=d, rho=rho, phi=A.study_angle(x[..., 0], x[..., 1]),
             r_in=r_in, r_ann=r_in - band * d, w=abs(float(omega)))
    s["annulus"] = rho >= s["r_ann"]
    if velocities is not None:
        v = A.cw_frame(_frames(velocities)[..., :2], direction)
        safe = np.where(rho > 0, rho, 1.0)
        s["v"] = v
        s["v_t"] = (v[..., 0] * x[..., 1] - v[..., 1] * x[..., 0]) / safe  # along (y, -x)/rho: clockwise
        s["v_r"] = (v[..., 0] * x[..., 0] + v[..., 1] * x[..., 1]) / safe
        s["bound"] = (s["w"] > 0) & (s["v_t"] > bound_fraction * s["w"] * rho)
    return s


def _groups(n_frames: int, revolution) -> tuple[np.ndarray, int]:
    """Group id per frame: floor(revolution) (compacted) if given, else one group per frame."""
    if revolution is None:
        return np.arange(n_frames), n_frames
    rev = np.floor(np.asarray(revolution, float)).astype(np.int64)
    if rev.shape != (n_frames,):
        raise ValueError(f"revolution must have one value per frame ({n_frames}), got shape {rev.shape}")
    _, inv = np.unique(rev, return_inverse=True)
    return inv.reshape(-1), int(inv.max()) + 1 if len(inv) else 0


def _both(name: str, phi_rot: float, direction: str, out: dict) -> None:
    out[name + "_rot_deg"] = float(phi_rot)
    out[name + "_deg"] = A.convert(phi_rot, direction)


# ---------------------------------------------------------------------------- 1. PDP
def position_density(positions, radius_mill, cell=None, weights=None, *, ball_radius=None):
    """Position density plot (PDP): occupancy of the cross-section by ball centres.

    H[i, j] = (1/F) sum_frames sum_balls w_fi [centre of ball i in frame f in cell (i, j)],
    with w = 1 by default: the mean number of ball centres in the cell per frame. Two centres
    are at least one diameter d apart, so in cells smaller than d/sqrt(2) at most one centre
    fits and H is exactly the fraction of frames the cell is occupied (in [0, 1]).

    positions: (F, N, >=2) or (N, >=2) [m]; radius_mill: the grid spans [-R, R]^2;
    cell: cell size [m]; default ball_radius / 2 (= d/4, single layers resolved) when
    ``ball_radius`` is given, else R / 100; weights: broadcastable to (F, N).
    Returns (H (nx, ny) with H[i, j] for x in x_edges[i:i+2], y in y_edges[j:j+2], x_edges, y_edges).
    """
    x = _frames(positions)
    f_ = x.shape[0]
    if cell is None:
        cell = 0.5 * float(ball_radius) if ball_radius is not None else radius_mill / 100.0
    if not cell > 0:
        raise ValueError(f"cell must be > 0, got {cell}")
    nc = int(math.ceil(2.0 * radius_mill / cell - 1e-9))
    edges = (np.arange(nc + 1) - 0.5 * nc) * cell
    w = np.ones(x.shape[:2]) if weights is None else np.broadcast_to(np.asarray(weights, float), x.shape[:2])
    ok = np.isfinite(x[..., 0]) & np.isfinite(x[..., 1])
    h, _, _ = np.histogram2d(x[..., 0][ok], x[..., 1][ok], bins=[edges, edges], weights=w[ok])
    return h / max(f_, 1), edges, edges.copy()


# ---------------------------------------------------------------------------- 2. paths, stills
def particle_paths(positions, frames_slice=slice(None), balls=None) -> list[np.ndarray]:
    """Paths of balls over consecutive frames: one (K, 2) polyline (x, y [m]) per ball of ``balls``
    (indices; default all), K the frames of ``frames_slice`` (a slice or index array)."""
    x = _frames(positions)[frames_slice]
    idx = range(x.shape[1]) if balls is None else np.atleast_1d(balls)
    return [np.ascontiguousarray(x[:, int(i), :2]) for i in idx]


def dem_frame(positions_frame, radii, velocities_frame=None, *, mill_radius=None, inner_radius=None,
              omega=None, direction="cw", liner_angle=None, labels=None) -> dict:
    """What a still of one frame needs: per ball x, y, r [m], rho [m], theta_deg (study angle),
    speed [m/s] (with velocities), and with ``omega`` the ratio of the tangential velocity to the
    liner's, v_t / (|omega| rho) (1 = moving with the liner); plus the mill outline values and any
    per-ball ``labels`` (e.g. a row of ``regime_fractions(...)["labels"]``) passed through."""
    x = np.asarray(positions_frame, float)
    r = np.broadcast_to(np.asarray(radii, float), x.shape[:1])
    out = {"x": x[:, 0].copy(), "y": x[:, 1].copy(), "r": np.array(r), "rho": np.hypot(x[:, 0], x[:, 1]),
           "theta_deg": A.study_angle(x[:, 0], x[:, 1]), "direction": direction,
           "mill_radius": mill_radius, "inner_radius": inner_radius, "liner_angle": liner_angle}
    if velocities_frame is not None:
        v = np.asarray(velocities_frame, float)
        out["speed"] = np.linalg.norm(v[:, :2], axis=1)
        if omega:
            st = _state(x, v, r, mill_radius or 1.0, inner_radius, omega, direction)
            out["tangential_ratio"] = st["v_t"][0] / np.maximum(st["w"] * st["rho"][0], 1e-300)
    if labels is not None:
        out["labels"] = np.asarray(labels)
    return out


# ---------------------------------------------------------------------------- 3. toe, shoulder
def _toe_shoulder_of(pa: np.ndarray, pb: np.ndarray, smooth: int, gap: int) -> tuple[float, float]:
    """(toe, shoulder) as rotation-sense angles from one pair of coverage profiles (all annulus
    balls, liner-bound annulus balls)."""
    nb = len(pa)
    sa, sb = A.smooth_circular(pa, smooth), A.smooth_circular(pb, smooth)
    if not sa.max() > 0:
        return float("nan"), float("nan")
    start = int(np.argmax(sb)) if sb.max() > 0 else int(np.argmax(sa))
    toe = A.edge(sa, start, +1, 0.5 * A.plateau(sa), gap)  # against the rotation: increasing phi
    sh = A.edge(sb, start, -1, 0.5 * A.plateau(sb), gap) if sb.max() > 0 else float("nan")
    return A.bins_to_deg(toe, nb), A.bins_to_deg(sh, nb)


def impact_toe(positions, velocities, radii, mill_radius, inner_radius, direction, time, *,
               gravity=STANDARD_GRAVITY, band=1.5, v_min=None, acc_tol=0.2, min_flight=2) -> dict:
    """Landing points of cataracting balls on the outer annulus (rho >= R_in - band d).

    A landing of ball i between frames k and k+1: rho_k < R_ann <= rho_{k+1}, the ball was in free
    flight (``angles.flight_intervals``) over the ``min_flight`` intervals ending at frame k, is
    falling (v_y < 0) and moves towards the shell at v_r >= v_min (default sqrt(2 g d): what a
    fall of one diameter gives). The landing point is where the parabola from frame k,
    p(t) = x_k + v_k t + g t^2 / 2, crosses rho = R_ann (bisection on [0, dt]); if the parabola
    does not get there within the interval (a contact came first), the linear interpolation of
    the frames' positions at rho = R_ann.
    Returns {"phi": rotation-sense landing angles, "frame", "ball", "speed" (|v_k|)}.
    """
    st = _state(positions, velocities, radii, mill_radius, inner_radius, 0.0, direction, band)
    x, v, rho, r_ann = st["x"], st["v"], st["rho"], st["r_ann"]
    f_ = x.shape[0]
    empty = {"phi": np.zeros(0), "frame": np.zeros(0, int), "ball": np.zeros(0, int), "speed": np.zeros(0)}
    if time is None or f_ < min_flight + 2:
        return empty
    t = np.asarray(time, float)
    fl = A.flight_intervals(x, v, t, gravity, acc_tol)  # (F-1, N)
    run = np.zeros_like(fl, dtype=np.int64)  # consecutive flight intervals ending at j
    for j in range(len(fl)):
        run[j] = np.where(fl[j], (run[j - 1] if j else 0) + 1, 0)
    vmin = math.sqrt(2.0 * gravity * st["d"]) if v_min is None else float(v_min)
    k, i = np.nonzero((rho[:-1] < r_ann) & (rho[1:] >= r_ann))
    keep = k >= 1
    k, i = k[keep], i[keep]
    keep = (run[k - 1, i] >= min_flight) & (v[k, i, 1] < 0) & (st["v_r"][k, i] >= vmin)
    k, i = k[keep], i[keep]
    if len(k) == 0:
        return empty
    x0, v0, dt = x[k, i], v[k, i], (t[k + 1] - t[k])[:, None]
    g = np.array([0.0, -gravity])
    path = lambda tt: x0 + v0 * tt + 0.5 * g * tt * tt
    reach = np.hypot(*path(dt).T) >= r_ann
    lo, hi = np.zeros_like(dt), dt.copy()
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        out = np.hypot(*path(mid).T)[:, None] >= r_ann
        hi, lo = np.where(out, mid, hi), np.where(out, lo, mid)
    p = path(hi)
    fr = ((r_ann - rho[k, i]) / (rho[k + 1, i] - rho[k, i]))[:, None]
    p_lin = x0 + fr * (x[k + 1, i] - x0)
    p = np.where(reach[:, None], p, p_lin)
    return {"phi": A.study_angle(p[:, 0], p[:, 1]), "frame": k, "ball": i, "speed": np.linalg.norm(v0, axis=1)}


def shoulder_toe(positions, velocities, radii, mill_radius, inner_radius=None, omega=1.0, direction="cw", *,
                 revolution=None, time=None, gravity=STANDARD_GRAVITY, band=1.5, bound_fraction=0.5, bin_deg=0.5,
                 v_min=None, acc_tol=0.2, gap_balls=2.0) -> dict:
    """Shoulder, bulk toe and impact toe [deg] with their spreads.

    Annulus: balls with centre rho >= R_ann = R_in - band d (R_in = ``inner_radius``, the lifter
    tips, default ``mill_radius``; d the median diameter). Liner-bound: moving with the liner,
    v_t > bound_fraction |omega| rho (v_t along the liner's motion). Coverage profile: each annulus
    ball covers the arc phi +- asin(r/rho) (its shadow from the axis); the profile is the mean
    number of balls covering an angle per frame, in bins of ``bin_deg``, smoothed over one ball's
    angular diameter. Plateau: the median of the profile where it is >= 20 % of its maximum.

    * shoulder: from the peak of the liner-bound profile, walk *with* the rotation (up the rising
      side) to where the liner-bound profile falls below half its plateau: where the en-masse
      charge leaves the shell;
    * bulk toe: from the same start walk *against* the rotation (down through 6 o'clock) to where
      the profile of all annulus balls falls below half its plateau: where the cascading charge
      meets the shell;
    * impact toe: circular mean of the landing angles of cataracting balls (``impact_toe``;
      needs ``time``).
    Half-plateau crossings of a step convolved with symmetric kernels (shadow, smoothing) sit
    on the step, so a sharp edge is found without bias. No crossing (a full ring, e.g.
    centrifuging) gives NaN.

    Values come from the profiles accumulated over all frames; ``*_std_deg`` is the spread over
    revolutions (groups floor(``revolution``), one value per frame of ``revolution``) or, without
    ``revolution``, over single frames; ``*_per_group`` holds the per-group values (study convention).
    """
    st = _state(positions, velocities, radii, mill_radius, inner_radius, omega, direction, band, bound_fraction)
    f_ = st["x"].shape[0]
    grp, ng = _groups(f_, revolution)
    nb = int(round(360.0 / bin_deg))
    half = np.degrees(np.arcsin(np.clip(st["r"][None, :] / np.maximum(st["rho"], 1e-300), 0.0, 1.0)))
    rho_mid = 0.5 * (st["r_ann"] + st["r_in"])
    ball_deg = 2.0 * math.degrees(math.asin(min(1.0, 0.5 * st["d"] / rho_mid)))  # a ball's angular diameter
    smooth = int(round(ball_deg / (360.0 / nb)))
    gap = max(2, int(round(gap_balls * ball_deg / (360.0 / nb))))
    gf = np.broadcast_to(grp[:, None], st["rho"].shape)
    n_per = np.bincount(grp, minlength=ng).astype(float)[:, None]
    prof = []
    for m in (st["annulus"], st["annulus"] & st["bound"]):
        prof.append(A.coverage_profiles(st["phi"][m], half[m], gf[m], ng, bin_deg) / n_per)
    pa, pb = prof
    out: dict = {"direction": direction, "n_frames": f_, "n_groups": ng, "annulus_inner_radius": st["r_ann"],
                 "bin_deg": 360.0 / nb,
                 "profile_angle_rot_deg": (np.arange(nb) + 0.5) * 360.0 / nb,
                 "profile_all": (pa * n_per).sum(0) / f_, "profile_bound": (pb * n_per).sum(0) / f_}
    toe, sh = _toe_shoulder_of(out["profile_all"], out["profile_bound"], smooth, gap)
    per = np.array([_toe_shoulder_of(pa[g], pb[g], smooth, gap) for g in range(ng)]).reshape(ng, 2)
    _both("toe", toe, direction, out)
    _both("shoulder", sh, direction, out)
    for j, name in enumerate(("toe", "shoulder")):
        out[name + "_std_deg"] = A.circ_mean_std(per[:, j])[1]
        out[name + "_per_group"] = A.convert(per[:, j], direction)
    imp = impact_toe(positions, velocities, radii, mill_radius, inner_radius, direction, time, gravity=gravity,
                     band=band, v_min=v_min, acc_tol=acc_tol)
    m_imp, sd_imp = A.circ_mean_std(imp["phi"])
    per_imp = np.array([A.circ_mean_std(imp["phi"][grp[imp["frame"]] == g])[0] for g in range(ng)])
    _both("impact_toe", m_imp, direction, out)
    with np.errstate(all="ignore"):
        out["impact_toe_std_deg"] = A.circ_mean_std(per_imp)[1]
    out["impact_toe_scatter_deg"] = sd_imp
    out["impact_toe_per_group"] = A.convert(per_imp, direction)
    out["n_impacts"] = int(len(imp["phi"]))
    out["impacts_deg"] = A.convert(imp["phi"], direction)
    return out


# ---------------------------------------------------------------------------- 4. repose
def _surface(x, keep, x_lo, x_hi, column, min_presence=0.5):
    """Free-surface points of columns tiling [x_lo, x_hi]: per frame and column the highest kept
    ball centre, then the median over the frames where the column holds one (NaN for a column
    that holds one in fewer than ``min_presence`` of the frames: outside the charge)."""
    n = max(5, int((x_hi - x_lo) // column))  # at least 5 columns, however big the balls
    xe = np.linspace(x_lo, x_hi, n + 1)
    f_ = x.shape[0]
    fi, bi = np.nonzero(keep & (x[..., 0] >= x_lo) & (x[..., 0] < x_hi))
    col = np.minimum(((x[fi, bi, 0] - x_lo) / (xe[1] - xe[0])).astype(int), n - 1)
    top = np.full((f_, n), -np.inf)
    np.maximum.at(top, (fi, col), x[fi, bi, 1])
    ys = np.full(n, np.nan)
    for c in range(n):
        t = top[:, c][np.isfinite(top[:, c])]
        if f_ and len(t) >= min_presence * f_:
            ys[c] = np.median(t)
    return 0.5 * (xe[1:] + xe[:-1]), ys


def dynamic_angle_of_repose(positions, radii, mill_radius, toe_deg, shoulder_deg, direction="cw", *,
                            exclude=None, revolution=None, column=None, min_columns=3) -> dict:
    """Dynamic angle of repose [deg] to the horizontal, positive when the surface rises towards
    the shoulder (for either sense of rotation).

    (a) chord: the line from the toe point to the shoulder point on the shell; with rotation-sense
        angles phi_t, phi_s: alpha_chord = 180 - (phi_t + phi_s) / 2 (computed as the atan2 of the
        chord's rise over its run, cw-equivalent frame);
    (b) surface: the free surface of the bulk in the middle third (in x) of the chord. Columns of
        width ``column`` (default d; narrower if needed to have at least 5) tile it; the surface
        height of a column is the median over frames of its highest ball centre (balls in
        ``exclude``, e.g. cataracting ones, left out; a column occupied in fewer than half of the
        frames is dropped). A least-squares line y = m x + b (cw-equivalent frame) through the
        column points gives alpha_surface = atan(-m); a constant offset of the heights (the top
        centre sits a fraction of d below the envelope) does not change the slope.
    ``toe_deg``/``shoulder_deg``: study convention (as from ``shoulder_toe``); a NaN one (e.g. a
    centrifuging charge) makes both angles NaN.
    ``exclude``: bool (F, N) of ball-frames to leave out (e.g. cataracting balls).
    Spread ``surface_std_deg`` over revolutions (groups of ``revolution``); NaN without it.
    """
    xc = A.cw_frame(_frames(positions)[..., :2], direction)
    f_ = xc.shape[0]
    d = 2.0 * float(np.median(np.asarray(radii, float)))
    column = d if column is None else float(column)
    keep = np.ones(xc.shape[:2], bool) if exclude is None else ~np.asarray(exclude, bool).reshape(xc.shape[:2])
    pt, ps = A.convert(toe_deg, direction), A.convert(shoulder_deg, direction)
    xt, yt = A.point(pt, mill_radius)
    xs, ys = A.point(ps, mill_radius)
    out = {"direction": direction, "chord_deg": float(np.degrees(np.arctan2(ys - yt, xt - xs)))}
    a, b = sorted((xt, xs)) if np.isfinite(xt) and np.isfinite(xs) else (0.0, 0.0)  # no chord: NaN
    lo, hi = a + (b - a) / 3.0, b - (b - a) / 3.0
    sgn = A.sense(direction)

    def fit(sel_frames):
        cx, cy = _surface(xc[sel_frames], keep[sel_frames], lo, hi, column)
        ok = np.isfinite(cy)
        if ok.sum() < max(2, min_columns) or not hi > lo:
            return float("nan"), cx, cy, float("nan")
        m, c0 = np.polyfit(cx[ok], cy[ok], 1)
        res = float(np.std(cy[ok] - (m * cx[ok] + c0)))
        return float(np.degrees(np.arctan(-m))), cx, cy, res

    ang, cx, cy, res = fit(np.ones(f_, bool))
    out.update(surface_deg=ang, surface_points_x=sgn * cx, surface_points_y=cy, surface_residual=res,
               columns=(float(sgn * lo), float(sgn * hi)))
    per = []
    if revolution is not None:
        grp, ng = _groups(f_, revolution)
        per = [fit(grp == g)[0] for g in range(ng)]
    out["surface_per_group"] = np.array(per)
    finite = [p for p in per if np.isfinite(p)]
    out["surface_std_deg"] = float(np.std(finite, ddof=1)) if len(finite) > 1 else float("nan")
    return out


# ---------------------------------------------------------------------------- 5. regimes
def regime_fractions(positions, velocities, radii, mill_radius, omega, direction="cw", *, time,
                     corotate_tol=0.05, bound_fraction=0.5, gravity=STANDARD_GRAVITY, acc_tol=0.2) -> dict:
    """Fractions of the charge (over balls and frames) in each motion regime, by priority
    (``radii`` and ``mill_radius`` are taken for a signature like the other functions'):

    * centrifuging: goes round with the mill (``angles.goes_round``): over a whole revolution
      (a window of one period holding the frame) its angle advances at least 1 - ``corotate_tol``
      (95 %) as fast as the liner's while its distance from the axis stays within one diameter.
      It needs no contact with the liner (inner layers of a centrifuged ring count) and rattling
      within the ring does not matter; the en-masse charge turns with the mill only from the toe
      to the shoulder, and a ball that circulates round the axis (cataracts over it) changes its
      radius by far more than d. Needs frames over at least a revolution (else none centrifuges);
    * cataracting: in free flight (``angles.flight_frames``: mean acceleration g within
      ``acc_tol`` g over the intervals on both sides of the frame, so at least two frame intervals
      without any contact);
    * en_masse: rising with the mill, v_t > ``bound_fraction`` |omega| rho (the solid-body part of
      the charge, anywhere in it);
    * cascading: the rest of the charge (moving off the liner, down the surface).
    Returns the four fractions, ``per_frame`` (F, 4) in the order of ``REGIMES`` and ``labels``
    (F, N) int8 codes (CASCADING 0, EN_MASSE 1, CATARACTING 2, CENTRIFUGING 3).
    """
    st = _state(positions, velocities, radii, mill_radius, None, omega, direction, bound_fraction=bound_fraction)
    f_, n = st["rho"].shape
    t = np.arange(f_, dtype=float) if time is None and f_ == 1 else np.asarray(time, float)
    if t.shape != (f_,):
        raise ValueError(f"time must have one value per frame ({f_})")
    centr = A.goes_round(st["phi"], st["rho"], t, st["w"], corotate_tol, st["d"])
    flight = A.flight_frames(A.flight_intervals(st["x"], st["v"], t, gravity, acc_tol), f_) if f_ > 1 \
        else np.zeros((f_, n), bool)
    lab = np.full((f_, n), CASCADING, np.int8)
    lab[st["bound"]] = EN_MASSE
    lab[flight] = CATARACTING
    lab[centr] = CENTRIFUGING
    per_frame = np.stack([(lab == c).mean(axis=1) for c in range(4)], axis=1)
    out = {name: float((lab == c).mean()) for c, name in enumerate(REGIMES)}
    out.update(per_frame=per_frame, labels=lab, regimes=REGIMES)
    return out


# ---------------------------------------------------------------------------- a whole run
def _sget(scene: dict, key: str, default=None):
    """Scene value by dotted key from a flattened ({"mill.radius": ..}) or nested scene dict."""
    v = scene.get(key, None) if isinstance(scene, dict) else None
    if v is None:
        v = scene
        for part in key.split("."):
            v = v.get(part) if isinstance(v, dict) else None
    if isinstance(v, np.generic):
        v = v.item()
    return default if v is None or (isinstance(v, str) and v == "None") else v


def _inner_radius(scene: dict, model: dict, world: int, radius: float) -> float:
    for key in ("inner_radius", "world_inner_r"):
        if key in model:
            return float(np.atleast_1d(model[key])[world])
    kind = _sget(scene, "liner.kind", "lifters")
    if kind == "lifters":
        return radius - float(_sget(scene, "liner.height", 0.015))
    poly = _sget(scene, "liner.polyline")
    if kind == "polyline" and isinstance(poly, (list, str)):
        pts = np.asarray(__import__("json").loads(poly) if isinstance(poly, str) else poly, float)
        return float(np.hypot(pts[:, 0], pts[:, 1]).min())
    return radius


def analyse_run(run_dict: dict, world: int = 0, start_rev: float = 2, end_rev: float | None = None, *,
                n_paths: int = 10) -> dict:
    """All load results of one world of a run (``warpmill.io.read_run`` output) over its steady state.

    Rotation starts at t0 = time.settle; omega = slope of the liner angle against time over the
    frames after t0 (the scene's speed if fewer than two), so revolution(t) = (t - t0) |omega| / 2 pi.
    Steady frames: start_rev <= revolution < end_rev (end_rev: argument, else time.steady_end_rev,
    else time.revolutions); per-revolution spreads use floor(revolution). Returns the meta data
    and {"position_density", "shoulder_toe", "repose", "regimes", "paths"} (see the functions).
    """
    scene, model, fr = run_dict.get("scene", {}), run_dict.get("model", {}), run_dict["frames"]
    t = np.asarray(fr["time"], float)
    radius = float(_sget(scene, "mill.radius", model.get("shell_radius", 0.2)))
    bw = np.asarray(model.get("ball_world", np.zeros(np.shape(fr["positions"])[1], int)))
    sel = bw == world
    if not sel.any():
        raise ValueError(f"world {world}: no balls of that world in the run")
    radii = np.asarray(model["radii"], float)[sel]
    pos, vel = np.asarray(fr["positions"])[:, sel], np.asarray(fr["velocities"])[:, sel]
    settle = float(_sget(scene, "time.settle", 0.0))
    rot = t > settle + 1e-12
    slope = None
    if "liner_angle" in fr and rot.sum() >= 2:
        ang = np.asarray(fr["liner_angle"], float).reshape(len(t), -1)[:, world]
        slope = float(np.polyfit(t[rot], ang[rot], 1)[0])
    direction = _sget(scene, "mill.direction") or ("cw" if (slope or -1) < 0 else "ccw")
    if slope is None or slope == 0:
        rpm = _sget(scene, "mill.speed_rpm")
        if rpm is None:  # N_c = 60/(2 pi) sqrt(g / (R - r)) rpm (42.3 / sqrt(D - d) at g = 9.81)
            nc = critical_speed_rpm(2.0 * radius, 2.0 * float(radii.max()),
                                    float(_sget(scene, "mill.gravity", STANDARD_GRAVITY)))
            rpm = float(_sget(scene, "mill.speed_percent_critical", 75.0)) / 100.0 * nc
        slope = float(rpm) * 2.0 * math.pi / 60.0 * (-1.0 if direction == "cw" else 1.0)
    w = abs(slope)
    rev = (t - settle) * w / (2.0 * math.pi)
    if end_rev is None:
        end_rev = _sget(scene, "time.steady_end_rev") or _sget(scene, "time.revolutions") or math.inf
    steady = (rev >= start_rev - 1e-9) & (rev < float(end_rev) - 1e-9)
    if not steady.any():
        raise ValueError(f"no frames in revolutions [{start_rev}, {end_rev}): the frames reach revolution "
                         f"{rev.max() if len(rev) else float('nan'):.3g}")
    idx = np.flatnonzero(steady)
    x, v, ts, rs = pos[idx], vel[idx], t[idx], rev[idx]
    r_in = _inner_radius(scene, model, world, radius)
    g = float(_sget(scene, "mill.gravity", STANDARD_GRAVITY))
    reg = regime_fractions(x, v, radii, radius, w, direction, time=ts, gravity=g)
    st = shoulder_toe(x, v, radii, radius, r_in, w, direction, revolution=rs, time=ts, gravity=g)
    rep = dynamic_angle_of_repose(x, radii, radius, st["toe_deg"], st["shoulder_deg"], direction,
                                  exclude=reg["labels"] == CATARACTING, revolution=rs)
    h, xe, ye = position_density(x, radius, ball_radius=float(np.median(radii)))
    first = rs < np.floor(rs[0]) + 1
    balls = np.unique(np.linspace(0, len(radii) - 1, min(n_paths, len(radii))).astype(int))
    return {
        "world": world, "direction": direction, "omega_rad_s": slope, "speed_rpm": w * 60.0 / (2.0 * math.pi),
        "period_s": 2.0 * math.pi / w, "rotation_start_s": settle, "revolutions": (float(start_rev), float(end_rev)),
        "frames": idx, "n_frames": len(idx), "mill_radius": radius, "inner_radius": r_in, "gravity": g,
        "convention": "*_deg: study angle (12 o'clock 0, 9 o'clock 90); *_rot_deg: same for the mill "
                      f"mirrored to turn cw (charge rises towards 90); this mill turns {direction}",
        "position_density": {"H": h, "x_edges": xe, "y_edges": ye},
        "shoulder_toe": st, "repose": rep, "regimes": reg,
        "paths": {"balls": balls, "polylines": particle_paths(x, np.flatnonzero(first), balls)},
    }
