"""Limb-collapse study, the setup: the static pose (from a coordinates file, a Storage, a dict
or a named bundled pose), the stance foot, the unlocked coordinates, the muscle groups, and the
:class:`CollapseSetup` holding the arrays of the load steps' static-optimization problems
(conventions: :mod:`bonemech.studies.collapse`).

Shapes: ``M`` muscles, ``C`` unlocked coordinates, ``A`` actuators, ``n`` load steps.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from bonemech.errors import DataError, ModelError
from bonemech.model.model import Model

__all__ = ["CollapseSetup", "NAMED_POSES", "collapse_setup", "default_foot_bodies", "default_unlocked", "load_pose",
           "muscle_groups"]

#: named poses: name -> bundled file (``bonemech.models.bundled`` parts), read at its first row
NAMED_POSES = {
    "midstance": ("gait2392", "midstance_pose.sto"),
    "gait2392:midstance": ("gait2392", "midstance_pose.sto"),
}

ML_RATIO = 0.011265  # seed 003: median ML/vertical GRF at 30% of the gait cycle (GaitRec)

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
        from bonemech.qp.problem import ActuatorControls, static_optimization_problem

        ks = np.asarray(factors, dtype=float).reshape(-1)
        n = ks.size
        A = len(self.actuator_names)
        cmin, cmax = self.min_control.copy(), self.max_control.copy()
        if A:
            lim = self.residual_limits(float(ks.max())) / self.optimal_force
            if n > 1 and isinstance(self.residual_tolerance, str):
                raise DataError("problem: a 'hicks' tolerance changes with the factor; build one problem per factor")
            cmin, cmax = np.maximum(cmin, -lim), np.minimum(cmax, lim)
        # one pose: the same moment arms and bounds at every factor, the moments scaled by it
        return static_optimization_problem(
            np.arange(n, dtype=float) if n > 1 else ks.copy(),
            np.broadcast_to(self.moment_arms, (n,) + self.moment_arms.shape),
            ks[:, None] * self.tau_1[None, :],
            (np.broadcast_to(self.passive, (n, self.passive.size)), np.broadcast_to(self.capacity, (n, self.capacity.size))),
            actuators=ActuatorControls(self.actuator_names, self.optimal_force, cmin, cmax, self.S) if A else None,
            min_activation=self.min_activation, max_activation=self.max_activation,
            max_isometric_force=self.max_isometric_force,
            muscle_names=self.muscle_names, coordinate_names=self.coordinate_names,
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


