"""Toe, shoulder and dynamic-angle-of-repose overlays, from a window of frames.

The definitions are those of ``warpmill.analysis.load`` (``shoulder_toe``: coverage profiles of
the outer annulus; ``dynamic_angle_of_repose``: the toe-shoulder chord); this module only calls
them on the viewer's rolling window, so the overlays are exactly the analysis of those frames.
Angles are in degrees, study convention (12 o'clock 0, 9 o'clock 90, whatever the sense of
rotation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Overlay:
    """Overlay values of a window of frames (NaN where the analysis gives none)."""

    toe_deg: float = math.nan
    shoulder_deg: float = math.nan
    impact_toe_deg: float = math.nan
    repose_deg: float = math.nan
    """Dynamic angle of repose of the toe-shoulder chord against the horizontal [deg]."""
    t_from: float = math.nan
    t_to: float = math.nan
    n_frames: int = 0
    frames: np.ndarray | None = None
    """Indices of the window's frames in a run file (FileSource), else None."""
    window: tuple | None = None
    """(times, positions, velocities, |omega|) the values were computed from, when kept (live
    viewer: a check that the overlays are the analysis of these frames)."""
    pdp: np.ndarray | None = None
    """Position density of the window (``analysis.load.position_density``: H[i, j], x bins i,
    y bins j over [-R, R]^2), when asked for."""

    @staticmethod
    def point(angle_deg: float, radius: float) -> tuple[float, float]:
        """(x, y) [m] of the point at study angle ``angle_deg`` and ``radius`` from the axis."""
        a = math.radians(angle_deg)
        return -radius * math.sin(a), radius * math.cos(a)

    def lines(self, radius: float) -> dict:
        """Name -> ((x0, y0), (x1, y1)) of the overlay lines that are defined: "toe" and "shoulder"
        from the axis to the shell, "repose" the chord from the toe point to the shoulder point."""
        out = {}
        for name, ang in (("toe", self.toe_deg), ("shoulder", self.shoulder_deg)):
            if math.isfinite(ang):
                out[name] = ((0.0, 0.0), self.point(ang, radius))
        if "toe" in out and "shoulder" in out:
            out["repose"] = (out["toe"][1], out["shoulder"][1])
        return out


def no_overlay() -> Overlay:
    return Overlay()


def compute_overlay(info, times, positions, velocities, omega_abs: float, frames=None, pdp: bool = False,
                    keep_window: bool = False) -> Overlay:
    """Overlays of frames (F, N, 3) of one mill (``info``: viewer.frames.MillInfo) turning at
    |omega| = ``omega_abs`` [rad/s]; ``pdp`` adds the position density of the frames,
    ``keep_window`` keeps the frames in ``Overlay.window``."""
    from warpmill.analysis.load import dynamic_angle_of_repose, position_density, shoulder_toe

    t = np.asarray(times, float)
    h = None
    if pdp and len(t):
        h = position_density(positions, info.mill_radius, ball_radius=float(np.median(info.radii)))[0]
    if len(t) < 2 or not omega_abs > 0:
        return Overlay(n_frames=len(t), pdp=h)
    with np.errstate(all="ignore"):
        st = shoulder_toe(positions, velocities, info.radii, info.mill_radius, info.inner_radius, omega_abs,
                          info.direction, time=t, gravity=info.gravity)
        toe, sh = float(st["toe_deg"]), float(st["shoulder_deg"])
        rep = math.nan
        if math.isfinite(toe) and math.isfinite(sh):
            rep = float(dynamic_angle_of_repose(positions, info.radii, info.mill_radius, toe, sh,
                                                info.direction)["chord_deg"])
    return Overlay(toe_deg=toe, shoulder_deg=sh, impact_toe_deg=float(st["impact_toe_deg"]), repose_deg=rep,
                   t_from=float(t[0]), t_to=float(t[-1]), n_frames=len(t),
                   frames=None if frames is None else np.asarray(frames), pdp=h,
                   window=(t, positions, velocities, float(omega_abs)) if keep_window else None)
