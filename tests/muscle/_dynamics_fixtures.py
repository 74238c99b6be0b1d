"""Test helpers for bonemech.muscle: tiny MuscleParameters built in code and the
Thelen2003Muscle parameters of gait2392 through the importer."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from bonemech.model.muscle_parameters import MuscleParameters

THELEN_DEFAULTS = dict(  # OpenSim 4.6 Thelen2003Muscle::constructProperties
    FmaxTendonStrain=0.033, FmaxMuscleStrain=0.6, KshapeActive=0.45, KshapePassive=5.0,
    Af=0.25, Flen=1.8, fv_linear_extrap_threshold=0.95,
)


def tiny_params(n=3, *, model_class="Thelen2003Muscle", **overrides) -> MuscleParameters:
    """n muscles with plausible, distinct parameters."""
    i = np.arange(n, dtype=float)
    kw = dict(
        names=tuple(f"m{k}" for k in range(n)),
        model_class=(model_class,) * n,
        max_isometric_force=1000.0 + 200.0 * i,
        optimal_fiber_length=0.08 + 0.01 * i,
        tendon_slack_length=0.20 + 0.05 * i,
        pennation_angle_at_optimal=0.05 + 0.08 * i,
        max_contraction_velocity=np.full(n, 10.0),
        activation_time_constant=np.full(n, 0.01),
        deactivation_time_constant=np.full(n, 0.04),
        minimum_activation=np.full(n, 0.01),
        curve_parameters=tuple(dict(THELEN_DEFAULTS) for _ in range(n)),
    )
    kw.update(overrides)
    for k in list(kw):
        if isinstance(kw[k], np.ndarray):
            kw[k] = np.asarray(kw[k], dtype=float)
    return MuscleParameters(**kw)


@lru_cache(maxsize=2)
def gait2392_thelen_params(osim_path: str) -> MuscleParameters:
    """The model's muscle parameters, through the importer (whose parameters are
    checked against OpenSim in tests/io/test_osim.py)."""
    from bonemech.io.osim import read_osim

    return read_osim(Path(osim_path)).muscle_parameters
