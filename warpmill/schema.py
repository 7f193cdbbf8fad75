"""The collision-event schema and the liner's element numbering, in one place (no Warp).

Used by the kernels (``kernels/events.py`` builds its ``Event`` struct from
``EVENT_FIELDS``), the engine, the run file (``io.py``), the spectra
(``analysis/spectra.py``) and the sweep workers (``sweep/worker.py``).

An event runs from a contact's first touch (t0) to its separation (t1).
"""

from __future__ import annotations

import numpy as np

KIND_BALL_BALL = 0
KIND_BALL_LIFTER = 1
"""Lifter faces, lifter corners and the edges/vertices of a polyline liner."""
KIND_BALL_SHELL = 2
KIND_BALL_ENDWALL = 3
KIND_NAMES = ("ball-ball", "ball-lifter", "ball-shell", "ball-endwall")
"""Name of each kind, indexed by kind."""

EVENT_FIELDS = (
    ("kind", "i4", "1", "event kind (KIND_NAMES)"),
    ("world", "i4", "1", "world of the batch"),
    ("i", "i4", "1", "ball"),
    ("j", "i4", "1", "partner: ball index (ball-ball) or liner element id (ELEMENT ids)"),
    ("t0", "f8", "s", "first touch"),
    ("t1", "f8", "s", "separation"),
    ("e_imp", "f8", "J", "impact energy 1/2 m* v_n^2 at first touch"),
    ("dn", "f8", "J", "normal dissipation"),
    ("dt", "f8", "J", "tangential dissipation"),
)
"""(name, numpy type, unit, meaning) of each column of the event table."""

EVENT_DTYPE = np.dtype([(name, typ) for name, typ, _, _ in EVENT_FIELDS])
EVENT_UNITS = {name: (f"{unit} ({what})" if unit == "J" else unit) for name, _, unit, what in EVENT_FIELDS}
"""Unit of each column (the run file's ``units`` attrs); the energies, which share the unit J,
with their meaning."""

# Liner elements of a world: the shell circle, the two end walls, then the world's
# segments (lifter faces / polyline edges, ids FIRST_ELEMENT_ID + k over the whole
# batch) and after all segments of the batch its convex corners.
SHELL_ID = 0
ENDWALL0_ID = 1
ENDWALL1_ID = 2
FIRST_ELEMENT_ID = 3

CORNER_TOL = 1.0e-8
"""A liner segment ends at a corner when the squared distance of its end from the corner is at
most this fraction of its squared length (the ends coincide within 1e-4 of its length)."""


def element_kind(elem):
    """Event kind of a contact with liner element(s) ``elem`` (numpy)."""
    elem = np.asarray(elem)
    return np.where(elem == SHELL_ID, KIND_BALL_SHELL,
                    np.where(elem < FIRST_ELEMENT_ID, KIND_BALL_ENDWALL, KIND_BALL_LIFTER))
