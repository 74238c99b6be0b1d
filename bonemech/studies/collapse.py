"""Limb-collapse search: how many body weights can a limb carry in a static pose?

After Wiseman, Charles & Hutchinson (2024, seed 003) and Bishop, Cuff & Hutchinson
(2021): a single-support pose is held static (zero speeds and accelerations); a
vertical ground reaction force (vGRF) of ``k`` body weights is applied to the stance
foot and ``k`` is raised in steps (0.2 BW from 0.2 BW in the paper) until static
optimization has no solution. Then the exact threshold between the last feasible and
the first failing step is found by one linear program.

Load step ``k`` (conventions)
-----------------------------
- Body weight ``BW = m_body |g_model|`` with ``m_body`` the model's total mass.
- GRF on the stance-foot body at the centre of pressure ``P`` (ground frame):
  ``k BW (e_up + ml_ratio e_ml)``; ``e_up = -g/|g|``; ``e_ml`` is the ground z axis
  (OpenSim: x forward, y up, z to the right) pointing from ``P`` towards the whole-body
  centre of mass, i.e. medially for a foot lateral of the centre of mass (the sign
  of ``ml_ratio`` flips it); no antero-posterior component. Default ``P``: the midpoint
  of the centres of mass of the two foot bodies (seed 003: pes and digits).
- Gravity is scaled to ``k g`` so the body's weight equals the vertical GRF (force
  balance; 1.6 BW of a 34.7 kg body is 544.5 N and g = 15.69 m/s^2).
- Static pose, so the generalized forces are linear in ``k``:
  ``tau(k) = k tau_1`` with ``tau_1`` the inverse dynamics at one body weight.
- Unknowns and equilibrium are those of :mod:`bonemech.qp.problem`:
  ``R^T (passive + a capacity) + S^T (f e) = k tau_1`` on the unlocked coordinates
  (the ones named; the others are locked at the pose), ``a`` in
  ``[min_activation, 1]``; the muscle bounds (``capacity``, ``passive``) do not depend
  on ``k`` because the pose does not change.
- The threshold ``k*`` is the largest ``k`` for which some ``(a, e)`` within the bounds
  satisfies the equilibrium: a linear program in ``(a, e, k)``. The feasible ``k`` form an
  interval (the feasible set is convex), so every step below ``k*`` is feasible and
  every step above it fails.
- Residual actuators (``actuators=``) are penalised by ``reserves:p=2,weight=1000``
  unless the cost names them. A pelvis (root) residual can never stand in for a muscle:
  no muscle length changes when the whole body moves rigidly, so the root residuals
  are exactly the moment the pose's own imbalance needs (centre of mass not above the
  centre of pressure) and grow linearly with ``k``. ``residual_tolerance`` bounds them:
  ``None`` (default) keeps the actuators' own control bounds (what OpenSim's static
  optimization would use), a number bounds every actuator's force (N) or moment (N m),
  ``"hicks"`` uses Hicks et al. (2015): forces below 5% of the applied vGRF, moments
  below 1% of the centre-of-mass height times the vGRF. Every row reports the ratio of
  the largest residual to the Hicks limit.
- Muscle groups: a muscle belongs to the group of the unlocked, non-root coordinate
  about which it has the largest moment arm at the pose, and the sign of that arm
  ("ankle plantarflexors" = negative moment arm about ``ankle_angle_r``).
- Limiting muscles at the threshold: those whose upper activation bound has a non-zero
  dual value in the linear program (raising their maximal force would raise ``k*``),
  ranked by ``dk*/dF_max``.

Shapes: ``M`` muscles, ``C`` unlocked coordinates, ``A`` actuators, ``n`` load steps.
"""

from __future__ import annotations

import csv
import json
import math
import re
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from bonemech.errors import BonemechError, DataError, ModelError
from bonemech.model.model import Model

__all__ = [
    "CollapseSetup", "CollapseResult", "LPThreshold", "collapse_setup", "collapse_search",
    "collapse_threshold_lp", "load_pose", "NAMED_POSES", "muscle_groups",
]

#: named poses: name -> bundled file (``bonemech.models.bundled`` parts), read at its first row
NAMED_POSES = {
    "midstance": ("gait2392", "midstance_pose.sto"),
    "gait2392:midstance": ("gait2392", "midstance_pose.sto"),
}

ML_RATIO = 0.011265  # seed 003: median ML/vertical GRF at 30% of the gait cycle (GaitRec)
RESERVE_WEIGHT = 1000.0
_K_CAP = 1000.0  # the LP looks for a threshold below this many body weights

# coordinate-name stem -> (group for a positive moment arm, group for a negative one)
_GROUP_NAMES = {
    "hip_flexion": ("hip flexors", "hip extensors"),
    "hip_adduction": ("hip adductors", "hip abductors"),
    "hip_rotation": ("hip internal rotators", "hip external rotators"),
    "knee_angle": ("knee extensors", "knee flexors"),
    "ankle_angle": ("ankle dorsiflexors", "ankle plantarflexors"),
    "subtalar_angle": ("subtalar invertors", "subtalar evertors"),
    "mtp_angle": ("toe extensors", "toe flexors"),
    "lumbar_extension": ("trunk extensors", "trunk flexors"),
    "lumbar_bending": ("trunk left benders", "trunk right benders"),
    "lumbar_rotation": ("trunk left rotators", "trunk right rotators"),
}


# ----------------------------------------------------------------------------- the pose
def _pose_from_storage(model: Model, st, time: float | None, src: str, need: Sequence[int]) -> tuple[np.ndarray, float]:
    from bonemech.io.storage import check_rotations_in_degrees

    from bonemech.io.motion import coordinate_column

    cols = {k: i for k, c in enumerate(model.coordinates) if (i := coordinate_column(st, c.name)) is not None}
    missing = [model.coordinate_names[k] for k in need if k not in cols]
    if missing:
        raise DataError(
            f"{src}: the pose file has no column for the unlocked coordinate(s) {', '.join(missing)}; "
            f"add them to the file or leave them out of the unlocked coordinates (--unlocked)"
        )
    if st.n_frames == 0:
        raise DataError(f"{src}: the pose file has no rows")
    if time is None:
        if st.n_frames > 1:
            raise DataError(
                f"{src}: the file has {st.n_frames} rows ({st.time[0]:g} to {st.time[-1]:g} s); say which "
                f"time is the pose (POSE@TIME on the command line, time= in Python)"
            )
        row = st.data[0]
        t = float(st.time[0])
    else:
        t = float(time)
        if not (st.time[0] - 1e-9 <= t <= st.time[-1] + 1e-9):
            raise DataError(f"{src}: time {t:g} s is outside the file ({st.time[0]:g} to {st.time[-1]:g} s)")
        row = np.array([np.interp(t, st.time, st.data[:, i]) for i in range(st.data.shape[1])])
    rot = [st.labels[i] for k, i in cols.items() if model.coordinates[k].is_rotational]
    check_rotations_in_degrees(st, rot, source=src)
    q = np.array([c.default_value for c in model.coordinates], dtype=float)
    for k, i in cols.items():
        v = float(row[i])
        q[k] = math.radians(v) if (st.in_degrees and model.coordinates[k].is_rotational) else v
    if not np.isfinite(q).all():
        raise DataError(f"{src}: non-finite coordinate value in the pose")
    return q, t


def load_pose(model: Model, pose, *, time: float | None = None, unlocked: Sequence[int] = ()) -> tuple[np.ndarray, str]:
    """The pose ``q`` (n_coordinates,) in rad and m, and a description of where it came from.

    ``pose``: a coordinates file (.sto/.mot; ``"FILE@TIME"`` picks a time, interpolated
    linearly; a one-row file needs none), a :class:`~bonemech.io.storage.Storage`, a named
    pose (``NAMED_POSES``: ``"midstance"``), a mapping coordinate name -> value (rad, m;
    missing coordinates at their defaults) or an array (n_coordinates,). The file must hold
    every coordinate in ``unlocked`` (indices); the others take the file's value or, if
    absent, their default (they are locked).
    """
    from bonemech.io.storage import Storage, read_storage

    if isinstance(pose, Mapping):
        q = np.array([c.default_value for c in model.coordinates], dtype=float)
        for name, v in pose.items():
            q[model.coordinate_index(name)] = float(v)
        return q, "pose mapping"
    if isinstance(pose, np.ndarray) or (isinstance(pose, (list, tuple)) and pose and not isinstance(pose[0], str)):
        q = np.asarray(pose, dtype=float).reshape(-1)
        if q.shape != (model.n_coordinates,):
            raise DataError(f"pose: expected {model.n_coordinates} coordinate values (one per coordinate of "
                            f"{model.name!r}), found shape {np.shape(pose)}")
        return q.copy(), "pose array"
    if isinstance(pose, Storage):
        q, t = _pose_from_storage(model, pose, time, pose.path or pose.name or "pose", unlocked)
        return q, f"{pose.path or pose.name or 'storage'} at t={t:g} s"
    if not isinstance(pose, (str, Path)):
        raise DataError(f"pose: expected a file, a named pose, a mapping or an array, found {type(pose).__name__}")
    text = str(pose)
    if text in NAMED_POSES:
        from bonemech.models import bundled

        path = bundled(*NAMED_POSES[text])
    else:
        path = Path(text)
        if not path.exists() and "@" in text:
            head, _, tail = text.rpartition("@")
            try:
                time = float(tail)
            except ValueError:
                raise DataError(f"pose {text!r}: expected FILE@TIME with TIME in seconds") from None
            path = Path(head)
        if not path.exists():
            raise DataError(f"pose {text!r}: no such file and no named pose of that name "
                            f"(named poses: {', '.join(NAMED_POSES)})")
    st = read_storage(path)
    q, t = _pose_from_storage(model, st, time, str(path), unlocked)
    return q, f"{path} at t={t:g} s"


# ------------------------------------------------------------------- model helpers
def _chain_to_ground(model: Model, body: int) -> list[int]:
    out = []
    b = body
    while b > 0:
        out.append(b)
        b = int(model.parent_of_body[b])
    return out


def default_foot_bodies(model: Model, stance: int) -> tuple[int, ...]:
    """The stance body and its first child body (calcn_r -> (calcn_r, toes_r))."""
    kids = [b for b in range(1, model.n_bodies) if int(model.parent_of_body[b]) == stance]
    return (stance, kids[0]) if kids else (stance,)


def default_unlocked(model: Model, foot_bodies: Sequence[int]) -> tuple[int, ...]:
    """Rotational, independent coordinates of the joints from ground to the foot bodies
    (seed 003: pelvis rotations, hip, knee, ankle and toes of the stance side; translations locked)."""
    bodies = set()
    for b in foot_bodies:
        bodies.update(_chain_to_ground(model, b))
    dep = set(model.dependent_coordinates)
    out = [k for k, c in enumerate(model.coordinates)
           if model.joints[c.joint].child in bodies and c.is_rotational and k not in dep]
    return tuple(out)


def _root_coordinates(model: Model) -> set[int]:
    """Coordinates of joints whose parent is ground (rigid motions of the whole model)."""
    return {k for k, c in enumerate(model.coordinates) if model.joints[c.joint].parent == 0}


def _group_name(coord: str, sign: float) -> str:
    stem = re.sub(r"_(r|l)$", "", coord)
    pos, neg = _GROUP_NAMES.get(stem, (f"{coord} positive", f"{coord} negative"))
    return pos if sign > 0 else neg


def muscle_groups(model: Model, moment_arms: np.ndarray, coords: Sequence[int], *, min_arm: float = 1e-4) -> list[str]:
    """Functional group of each muscle: largest ``|moment arm|`` (M, len(coords)) among ``coords``
    (rotational, non-root) and its sign; ``"none"`` when the muscle crosses none of them."""
    names = model.coordinate_names
    keep = [i for i, k in enumerate(coords) if model.coordinates[k].is_rotational
            and k not in _root_coordinates(model)]
    out = []
    for j in range(moment_arms.shape[0]):
        if not keep:
            out.append("none")
            continue
        r = moment_arms[j, keep]
        i = int(np.argmax(np.abs(r)))
        out.append("none" if abs(r[i]) < min_arm else _group_name(names[coords[keep[i]]], r[i]))
    return out


# ----------------------------------------------------------------------------- setup
@dataclass(frozen=True, eq=False)
class CollapseSetup:
    """Everything of a collapse search that does not depend on the load factor.

    ``moment_arms`` (M, C), ``passive`` and ``capacity`` (M,) N, ``tau_1`` (C,) generalized
    force at one body weight (N m or N), ``S`` (A, C) actuator map per unit force,
    ``optimal_force``/``min_control``/``max_control`` (A,), ``muscle_names`` (M,),
    ``coordinate_names`` (C,), ``groups`` (M,), ``active`` (M,) bool: crosses an unlocked coordinate.
    """

    model: Model
    q: np.ndarray
    pose_source: str
    unlocked: tuple[int, ...]
    coordinate_names: tuple[str, ...]
    stance_foot: str
    foot_bodies: tuple[str, ...]
    cop: np.ndarray
    direction: np.ndarray
    body_weight: float
    gravity: float
    com: np.ndarray
    bounds: str
    moment_arms: np.ndarray
    passive: np.ndarray
    capacity: np.ndarray
    min_activation: np.ndarray
    max_activation: np.ndarray
    max_isometric_force: np.ndarray
    tau_1: np.ndarray
    muscle_names: tuple[str, ...]
    groups: tuple[str, ...]
    active: np.ndarray
    S: np.ndarray
    optimal_force: np.ndarray
    min_control: np.ndarray
    max_control: np.ndarray
    actuator_names: tuple[str, ...]
    actuator_kind: tuple[str, ...]  # "force" or "moment"
    residual_tolerance: object = None
    fiber: dict = field(default_factory=dict)

    @property
    def com_height(self) -> float:
        """Height of the whole-body centre of mass above the centre of pressure, m."""
        up = -self.model.gravity / np.linalg.norm(self.model.gravity)
        return float((self.com - self.cop) @ up)

    def residual_limits(self, k: float) -> np.ndarray:
        """Largest ``|force|`` (N) or ``|moment|`` (N m) each actuator may carry at factor ``k`` (A,)."""
        A = len(self.actuator_names)
        lim = np.full(A, np.inf)
        tol = self.residual_tolerance
        if tol is None or A == 0:
            return lim
        if isinstance(tol, str):  # "hicks"
            F = k * self.body_weight
            kinds = np.array(self.actuator_kind)
            return np.where(kinds == "force", 0.05 * F, 0.01 * self.com_height * F)
        return np.full(A, float(tol))

    def hicks_limits(self, k: float) -> np.ndarray:
        F = k * self.body_weight
        kinds = np.array(self.actuator_kind)
        return np.where(kinds == "force", 0.05 * F, 0.01 * self.com_height * F) if len(kinds) else np.zeros(0)

    def problem(self, factors: Sequence[float]):
        """The static-optimization problem with one frame per load factor."""
        from bonemech.qp import StaticOptimizationProblem

        ks = np.asarray(factors, dtype=float).reshape(-1)
        n = ks.size
        A = len(self.actuator_names)
        cmin, cmax = self.min_control.copy(), self.max_control.copy()
        if A:
            lim = self.residual_limits(float(ks.max())) / self.optimal_force
            if n > 1 and isinstance(self.residual_tolerance, str):
                raise DataError("problem: a 'hicks' tolerance changes with the factor; build one problem per factor")
            cmin, cmax = np.maximum(cmin, -lim), np.minimum(cmax, lim)
        return StaticOptimizationProblem(
            time=np.arange(n, dtype=float) if n > 1 else ks.copy(),
            moment_arms=np.broadcast_to(self.moment_arms, (n,) + self.moment_arms.shape),
            passive=np.broadcast_to(self.passive, (n, self.passive.size)),
            capacity=np.broadcast_to(self.capacity, (n, self.capacity.size)),
            tau=ks[:, None] * self.tau_1[None, :],
            actuator_map=np.broadcast_to(self.S, (n,) + self.S.shape) if A else None,
            optimal_force=self.optimal_force if A else None,
            min_control=cmin if A else None, max_control=cmax if A else None,
            min_activation=self.min_activation, max_activation=self.max_activation,
            max_isometric_force=self.max_isometric_force,
            muscle_names=self.muscle_names, coordinate_names=self.coordinate_names,
            actuator_names=self.actuator_names,
        )


def _read_actuator_files(actuators, model=None):
    from bonemech.io.actuators import actuator_defaults, read_actuator_files

    return read_actuator_files(actuators, defaults=actuator_defaults(model) if model is not None else None)


def collapse_setup(
    model: Model | str | Path,
    pose,
    *,
    time: float | None = None,
    stance_foot: str = "calcn_r",
    foot_bodies: Sequence[str] | None = None,
    unlocked: Sequence[str] | None = None,
    ml_ratio: float = ML_RATIO,
    cop=None,
    bounds: str = "rigid_flv",
    actuators=None,
    residual_tolerance=None,
) -> CollapseSetup:
    """Build the load-independent part of a collapse search (see the module docstring).

    Parameters
    ----------
    model : Model or path to .osim
    pose : see :func:`load_pose`
    time : float, optional
        Time of the pose in a multi-row file.
    stance_foot : str
        Body the GRF is applied to.
    foot_bodies : two body names, optional
        Bodies whose centres of mass define the default centre of pressure (their
        midpoint); default the stance foot and its first child (calcn_r, toes_r).
    unlocked : coordinate names, optional
        Coordinates free to balance (the others are locked at the pose); default the
        rotational coordinates of the joints from ground to the foot bodies, without the
        root (pelvis) ones when there are no actuators (no muscle acts on them). A named
        coordinate that no muscle or actuator acts on is an error.
    ml_ratio : float
        Medio-lateral / vertical GRF (towards the centre of mass; negative: away).
    cop : (3,) array, optional
        Centre of pressure in ground, m.
    bounds : str
        Muscle bound mode (:mod:`bonemech.muscle.bounds`): ``constant`` (static muscles),
        ``rigid_flv`` or ``equilibrium`` (dynamic muscles, elastic tendon). Isometric:
        the pose has zero speeds.
    actuators : ActuatorSet, path or paths, optional
        Residual/reserve actuators (e.g. the pelvis residuals of gait2392).
    residual_tolerance : None, float or "hicks"
        See the module docstring.
    """
    from bonemech.geometry.kinematics import forward_kinematics
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.io.actuators import CoordinateActuator, PointActuator
    from bonemech.io.external_loads import ExternalForce, ExternalLoads
    from bonemech.io.storage import Storage
    from bonemech.mechanics.actuators import actuator_map, enabled_arrays
    from bonemech.mechanics.inverse_dynamics import inverse_dynamics
    from bonemech.muscle.bounds import MODES, force_bounds

    if not isinstance(model, Model):
        from bonemech.io.osim import read_osim

        model = read_osim(model)
    if bounds not in MODES or bounds in ("hill_integrated", "reachable"):
        raise DataError(f"bounds: expected constant, rigid_flv or equilibrium (a static pose has no time course), "
                        f"found {bounds!r}")
    if not np.isfinite(ml_ratio):
        raise DataError(f"ml_ratio: expected a finite number, found {ml_ratio!r}")
    if stance_foot not in model.body_names or stance_foot == model.bodies[0].name:
        raise ModelError(f"stance foot {stance_foot!r}: model {model.name!r} has no such body; bodies: "
                         f"{', '.join(model.body_names[1:])}")
    sb = model.body_index(stance_foot)
    if foot_bodies is None:
        fb = default_foot_bodies(model, sb)
    else:
        fb = []
        for name in foot_bodies:
            if name not in model.body_names:
                raise ModelError(f"foot body {name!r}: model {model.name!r} has no such body; bodies: "
                                 f"{', '.join(model.body_names[1:])}")
            fb.append(model.body_index(name))
        fb = tuple(fb)
        if not fb:
            raise DataError("foot_bodies: name at least one body")
    if unlocked is None:
        ul = default_unlocked(model, fb)
    else:
        ul = tuple(model.coordinate_index(n) for n in unlocked)
        dep = [model.coordinate_names[k] for k in ul if k in model.dependent_coordinates]
        if dep:
            raise DataError(f"unlocked: {', '.join(dep)} are coupled (dependent) coordinates; name their "
                            f"independent coordinates instead")
        if len(set(ul)) != len(ul):
            raise DataError("unlocked: a coordinate is named twice")
    aset = _read_actuator_files(actuators, model)
    n_act = 0 if aset is None else sum(a.enabled for a in aset.actuators)
    if not ul:
        raise DataError("unlocked: no coordinate is free; name at least one (--unlocked)")
    q, src = load_pose(model, pose, time=time, unlocked=ul)
    Q = q[None, :]
    Z = np.zeros_like(Q)
    kin = forward_kinematics(model, Q)
    coms = np.einsum("bij,bj->bi", kin.R[0], np.array([b.com for b in model.bodies])) + kin.p[0]
    mass = np.array([b.mass for b in model.bodies])
    if mass.sum() <= 0:
        raise ModelError(f"model {model.name!r} has no mass; the body weight is zero")
    com = (mass[:, None] * coms).sum(0) / mass.sum()
    P = np.mean(coms[list(fb)], axis=0) if cop is None else np.asarray(cop, dtype=float).reshape(3)
    g0 = float(np.linalg.norm(model.gravity))
    if g0 <= 0:
        raise ModelError(f"model {model.name!r} has zero gravity; the body weight is undefined")
    up = -np.asarray(model.gravity, float) / g0
    BW = float(mass.sum()) * g0
    side = com[2] - P[2]
    ml = np.array([0.0, 0.0, 1.0 if side >= 0 else -1.0])
    direction = up + ml_ratio * ml
    # one body weight of GRF: ExternalLoads of one row (constant in time)
    data = Storage(time=[0.0], labels=("grf_vx", "grf_vy", "grf_vz", "grf_px", "grf_py", "grf_pz"),
                   data=[np.r_[BW * direction, P]], name="collapse_grf")
    el = ExternalLoads((ExternalForce("grf", stance_foot, "ground", "ground", "grf_v", "grf_p", ""),), data)
    tau_full = inverse_dynamics(model, Q, Z, Z, time=np.zeros(1), external_loads=el)[0]
    geo = muscle_geometry(model, Q, Z)
    mp = model.muscle_parameters
    fbd = force_bounds(mp, geo.length, geo.speed, None, bounds)
    R = geo.moment_arms[0][:, list(ul)]
    if aset is not None and n_act:
        names, fopt, cmin, cmax = enabled_arrays(aset)
        S = actuator_map(model, aset, kin)[0][:, list(ul)] if names else np.zeros((0, len(ul)))
        acts = [a for a in aset.actuators if a.enabled]
        kinds = tuple("force" if isinstance(a, PointActuator) or (
            isinstance(a, CoordinateActuator) and not model.coordinates[model.coordinate_index(a.coordinate)].is_rotational)
            else "moment" for a in acts)
    else:
        names, fopt, cmin, cmax, S, kinds = (), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, len(ul))), ()
    if isinstance(residual_tolerance, str):
        if residual_tolerance != "hicks":
            raise DataError(f"residual_tolerance: expected None, a number (N, N m) or 'hicks', found {residual_tolerance!r}")
    elif residual_tolerance is not None:
        residual_tolerance = float(residual_tolerance)
        if not residual_tolerance >= 0:
            raise DataError(f"residual_tolerance: expected >= 0, found {residual_tolerance!r}")
    acted = (np.abs(R).max(axis=0) > 1e-9) | (np.abs(S).max(axis=0) > 1e-12 if len(names) else False)
    if unlocked is None and not acted.all():
        # by default, coordinates nothing acts on stay locked (without residual actuators: the
        # pelvis, which no muscle moves; see the module docstring)
        keep = np.flatnonzero(acted)
        ul, R, S = tuple(ul[i] for i in keep), R[:, keep], S[:, keep]
        acted = acted[keep]
        if not ul:
            raise DataError("unlocked: no muscle or actuator acts on any coordinate of the stance chain")
    if not acted.all():
        bad = [model.coordinate_names[ul[i]] for i in np.flatnonzero(~acted)]
        raise DataError(
            f"unlocked: no muscle and no actuator acts on {', '.join(bad)}, so no load can be balanced there; "
            f"add residual actuators (actuators=..., --actuators XML, e.g. the pelvis residuals) or leave "
            f"{'it' if len(bad) == 1 else 'them'} locked")
    active = np.abs(R).max(axis=1) > 1e-9
    fiber = {key: val[0] for key, val in fbd.extras.items() if isinstance(val, np.ndarray) and val.ndim == 2}
    return CollapseSetup(
        model=model, q=q, pose_source=src, unlocked=ul,
        coordinate_names=tuple(model.coordinate_names[k] for k in ul), stance_foot=stance_foot,
        foot_bodies=tuple(model.body_names[b] for b in fb), cop=P, direction=direction, body_weight=BW,
        gravity=g0, com=com, bounds=bounds, moment_arms=R, passive=fbd.passive[0].copy(),
        capacity=fbd.active_capacity[0].copy(), min_activation=np.asarray(mp.minimum_activation, float).copy(),
        max_activation=np.ones(model.n_muscles), max_isometric_force=np.asarray(mp.max_isometric_force, float).copy(),
        tau_1=tau_full[list(ul)], muscle_names=model.muscle_names,
        groups=tuple(muscle_groups(model, R, ul)), active=active, S=S, optimal_force=np.asarray(fopt, float),
        min_control=np.asarray(cmin, float), max_control=np.asarray(cmax, float), actuator_names=tuple(names),
        actuator_kind=kinds, residual_tolerance=residual_tolerance, fiber=fiber,
    )


# ------------------------------------------------------------------------ the LP
@dataclass(frozen=True)
class LPThreshold:
    """The exact collapse threshold of a setup.

    ``factor`` k* (body weights; NaN when even k = ``lower`` is infeasible, ``inf`` when no
    threshold lies below the search cap), ``lower`` the smallest feasible k (>= 0),
    ``force`` k* BW in N, ``activations`` (M,) and ``controls`` (A,) at k*, ``limiting``
    muscle names ranked by ``sensitivity`` (dk*/dF_max of each, in BW per N, from the
    dual value of the upper activation bound), ``saturated`` muscles at their upper bound at
    k*, ``limiting_groups`` their groups (most sensitive first), ``seconds`` solve time.
    """

    factor: float
    lower: float
    force: float
    activations: np.ndarray
    controls: np.ndarray
    limiting: tuple[str, ...]
    sensitivity: tuple[float, ...]
    saturated: tuple[str, ...]
    limiting_groups: tuple[str, ...]
    status: str
    seconds: float


def _lp(setup: CollapseSetup, maximise: bool = True):
    from scipy.optimize import linprog

    M, A = setup.moment_arms.shape[0], len(setup.actuator_names)
    # equality: R^T (passive + a cap) + S^T (f e) - k tau_1 = 0
    Bm = setup.moment_arms.T * setup.capacity[None, :]
    Ba = setup.S.T * setup.optimal_force[None, :] if A else np.zeros((len(setup.unlocked), 0))
    Aeq = np.hstack([Bm, Ba, -setup.tau_1[:, None]])
    beq = -setup.moment_arms.T @ setup.passive
    lo = np.r_[setup.min_activation, setup.min_control, 0.0]
    hi = np.r_[setup.max_activation, setup.max_control, _K_CAP]
    Aub = bub = None
    tol = setup.residual_tolerance
    if A and tol is not None:
        if isinstance(tol, str):  # |f e| <= h k
            h = setup.hicks_limits(1.0)
            rows = np.zeros((2 * A, M + A + 1))
            for r in range(A):
                rows[2 * r, M + r], rows[2 * r, -1] = setup.optimal_force[r], -h[r]
                rows[2 * r + 1, M + r], rows[2 * r + 1, -1] = -setup.optimal_force[r], -h[r]
            Aub, bub = rows, np.zeros(2 * A)
        else:
            lim = tol / setup.optimal_force
            lo[M:M + A] = np.maximum(lo[M:M + A], -lim)
            hi[M:M + A] = np.minimum(hi[M:M + A], lim)
    # scale the rows so HiGHS sees numbers near 1
    s = np.maximum(np.abs(Aeq).max(axis=1), 1e-12)
    c = np.zeros(M + A + 1)
    c[-1] = -1.0 if maximise else 1.0
    res = linprog(c, A_ub=Aub, b_ub=bub, A_eq=Aeq / s[:, None], b_eq=beq / s,
                  bounds=np.column_stack([lo, np.where(np.isfinite(hi), hi, None)]), method="highs")
    return res, M, A


def collapse_threshold_lp(setup_or_model, pose=None, **kwargs) -> LPThreshold:
    """Largest load factor k with an equilibrium within the bounds (one linear program).

    Call with a :class:`CollapseSetup`, or with ``(model, pose, **collapse_setup options)``.
    """
    setup = setup_or_model if isinstance(setup_or_model, CollapseSetup) else collapse_setup(
        setup_or_model, pose, **kwargs)
    t0 = _time.perf_counter()
    res, M, A = _lp(setup, True)
    if res.status == 2:  # infeasible at every k >= 0
        return LPThreshold(np.nan, np.nan, np.nan, np.full(M, np.nan), np.full(A, np.nan), (), (), (), (),
                           "infeasible at every load", _time.perf_counter() - t0)
    if res.status != 0:
        raise BonemechError(f"collapse threshold LP failed: {res.message}")
    lo_res, _, _ = _lp(setup, False)
    kmin = float(lo_res.x[-1]) if lo_res.status == 0 else 0.0
    x = res.x
    k = float(x[-1])
    a = x[:M]
    if k >= _K_CAP * (1 - 1e-9):
        return LPThreshold(np.inf, kmin, np.inf, a, x[M:M + A], (), (), (), (),
                           f"no threshold below {_K_CAP:g} BW", _time.perf_counter() - t0)
    # dual of the upper bounds: d(-k)/d(a_max_j); a muscle's F_max scales its capacity,
    # so dk/dF_max_j = -marginal_j * a_max_j / F_max_j (per N of maximal isometric force)
    marg = np.asarray(res.upper.marginals[:M], dtype=float)
    sens = -marg / np.maximum(setup.max_isometric_force, 1e-12)
    order = [j for j in np.argsort(-sens) if sens[j] > 1e-12 * max(1.0, np.abs(sens).max())]
    sat = tuple(setup.muscle_names[j] for j in np.flatnonzero(setup.active & (a >= setup.max_activation - 1e-7)))
    status = "optimal" if k > 1e-9 else "no positive load is sustainable"
    groups = []
    for j in order:
        g = setup.groups[j]
        if g not in groups:
            groups.append(g)
    return LPThreshold(
        factor=k, lower=kmin, force=k * setup.body_weight, activations=a, controls=x[M:M + A],
        limiting=tuple(setup.muscle_names[j] for j in order), sensitivity=tuple(float(sens[j]) for j in order),
        saturated=sat, limiting_groups=tuple(groups), status=status, seconds=_time.perf_counter() - t0)


# ------------------------------------------------------------------- the search
@dataclass
class CollapseResult:
    """Rows of an incremental collapse search and its exact threshold.

    ``rows``: one dict per load step (``factor``, ``force_N``, ``gravity``, ``feasible``,
    ``status``, ``reason``, ``cost``, ``max_activation``, ``top_activations``,
    ``saturated``, ``max_residual_force``, ``max_residual_moment``, ``hicks_ratio``,
    ``residual/<actuator>``, ``activation/<muscle>``); ``activations`` (n, M) (NaN on
    failing steps); ``largest_sustained`` the largest feasible factor (NaN if none);
    ``first_failure`` the first failing factor (NaN if none within ``max_factor``);
    ``lp`` the :class:`LPThreshold`; ``interrupted`` True when stopped by the user.
    """

    setup: CollapseSetup
    rows: list
    activations: np.ndarray
    lp: LPThreshold | None
    interrupted: bool = False
    seconds: float = 0.0
    files: list = field(default_factory=list)

    @property
    def factors(self) -> np.ndarray:
        return np.array([r["factor"] for r in self.rows])

    @property
    def feasible(self) -> np.ndarray:
        return np.array([r["feasible"] for r in self.rows], dtype=bool)

    @property
    def largest_sustained(self) -> float:
        f = self.factors[self.feasible]
        return float(f.max()) if f.size else float("nan")

    @property
    def first_failure(self) -> float:
        f = self.factors[~self.feasible]
        return float(f.min()) if f.size else float("nan")

    @property
    def limiting_muscles(self) -> tuple[str, ...]:
        return self.lp.limiting if self.lp is not None else ()

    @property
    def limiting_groups(self) -> tuple[str, ...]:
        return self.lp.limiting_groups if self.lp is not None else ()

    @property
    def saturated_at_last_feasible(self) -> tuple[str, ...]:
        ok = [r for r in self.rows if r["feasible"]]
        return tuple(ok[-1]["saturated"].split("; ")) if ok and ok[-1]["saturated"] else ()

    def to_dataframe(self, activations: bool = False):
        """One row per load step; ``activations=True`` adds ``activation/<muscle>`` columns."""
        import pandas as pd

        rows = [{k: v for k, v in r.items() if activations or not k.startswith("activation/")} for r in self.rows]
        return pd.DataFrame(rows)

    def summary(self) -> dict:
        lp = self.lp
        return {
            "model": self.setup.model.name, "pose": self.setup.pose_source, "bounds": self.setup.bounds,
            "stance_foot": self.setup.stance_foot, "foot_bodies": list(self.setup.foot_bodies),
            "cop": self.setup.cop.tolist(), "body_weight_N": self.setup.body_weight,
            "unlocked": list(self.setup.coordinate_names),
            "residual_tolerance": self.setup.residual_tolerance,
            "largest_sustained": self.largest_sustained, "first_failure": self.first_failure,
            "lp_threshold": None if lp is None else lp.factor,
            "lp_threshold_N": None if lp is None else lp.force,
            "lp_lower": None if lp is None else lp.lower,
            "limiting_muscles": list(self.limiting_muscles),
            "limiting_sensitivity_BW_per_N": [] if lp is None else list(lp.sensitivity),
            "limiting_groups": list(self.limiting_groups),
            "saturated_at_threshold": [] if lp is None else list(lp.saturated),
            "interrupted": self.interrupted, "seconds": self.seconds, "n_steps": len(self.rows),
        }

    def write(self, out) -> list[Path]:
        """``collapse.csv`` (all columns), ``collapse.json`` (summary and rows) and
        ``collapse_heatmap.png`` under ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        from bonemech.io.outputs import atomic_file, write_text

        df = self.to_dataframe(activations=True)
        files = [out / "collapse.csv", out / "collapse.json"]
        with atomic_file(files[0]) as tmp:
            df.to_csv(tmp, index=False)
        js = {"summary": self.summary(), "rows": [_jsonable(r) for r in self.rows]}
        write_text(files[1], json.dumps(js, indent=1, default=_jsonable))
        if self.rows:
            from bonemech.plots import save

            files.append(save(self.heatmap(), out / "collapse_heatmap.png"))
        self.files = files
        return files

    def heatmap(self, muscles: Sequence[str] | None = None, *, title: str | None = None):
        """Activation of every muscle that crosses an unlocked coordinate against the vGRF
        (muscles sorted by group; failing steps blank), as the paper's Fig. 4."""
        from bonemech.plots import activation_heatmap

        st = self.setup
        if muscles is None:
            idx = [j for j in np.flatnonzero(st.active)]
            idx.sort(key=lambda j: (st.groups[j], st.muscle_names[j]))
        else:
            idx = [st.muscle_names.index(m) for m in muscles]
        labels = [f"{st.muscle_names[j]} ({st.groups[j]})" for j in idx]
        x = self.factors
        vals = self.activations[:, idx]
        # activation_heatmap spans x[0]..x[-1] with its cells: pass the cell edges' ends so that
        # each cell is centred on its load factor
        h = float(np.diff(x).min()) if x.size > 1 else 0.2
        xe = np.linspace(x[0] - h / 2, x[-1] + h / 2, x.size) if x.size > 1 else np.r_[x - h / 2, x + h / 2]
        if x.size == 1:
            vals = np.vstack([vals, vals])
        fig = activation_heatmap(vals, labels, xe,
                                 xlabel="vertical GRF (body weights)",
                                 title=title or f"{st.model.name}: activation vs vGRF ({st.bounds})")
        ax = fig.axes[0]
        if self.lp is not None and np.isfinite(self.lp.factor):
            ax.axvline(self.lp.factor, color="red", lw=1.2, ls="--")
            ax.text(self.lp.factor, len(idx) - 1, f"LP k* = {self.lp.factor:.3f} ", color="red", fontsize=7,
                    va="top", ha="right", backgroundcolor="white")
        return fig


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    return v


def _factors(start, step, max_factor) -> np.ndarray:
    for name, v in (("start", start), ("step", step), ("max", max_factor)):
        if not np.isfinite(v):
            raise DataError(f"{name}: expected a finite number of body weights, found {v!r}")
    if step <= 0:
        raise DataError(f"step: expected a positive number of body weights (e.g. 0.2), found {step!r}")
    if start <= 0:
        raise DataError(f"start: expected a positive number of body weights (e.g. 0.2), found {start!r}")
    if max_factor < start:
        raise DataError(f"max: expected at least start ({start!r}), found {max_factor!r}")
    n = int(math.floor((max_factor - start) / step + 1e-9)) + 1
    if n > 100000:
        raise DataError(f"step: {n} steps from {start} to {max_factor} BW; take a larger step")
    return np.round(start + step * np.arange(n), 10)


def _row(setup: CollapseSetup, k: float, res, top: int = 5) -> dict:
    M = len(setup.muscle_names)
    ok = bool(res.status[0] == "optimal")
    a = res.activations[0] if ok else np.full(M, np.nan)
    row = {"factor": float(k), "force_N": float(k * setup.body_weight), "gravity": float(k * setup.gravity),
           "feasible": ok, "status": str(res.status[0]), "reason": str(res.status_reason[0]),
           "cost": float(res.cost[0]) if ok else float("nan"),
           "activation_cost": float(np.sum(a[setup.active] ** 2)) if ok else float("nan")}
    act = np.where(setup.active, a, np.nan)
    if ok:
        order = [j for j in np.argsort(-np.nan_to_num(act, nan=-1.0))[:top]]
        row["max_activation"] = float(np.nanmax(act)) if np.isfinite(act).any() else 0.0
        row["top_activations"] = "; ".join(f"{setup.muscle_names[j]} {a[j]:.3f}" for j in order)
        sat = np.flatnonzero(setup.active & (a >= setup.max_activation - 1e-4))
        row["saturated"] = "; ".join(setup.muscle_names[j] for j in sat)
    else:
        row["max_activation"], row["top_activations"], row["saturated"] = float("nan"), "", ""
    A = len(setup.actuator_names)
    if A:
        rf = res.reserve_forces[0] if ok else np.full(A, np.nan)
        kinds = np.array(setup.actuator_kind)
        fmask, mmask = kinds == "force", kinds == "moment"
        row["max_residual_force"] = float(np.abs(rf[fmask]).max()) if fmask.any() and ok else float("nan")
        row["max_residual_moment"] = float(np.abs(rf[mmask]).max()) if mmask.any() and ok else float("nan")
        h = setup.hicks_limits(k)
        row["hicks_ratio"] = float(np.max(np.abs(rf) / np.maximum(h, 1e-12))) if ok else float("nan")
        for r, n in enumerate(setup.actuator_names):
            row[f"residual/{n}"] = float(rf[r])
        lim = setup.residual_limits(k)
        if ok and (np.abs(rf) > lim * (1 + 1e-6) + 1e-9).any():
            r = int(np.argmax(np.abs(rf) - lim))
            row["feasible"], row["status"] = False, "residual_exceeded"
            row["reason"] = (f"residual {setup.actuator_names[r]} = {rf[r]:.4g} exceeds the tolerance "
                             f"{lim[r]:.4g}")
    for j, n in enumerate(setup.muscle_names):
        row[f"activation/{n}"] = float(a[j])
    return row


def collapse_search(
    model: Model | str | Path,
    pose,
    *,
    time: float | None = None,
    stance_foot: str = "calcn_r",
    foot_bodies: Sequence[str] | None = None,
    unlocked: Sequence[str] | None = None,
    start: float = 0.2,
    step: float = 0.2,
    max_factor: float = 6.0,
    ml_ratio: float = ML_RATIO,
    cop=None,
    bounds: str = "rigid_flv",
    cost: str = "activation:p=2",
    actuators=None,
    residual_tolerance=None,
    solver: str = "auto",
    stop_at_failure: bool = True,
    out: str | Path | None = None,
    progress: bool = True,
    callback: Callable[[dict], None] | None = None,
    setup: CollapseSetup | None = None,
) -> CollapseResult:
    """Incremental vertical-GRF failure test of a static pose, and its exact LP threshold.

    Load factors ``start, start + step, ... <= max_factor`` (body weights) are solved in
    turn as static optimization (``cost``; residual actuators get ``reserves:p=2,weight=1000``
    unless the cost names them) until the first failing step (``stop_at_failure``): a
    step fails when the QP layer reports it infeasible or a residual exceeds
    ``residual_tolerance``. Then :func:`collapse_threshold_lp` gives the exact threshold.
    Setup options: see :func:`collapse_setup`.

    ``out``: folder; rows are appended to ``collapse.csv`` as they are computed, and
    ``collapse.json`` and ``collapse_heatmap.png`` are written at the end. ``callback(row)``
    is called after each step. Ctrl-C (KeyboardInterrupt, also from the callback) stops the
    search and returns (and writes) the rows already computed, with ``interrupted=True``.
    """
    import contextlib

    from bonemech.io.outputs import atomic_file, run_outputs

    factors = _factors(start, step, max_factor)
    with contextlib.ExitStack() as stack:
        # one run in ``out``: files complete or absent, run.json last (bonemech.io.outputs)
        run = stack.enter_context(run_outputs(
            out, "collapse", inputs={"model": model if isinstance(model, (str, Path)) else getattr(model, "source", None),
                                     "pose": pose if isinstance(pose, (str, Path)) and Path(str(pose)).is_file() else None},
            options=dict(pose=str(pose), time=time, stance_foot=stance_foot, start=start, step=step,
                         max_factor=max_factor, bounds=bounds, cost=cost)))
        result = _collapse_search(model, pose, factors, time=time, stance_foot=stance_foot, foot_bodies=foot_bodies,
                                  unlocked=unlocked, ml_ratio=ml_ratio, cop=cop, bounds=bounds, cost=cost,
                                  actuators=actuators, residual_tolerance=residual_tolerance, solver=solver,
                                  stop_at_failure=stop_at_failure, out=out, progress=progress, callback=callback,
                                  setup=setup, stack=stack, atomic_file=atomic_file)
        if run is not None:
            run.set_frames(steps=len(result.rows), feasible=int(result.feasible.sum()) if result.rows else 0)
            if result.interrupted:
                run.note("interrupted by the user: the rows computed are kept")
                run.final_status = "interrupted"
    if run is not None:
        result.files = [Path(f) for f in run.files] + [run.manifest_path]
    return result


def _collapse_search(model, pose, factors, *, time, stance_foot, foot_bodies, unlocked, ml_ratio, cop, bounds,
                     cost, actuators, residual_tolerance, solver, stop_at_failure, out, progress, callback, setup,
                     stack, atomic_file):
    from bonemech.qp import solve_static_optimization

    t0 = _time.perf_counter()
    if setup is None:
        setup = collapse_setup(model, pose, time=time, stance_foot=stance_foot, foot_bodies=foot_bodies,
                               unlocked=unlocked, ml_ratio=ml_ratio, cop=cop, bounds=bounds, actuators=actuators,
                               residual_tolerance=residual_tolerance)
    spec = cost
    if setup.actuator_names and "reserves" not in cost:
        spec = f"{cost} reserves:p=2,weight={RESERVE_WEIGHT:g}"
    from bonemech.qp.costs import parse_cost

    parse_cost(spec)  # a bad cost fails before the first step
    rows: list[dict] = []
    acts: list[np.ndarray] = []
    csv_path = None
    writer = fh = None
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        csv_path = Path(out) / "collapse.csv"
    con = None
    if progress:
        from rich.console import Console

        con = Console(soft_wrap=True)
        con.print(f"[bold]{setup.model.name}[/bold]: {setup.pose_source}; bounds {setup.bounds}; "
                  f"BW {setup.body_weight:.1f} N; CoP {np.round(setup.cop, 4).tolist()} on {setup.stance_foot}; "
                  f"{len(setup.unlocked)} unlocked coordinates", highlight=False)
        con.print(f"{'factor':>7} {'force N':>9} {'feasible':>8} {'sum a^2':>9} {'max a':>6}  "
                  f"largest activations / reason", highlight=False)
    interrupted = False
    try:
        for k in factors:
            res = solve_static_optimization(setup.problem([k]), spec, solver, progress=False)
            row = _row(setup, float(k), res)
            rows.append(row)
            acts.append(np.array([row[f"activation/{n}"] for n in setup.muscle_names]))
            if csv_path is not None:
                if writer is None:
                    # streamed row by row under a temporary name; renamed when the run commits
                    fh = open(stack.enter_context(atomic_file(csv_path)), "w", newline="")
                    writer = csv.DictWriter(fh, fieldnames=list(row))
                    writer.writeheader()
                writer.writerow(row)
                fh.flush()
            if con is not None:
                tail = row["top_activations"] if row["feasible"] else f"[red]{row['status']}[/red]: {row['reason'][:150]}"
                con.print(f"{row['factor']:7.3f} {row['force_N']:9.1f} {str(row['feasible']):>8} "
                          f"{row['activation_cost']:9.4g} {row['max_activation']:6.3f}  {tail}", highlight=False)
            if callback is not None:
                callback(row)
            if stop_at_failure and not row["feasible"]:
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if fh is not None:
            fh.close()
    lp = None
    if not interrupted:
        try:
            lp = collapse_threshold_lp(setup)
        except KeyboardInterrupt:
            interrupted = True
    M = len(setup.muscle_names)
    result = CollapseResult(setup=setup, rows=rows, activations=np.array(acts) if acts else np.zeros((0, M)),
                            lp=lp, interrupted=interrupted, seconds=_time.perf_counter() - t0)
    if con is not None:
        if interrupted:
            con.print(f"[yellow]interrupted after {len(rows)} step(s); the rows computed are kept[/yellow]")
        elif lp is not None:
            con.print(f"largest sustained factor {result.largest_sustained:g} BW; first failure "
                      f"{result.first_failure:g} BW; LP threshold {lp.factor:.4f} BW ({lp.force:.1f} N); "
                      f"limiting: {', '.join(lp.limiting_groups[:3]) or '-'}", highlight=False)
    if out is not None:
        from bonemech.io.outputs import write_text

        if interrupted:
            # the CSV holds the rows; add the summary so the folder is self-describing
            write_text(Path(out) / "collapse.json", json.dumps(
                {"summary": result.summary(), "rows": [_jsonable(r) for r in rows]}, indent=1, default=_jsonable))
        else:
            result.write(out)
    return result
