"""Muscle architecture estimation: static- versus dynamic-muscle model variants.

The equations of Wiseman, Charles & Hutchinson (2024, seed 003), SI units
(kg, m, rad, Pa, N):

- normalised mass, dynamic-muscle models (Eq. 1): ``m* = m / m_body``;
  static-muscle models (Eq. 2): ``m* = m cos(alpha) / m_body``;
- normalised fibre length (Eq. 3): ``l* = l_o / m_body^0.33``;
- physiological cross-sectional area (Eq. 4): ``PCSA = cos(alpha) m / (rho l_o)``,
  ``rho = 1060 kg/m^3``; for the dynamic-muscle models the paper leaves ``alpha`` out of
  Eq. 4 (``PCSA = m / (rho l_o)``) because the muscle model applies it;
- maximal isometric force (Eq. 5): ``F_max = PCSA sigma``, ``sigma = 300 kPa``;
- tendon slack length (dynamic-muscle models): chosen so that the fibres span
  0.5 to 1.5 ``l_o`` over the joints' ranges of motion (after Manal & Buchanan 2004):
  with a rigid tendon the fibre length at the shortest and the longest
  musculotendon length ``L_min``, ``L_max`` are centred on ``l_o``
  (``(l_f(L_min) + l_f(L_max)) / 2 = l_o``); then they lie within 0.5-1.5 ``l_o``
  whenever the excursion allows (``fits``) and the span is reported;
- static-muscle models: no force-length-velocity, rigid tendon (bound mode
  ``constant``), pennation 0 in the model, tendon slack length 1 m (the paper's
  OpenSim default; it plays no part with constant bounds);
- specialisation ratio ``l_o / PCSA`` (1/m): high for velocity-, low for
  force-specialised muscles.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from bonemech.errors import DataError, ModelError
from bonemech.model.model import Model

__all__ = [
    "RHO", "SIGMA", "normalised_mass", "normalised_fibre_length", "pcsa", "max_isometric_force",
    "specialisation_ratio", "tendon_slack_from_span", "fibre_span", "mtu_length_range",
    "ArchitectureVariant", "architecture_variant", "architecture_report", "model_architecture_table",
]

RHO = 1060.0  # kg/m^3, muscle density (Mendez & Keys 1960)
SIGMA = 300e3  # Pa, maximal isometric stress (seed 003)
MASS_EXPONENT = 0.33  # l* = l_o / m_body^0.33 (seed 003, Eq. 3)
MIN_TENDON = 0.01  # l_o: the shortest tendon slack length the span rule returns
STATIC_TENDON_SLACK = 1.0  # m (seed 003: left at the default for static-muscle models)


def _pos(name, x):
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)) or np.any(x <= 0):
        raise DataError(f"{name}: expected finite positive values, found {x!r}")
    return x


def _angle(alpha):
    a = np.asarray(alpha, dtype=float)
    if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a >= np.pi / 2):
        raise DataError(f"pennation: expected angles in [0, pi/2) rad, found {a!r} (degrees given as radians?)")
    return a


def normalised_mass(mass, body_mass, pennation=0.0, kind: str = "dynamic"):
    """``m*`` (Eq. 1 dynamic: m / m_body; Eq. 2 static: m cos(alpha) / m_body)."""
    m, mb = _pos("mass", mass), _pos("body_mass", body_mass)
    if kind == "dynamic":
        return m / mb
    if kind == "static":
        return m * np.cos(_angle(pennation)) / mb
    raise DataError(f"kind: expected 'static' or 'dynamic', found {kind!r}")


def normalised_fibre_length(l_o, body_mass, exponent: float = MASS_EXPONENT):
    """``l* = l_o / m_body^0.33`` (Eq. 3), m kg^-0.33."""
    return _pos("optimal_fiber_length", l_o) / _pos("body_mass", body_mass) ** exponent


def pcsa(mass, l_o, pennation=0.0, rho: float = RHO):
    """``PCSA = cos(alpha) m / (rho l_o)`` (Eq. 4), m^2."""
    return np.cos(_angle(pennation)) * _pos("mass", mass) / (float(rho) * _pos("optimal_fiber_length", l_o))


def max_isometric_force(area, sigma: float = SIGMA):
    """``F_max = PCSA sigma`` (Eq. 5), N."""
    return _pos("pcsa", area) * float(sigma)


def specialisation_ratio(l_o, area):
    """``l_o / PCSA`` (1/m): high = velocity-, low = force-specialised."""
    return _pos("optimal_fiber_length", l_o) / _pos("pcsa", area)


def _fibre(l_along, l_o, alpha):
    # constant-height pennation: fibre length from its projection on the tendon
    h = l_o * np.sin(alpha)
    return np.sqrt(np.maximum(l_along, 0.0) ** 2 + h ** 2)


def fibre_span(l_mtu_min, l_mtu_max, l_o, l_s, pennation=0.0):
    """Normalised fibre lengths (l_f / l_o) at ``L_min`` and ``L_max`` with a rigid tendon."""
    a = _angle(pennation)
    lo = np.asarray(l_o, float)
    return (_fibre(np.asarray(l_mtu_min, float) - l_s, lo, a) / lo,
            _fibre(np.asarray(l_mtu_max, float) - l_s, lo, a) / lo)


def tendon_slack_from_span(l_mtu_min, l_mtu_max, l_o, pennation=0.0, span=(0.5, 1.5)):
    """Tendon slack length (m) centring the fibre range over ``[L_min, L_max]`` on ``l_o``.

    Returns ``(l_s, fits)``: ``fits`` True where the fibres then stay within ``span``
    (x ``l_o``) over the whole range (the excursion is short enough). Where centring would
    need a negative tendon, ``l_s`` is ``0.01 l_o`` and ``fits`` is False.
    """
    Lmin = np.atleast_1d(np.asarray(l_mtu_min, float))
    Lmax = np.atleast_1d(np.asarray(l_mtu_max, float))
    lo = np.atleast_1d(_pos("optimal_fiber_length", l_o)) * np.ones_like(Lmin)
    a = np.atleast_1d(_angle(pennation)) * np.ones_like(Lmin)
    if (Lmax < Lmin).any():
        raise DataError("l_mtu_max: expected >= l_mtu_min")
    from scipy.optimize import brentq

    ls = np.empty_like(Lmin)
    for j in range(Lmin.size):
        f = lambda s: 0.5 * (_fibre(Lmin[j] - s, lo[j], a[j]) + _fibre(Lmax[j] - s, lo[j], a[j])) - lo[j]
        lo_s, hi_s = Lmin[j] - 10 * lo[j] - (Lmax[j] - Lmin[j]), Lmin[j]
        if f(hi_s) > 0:  # even a tendon as long as L_min leaves the mean fibre above l_o
            ls[j] = hi_s
        else:
            ls[j] = brentq(f, lo_s, hi_s, xtol=1e-12)
    ls = np.maximum(ls, MIN_TENDON * lo)  # a muscle too short for its range keeps a token tendon
    smin, smax = fibre_span(Lmin, Lmax, lo, ls, a)
    fits = (smin >= span[0] - 1e-9) & (smax <= span[1] + 1e-9)
    if np.ndim(l_mtu_min) == 0:
        return float(ls[0]), bool(fits[0])
    return ls, fits


def mtu_length_range(model: Model, q, coordinates: Sequence[str] | None = None, *,
                     ranges: Mapping[str, tuple[float, float]] | None = None, n: int = 9):
    """Shortest and longest musculotendon length (M,) each over the coordinates' ranges.

    Every combination of ``n`` values (ends included) of each coordinate a muscle crosses
    is sampled (at most 4 crossed coordinates per muscle on the full grid; more are
    sampled on their 1-D sweeps and corners), the others held at ``q``. ``ranges`` override
    the model's coordinate ranges (rad, m).
    """
    from itertools import product

    from bonemech.geometry.paths import muscle_geometry

    q = np.asarray(q, float).reshape(-1)
    names = list(coordinates) if coordinates is not None else [model.coordinate_names[k] for k in
                                                                 model.unlocked_coordinates]
    idx = [model.coordinate_index(c) for c in names]
    rng = {}
    for c, k in zip(names, idx):
        lo, hi = (ranges or {}).get(c, model.coordinates[k].range)
        rng[k] = np.linspace(float(lo), float(hi), n)
    geo = muscle_geometry(model, q[None, :])
    R = geo.moment_arms[0]
    crossed = [tuple(k for k in idx if abs(R[j, k]) > 1e-6) for j in range(model.n_muscles)]
    # one set of sample poses per distinct crossed set
    Lmin = geo.length[0].copy()
    Lmax = geo.length[0].copy()
    for cs in sorted(set(crossed)):
        if not cs:
            continue
        if len(cs) <= 4:
            combos = np.array(list(product(*[rng[k] for k in cs])))
        else:
            corners = np.array(list(product(*[rng[k][[0, -1]] for k in cs])))
            sweeps = []
            for i, k in enumerate(cs):
                base = np.tile(q[list(cs)], (n, 1))
                base[:, i] = rng[k]
                sweeps.append(base)
            combos = np.vstack([corners, *sweeps])
        Q = np.tile(q, (combos.shape[0], 1))
        Q[:, list(cs)] = combos
        L = muscle_geometry(model, Q, moment_arms=False).length
        js = [j for j in range(model.n_muscles) if crossed[j] == cs]
        Lmin[js] = np.minimum(Lmin[js], L[:, js].min(axis=0))
        Lmax[js] = np.maximum(Lmax[js], L[:, js].max(axis=0))
    return Lmin, Lmax


def _table_arrays(table, names_model):
    import pandas as pd

    df = table if isinstance(table, pd.DataFrame) else pd.DataFrame(table)
    need = {"muscle", "mass", "optimal_fiber_length"}
    miss = need - set(df.columns)
    if miss:
        raise DataError(f"architecture table: missing column(s) {', '.join(sorted(miss))}; expected muscle, mass (kg), "
                        f"optimal_fiber_length (m) and pennation (rad) or pennation_deg")
    if "pennation" in df.columns:
        pen = df["pennation"].to_numpy(float)
    elif "pennation_deg" in df.columns:
        pen = np.deg2rad(df["pennation_deg"].to_numpy(float))
    else:
        pen = np.zeros(len(df))
    unknown = [m for m in df["muscle"] if m not in names_model]
    if unknown:
        raise ModelError(f"architecture table: muscle(s) {', '.join(unknown)} not in the model")
    return list(df["muscle"]), df["mass"].to_numpy(float), df["optimal_fiber_length"].to_numpy(float), _angle(pen)


@dataclass(frozen=True, eq=False)
class ArchitectureVariant:
    """A model variant: ``model`` (new muscle parameters), ``kind`` ("static"/"dynamic"),
    ``bounds`` (the bound mode it is meant for: constant / equilibrium) and ``table``
    (DataFrame per muscle: mass, l_o, pennation, m*, l*, PCSA, F_max, l_s, span, ratio)."""

    model: Model
    kind: str
    bounds: str
    table: object


def architecture_variant(
    model: Model,
    table,
    kind: str = "dynamic",
    *,
    body_mass: float | None = None,
    rho: float = RHO,
    sigma: float = SIGMA,
    tendon_slack="span",
    pose=None,
    coordinates: Sequence[str] | None = None,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    name: str | None = None,
) -> ArchitectureVariant:
    """A model variant with muscle parameters from a table of mass, fibre length and pennation.

    Parameters
    ----------
    model : Model (not changed)
    table : DataFrame or mapping of columns ``muscle``, ``mass`` (kg), ``optimal_fiber_length``
        (m), ``pennation`` (rad) or ``pennation_deg``. Muscles not in the table keep the
        model's parameters.
    kind : "dynamic" (elastic tendon, force-length-velocity; pennation kept in the model,
        PCSA = m / (rho l_o)) or "static" (rigid tendon, no force-length-velocity;
        pennation 0 in the model, PCSA = cos(alpha) m / (rho l_o)).
    body_mass : kg, default the model's total mass.
    tendon_slack : "span" (the 0.5-1.5 l_o rule over the ranges of motion), "model" (keep),
        or a length in m. Static variants default to 1 m as in the paper.
    pose, coordinates, ranges : reference pose (default the coordinates' defaults), the
        coordinates whose ranges of motion the span rule uses (default the unlocked ones)
        and range overrides (see :func:`mtu_length_range`).
    """
    import pandas as pd

    if kind not in ("static", "dynamic"):
        raise DataError(f"kind: expected 'static' or 'dynamic', found {kind!r}")
    mb = float(model.total_mass if body_mass is None else body_mass)
    names, mass, lo, pen = _table_arrays(table, model.muscle_names)
    idx = np.array([model.muscle_index(m) for m in names], dtype=int)
    mp = model.muscle_parameters
    area = pcsa(mass, lo, pen if kind == "static" else 0.0, rho)
    fmax = max_isometric_force(area, sigma)
    new_pen = pen if kind == "dynamic" else np.zeros_like(pen)
    span_lo = span_hi = np.full(len(names), np.nan)
    fits = np.full(len(names), False)
    if kind == "static" and isinstance(tendon_slack, str) and tendon_slack == "span":
        tendon_slack = STATIC_TENDON_SLACK
    if isinstance(tendon_slack, str):
        if tendon_slack == "model":
            ls = np.asarray(mp.tendon_slack_length, float)[idx]
        elif tendon_slack == "span":
            q = np.array([c.default_value for c in model.coordinates]) if pose is None else np.asarray(pose, float)
            Lmin, Lmax = mtu_length_range(model, q, coordinates, ranges=ranges)
            ls, fits = tendon_slack_from_span(Lmin[idx], Lmax[idx], lo, new_pen)
            span_lo, span_hi = fibre_span(Lmin[idx], Lmax[idx], lo, ls, new_pen)
        else:
            raise DataError(f"tendon_slack: expected 'span', 'model' or a length in m, found {tendon_slack!r}")
    else:
        ls = np.full(len(names), float(_pos("tendon_slack", tendon_slack)))
    arr = lambda a: np.array(a, dtype=float, copy=True)  # noqa: E731
    F0, L0, LS, PA = arr(mp.max_isometric_force), arr(mp.optimal_fiber_length), arr(mp.tendon_slack_length), \
        arr(mp.pennation_angle_at_optimal)
    F0[idx], L0[idx], LS[idx], PA[idx] = fmax, lo, ls, new_pen
    params = dataclasses.replace(mp, max_isometric_force=F0, optimal_fiber_length=L0, tendon_slack_length=LS,
                                 pennation_angle_at_optimal=PA)
    new = dataclasses.replace(model, muscle_parameters=params, name=name or f"{model.name}_{kind}")
    df = pd.DataFrame({
        "muscle": names, "mass": mass, "optimal_fiber_length": lo, "pennation_deg": np.rad2deg(pen),
        "m_star": normalised_mass(mass, mb, pen, kind), "l_star": normalised_fibre_length(lo, mb),
        "pcsa": area, "max_isometric_force": fmax, "tendon_slack_length": ls,
        "fibre_min": span_lo, "fibre_max": span_hi, "span_fits": fits,
        "specialisation_ratio": specialisation_ratio(lo, area),
    })
    return ArchitectureVariant(new, kind, "constant" if kind == "static" else "equilibrium", df)


def model_architecture_table(model: Model, muscles: Sequence[str] | None = None, *, sigma: float = SIGMA,
                             rho: float = RHO):
    """The masses a model's parameters imply (m = rho l_o F_max / sigma, Eqs. 4-5 with the
    dynamic-muscle PCSA), with its fibre lengths and pennation: a table for
    :func:`architecture_variant` when no dissection data are at hand."""
    import pandas as pd

    mp = model.muscle_parameters
    idx = range(model.n_muscles) if muscles is None else [model.muscle_index(m) for m in muscles]
    idx = list(idx)
    F0 = np.asarray(mp.max_isometric_force, float)[idx]
    lo = np.asarray(mp.optimal_fiber_length, float)[idx]
    return pd.DataFrame({"muscle": [model.muscle_names[j] for j in idx], "mass": rho * lo * F0 / sigma,
                         "optimal_fiber_length": lo,
                         "pennation": np.asarray(mp.pennation_angle_at_optimal, float)[idx]})


def architecture_report(model: Model, q, *, kind: str = "dynamic", activation: float = 1.0,
                        muscles: Sequence[str] | None = None, sigma: float = SIGMA):
    """Per muscle: l_o, PCSA (F_max / sigma), specialisation ratio l_o / PCSA, normalised
    fibre length at pose ``q`` and its force-length region (steep/shallow ascending,
    plateau, descending; seed 001 edges). ``kind`` "static": rigid tendon; "dynamic":
    elastic tendon in equilibrium at ``activation``."""
    import pandas as pd

    from bonemech.geometry.paths import muscle_geometry
    from bonemech.muscle.contraction import equilibrium_fiber_length, get_curves, rigid_tendon_fiber_kinematics
    from bonemech.muscle.diagnostics import REGIONS, operating_region

    mp = model.muscle_parameters
    q = np.asarray(q, float).reshape(1, -1)
    L = muscle_geometry(model, q, moment_arms=False).length
    if kind == "static":
        lm = rigid_tendon_fiber_kinematics(mp, L)[0]
    elif kind == "dynamic":
        lm = equilibrium_fiber_length(mp, get_curves(mp), L, float(activation))
    else:
        raise DataError(f"kind: expected 'static' or 'dynamic', found {kind!r}")
    lo = np.asarray(mp.optimal_fiber_length, float)
    area = np.asarray(mp.max_isometric_force, float) / sigma
    x = lm[0] / lo
    df = pd.DataFrame({"muscle": model.muscle_names, "optimal_fiber_length": lo, "pcsa": area,
                       "specialisation_ratio": lo / area, "norm_fiber_length": x,
                       "region": [REGIONS[i] for i in operating_region(x)]})
    if muscles is not None:
        df = df.set_index("muscle").loc[list(muscles)].reset_index()
    return df
