"""Curve parameters of a muscle from its XML element (the keys OpenSim's muscle classes read).

The layout of the returned dict is :mod:`bonemech.muscle.curves`' ``curve_parameters``; only the
keys the file gives appear (absent keys mean OpenSim's default). Used by the model reader, so it
lives in the io layer; :mod:`bonemech.muscle.curves` re-exports it.
"""

from __future__ import annotations

from bonemech.errors import ModelError
from bonemech.io.values import TRUE_FALSE, parse_bool

__all__ = ["curve_parameters_from_xml"]


_THELEN_KEYS = (
    "FmaxTendonStrain",
    "FmaxMuscleStrain",
    "KshapeActive",
    "KshapePassive",
    "Af",
    "Flen",
    "fv_linear_extrap_threshold",
    "maximum_pennation_angle",
)
_MILLARD_CURVE_KEYS = {
    "ActiveForceLengthCurve": (
        "min_norm_active_fiber_length",
        "transition_norm_fiber_length",
        "max_norm_active_fiber_length",
        "shallow_ascending_slope",
        "minimum_value",
    ),
    "ForceVelocityCurve": (
        "concentric_slope_at_vmax",
        "concentric_slope_near_vmax",
        "isometric_slope",
        "eccentric_slope_at_vmax",
        "eccentric_slope_near_vmax",
        "max_eccentric_velocity_force_multiplier",
        "concentric_curviness",
        "eccentric_curviness",
    ),
    "FiberForceLengthCurve": (
        "strain_at_zero_force",
        "strain_at_one_norm_force",
        "stiffness_at_low_force",
        "stiffness_at_one_norm_force",
        "curviness",
    ),
    "TendonForceLengthCurve": (
        "strain_at_one_norm_force",
        "stiffness_at_one_norm_force",
        "norm_force_at_toe_end",
        "curviness",
    ),
}
_MILLARD_KEYS = ("fiber_damping", "maximum_pennation_angle")
_DEGROOTE_KEYS = (
    "active_force_width_scale",
    "passive_fiber_strain_at_one_norm_force",
    "tendon_strain_at_one_norm_force",
    "fiber_damping",
    "ignore_passive_fiber_force",
)
_BOOL_KEYS = {"ignore_passive_fiber_force"}


def _xml_value(node, key):
    text = node.text
    where = node.describe() if hasattr(node, "describe") else f"<{node.tag}>"
    if key in _BOOL_KEYS:
        return parse_bool(text, where, TRUE_FALSE, error=ModelError)
    try:
        return float(text)
    except ValueError:
        raise ModelError(f"{where}: expected a number, found {text!r}; fix the value") from None


def _read_keys(node, keys) -> dict:
    out = {}
    for key in keys:
        child = node.find(key)
        if child is not None and child.text != "":
            out[key] = _xml_value(child, key)
    return out


def curve_parameters_from_xml(muscle_node) -> dict:
    """Curve parameters of one muscle from its XML element.

    Parameters
    ----------
    muscle_node : bonemech.io.xml.Node
        The muscle's element, e.g. ``<Thelen2003Muscle name="...">``.

    Returns
    -------
    dict
        The muscle's curve parameters in the layout of this module's docstring:
        only the keys the file gives (absent keys mean OpenSim's default).
        Classes without curve parameters give ``{}``.
    """
    from bonemech.model.muscle_classes import MUSCLE_CLASSES

    tag = muscle_node.tag
    family = MUSCLE_CLASSES[tag].family if tag in MUSCLE_CLASSES else None
    if family == "thelen2003":
        return _read_keys(muscle_node, _THELEN_KEYS)
    if family == "degroote2016":
        return _read_keys(muscle_node, _DEGROOTE_KEYS)
    if family == "millard2012":
        out = _read_keys(muscle_node, _MILLARD_KEYS)
        for curve, keys in _MILLARD_CURVE_KEYS.items():
            sub = muscle_node.find(curve)
            out[curve] = {} if sub is None else _read_keys(sub, keys)
        return out
    return {}
