"""Colours shared by every backend (browser viewer, video renderer), so both show the same thing.

Balls are coloured by speed (a blue -> cyan -> green -> yellow -> red ramp from 0 to
``speed_scale``) or by size (one colour per distinct diameter). ``speed_scale`` is twice the
critical tip speed of a ball centre at the shell, 2 omega_c (R - r): balls thrown off the
shoulder reach about that before they land on the toe.
"""

from __future__ import annotations

import numpy as np

COLOURINGS = ("speed", "size")

BACKGROUND = (16, 18, 22)
"""Outside the mill and behind the text panel."""
INTERIOR = (34, 38, 46)
"""The free space inside the mill (and the back end wall of a 3D mill)."""
SHELL = (112, 118, 128)
LINER = (150, 156, 166)
"""Lifters and polyline liners."""
TEXT = (230, 232, 236)
TEXT_DIM = (150, 154, 162)
TOE = (255, 120, 60)
SHOULDER = (90, 200, 255)
REPOSE = (255, 230, 90)
POWER_ROUTES = {"torque": (255, 120, 60), "balance": (90, 200, 255), "dissipation": (140, 220, 110)}

_RAMP = np.array([(40, 90, 225), (40, 190, 230), (110, 215, 95), (250, 205, 45), (230, 60, 40)], float)
SIZE_COLOURS = np.array([(235, 130, 60), (80, 165, 235), (125, 205, 95), (205, 100, 210), (240, 205, 70),
                         (90, 210, 190), (230, 90, 110), (170, 170, 240)], np.uint8)


def _lut(n: int = 256) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    k = np.linspace(0.0, 1.0, len(_RAMP))
    return np.stack([np.interp(t, k, _RAMP[:, c]) for c in range(3)], 1).round().astype(np.uint8)


SPEED_LUT = _lut()
"""(256, 3) uint8: speed colour ramp, index 0 = at rest, 255 = ``speed_scale`` and above."""


def speed_colours(speeds: np.ndarray, scale: float) -> np.ndarray:
    """(n, 3) uint8 colours of ball speeds [m/s] on the ramp 0 .. scale."""
    idx = np.clip(np.asarray(speeds, float) / max(scale, 1e-12) * 255.0, 0, 255).astype(np.int64)
    return SPEED_LUT[idx]


def size_colours(size_index: np.ndarray) -> np.ndarray:
    """(n, 3) uint8 colours of balls by the index of their diameter among the distinct sizes."""
    return SIZE_COLOURS[np.asarray(size_index, np.int64) % len(SIZE_COLOURS)]


def ball_colours(frame, colouring: str = "speed") -> np.ndarray:
    """(n, 3) uint8 colours of the balls of a Frame ("speed" or "size")."""
    if colouring == "speed":
        return speed_colours(frame.speeds, frame.info.speed_scale)
    if colouring == "size":
        return size_colours(frame.info.size_index)
    raise ValueError(f"colouring = {colouring!r}: must be one of {', '.join(COLOURINGS)}")


def heat_colours(values: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 heat-map colours of values in [0, 1] (PDP): dark -> red -> yellow -> white."""
    v = np.clip(np.asarray(values, float), 0.0, 1.0)
    anchors = np.array([INTERIOR, (120, 30, 60), (220, 70, 40), (250, 200, 60), (255, 255, 235)], float)
    k = np.linspace(0, 1, len(anchors))
    return np.stack([np.interp(v, k, anchors[:, c]) for c in range(3)], -1).round().astype(np.uint8)
