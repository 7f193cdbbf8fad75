"""Analytic facts of the mill and of the linear spring-dashpot law (SPEC §1).

These are the formulas the engine sizes itself with and the tests check against.
They live here, not in the kernels, so a test can compare a kernel's result with
physics that the kernel did not compute.
"""

from __future__ import annotations

import math


def damping_ratio(e: float) -> float:
    """Damping ratio of the linear dashpot that gives restitution ``e``.

    zeta = -ln e / sqrt(pi^2 + ln^2 e); e = 1 gives 0, e -> 0 gives 1.
    """
    if not 0.0 < e <= 1.0:
        raise ValueError(f"restitution must be in (0, 1], got {e}")
    le = math.log(e)
    return -le / math.sqrt(math.pi**2 + le * le)


def contact_time(k_n: float, m_eff: float, e: float) -> float:
    """Duration of a head-on contact of the linear law, t_c = pi / (omega_n sqrt(1 - zeta^2)) [s]."""
    zeta = damping_ratio(e)
    omega_n = math.sqrt(k_n / m_eff)
    return math.pi / (omega_n * math.sqrt(1.0 - zeta * zeta))


def sphere_mass(d: float, density: float) -> float:
    """Mass of a sphere of diameter ``d`` [kg]."""
    return density * math.pi * d**3 / 6.0


STANDARD_GRAVITY = 9.81
"""m/s^2: the study's gravity (SPEC section 1), the default ``mill.gravity``."""


def critical_speed_rpm(mill_diameter: float, ball_diameter: float, gravity: float = STANDARD_GRAVITY) -> float:
    """Critical speed N_c [rpm]: a ball centre on the shell (radius R - r) feels 1 g,
    omega_c^2 (R - r) = g, so N_c = 60/(2 pi) sqrt(g / (R - r)) with R = D/2, r = d/2.

    With g = 9.81 m/s^2 this is the study's N_c = 42.3 / sqrt(D - d) (D, d in metres):
    60/(2 pi) sqrt(2 g) = 42.297.  Without gravity (g = 0) there is no critical speed: 0.
    """
    if mill_diameter <= ball_diameter:
        raise ValueError("mill diameter must exceed the ball diameter")
    if not gravity >= 0:
        raise ValueError(f"gravity must be >= 0, got {gravity}")
    return 60.0 / (2.0 * math.pi) * math.sqrt(gravity / (0.5 * (mill_diameter - ball_diameter)))


def rpm_to_rad_s(rpm: float) -> float:
    return rpm * 2.0 * math.pi / 60.0


# Packing fractions used to turn a bulk filling J into a ball count.  J is the
# bulk volume (voids included) as a fraction of the mill volume (SPEC §1).
PACKING_3D = 0.60
"""Solid fraction of a poured bed of mono-size spheres (random loose-to-poured)."""
PACKING_2D = 0.82
"""Area fraction of a poured bed of mono-size discs."""
