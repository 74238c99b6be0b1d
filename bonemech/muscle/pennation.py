"""Constant-height (fixed-width) pennation, as OpenSim's MuscleFixedWidthPennationModel.

The fibres and the tendon meet at the pennation angle ``alpha``; the height of the
fibre panel (parallelogram) stays constant as the fibre changes length
(opensim-core ``OpenSim/Actuators/MuscleFixedWidthPennationModel.cpp``;
Millard et al. 2013, J Biomech Eng 135(2), eq. 8)::

    h = l_opt * sin(alpha_opt)                  (parallelogram height)
    sin(alpha) = h / l_fiber
    l_fiber * cos(alpha) + l_tendon = l_mtu     (along-tendon projection)

OpenSim keeps the angle below a maximum pennation angle (property
``maximum_pennation_angle``, default ``acos(0.1)`` = 84.26 degrees, in both
Thelen2003Muscle and Millard2012EquilibriumMuscle) and so the fibre above a
minimum length. The geometric functions here use the pennation model's own
minimum (:func:`pennation_minimum_fiber_length`), as OpenSim's pennation model
does; :func:`minimum_fiber_length` gives the muscle class's clamp
(apply it with :func:`clamp_fiber_length`):

* pennation-model minimum: ``h / sin(maximum_pennation_angle)`` (0 for a
  muscle without pennation);
* Millard2012 muscles also clamp at the start of the active force-length curve,
  ``min_norm_active_fiber_length * l_opt``, and at SimTK's SignificantReal
  (Millard2012EquilibriumMuscle::extendFinalizeFromProperties);
* De Groote-Fregly 2016 muscles do not clamp the fibre length in OpenSim; their
  minimum is the pennation-model one.

Shapes and units
----------------
Lengths in m, velocities in m/s, angles in rad. Per-muscle arrays have shape
``(n_muscles,)``; state arrays broadcast over ``(..., n_muscles)`` (last axis
muscles), typically ``(n_frames, n_muscles)``.
"""

from __future__ import annotations

import numpy as np

from bonemech.errors import DataError

__all__ = [
    "DEFAULT_MAXIMUM_PENNATION_ANGLE",
    "validate_muscle_parameters",
    "parallelogram_height",
    "maximum_pennation_angle",
    "minimum_fiber_length",
    "pennation_minimum_fiber_length",
    "minimum_fiber_length_along_tendon",
    "clamp_fiber_length",
    "fiber_length_from_mtu",
    "pennation_angle",
    "fiber_length_along_tendon",
    "tendon_length",
    "fiber_velocity_from_along_tendon",
    "pennation_angular_velocity",
    "fiber_velocity_along_tendon",
]

from bonemech.model.muscle_validation import (  # noqa: F401  (re-exported; the model reader checks with them)
    _EPS,
    _SIGNIFICANT_REAL,
    DEFAULT_MAXIMUM_PENNATION_ANGLE,
    maximum_pennation_angle,
    validate_muscle_parameters,
)


def parallelogram_height(params) -> np.ndarray:
    """Constant fibre-panel height ``l_opt * sin(alpha_opt)``, shape (n_muscles,), m."""
    return np.asarray(params.optimal_fiber_length, float) * np.sin(
        np.asarray(params.pennation_angle_at_optimal, float)
    )


def fiber_length_from_along_tendon(l_along, h):
    """Fibre length ``sqrt(h^2 + l_along^2)`` (m) from its projection on the tendon ``l_along``
    (m) and the panel height ``h`` (:func:`parallelogram_height`): the fixed-width pennation
    model (MuscleFixedWidthPennationModel::calcFiberLength, without its clamp)."""
    return np.sqrt(h * h + l_along * l_along)


def along_tendon_length(l_fiber, h):
    """The fibre's projection on the tendon ``l cos(alpha) = sqrt(max(l^2 - h^2, 0))`` (m), the
    inverse of :func:`fiber_length_from_along_tendon` (0 for a fibre shorter than ``h``)."""
    return np.sqrt(np.maximum(l_fiber * l_fiber - h * h, 0.0))


def pennation_minimum_fiber_length(params) -> np.ndarray:
    """The pennation model's minimum fibre length, shape (n_muscles,), m.

    ``h / sin(maximum_pennation_angle)``, or ``0.01 l_opt`` when the maximum
    angle is 0 (MuscleFixedWidthPennationModel::extendFinalizeFromProperties).
    The pennation functions of this module use this bound.
    """
    l_opt = np.asarray(params.optimal_fiber_length, float)
    h = parallelogram_height(params)
    mx = maximum_pennation_angle(params)
    return np.where(mx > _SIGNIFICANT_REAL, h / np.where(mx > 0, np.sin(mx), 1.0), 0.01 * l_opt)


def minimum_fiber_length(params, curves=None) -> np.ndarray:
    """Fibre length below which the muscle class clamps the fibre, shape (n_muscles,), m.

    The pennation model's minimum, raised for Millard2012 muscles to
    ``max(SignificantReal, min_norm_active_fiber_length * l_opt, ...)``. Apply it
    with :func:`clamp_fiber_length`.

    Parameters
    ----------
    params : MuscleParameters
    curves : CurveSet, optional
        When given, its ``family`` decides which muscles also clamp at
        ``min_norm_active_fiber_length * l_opt`` ("millard2012"); otherwise the
        ``model_class`` decides.
    """
    validate_muscle_parameters(params)
    l_opt = np.asarray(params.optimal_fiber_length, float)
    pen_min = pennation_minimum_fiber_length(params)
    if curves is not None:
        millard = np.array([f == "millard2012" for f in curves.family])
        active_min = curves.min_norm_fiber_length() * l_opt
    else:
        from bonemech.model.muscle_classes import MUSCLE_CLASSES

        millard = np.array([c in MUSCLE_CLASSES and MUSCLE_CLASSES[c].family == "millard2012"
                            for c in params.model_class])
        active_min = np.zeros_like(l_opt)
        if millard.any():
            from bonemech.muscle.curves import curves_for  # local: avoid a module cycle

            sub = np.flatnonzero(millard)
            active_min[sub] = curves_for(params.subset(sub)).min_norm_fiber_length() * l_opt[sub]
    return np.where(millard, np.maximum(_SIGNIFICANT_REAL, np.maximum(active_min, pen_min)), pen_min)


def _state(x, n, name):
    a = np.asarray(x, dtype=float)
    if a.ndim and a.shape[-1] not in (1, n):
        raise DataError(f"argument {name}: last axis must be muscles (length {n}), found shape {a.shape}")
    return a


def pennation_angle(l_fiber, params) -> np.ndarray:
    """Pennation angle at fibre length ``l_fiber`` (m), shape (..., n_muscles), rad.

    ``asin(h / l_fiber)``, held at the maximum pennation angle when the fibre is
    at or below its minimum length (MuscleFixedWidthPennationModel::calcPennationAngle);
    exactly 0 for muscles without pennation.
    """
    validate_muscle_parameters(params)
    n = params.n_muscles
    l = _state(l_fiber, n, "l_fiber")
    h = parallelogram_height(params)
    mx = maximum_pennation_angle(params)
    lmin = pennation_minimum_fiber_length(params)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = h / l
    phi = np.where((l > lmin) & (s < np.sin(mx)), np.arcsin(np.clip(s, -1.0, 1.0)), mx)
    pennated = np.asarray(params.pennation_angle_at_optimal, float) > _EPS
    return np.where(pennated, phi, 0.0)


def fiber_length_along_tendon(l_fiber, params) -> np.ndarray:
    """Fibre length projected on the tendon, ``l_fiber * cos(alpha)``, (..., n_muscles), m."""
    return np.asarray(l_fiber, float) * np.cos(pennation_angle(l_fiber, params))


def tendon_length(l_mtu, l_fiber, params) -> np.ndarray:
    """Tendon length ``l_mtu - l_fiber cos(alpha)``, shape (..., n_muscles), m."""
    return np.asarray(l_mtu, float) - fiber_length_along_tendon(l_fiber, params)


def minimum_fiber_length_along_tendon(params, min_fiber_length=None) -> np.ndarray:
    """Projection of a minimum fibre length on the tendon, shape (n_muscles,), m.

    Default: the pennation model's minimum (projected at the maximum angle).
    """
    lmin = pennation_minimum_fiber_length(params) if min_fiber_length is None else np.asarray(min_fiber_length, float)
    return lmin * np.cos(pennation_angle(lmin, params))


def clamp_fiber_length(l_fiber, params, min_fiber_length=None) -> np.ndarray:
    """``max(l_fiber, minimum fibre length)``, shape (..., n_muscles), m.

    Default bound: the muscle class's :func:`minimum_fiber_length`.
    """
    lmin = minimum_fiber_length(params) if min_fiber_length is None else np.asarray(min_fiber_length, float)
    return np.maximum(np.asarray(l_fiber, float), lmin)


def fiber_length_from_mtu(l_mtu, l_tendon, params, min_fiber_length=None) -> np.ndarray:
    """Fibre length from the musculotendon and tendon lengths (m), shape (..., n_muscles).

    ``sqrt(h^2 + (l_mtu - l_tendon)^2)``; when the along-tendon projection
    ``l_mtu - l_tendon`` is below the minimum fibre length's projection the
    minimum fibre length is returned (MuscleFixedWidthPennationModel::calcFiberLength).
    For a rigid tendon pass ``l_tendon = params.tendon_slack_length``.

    Parameters
    ----------
    l_mtu : array_like, (..., n_muscles)
        Musculotendon (path) length, m.
    l_tendon : array_like, broadcastable to l_mtu
        Tendon length, m.
    min_fiber_length : array_like (n_muscles,), optional
        Lower bound; default the pennation model's minimum
        (:func:`pennation_minimum_fiber_length`), as OpenSim's pennation model.
        Pass :func:`minimum_fiber_length` for the muscle class's clamp.
    """
    validate_muscle_parameters(params)
    n = params.n_muscles
    lm = _state(l_mtu, n, "l_mtu")
    lt = _state(l_tendon, n, "l_tendon")
    lmin = pennation_minimum_fiber_length(params) if min_fiber_length is None else np.asarray(min_fiber_length, float)
    lmin_at = minimum_fiber_length_along_tendon(params, lmin)
    h = parallelogram_height(params)
    l_at = lm - lt
    return np.where(l_at >= lmin_at, fiber_length_from_along_tendon(l_at, h), lmin + 0.0 * l_at)


def fiber_velocity_from_along_tendon(v_along, l_fiber, params) -> np.ndarray:
    """Fibre lengthening velocity from its along-tendon velocity (m/s), (..., n_muscles).

    With constant height, ``d/dt(l cos alpha) = v_fiber / cos(alpha)``, so
    ``v_fiber = v_along * cos(alpha)`` (MuscleFixedWidthPennationModel::calcFiberVelocity,
    where ``v_along = v_mtu - v_tendon``; for a rigid tendon ``v_along = v_mtu``).
    """
    return np.asarray(v_along, float) * np.cos(pennation_angle(l_fiber, params))


def pennation_angular_velocity(l_fiber, v_fiber, params) -> np.ndarray:
    """Rate of change of the pennation angle, ``-(v_fiber / l_fiber) tan(alpha)``, rad/s.

    (MuscleFixedWidthPennationModel::calcPennationAngularVelocity; 0 for
    muscles without pennation.) Shapes (..., n_muscles).
    """
    phi = pennation_angle(l_fiber, params)
    return -(np.asarray(v_fiber, float) / np.asarray(l_fiber, float)) * np.tan(phi)


def fiber_velocity_along_tendon(l_fiber, v_fiber, params) -> np.ndarray:
    """Along-tendon fibre velocity ``v cos(alpha) - l sin(alpha) d(alpha)/dt``, m/s.

    (MuscleFixedWidthPennationModel::calcFiberVelocityAlongTendon.) Shapes (..., n_muscles).
    """
    l = np.asarray(l_fiber, float)
    v = np.asarray(v_fiber, float)
    phi = pennation_angle(l, params)
    dphi = -(v / l) * np.tan(phi)
    return v * np.cos(phi) - l * np.sin(phi) * dphi
