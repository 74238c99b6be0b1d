"""Muscle-tendon parameters of a scaled model: OFL and TSL (linear or non-linear) and MIF.

A *generic* model supplies the reference parameters; a *scaled* model (same muscles,
geometry scaled to a subject, e.g. by OpenSim's ScaleTool or by
:func:`bonemech.model.scaling.scale_model`) supplies the subject's muscle paths.
Lengths in m, forces in N, volumes in cm^3.

Optimal fibre length (OFL) and tendon slack length (TSL)
---------------------------------------------------------
``linear``
    OpenSim's ScaleTool (``Millard2012EquilibriumMuscle::extendPostScale`` and the other
    muscles' ``postScale``): both multiplied by the ratio of the musculotendon lengths of
    the scaled and the generic model at the default pose (the generic model's default
    coordinate values, coupled coordinates completed, as ``Model::scale`` poses it).
``nonlinear``
    Winby, Lloyd & Kirk (2008, J Biomech 41:1682) and Modenese et al. (2016, J Biomech
    49:141): keep each muscle's operating range. Over sampled poses of the coordinates
    the muscle crosses (a grid of ``points_per_coordinate`` values over each coordinate's
    range, or ``max_poses`` Halton points when the grid is larger), the generic model gives
    the normalised fibre length l~_M, pennation alpha and normalised tendon length l~_T;
    the scaled parameters solve, in least squares,
    ``L_scaled(pose) = OFL_s * l~_M cos(alpha) + TSL_s * l~_T``.
    With a rigid tendon (``tendon="rigid"``, default) l~_T = 1 and
    ``l~_M cos(alpha) = (L_generic - TSL) / OFL``; ``tendon="equilibrium"`` takes l~_M
    from the elastic-tendon equilibrium at activation ``activation``.

Maximum isometric force (MIF)
-----------------------------
``generic``: unchanged. ``handsfield``: Handsfield et al. (2014, J Biomech 47:631-638)
predict one leg's total muscle volume from height h (m) and mass m (kg),
``V_T = 47 h m + 1285`` cm^3; each muscle's volume is its share of V_T
(:data:`HANDSFIELD_2014`), PCSA = V / OFL and MIF = sigma PCSA with sigma = 60 N/cm^2
(Rajagopal et al. 2016; seed 001, Eq. 1). A Handsfield muscle that a model splits into
parts (gluteus maximus 1-3, adductor magnus, ...) or a Handsfield group that a model
splits into muscles (peroneals, the long toe extensors) is shared out in proportion to
the generic model's MIF x OFL (proportional to volume at equal sigma), which is how the
Rajagopal models split them.

S1-S4 (seed 001): linear/generic, nonlinear/generic, linear/handsfield, nonlinear/handsfield.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from bonemech.errors import DataError, ModelError
from bonemech.model.model import Model
from bonemech.model.muscle_parameters import MuscleParameters

__all__ = [
    "HANDSFIELD_2014", "RAJAGOPAL_HANDSFIELD_GROUPS", "SCALINGS", "SPECIFIC_TENSION",
    "default_pose", "linear_scaling", "nonlinear_scaling", "handsfield_total_volume", "handsfield_volumes",
    "handsfield_max_isometric_force", "scale_muscles", "scale_muscles_file", "MuscleScaling",
]

#: N/cm^2 (Rajagopal et al. 2016; seed 001)
SPECIFIC_TENSION = 60.0

#: Fraction of the total lower-limb muscle volume of one leg, by muscle (Handsfield et al.
#: 2014, J Biomech 47:631-638, supplementary table of mean volume fractions), for the
#: muscles and groups the Rajagopal models represent. Transcribed from publicly shared code
#: that cites that table (R. Akhundov's computeHandsfieldMaxIsoForces.m, "from Appendix A.
#: Supplementary materials"); the Handsfield muscles that the models lack (pectineus,
#: obturators, quadratus femoris, small external rotators, popliteus) are not listed. These
#: values are exactly the ones behind Rajagopal 2016's generic MIFs: their MIF x OFL / sigma
#: is 1.00521 x fraction x (47 * 1.70 * 75 + 1285) cm^3 for every muscle
#: (tests/muscle/test_scaling.py).
HANDSFIELD_2014: dict[str, float] = {
    "gluteus maximus": 0.1193, "adductor magnus": 0.0786, "gluteus medius": 0.0454, "psoas": 0.0380,
    "iliacus": 0.0248, "sartorius": 0.0229, "adductor longus": 0.0226, "gluteus minimus": 0.0147,
    "adductor brevis": 0.0147, "gracilis": 0.0146, "tensor fasciae latae": 0.0089, "piriformis": 0.0061,
    "vastus lateralis": 0.1166, "vastus medialis": 0.0606, "vastus intermedius": 0.0384, "rectus femoris": 0.0379,
    "semimembranosus": 0.0346, "biceps femoris long head": 0.0292, "semitendinosus": 0.0260,
    "biceps femoris short head": 0.0140, "soleus": 0.0621, "medial gastrocnemius": 0.0362,
    "lateral gastrocnemius": 0.0211, "tibialis anterior": 0.0191, "peroneals (brevis and longus)": 0.0183,
    "tibialis posterior": 0.0149, "extensors (EDL and EHL)": 0.0144, "flexor hallucis longus": 0.0109,
    "flexor digitorum longus": 0.0043,
}

#: Rajagopal-family muscle name (without the side suffix) -> Handsfield muscle or group
RAJAGOPAL_HANDSFIELD_GROUPS: dict[str, str] = {
    r"addbrev": "adductor brevis", r"addlong": "adductor longus", r"addmag(Dist|Isch|Mid|Prox)?": "adductor magnus",
    r"bflh": "biceps femoris long head", r"bfsh": "biceps femoris short head", r"edl|ehl": "extensors (EDL and EHL)",
    r"fdl": "flexor digitorum longus", r"fhl": "flexor hallucis longus", r"gaslat": "lateral gastrocnemius",
    r"gasmed": "medial gastrocnemius", r"glmax\d*": "gluteus maximus", r"glmed\d*": "gluteus medius",
    r"glmin\d*": "gluteus minimus", r"grac": "gracilis", r"iliacus": "iliacus",
    r"perbrev|perlong": "peroneals (brevis and longus)", r"piri": "piriformis", r"psoas": "psoas",
    r"recfem": "rectus femoris", r"sart": "sartorius", r"semimem": "semimembranosus", r"semiten": "semitendinosus",
    r"soleus": "soleus", r"tfl": "tensor fasciae latae", r"tibant": "tibialis anterior",
    r"tibpost": "tibialis posterior", r"vasint": "vastus intermedius", r"vaslat": "vastus lateralis",
    r"vasmed": "vastus medialis",
}

#: seed 001's scaling variants: name -> (OFL/TSL method, MIF method)
SCALINGS: dict[str, tuple[str, str]] = {
    "S1": ("linear", "generic"), "S2": ("nonlinear", "generic"),
    "S3": ("linear", "handsfield"), "S4": ("nonlinear", "handsfield"),
}


# ------------------------------------------------------------------------------ helpers
def default_pose(model: Model) -> np.ndarray:
    """(1, C) the default coordinate values, coupled coordinates completed."""
    from bonemech.geometry.kinematics import complete_coordinates

    q = np.array([[c.default_value for c in model.coordinates]], dtype=float)
    return complete_coordinates(model, q)[0]


def _same_muscles(generic: Model, scaled: Model) -> None:
    if generic.muscle_names != scaled.muscle_names:
        missing = sorted(set(generic.muscle_names) ^ set(scaled.muscle_names))
        raise ModelError(
            f"{scaled.source or scaled.name}: its muscles differ from {generic.source or generic.name} "
            f"({', '.join(missing[:8]) or 'same names, different order'}); scaling needs the same muscles in "
            f"the same order")


def _pose_in(model: Model, ref: Model, q_ref: np.ndarray) -> np.ndarray:
    """Coordinates q_ref (F, C_ref) of model ``ref`` mapped onto ``model`` by name."""
    from bonemech.geometry.kinematics import complete_coordinates

    q = np.tile([c.default_value for c in model.coordinates], (q_ref.shape[0], 1)).astype(float)
    idx = {n: i for i, n in enumerate(ref.coordinate_names)}
    for k, n in enumerate(model.coordinate_names):
        if n in idx:
            q[:, k] = q_ref[:, idx[n]]
    return complete_coordinates(model, q)[0]


def _lengths(model: Model, q: np.ndarray, muscles: Sequence[int] | None = None) -> np.ndarray:
    """Musculotendon lengths (F, M_sub) of some muscles (a sub-model keeps it cheap)."""
    from bonemech.geometry.paths import muscle_geometry

    m = model
    if muscles is not None and len(muscles) < model.n_muscles:
        extras = {k: v for k, v in model.extras.items() if k != "_cache"}
        m = dataclasses.replace(model, muscles=tuple(model.muscles[i] for i in muscles),
                                muscle_parameters=model.muscle_parameters.subset(list(muscles)), extras=extras)
    return muscle_geometry(m, q, moment_arms=False).length


def _with(params: MuscleParameters, **arrays) -> MuscleParameters:
    return dataclasses.replace(params, **{k: np.asarray(v, dtype=float) for k, v in arrays.items()})


# ------------------------------------------------------------------------------ OFL / TSL
def linear_scaling(generic: Model, scaled: Model) -> MuscleParameters:
    """OFL and TSL of ``generic`` times L_scaled / L_generic at the default pose
    (OpenSim's ScaleTool); every other parameter from ``generic``."""
    _same_muscles(generic, scaled)
    q0 = default_pose(generic)
    Lg = _lengths(generic, q0)[0]
    Ls = _lengths(scaled, _pose_in(scaled, generic, q0))[0]
    bad = [generic.muscle_names[i] for i in np.flatnonzero(~(Lg > 0))]
    if bad:
        raise ModelError(f"{generic.source or generic.name}: zero path length at the default pose for {', '.join(bad)}")
    r = Ls / Lg
    gp = generic.muscle_parameters
    return _with(gp, optimal_fiber_length=gp.optimal_fiber_length * r, tendon_slack_length=gp.tendon_slack_length * r)


def muscle_coordinates(model: Model) -> list[tuple[int, ...]]:
    """Per muscle, the unlocked independent coordinates that change its path: those
    moving some of its points' bodies but not others, or driving its moving and
    conditional points."""
    A = model.coordinate_affects_body
    dep = set(model.dependent_coordinates)
    out = []
    for mu in model.muscles:
        bodies = sorted({p.body for p in mu.points})
        ks = set()
        for k in range(model.n_coordinates):
            if len({bool(A[k, b]) for b in bodies}) > 1:
                ks.add(k)
        for p in mu.points:
            if p.kind == "conditional":
                ks.add(p.coordinate)
            if p.kind == "moving":
                ks.update(c for c in p.moving_coordinates if c >= 0)
        # a dependent coordinate moves with its independent one
        ks = {model.coupler_for(k).independent if k in dep else k for k in ks}
        ks = {k for k in ks if not model.coordinates[k].locked and k not in dep}
        out.append(tuple(sorted(ks)))
    return out


_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37)


def _halton(n: int, dim: int, skip: int = 0) -> np.ndarray:
    """(n, dim) points of the Halton sequence in [0, 1) (radical inverses in the first primes),
    a low-discrepancy cover of the coordinate box that is deterministic."""
    if dim > len(_PRIMES):
        raise DataError(f"nonlinear scaling samples at most {len(_PRIMES)} coordinates per muscle, found {dim}")
    i = np.arange(1 + skip, n + 1 + skip)
    out = np.zeros((n, dim))
    for d in range(dim):
        b = _PRIMES[d]
        f, k = np.ones(n), i.copy()
        while (k > 0).any():
            f /= b
            out[:, d] += f * (k % b)
            k //= b
    return out


def _poses(model: Model, coords: tuple[int, ...], n: int, max_poses: int, seed: int) -> np.ndarray:
    """(P, C) poses: coordinates ``coords`` sampled over their ranges, the rest at default."""
    lo = np.array([model.coordinates[k].range[0] for k in coords], dtype=float)
    hi = np.array([model.coordinates[k].range[1] for k in coords], dtype=float)
    bad = [model.coordinates[k].name for k, a, b in zip(coords, lo, hi) if not (np.isfinite(a) and np.isfinite(b) and b > a)]
    if bad:
        raise ModelError(f"{model.source or model.name}: coordinate(s) {', '.join(bad)} need a finite range to sample "
                         f"their poses")
    k = len(coords)
    if n ** k <= max_poses:
        grids = np.meshgrid(*[np.linspace(a, b, n) for a, b in zip(lo, hi)], indexing="ij")
        u = np.stack([g.ravel() for g in grids], axis=1)
    else:
        u = lo + (hi - lo) * _halton(max_poses, k, skip=seed)
    q = np.tile([c.default_value for c in model.coordinates], (u.shape[0], 1)).astype(float)
    q[:, list(coords)] = u
    from bonemech.geometry.kinematics import complete_coordinates

    return complete_coordinates(model, q)[0]


@dataclass(frozen=True)
class NonlinearFit:
    """Per muscle: the coordinates sampled, the number of poses used and the RMS of
    ``L_scaled - (OFL_s l~_M cos(alpha) + TSL_s l~_T)`` over them (m)."""

    coordinates: tuple[tuple[str, ...], ...]
    n_poses: np.ndarray
    rms: np.ndarray


def nonlinear_scaling(generic: Model, scaled: Model, *, points_per_coordinate: int = 7, max_poses: int = 2000,
                      tendon: str = "rigid", activation: float = 0.0, seed: int = 0,
                      return_fit: bool = False):
    """OFL and TSL that keep each muscle's operating range (see the module docstring).

    Returns the parameters (and a :class:`NonlinearFit` with ``return_fit``).
    """
    from bonemech.muscle.contraction import equilibrium_fiber_length
    from bonemech.muscle.pennation import along_tendon_length, parallelogram_height

    _same_muscles(generic, scaled)
    if tendon not in ("rigid", "equilibrium"):
        raise DataError(f"nonlinear_scaling: tendon must be 'rigid' or 'equilibrium', found {tendon!r}")
    if int(points_per_coordinate) < 2 or int(max_poses) < 3:
        raise DataError("nonlinear_scaling: points_per_coordinate must be >= 2 and max_poses >= 3")
    gp = generic.muscle_parameters
    ofl = np.array(gp.optimal_fiber_length, dtype=float)
    tsl = np.array(gp.tendon_slack_length, dtype=float)
    new_ofl, new_tsl = ofl.copy(), tsl.copy()
    M = generic.n_muscles
    n_used, rms = np.zeros(M, dtype=int), np.full(M, np.nan)
    per_muscle = muscle_coordinates(generic)
    groups: dict[tuple[int, ...], list[int]] = {}
    for j, ks in enumerate(per_muscle):
        groups.setdefault(ks, []).append(j)
    for ks, mus in groups.items():
        if not ks:
            raise ModelError(f"{generic.source or generic.name}: muscle(s) {', '.join(generic.muscle_names[j] for j in mus)} "
                             f"cross no unlocked coordinate; their operating range cannot be sampled")
        qg = _poses(generic, ks, int(points_per_coordinate), int(max_poses), seed)
        Lg = _lengths(generic, qg, mus)
        Ls = _lengths(scaled, _pose_in(scaled, generic, qg), mus)
        sub = gp.subset(mus)
        if tendon == "rigid":
            x = (Lg - tsl[mus]) / ofl[mus]  # = l~_M cos(alpha) with a rigid tendon
            lt = np.ones_like(x)
            valid = x > 0
        else:
            lm = equilibrium_fiber_length(sub, None, Lg, activation)
            h = parallelogram_height(gp)[mus]
            xc = along_tendon_length(lm, h)
            x = xc / ofl[mus]
            lt = (Lg - xc) / tsl[mus]
            valid = (x > 0) & (lt > 0)
        for c, j in enumerate(mus):
            v = valid[:, c]
            if v.sum() < 3:
                raise ModelError(f"muscle {generic.muscle_names[j]!r}: fewer than 3 sampled poses with a positive fibre "
                                 f"length; check its tendon slack length and coordinate ranges")
            A = np.stack([x[v, c], lt[v, c]], axis=1)
            sol, *_ = np.linalg.lstsq(A, Ls[v, c], rcond=None)
            new_ofl[j], new_tsl[j] = sol
            n_used[j] = int(v.sum())
            rms[j] = float(np.sqrt(np.mean((A @ sol - Ls[v, c]) ** 2)))
    bad = [generic.muscle_names[j] for j in np.flatnonzero(~((new_ofl > 0) & (new_tsl > 0)))]
    if bad:
        raise ModelError(f"nonlinear scaling gives non-positive OFL or TSL for {', '.join(bad)}; the scaled paths do not "
                         f"map onto the generic operating range (check the models)")
    params = _with(gp, optimal_fiber_length=new_ofl, tendon_slack_length=new_tsl)
    if not return_fit:
        return params
    names = generic.coordinate_names
    fit = NonlinearFit(tuple(tuple(names[k] for k in ks) for ks in per_muscle), n_used, rms)
    return params, fit


# ------------------------------------------------------------------------------ MIF
def handsfield_total_volume(height: float, mass: float) -> float:
    """One leg's total muscle volume, cm^3: ``47 h m + 1285`` (Handsfield et al. 2014)."""
    for name, v, lo, hi in (("height", height, 0.5, 2.8), ("mass", mass, 10.0, 400.0)):
        if not (np.isfinite(v) and lo <= v <= hi):
            unit = "m" if name == "height" else "kg"
            raise DataError(f"Handsfield volumes: {name} must be in {unit} (between {lo:g} and {hi:g}), found {v!r}")
    return 47.0 * float(height) * float(mass) + 1285.0


def _group_of(name: str, groups: Mapping[str, str]) -> tuple[str, str] | None:
    """(Handsfield muscle, side) of a model muscle name, or None."""
    m = re.fullmatch(r"(.*?)(_[rl])?", name)
    root, side = m.group(1), (m.group(2) or "")
    for pat, hname in groups.items():
        if re.fullmatch(pat, root):
            return hname, side
    return None


def handsfield_volumes(model: Model | MuscleParameters, height: float, mass: float, *,
                       fractions: Mapping[str, float] = HANDSFIELD_2014,
                       groups: Mapping[str, str] = RAJAGOPAL_HANDSFIELD_GROUPS,
                       reference: MuscleParameters | None = None) -> np.ndarray:
    """Volume of every muscle (M,), cm^3, for a subject of ``height`` m and ``mass`` kg.

    ``groups`` maps a regular expression of the muscle name (side suffix ``_r``/``_l``
    removed) to a key of ``fractions``. Muscles sharing a Handsfield entry on one side
    share its volume in proportion to ``reference`` MIF x OFL (default: the model's own).

    Raises
    ------
    ModelError
        A muscle matches no group, or its group has no fraction.
    """
    params = model.muscle_parameters if isinstance(model, Model) else model
    ref = params if reference is None else reference
    VT = handsfield_total_volume(height, mass)
    keys = []
    missing = []
    for n in params.names:
        g = _group_of(n, groups)
        if g is None or g[0] not in fractions:
            missing.append(n)
        keys.append(g)
    if missing:
        raise ModelError(f"no Handsfield volume fraction for muscle(s) {', '.join(missing[:10])}"
                         f"{' ...' if len(missing) > 10 else ''}; pass groups={{name pattern: Handsfield muscle}} "
                         f"covering them")
    w = np.asarray(ref.max_isometric_force, float) * np.asarray(ref.optimal_fiber_length, float)
    V = np.zeros(params.n_muscles)
    for key in set(keys):
        idx = [i for i, k in enumerate(keys) if k == key]
        V[idx] = fractions[key[0]] * VT * w[idx] / w[idx].sum()
    return V


def handsfield_max_isometric_force(params: MuscleParameters, height: float, mass: float, *,
                                   sigma: float = SPECIFIC_TENSION, reference: MuscleParameters | None = None,
                                   **kwargs) -> np.ndarray:
    """MIF (M,), N: ``sigma V / OFL`` with V from :func:`handsfield_volumes` (cm^3),
    OFL of ``params`` (the scaled OFL) in cm and sigma in N/cm^2."""
    if not (np.isfinite(sigma) and sigma > 0):
        raise DataError(f"specific tension must be a positive number of N/cm^2, found {sigma!r}")
    V = handsfield_volumes(params, height, mass, reference=reference, **kwargs)
    return sigma * V / (np.asarray(params.optimal_fiber_length, float) * 100.0)


# ------------------------------------------------------------------------------ together
def _check_options(method, strength, height, mass) -> None:
    if method not in ("linear", "nonlinear"):
        raise DataError(f"scaling method must be 'linear' or 'nonlinear', found {method!r}")
    if strength not in ("generic", "handsfield"):
        raise DataError(f"strength must be 'generic' or 'handsfield', found {strength!r}")
    if strength == "handsfield":
        if height is None or mass is None:
            raise DataError("strength 'handsfield' needs the subject's height (m) and mass (kg): give --height and --mass")
        handsfield_total_volume(height, mass)


@dataclass(frozen=True)
class MuscleScaling:
    """A scaled model with new muscle parameters, and how they were obtained."""

    model: Model
    method: str
    strength: str
    generic: MuscleParameters
    height: float | None = None
    mass: float | None = None
    fit: NonlinearFit | None = None

    def to_dataframe(self):
        """One row per muscle: generic and scaled MIF (N), OFL and TSL (m)."""
        import pandas as pd

        g, s = self.generic, self.model.muscle_parameters
        return pd.DataFrame({
            "muscle": list(s.names),
            "mif_generic": g.max_isometric_force, "mif": s.max_isometric_force,
            "ofl_generic": g.optimal_fiber_length, "ofl": s.optimal_fiber_length,
            "tsl_generic": g.tendon_slack_length, "tsl": s.tendon_slack_length,
        })


def scale_muscles(generic: Model, scaled: Model, *, method: str = "linear", strength: str = "generic",
                  height: float | None = None, mass: float | None = None, sigma: float = SPECIFIC_TENSION,
                  **nonlinear_options) -> MuscleScaling:
    """Muscle-tendon parameters for ``scaled`` from ``generic`` (see the module docstring).

    Parameters
    ----------
    generic, scaled : Model
        Same muscles; ``scaled`` gives the subject's geometry.
    method : {"linear", "nonlinear"}
    strength : {"generic", "handsfield"}
    height, mass : float
        Subject's height (m) and mass (kg); needed by ``strength="handsfield"``.
    sigma : float
        Specific tension, N/cm^2.
    **nonlinear_options
        Passed to :func:`nonlinear_scaling`.

    Returns
    -------
    MuscleScaling
        ``.model`` is ``scaled`` with the new parameters.
    """
    _check_options(method, strength, height, mass)
    fit = None
    if method == "linear":
        if nonlinear_options:
            raise DataError(f"options {', '.join(nonlinear_options)} apply to the nonlinear method only")
        p = linear_scaling(generic, scaled)
    else:
        p, fit = nonlinear_scaling(generic, scaled, return_fit=True, **nonlinear_options)
    if strength == "handsfield":
        mif = handsfield_max_isometric_force(p, height, mass, sigma=sigma, reference=generic.muscle_parameters)
        p = _with(p, max_isometric_force=mif)
    from bonemech.muscle.pennation import validate_muscle_parameters

    validate_muscle_parameters(p)
    extras = {k: v for k, v in scaled.extras.items() if k != "_cache"}
    model = dataclasses.replace(scaled, muscle_parameters=p, extras=extras)
    return MuscleScaling(model, method, strength, generic.muscle_parameters, height, mass, fit)


def scale_muscles_file(generic, scaled, out, *, method: str = "linear", strength: str = "generic",
                       height: float | None = None, mass: float | None = None, sigma: float = SPECIFIC_TENSION,
                       **nonlinear_options) -> MuscleScaling:
    """:func:`scale_muscles` on two .osim files; writes ``out``: the scaled file with the
    new max_isometric_force, optimal_fiber_length and tendon_slack_length of every muscle."""
    from bonemech.io.osim import read_osim
    from bonemech.io.osim_edit import write_muscle_parameters

    out = Path(out)
    if out.suffix.lower() != ".osim":
        raise DataError(f"{out}: the output must be an .osim file")
    _check_options(method, strength, height, mass)
    g = read_osim(generic)
    s = read_osim(scaled)
    res = scale_muscles(g, s, method=method, strength=strength, height=height, mass=mass, sigma=sigma,
                        **nonlinear_options)
    note = (f"muscle-tendon parameters by bonemech scale-muscles: OFL/TSL {method}, MIF {strength}"
            + (f" (height {height:g} m, mass {mass:g} kg, sigma {sigma:g} N/cm^2)" if strength == "handsfield" else "")
            + f"; generic model {Path(generic).name}")
    write_muscle_parameters(scaled, out, res.model.muscle_parameters, note=note)
    return res
