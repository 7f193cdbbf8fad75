"""Angle conventions, angular occupancy profiles, edges and free-flight kinematics.

Frames (README "Model and assumptions"): mill axis z, x right, y up, seen from +z.
A "cw" mill turns clockwise in that view, so the charge rises on the left (x < 0).

Two angle conventions are used by ``warpmill.analysis.load``:

* **study angle** theta = atan2(-x, y) in degrees, wrapped to [0, 360): 12 o'clock = 0,
  9 o'clock = 90, 6 o'clock = 180, 3 o'clock = 270 (the study's convention, for either
  sense of rotation);
* **rotation-sense angle** phi = atan2(-s x, y) with s = +1 for "cw", -1 for "ccw": the
  study angle of the point in the mill mirrored (x -> -x) to turn clockwise; it is measured
  from 12 o'clock towards the side where the charge rises. For a cw mill phi = theta; for a
  ccw mill phi = (360 - theta) mod 360. Angles in this convention are comparable between
  the two senses of rotation.

Internally everything is computed in the cw-equivalent frame (x multiplied by s), where the
liner moves towards *decreasing* phi (6 o'clock = 180 -> 9 o'clock = 90 -> 12 o'clock = 0).
"""

from __future__ import annotations

import numpy as np

from ..physics import STANDARD_GRAVITY


def sense(direction: str) -> int:
    """+1 for "cw", -1 for "ccw" (the x mirror that makes a mill cw-equivalent)."""
    if direction == "cw":
        return 1
    if direction == "ccw":
        return -1
    raise ValueError(f"direction must be 'cw' or 'ccw', got {direction!r}")


def cw_frame(a: np.ndarray, direction: str) -> np.ndarray:
    """Copy of positions or velocities (..., >=2) as float64 with x mirrored for a ccw mill."""
    out = np.array(a, dtype=np.float64, copy=True)
    out[..., 0] *= sense(direction)
    return out


def study_angle(x, y) -> np.ndarray:
    """theta = atan2(-x, y) [deg] in [0, 360): 12 o'clock 0, 9 o'clock 90."""
    return np.degrees(np.arctan2(-np.asarray(x, float), np.asarray(y, float))) % 360.0


def convert(angle_deg, direction: str):
    """Study angle <-> rotation-sense angle (the map is its own inverse): a for cw, 360 - a for ccw.
    NaN stays NaN."""
    a = np.asarray(angle_deg, dtype=float)
    out = a % 360.0 if sense(direction) > 0 else (-a) % 360.0
    return float(out) if out.ndim == 0 else out


def point(phi_deg, radius):
    """(x, y) in the cw-equivalent frame of the point at rotation-sense angle phi and ``radius``."""
    p = np.radians(phi_deg)
    return -radius * np.sin(p), radius * np.cos(p)


def wrap180(a):
    """Wrap degrees to (-180, 180]."""
    return 180.0 - (180.0 - np.asarray(a, float)) % 360.0


def circ_mean_std(deg) -> tuple[float, float]:
    """Circular mean in [0, 360) and spread [deg] of angles, NaNs ignored.

    The spread is the standard deviation (ddof=1) of the deviations from the circular mean,
    each wrapped to (-180, 180]; NaN for fewer than two values (mean NaN for none)."""
    a = np.asarray(deg, float).ravel()
    a = a[np.isfinite(a)]
    if len(a) == 0:
        return float("nan"), float("nan")
    r = np.radians(a)
    m = float(np.degrees(np.arctan2(np.sin(r).mean(), np.cos(r).mean())) % 360.0)
    sd = float(np.std(wrap180(a - m), ddof=1)) if len(a) > 1 else float("nan")
    return m, sd


def coverage_profiles(phi, half_width, group, n_groups: int, bin_deg: float) -> np.ndarray:
    """Angular coverage of balls, per group: (n_groups, n_bins) sums over balls of a box.

    Ball j covers the arc [phi_j - h_j, phi_j + h_j] (h_j its angular half-width, its
    "shadow" seen from the axis, asin(r/rho)); bin k = [k b, (k+1) b) gets +1 from every
    ball whose arc holds it (arcs quantised to whole bins, circular). Callers divide by
    the frames in a group to get the mean number of balls covering an angle per frame.
    """
    nb = int(round(360.0 / bin_deg))
    b = 360.0 / nb
    phi = np.asarray(phi, float) % 360.0
    half = np.minimum(np.asarray(half_width, float), 179.0)
    s = np.floor((phi - half) / b).astype(np.int64)
    e = np.floor((phi + half) / b).astype(np.int64)
    wrapped = (s < 0) | (e >= nb)
    s, e = s % nb, e % nb
    g = np.asarray(group, np.int64) * (nb + 1)
    diff = np.zeros(n_groups * (nb + 1))
    np.add.at(diff, g + s, 1.0)
    np.add.at(diff, g + e + 1, -1.0)
    np.add.at(diff, g[wrapped], 1.0)
    return np.cumsum(diff.reshape(n_groups, nb + 1), axis=1)[:, :nb]


def smooth_circular(profile: np.ndarray, width_bins: int) -> np.ndarray:
    """Circular moving average over ``width_bins`` bins (odd; <= 1 means none), last axis."""
    w = int(width_bins) | 1
    if w <= 1:
        return np.asarray(profile, float)
    p = np.asarray(profile, float)
    k = w // 2
    ext = np.concatenate([p[..., -k:], p, p[..., :k]], axis=-1)
    c = np.cumsum(np.concatenate([np.zeros(p.shape[:-1] + (1,)), ext], axis=-1), axis=-1)
    return (c[..., w:] - c[..., :-w]) / w


def plateau(profile: np.ndarray, floor: float = 0.2) -> float:
    """Plateau of a profile: median of the values at or above ``floor`` x its maximum (0 if empty)."""
    p = np.asarray(profile, float)
    top = p.max() if p.size else 0.0
    if not top > 0:
        return 0.0
    return float(np.median(p[p >= floor * top]))


def edge(profile: np.ndarray, start: int, step: int, level: float, min_run: int = 1) -> float:
    """Fractional bin position where a circular profile falls below ``level`` for good, walking
    from bin ``start`` by ``step`` (+1 / -1): the first bin that starts a run of at least ``min_run``
    consecutive bins below the level (shorter dips, e.g. gaps between single balls, are walked
    through); linear interpolation between it and the bin before it. NaN if no such run (or the
    start is below the level)."""
    n = len(profile)
    m = max(1, min(int(min_run), n))
    idx = (start + step * np.arange(n + m)) % n
    vals = np.asarray(profile, float)[idx]
    if not level > 0 or vals[0] < level:
        return float("nan")
    c = np.concatenate([[0], np.cumsum(vals < level)])
    runs = np.flatnonzero(c[m:n + m] - c[:n] == m)  # bins k .. k+m-1 all below
    if len(runs) == 0:
        return float("nan")
    k = runs[0]
    v0, v1 = vals[k - 1], vals[k]
    frac = (v0 - level) / (v0 - v1) if v0 != v1 else 0.0
    return float(start + step * (k - 1 + frac))


def bins_to_deg(pos_bins: float, n_bins: int) -> float:
    """Fractional bin position -> angle of that point [deg] (bin k's centre is (k + 1/2) b)."""
    return float(((pos_bins + 0.5) * 360.0 / n_bins) % 360.0) if np.isfinite(pos_bins) else float("nan")


# ---------------------------------------------------------------------------- kinematics
def flight_intervals(positions, velocities, time, gravity: float = STANDARD_GRAVITY,
                     acc_tol: float = 0.2) -> np.ndarray:
    """Free flight between consecutive frames: bool (F-1, N); interval j is frames j -> j+1.

    Cross-section components only (an axial wrap of a periodic slab cannot spoil it).
    Ball i is in free flight over interval j when its mean acceleration there is gravity,
        | (v_{j+1} - v_j) / dt_j - g | <= acc_tol * |g|,   g = (0, -gravity),
    and its displacement obeys constant acceleration (trapezoidal rule, exact for a parabola),
        | x_{j+1} - x_j - (v_j + v_{j+1}) dt_j / 2 | <= acc_tol * |g| * dt_j^2.
    A ball in any contact during the interval (support, impact) has another mean acceleration.
    """
    x = np.asarray(positions, float)[..., :2]
    v = np.asarray(velocities, float)[..., :2]
    t = np.asarray(time, float)
    if x.shape[0] < 2:
        return np.zeros((0,) + x.shape[1:2], dtype=bool)
    dt = np.diff(t)[:, None, None]
    if not np.all(dt > 0):
        raise ValueError("frame times must increase")
    g = np.array([0.0, -gravity])
    acc_ok = np.linalg.norm((v[1:] - v[:-1]) / dt - g, axis=-1) <= acc_tol * gravity
    dx = x[1:] - x[:-1] - 0.5 * (v[1:] + v[:-1]) * dt
    pos_ok = np.linalg.norm(dx, axis=-1) <= acc_tol * gravity * dt[..., 0] ** 2
    return acc_ok & pos_ok


def flight_frames(intervals: np.ndarray, n_frames: int) -> np.ndarray:
    """Frame-level free flight (F, N): a frame is in flight when every interval next to it is
    (both for an inner frame, so at least two consecutive flight intervals; the one for the
    first and last frames)."""
    n = intervals.shape[1] if intervals.ndim == 2 else 0
    out = np.zeros((n_frames, n), dtype=bool)
    if n_frames < 2:
        return out
    out[0] = intervals[0]
    out[-1] = intervals[-1]
    out[1:-1] = intervals[:-1] & intervals[1:]
    return out


def goes_round(phi_deg, rho, time, omega: float, rate_tol: float = 0.05, rho_tol: float = np.inf) -> np.ndarray:
    """Balls going round with the mill: bool (F, N).

    Windows of one revolution, frames [s, s + m] with m = round(T / dt) (T = 2 pi/omega, dt the
    median frame interval; no ball is flagged when the frames span less than a revolution). Ball i goes round in a window
    when its angle advances with the liner, travel / (omega (t_{s+m} - t_s)) >= 1 - rate_tol
    (travel unwrapped along the frames in the liner's sense; phi_deg rotation-sense angles of
    the cw-equivalent frame, where the liner moves to decreasing phi; frames must be closer than
    half a turn apart), at a steady distance from the axis, max rho - min rho <= rho_tol.
    A frame is flagged when some such window holds it.
    """
    t = np.asarray(time, float)
    rho = np.asarray(rho, float)
    f_ = len(t)
    out = np.zeros(rho.shape, bool)
    if f_ < 2 or not omega > 0:
        return out
    travel = -np.unwrap(np.radians(np.asarray(phi_deg, float)), axis=0)  # along the liner's motion
    dt = float(np.median(np.diff(t)))
    m = max(1, int(round(2.0 * np.pi / omega / dt)))
    if m > f_ - 1:  # less than a revolution of frames: nobody can be seen to go round
        return out
    nw = f_ - m  # windows [s, s+m], s = 0 .. nw-1
    rate = (travel[m:] - travel[:nw]) / (omega * (t[m:] - t[:nw]))[:, None]
    lo, hi = rho[:nw].copy(), rho[:nw].copy()
    for j in range(1, m + 1):  # running min/max over each window, O(F N) memory
        np.minimum(lo, rho[j:j + nw], out=lo)
        np.maximum(hi, rho[j:j + nw], out=hi)
    ok = (rate >= 1.0 - rate_tol) & (hi - lo <= rho_tol)
    mark = np.zeros((f_ + 1,) + rho.shape[1:], np.int64)
    mark[:nw] += ok
    mark[m + 1:m + 1 + nw] -= ok
    return np.cumsum(mark, axis=0)[:f_] > 0
