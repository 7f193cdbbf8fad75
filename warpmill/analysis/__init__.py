"""Post-processing of run files: load behaviour of the charge (``load``) and its angle
conventions and kinematic helpers (``angles``). Pure numpy."""

from .angles import circ_mean_std, convert, study_angle
from .load import (CASCADING, CATARACTING, CENTRIFUGING, EN_MASSE, REGIMES, analyse_run, dem_frame,
                   dynamic_angle_of_repose, impact_toe, particle_paths, position_density, regime_fractions,
                   shoulder_toe)

__all__ = [
    "CASCADING", "CATARACTING", "CENTRIFUGING", "EN_MASSE", "REGIMES", "analyse_run", "circ_mean_std",
    "convert", "dem_frame", "dynamic_angle_of_repose", "impact_toe", "particle_paths", "position_density",
    "regime_fractions", "shoulder_toe", "study_angle",
]
