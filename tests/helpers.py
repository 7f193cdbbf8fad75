"""Scenes and measurements shared by the physics tests (analytic setups only)."""

import math

import numpy as np

from warpmill.scene import default_scene


def scene(dim="2d", **fields):
    """The reference scene with dotted-path overrides, e.g. scene("3d", **{"mill.gravity": 0})."""
    sets = [f"domain.dimension={dim!r}".replace("'", '"')]
    for k, v in fields.items():
        if isinstance(v, str):
            sets.append(f'{k}="{v}"')
        elif isinstance(v, bool):
            sets.append(f"{k}={'true' if v else 'false'}")
        elif isinstance(v, (list, tuple)):
            sets.append(f"{k}={list(v)!r}")
        else:
            sets.append(f"{k}={v!r}")
    return default_scene().with_overrides(sets)


def box_polyline(half: float, tilt_deg: float = 0.0):
    """A closed square box of half-width ``half`` centred on the axis, turned by tilt."""
    c, s = math.cos(math.radians(tilt_deg)), math.sin(math.radians(tilt_deg))
    pts = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return (pts @ np.array([[c, s], [-s, c]])).tolist()


def sphere_mass(d, rho=7800.0):
    return rho * math.pi * d**3 / 6.0


def analytic_contact_time(k, m_eff, e):
    le = math.log(e)
    zeta = -le / math.sqrt(math.pi**2 + le * le)
    return math.pi / (math.sqrt(k / m_eff) * math.sqrt(1.0 - zeta * zeta))


def untracked_touching_pairs(sim):
    """Pairs of balls that touch now but are missing from the Verlet list (should be none)."""
    x = sim.state_numpy()[0]
    r = sim.model.radius
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    touching = (d < r[:, None] + r[None, :]) & ~np.eye(len(x), dtype=bool)
    nb = sim.nbr[sim.nlist].numpy()
    cnt = sim.nbr_count[sim.nlist].numpy()
    listed = np.zeros_like(touching)
    for i in range(len(x)):
        listed[i, nb[i, : cnt[i]]] = True
    return touching & ~listed
