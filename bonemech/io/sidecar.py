"""The model sidecar: what an .osim file has no place for.

A JSON file beside the model (``<model>.sidecar.json``) with

``bones``
    ``{name: {"body", "distal_body", "mass_distribution", "radii": [r0, r1],
    "regions": {muscle: {"range": [s0, s1], "source": "..."}}}}``: bones for
    section loads (:func:`bonemech.bones.definition.define_bone`); a region is the
    stretch of the bone (fractions of its length from the proximal joint centre)
    along which a muscle attaches (Munih & Kralj 1996, attachment variable q).
``ligaments``
    ``{coordinate: {"model": "double_exponential", "k": [k1, k2, k3, k4],
    "theta": [theta_lower, theta_upper], "source": "..."}}``: passive joint moments
    ``M = k1 exp(k2 (q - theta_upper)) + k3 exp(k4 (q - theta_lower))`` in N m, q in rad
    (the form of Anderson & Pandy 2001).

``credits``, ``sources``, ``body_mass`` and free notes.

Units: SI (m, kg, rad, N m). Everything is checked against the model on reading:
unknown bodies, muscles or coordinates raise :class:`~bonemech.errors.ModelError`
naming the sidecar file and the element.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bonemech.errors import DataError, ModelError

LIGAMENT_MODELS = ("double_exponential",)


def sidecar_path_for(model_path: str | Path) -> Path:
    """``standing2d.osim`` -> ``standing2d.sidecar.json`` (same folder)."""
    p = Path(model_path)
    return p.with_name(p.stem + ".sidecar.json")


def _check(sc: dict, path, model) -> None:
    where = str(path)
    for name, bd in sc.get("bones", {}).items():
        for key in ("body",):
            if key not in bd:
                raise ModelError(f"{where}: bone {name!r} has no {key!r}")
        if model is not None:
            for key in ("body", "distal_body"):
                if bd.get(key) and bd[key] not in model.body_names:
                    raise ModelError(f"{where}: bone {name!r}: {key} {bd[key]!r} is not a body of the model "
                                     f"({', '.join(model.body_names[1:])})")
        for mu, reg in bd.get("regions", {}).items():
            rng = reg["range"] if isinstance(reg, dict) else reg
            if len(rng) != 2 or not (0.0 <= rng[0] < rng[1] <= 1.0):
                raise ModelError(f"{where}: bone {name!r}, region of {mu!r}: expected [s0, s1] with "
                                 f"0 <= s0 < s1 <= 1, found {rng}")
            if model is not None and mu not in model.muscle_names:
                raise ModelError(f"{where}: bone {name!r}: region for {mu!r}, which is not a muscle of the model")
    for coord, lig in sc.get("ligaments", {}).items():
        if lig.get("model") not in LIGAMENT_MODELS:
            raise ModelError(f"{where}: ligament moment of {coord!r}: model must be one of {LIGAMENT_MODELS}, "
                             f"found {lig.get('model')!r}")
        if len(lig.get("k", [])) != 4 or len(lig.get("theta", [])) != 2:
            raise ModelError(f"{where}: ligament moment of {coord!r}: expected k (4 values) and theta (2 values)")
        if model is not None and coord not in model.coordinate_names:
            raise ModelError(f"{where}: ligament moment for {coord!r}, which is not a coordinate of the model")


def read_sidecar(path: str | Path, *, model=None) -> dict:
    """Read and check a sidecar (against ``model`` when given)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"sidecar {path} not found; it holds the bones and ligament moments of the model "
                        "(write one with bonemech.io.sidecar.write_sidecar)")
    try:
        sc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(sc, dict):
        raise DataError(f"{path}: expected a JSON object at the top level")
    _check(sc, path, model)
    return sc


def write_sidecar(path: str | Path, sidecar: dict) -> Path:
    path = Path(path)
    _check(sidecar, path, None)
    from bonemech.io.outputs import write_text

    write_text(path, json.dumps(sidecar, indent=1, sort_keys=False) + "\n")
    return path


def double_exponential(q, k, theta, deriv: int = 0):
    """``k1 exp(k2 (q - theta_upper)) + k3 exp(k4 (q - theta_lower))`` (or its derivative)."""
    k1, k2, k3, k4 = k
    lo, hi = theta
    q = np.asarray(q, float)
    if deriv == 0:
        return k1 * np.exp(k2 * (q - hi)) + k3 * np.exp(k4 * (q - lo))
    return k1 * k2 * np.exp(k2 * (q - hi)) + k3 * k4 * np.exp(k4 * (q - lo))


def ligament_moments(model, sidecar: dict, q: np.ndarray) -> np.ndarray:
    """Passive joint moments (F, n_coordinates) in N m at coordinates q (F, n_coordinates)."""
    q = np.atleast_2d(np.asarray(q, float))
    if q.shape[1] != model.n_coordinates:
        raise DataError(f"ligament_moments: q must have shape (n_frames, {model.n_coordinates}), found {q.shape}")
    out = np.zeros_like(q)
    for coord, lig in sidecar.get("ligaments", {}).items():
        k = model.coordinate_index(coord)
        out[:, k] = double_exponential(q[:, k], lig["k"], lig["theta"])
    return out
