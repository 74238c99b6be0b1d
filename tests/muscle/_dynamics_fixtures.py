"""Test helpers for bonemech.muscle: tiny MuscleParameters built in code and the
Thelen2003Muscle parameters of gait2392 read straight from the .osim file (until
the lead's importer replaces this)."""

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
    from bonemech.io.xml import parse_xml
    from bonemech.muscle.curves import curve_parameters_from_xml

    root = parse_xml(Path(osim_path))
    rows = []
    for node in root.iter("Thelen2003Muscle"):
        get = lambda tag, d=None: float(node.findtext(tag)) if node.find(tag) is not None else d
        cp = curve_parameters_from_xml(node)
        rows.append(dict(
            name=node.name,
            F=get("max_isometric_force"), lo=get("optimal_fiber_length"),
            ls=get("tendon_slack_length"), al=get("pennation_angle_at_optimal"),
            vm=get("max_contraction_velocity", 10.0),
            ta=get("activation_time_constant", 0.015), td=get("deactivation_time_constant", 0.05),
            amin=get("minimum_activation", 0.01), cp=cp,
        ))
    col = lambda k: np.array([r[k] for r in rows], dtype=float)
    return MuscleParameters(
        names=tuple(r["name"] for r in rows),
        model_class=("Thelen2003Muscle",) * len(rows),
        max_isometric_force=col("F"), optimal_fiber_length=col("lo"),
        tendon_slack_length=col("ls"), pennation_angle_at_optimal=col("al"),
        max_contraction_velocity=col("vm"), activation_time_constant=col("ta"),
        deactivation_time_constant=col("td"), minimum_activation=col("amin"),
        curve_parameters=tuple(r["cp"] for r in rows),
    )
