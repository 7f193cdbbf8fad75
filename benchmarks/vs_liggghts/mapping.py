"""warpmill's contact law -> LIGGGHTS ``gran model hooke/stiffness tangential history``.

warpmill (kernels/law.py, README "Contact law"), per pair with effective mass m* (m_i m_j / (m_i + m_j)
ball-ball, m_i against the liner):

    F_n = k_n delta + c_n v_app,  c_n = 2 zeta sqrt(m* k_n),  zeta = -ln e / sqrt(pi^2 + ln^2 e)
    F_t = -k_s xi - c_t v_t,      c_t = 2 zeta sqrt(m* k_s)       (same zeta, the pair's e)

LIGGGHTS 3.8 hooke/stiffness (src/normal_model_hooke_stiffness.h; doc gran_model_hooke_stiffness):
with the default ``absolute_damping off`` the per-type-pair properties ``gamman`` and ``gammat`` are
damping *per unit effective mass* [1/s]: the dashpots are ``meff * gamman`` and ``meff * gammat``
(meff = m_i m_j / (m_i + m_j) between particles, the particle's mass against a wall).  So

    gamman = c_n / m* = 2 zeta sqrt(k_n / m*),   gammat = c_t / m* = 2 zeta sqrt(k_s / m*),

one value per pair of atom types: type 1 = balls, type 2 = the liner mesh.  With one ball size
m* is one number per pair, so the map is exact; a size mix has no single per-unit-mass gamma
(``absolute_damping on`` with ``gamman_abs`` = c_n would still need one m*): refused here.
kn, kt are the stiffnesses [N/m] unchanged (SI units: nktv2p = 1), coefficientFriction = mu.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

BALL, WALL = 1, 2
"""LIGGGHTS atom types: the balls and the liner's material."""


def damping_ratio(e: float) -> float:
    """zeta of restitution e (the same formula as warpmill.physics.damping_ratio)."""
    le = math.log(e)
    return -le / math.sqrt(math.pi ** 2 + le * le)


def gamma_per_mass(k: float, m_eff: float, e: float) -> float:
    """LIGGGHTS hooke/stiffness damping per unit effective mass [1/s] equal to warpmill's
    dashpot 2 zeta sqrt(m* k) of stiffness k, restitution e: 2 zeta sqrt(k / m*)."""
    return 2.0 * damping_ratio(e) * math.sqrt(k / m_eff)


def restitution_of(gamma: float, k: float, m_eff: float) -> float:
    """Head-on restitution of a linear spring k with dashpot m* gamma: exp(-zeta pi / sqrt(1 - zeta^2)),
    zeta = gamma / (2 sqrt(k / m*)) (the inverse of gamma_per_mass, for checks)."""
    zeta = gamma / (2.0 * math.sqrt(k / m_eff))
    return math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))


@dataclass
class PairParams:
    kn: float
    kt: float
    gamman: float
    gammat: float
    friction: float
    m_eff: float
    zeta: float
    c_n: float
    c_t: float


@dataclass
class LiggghtsParams:
    ball_ball: PairParams
    ball_wall: PairParams
    diameter: float
    density: float
    mass: float

    def matrix(self, key: str) -> list[float]:
        """Row-major 2 x 2 per-type-pair values for ``fix property/global KEY peratomtypepair 2``
        (type 1 = balls, type 2 = wall; the unused wall-wall entry copies ball-wall)."""
        bb, bw = getattr(self.ball_ball, key), getattr(self.ball_wall, key)
        return [bb, bw, bw, bw]


def _pair(pm, m_eff: float) -> PairParams:
    zeta = damping_ratio(pm.restitution)
    mu = pm.friction if math.isfinite(pm.friction) else 1e30
    return PairParams(kn=pm.kn, kt=pm.ks, gamman=gamma_per_mass(pm.kn, m_eff, pm.restitution),
                      gammat=gamma_per_mass(pm.ks, m_eff, pm.restitution) if pm.ks > 0 else 0.0,
                      friction=mu, m_eff=m_eff, zeta=zeta, c_n=2.0 * zeta * math.sqrt(m_eff * pm.kn),
                      c_t=2.0 * zeta * math.sqrt(m_eff * pm.ks))


def liggghts_params(scene) -> LiggghtsParams:
    """The LIGGGHTS contact parameters of a (mono-size) warpmill scene."""
    diam, _ = scene.ball_diameters()
    if len(diam) != 1:
        raise ValueError("vs_liggghts maps mono-size charges only (media.sizes has several sizes)")
    for pm in (scene.materials.ball_ball, scene.materials.ball_liner):
        if pm.clip_normal:
            raise ValueError("clip_normal = true: use LIGGGHTS limitForce on; not mapped here")
    d, rho = float(diam[0]), float(scene.media.density)
    m = rho * math.pi * d ** 3 / 6.0
    return LiggghtsParams(ball_ball=_pair(scene.materials.ball_ball, m / 2.0),
                          ball_wall=_pair(scene.materials.ball_liner, m), diameter=d, density=rho, mass=m)
