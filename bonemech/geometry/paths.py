"""Muscle paths: lengths, lengthening speeds, moment arms and force lines.

Shapes
------
F frames, M muscles, C coordinates, P path points of all muscles together
(muscle m owns points ``start[m]:start[m+1]``).

- ``length`` (F, M) m; ``speed`` (F, M) m/s (positive when lengthening);
- ``moment_arms`` (F, M, C): r = -dL/dq (m per rad for rotational coordinates,
  dimensionless for translational ones), OpenSim's sign. For a coordinate that
  drives others through a CoordinateCouplerConstraint, the moment arm is the
  total derivative (the dependent coordinates move with it), as OpenSim's
  MomentArmSolver reports it; a dependent coordinate gets the derivative along
  the constraint, (dL/dq_ind) / (dq_dep/dq_ind), which is what OpenSim reports
  for it (its partial one where the coupling slope vanishes).

A path's length is the sum of the distances between consecutive *active*
points: ConditionalPathPoints are active while their coordinate lies within
their range widened by 1e-5 at both ends, as in OpenSim's
ConditionalPathPoint::isActive.

Muscles with PathWraps follow OpenSim's GeometryPath::applyWrapObjects
(:mod:`bonemech.geometry.wrap.path`): their length includes the wrap arcs,
their moment arms are MomentArmSolver's generalized forces of a unit tension
along the final path (tangent points fixed on the wrap body), and their
lengthening speed is OpenSim's sum of segment speeds; for a path with exact
tangent points these equal -dL/dq and dL/dt, and where OpenSim's tangent
points are approximate they are what OpenSim reports. Pass
``kernels={"WrapSphere": ...}`` to replace a wrap kernel (see
:mod:`bonemech.geometry.wrap.sphere` for the corrected far-side sphere).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonemech.errors import DataError
from bonemech.geometry.kinematics import (
    Kinematics,
    check_coordinates,
    complete_coordinates,
    coupling_matrix,
    forward_kinematics,
)
from bonemech.model.model import Model


@dataclass(frozen=True)
class PathTable:
    """All path points of a model as flat arrays (compiled once per model)."""

    body: np.ndarray  # (P,) body index of each point
    muscle: np.ndarray  # (P,) muscle index
    start: np.ndarray  # (M+1,) first point of each muscle
    local: np.ndarray  # (P, 3) fixed location in the body frame
    conditional: np.ndarray  # (P,) bool
    cond_coord: np.ndarray  # (P,) coordinate index or -1
    cond_range: np.ndarray  # (P, 2)
    moving: tuple[int, ...]  # indices of moving points
    candidates: np.ndarray  # (Q,) points whose incoming segment may span bodies or moving points
    pair_point: np.ndarray  # (Pp,) end point i of a possible segment (prev j -> i) across bodies
    pair_prev: np.ndarray  # (Pp,) its start point j
    trip_pair: np.ndarray  # (T,) pair of each (pair, coordinate) term, sorted by trip_flat
    trip_sign: np.ndarray  # (T,) +1 / -1: the coordinate moves only the end / only the start
    trip_coord: np.ndarray  # (T,) coordinate index
    trip_flat: np.ndarray  # (T,) muscle * n_coordinates + coordinate
    wrapped: np.ndarray  # (M,) bool: the muscle has PathWraps (its path is computed in geometry.wrap)
    plain_terms: tuple  # (terms (T',), first (U,), flat (U,)): the dL/dq terms of the muscles without
    #                     PathWraps, where each (muscle, coordinate) group starts and its flat index
    body_points: tuple  # ((body, its points, which of those are moving), ...)


def path_table(model: Model) -> PathTable:
    """The model's :class:`PathTable` (built on first use, then cached)."""
    cache = model.extras.setdefault("_cache", {})
    if "paths" in cache:
        return cache["paths"]
    body, muscle, local, cond, ck, cr, moving = [], [], [], [], [], [], []
    start = [0]
    for m, mu in enumerate(model.muscles):
        for pt in mu.points:
            if pt.kind == "moving":
                moving.append(len(body))
            body.append(pt.body)
            muscle.append(m)
            local.append(pt.location)
            cond.append(pt.kind == "conditional")
            ck.append(pt.coordinate if pt.kind == "conditional" else -1)
            cr.append(pt.range)
        start.append(len(body))
    body = np.array(body, dtype=int)
    muscle = np.array(muscle, dtype=int)
    cond = np.array(cond, dtype=bool)
    moving_set = set(moving)
    # a point's incoming segment can span two bodies when any of its possible
    # predecessors (back to the last unconditional point) is on another body
    cand = []
    for m in range(len(model.muscles)):
        for i in range(start[m] + 1, start[m + 1]):
            j = i - 1
            span = i in moving_set
            while j >= start[m]:
                if body[j] != body[i] or j in moving_set:
                    span = True
                if not cond[j]:
                    break
                j -= 1
            if span:
                cand.append(i)
    # possible segments (j -> i) between different bodies and, for each, the
    # coordinates that move one end but not the other: only these terms of
    # dL/dq can be non-zero (a rigid segment's length does not change)
    A = model.coordinate_affects_body
    C = len(model.coordinates)
    pp, pj, tp, ts, tc, tf = [], [], [], [], [], []
    for i in cand:
        m = muscle[i]
        j = i - 1
        while j >= start[m]:
            if body[j] != body[i]:
                sgn = A[:, body[i]].astype(int) - A[:, body[j]].astype(int)
                ks = np.flatnonzero(sgn)
                if ks.size:
                    pid = len(pp)
                    pp.append(i)
                    pj.append(j)
                    for k in ks:
                        tp.append(pid)
                        ts.append(float(sgn[k]))
                        tc.append(int(k))
                        tf.append(int(m) * C + int(k))
            if not cond[j]:
                break
            j -= 1
    order = np.argsort(np.array(tf, dtype=int), kind="stable")
    trip_pair = np.array(tp, dtype=int)[order]
    trip_flat = np.array(tf, dtype=int)[order]
    wrapped = np.array([bool(mu.wraps) for mu in model.muscles], dtype=bool)
    pair_point = np.array(pp, dtype=int)
    plain = np.flatnonzero(~wrapped[muscle[pair_point[trip_pair]]]) if trip_pair.size else np.zeros(0, int)
    pf = trip_flat[plain]
    first = np.flatnonzero(np.r_[True, pf[1:] != pf[:-1]]) if pf.size else np.zeros(0, int)
    is_moving = np.zeros(body.size, dtype=bool)
    is_moving[list(moving)] = True
    body_points = tuple((int(b), np.flatnonzero(body == b), np.flatnonzero(is_moving[body == b]))
                        for b in np.unique(body))
    table = PathTable(
        pair_point=pair_point,
        pair_prev=np.array(pj, dtype=int),
        trip_pair=trip_pair,
        trip_sign=np.array(ts, dtype=float)[order],
        trip_coord=np.array(tc, dtype=int)[order],
        trip_flat=trip_flat,
        wrapped=wrapped,
        plain_terms=(plain, first, pf[first]),
        body_points=body_points,
        body=body,
        muscle=muscle,
        start=np.array(start, dtype=int),
        local=np.array(local, dtype=float).reshape(-1, 3),
        conditional=cond,
        cond_coord=np.array(ck, dtype=int),
        cond_range=np.array(cr, dtype=float).reshape(-1, 2),
        moving=tuple(moving),
        candidates=np.array(cand, dtype=int),
    )
    cache["paths"] = table
    return table


@dataclass(frozen=True)
class PathPoints:
    """Path points of every muscle at every frame.

    ``position`` (F, P, 3) in ground; ``active`` (F, P) bool; ``prev`` (F, P)
    index of the previous active point of the same muscle (-1 if none);
    ``unit`` (F, P, 3) unit vector from the previous active point to this one
    (zero where there is no incoming segment); ``seglen`` (F, P) that segment's
    length.
    """

    position: np.ndarray
    active: np.ndarray
    prev: np.ndarray
    unit: np.ndarray
    seglen: np.ndarray


def _moving_local(model: Model, table: PathTable, q: np.ndarray, deriv: int = 0,
                  points=None) -> dict[int, np.ndarray]:
    """Local positions (deriv=0) or per-axis derivatives of moving points.

    As OpenSim 4 (MovingPathPoint::getLocation), the location takes the coordinate clamped
    to its range; the derivative (getdPointdQ, getVelocity) takes it unclamped."""
    out = {}
    for i in table.moving if points is None else points:
        m = table.muscle[i]
        pt = model.muscles[m].points[i - table.start[m]]
        cols = []
        for ax in range(3):
            k = pt.moving_coordinates[ax]
            f = pt.moving_functions[ax]
            x = q[:, k] if k >= 0 else np.zeros(q.shape[0])
            if k >= 0 and deriv == 0:
                lo, hi = model.coordinates[k].range
                x = np.clip(x, lo, hi)
            if deriv and k < 0:
                cols.append(np.zeros(q.shape[0]))
            else:
                cols.append(np.broadcast_to(np.asarray(f(x, deriv), dtype=float), (q.shape[0],)))
        out[i] = np.stack(cols, axis=-1)
    return out


def path_points(model: Model, kin: Kinematics) -> PathPoints:
    """Ground positions and active flags of all path points."""
    table = path_table(model)
    q = kin.q
    F = q.shape[0]
    P = table.body.size
    pos = np.empty((F, P, 3))
    Rt = np.transpose(kin.R, (0, 1, 3, 2))
    moving = _moving_local(model, table, q) if table.moving else {}
    for b, sel, mov in table.body_points:  # one batched matmul per body, not per point
        if mov.size:  # a body with moving points: their local positions change with the frame
            local = np.broadcast_to(table.local[sel], (F, sel.size, 3)).copy()
            for j in mov:
                local[:, j] = moving[int(sel[j])]
        else:
            local = table.local[sel]
        pos[:, sel] = local @ Rt[:, b] + kin.p[:, b][:, None, :]
    active = np.ones((F, P), dtype=bool)
    if table.conditional.any():
        ci = np.flatnonzero(table.conditional)
        qc = q[:, table.cond_coord[ci]]
        # OpenSim's ConditionalPathPoint::isActive widens the range by 1e-5 at both ends
        active[:, ci] = (qc >= table.cond_range[ci, 0] - 1e-5) & (qc <= table.cond_range[ci, 1] + 1e-5)
    idx = np.broadcast_to(np.arange(P), (F, P))
    last = np.maximum.accumulate(np.where(active, idx, -1), axis=1)
    prev = np.full((F, P), -1, dtype=int)
    prev[:, 1:] = last[:, :-1]
    own_start = table.start[table.muscle]
    prev = np.where(active & (prev >= own_start[None, :]), prev, -1)
    has = prev >= 0
    # the previous active point is mostly the previous point: a shifted difference, and a
    # gather only where a conditional point is skipped (or a muscle starts)
    d = np.empty_like(pos)
    d[:, :1] = 0.0  # (no point at all in a model without muscles)
    d[:, 1:] = pos[:, 1:] - pos[:, :-1]
    other = prev != (np.arange(P) - 1)[None, :]
    if other.any():
        fo, io = np.nonzero(other)
        d[fo, io] = pos[fo, io] - pos[fo, np.maximum(prev[fo, io], 0)]
    seglen = np.where(has, np.linalg.norm(d, axis=-1), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(has[..., None] & (seglen[..., None] > 0), d / seglen[..., None], 0.0)
    return PathPoints(position=pos, active=active, prev=prev, unit=unit, seglen=seglen)


@dataclass(frozen=True)
class MuscleGeometry:
    """Musculotendon geometry over frames (see the module docstring for shapes).

    ``wraps`` holds the final paths of the muscles with PathWraps
    (:class:`~bonemech.geometry.wrap.path.WrappedPaths`), None when the model
    has none.
    """

    length: np.ndarray
    speed: np.ndarray | None
    moment_arms: np.ndarray | None
    points: PathPoints
    kinematics: Kinematics
    wraps: object = None


def _wraps(model: Model, kin: Kinematics, pts: PathPoints, kernels=None, opensim_defects=True):
    """The wrapped paths, or None for a model without PathWraps."""
    from bonemech.geometry.wrap.path import apply_wraps, wrap_table

    if wrap_table(model).muscles.size == 0:
        return None
    return apply_wraps(model, kin, pts, kernels, opensim_defects=opensim_defects)


def _muscle_sum(table: PathTable, per_point: np.ndarray) -> np.ndarray:
    """Sum a (F, P) array over each muscle's points -> (F, M)."""
    cs = np.concatenate([np.zeros((per_point.shape[0], 1)), np.cumsum(per_point, axis=1)], axis=1)
    return cs[:, table.start[1:]] - cs[:, table.start[:-1]]


def partial_moment_arms(model: Model, kin: Kinematics, pts: PathPoints, *, wrapped: bool = True) -> np.ndarray:
    """-dL/dq_k (F, M, C) of the straight paths through the active points, with every
    coordinate treated as independent. ``wrapped=False`` leaves zeros for the
    muscles with PathWraps (whose moment arms come from
    :func:`bonemech.geometry.wrap.path.wrapped_moment_arms`) instead of computing them."""
    table = path_table(model)
    F = kin.q.shape[0]
    M = model.n_muscles
    C = model.n_coordinates
    out = np.zeros((F, M * C))
    if wrapped:
        terms = np.arange(table.trip_pair.size)
        flat = table.trip_flat
        first = np.flatnonzero(np.r_[True, flat[1:] != flat[:-1]]) if flat.size else terms
        cols = flat[first]
    else:
        terms, first, cols = table.plain_terms
    if terms.size:
        ii = table.pair_point
        # which possible segment is the actual one at each frame
        mask = (pts.prev[:, ii] == table.pair_prev[None, :]).astype(float)  # (F, Pp)
        u = pts.unit[:, ii]  # (F, Pp, 3)
        c2 = np.cross(pts.position[:, ii], u)
        tp, tc = table.trip_pair[terms], table.trip_coord[terms]
        # d(seg length)/dq_k = sign * (u . v_k + (P x u) . w_k) for the terms that can be non-zero
        val = np.einsum("ftd,ftd->ft", u[:, tp], kin.vel[:, tc]) + np.einsum("ftd,ftd->ft", c2[:, tp], kin.omega[:, tc])
        val *= mask[:, tp] * table.trip_sign[terms]
        summed = np.add.reduceat(np.ascontiguousarray(val.T), first, axis=0)  # (U, F)
        out[:, cols] = -summed.T
    out = out.reshape(F, M, C)
    moving = [i for i in table.moving if wrapped or not table.wrapped[table.muscle[i]]]
    if moving:
        dloc = _moving_local(model, table, kin.q, deriv=1, points=moving)
        for i, dl in dloc.items():
            m = table.muscle[i]
            pt = model.muscles[m].points[i - table.start[m]]
            Rb = kin.R[:, table.body[i]]
            act = pts.active[:, i]
            # following active point: the first j > i in the same muscle whose prev is i
            nxt_u = np.zeros((F, 3))
            for j in range(i + 1, table.start[m + 1]):
                hit = pts.prev[:, j] == i
                nxt_u[hit] = pts.unit[hit, j]
            for ax in range(3):
                k = pt.moving_coordinates[ax]
                if k < 0:
                    continue
                dP = Rb[:, :, ax] * dl[:, ax][:, None]  # (F, 3) ground motion per unit q_k
                dL = np.einsum("fi,fi->f", pts.unit[:, i], dP) - np.einsum("fi,fi->f", nxt_u, dP)
                out[:, m, k] -= np.where(act, dL, 0.0)
    return out


def muscle_geometry(
    model: Model,
    q: np.ndarray,
    qdot: np.ndarray | None = None,
    *,
    moment_arms: bool = True,
    kernels: dict | None = None,
    opensim_defects: bool = True,
) -> MuscleGeometry:
    """Musculotendon lengths, lengthening speeds and moment arms.

    Parameters
    ----------
    model : Model
    q : ndarray (F, C)
        Coordinates in model order (rad, m).
    qdot : ndarray (F, C), optional
        Coordinate speeds (rad/s, m/s); gives ``speed``.
    moment_arms : bool
        Compute ``moment_arms`` (F, M, C).
    kernels : dict, optional
        Wrap class -> kernel, replacing those of
        :data:`bonemech.geometry.wrap.KERNELS` for this call.
    opensim_defects : bool
        Reproduce the OpenSim 4.6 defects that change wrapped paths (the
        stale tangent-point locations of paths with several wraps, the
        sphere's negative far-side arc), as OpenSim reports them (default);
        False computes the geometry as intended
        (:mod:`bonemech.geometry.wrap.path`).

    Raises
    ------
    ModelError
        An active wrap object whose class has no kernel.
    """
    q = check_coordinates(model, q)
    if qdot is not None:
        qdot = check_coordinates(model, qdot, "qdot")
        if qdot.shape != q.shape:
            raise DataError(f"qdot: expected shape {q.shape}, found {qdot.shape}")
    q, qdot, _ = complete_coordinates(model, q, qdot)
    need_partials = moment_arms or qdot is not None
    kin = forward_kinematics(model, q, twists=need_partials)
    pts = path_points(model, kin)
    table = path_table(model)
    length = _muscle_sum(table, pts.seglen)
    wp = _wraps(model, kin, pts, kernels, opensim_defects)
    pairs = None
    if wp is not None:
        from bonemech.geometry.wrap.path import path_pairs, wrapped_moment_arms, wrapped_speeds

        length[:, wp.muscles] = wp.length
        pairs = path_pairs(model, wp)
    speed = None
    r_total = None
    if need_partials:
        r_part = partial_moment_arms(model, kin, pts, wrapped=wp is None)
        if wp is not None:
            r_part[:, wp.muscles] = wrapped_moment_arms(model, kin, wp, pairs)
        if qdot is not None:
            speed = -np.einsum("fmc,fc->fm", r_part, qdot)
            if wp is not None:
                speed[:, wp.muscles] = wrapped_speeds(model, kin, wp, qdot, pairs)
        if moment_arms:
            if model.couplers:
                T = coupling_matrix(model, kin.q)  # (F, C, C): dq_full/dq_i
                # r_part @ T; T is the identity outside the couplers' columns
                cols = sorted({c.dependent for c in model.couplers} | {c.independent for c in model.couplers})
                r_total = r_part.copy()
                for i in cols:
                    # the coordinates that move with i (i itself, its dependents), in order
                    ks = np.flatnonzero(np.any(T[:, :, i] != 0.0, axis=0))
                    acc = np.zeros(r_part.shape[:2])
                    for k in ks:
                        acc = acc + r_part[:, :, k] * T[:, k, i][:, None]
                    r_total[:, :, i] = acc
                for c in model.couplers:
                    # along the constraint, as OpenSim reports it: dL/dq_dep = (dL/dq_ind) / (dq_dep/dq_ind)
                    slope = T[:, c.dependent, c.independent]
                    ok = np.abs(slope) > 1e-12
                    r_total[:, :, c.dependent] = np.where(
                        ok[:, None], r_total[:, :, c.independent] / np.where(ok, slope, 1.0)[:, None],
                        r_part[:, :, c.dependent])
            else:
                r_total = r_part
    return MuscleGeometry(length=length, speed=speed, moment_arms=r_total, points=pts, kinematics=kin, wraps=wp)


@dataclass(frozen=True)
class ForceLines:
    """Where and along which direction each muscle pulls on each body.

    For every path point (P of them, flat over muscles, as in
    :class:`PathTable`), followed by the two tangent points of every PathWrap
    (2 G of them, PathWrap by PathWrap, on the wrap object's body):
    ``muscle`` (P + 2G,), ``body`` (P + 2G,), ``position`` (F, P + 2G, 3) in
    ground and ``local`` (F, P + 2G, 3) in the body frame, ``direction``
    (F, P + 2G, 3): the force that a unit tension puts on that body at that
    point, in ground (sum of the unit vectors towards the neighbouring points
    of the path; zero where the point is inactive or the wrap did not occur),
    ``direction_local`` the same in the body frame, and ``active``
    (F, P + 2G). Summed over a muscle's points on one body, these give the
    muscle's whole load on that body: a wrapped muscle presses on the wrap
    object's body through its tangent points, each pulled along its straight
    segment (the arc between them lies on the body and adds no load of its
    own), as OpenSim's GeometryPath::produceForces applies the tension. Points
    on the same body whose pulls cancel (a straight via point) still appear
    so that section loads along a bone see where each force acts. A tangent
    point that is not in the path sits at its wrap object's origin.
    """

    muscle: np.ndarray
    body: np.ndarray
    position: np.ndarray
    local: np.ndarray
    direction: np.ndarray
    direction_local: np.ndarray
    active: np.ndarray


def muscle_force_lines(model: Model, q: np.ndarray, *, geometry: MuscleGeometry | None = None,
                       kinematics: Kinematics | None = None, kernels: dict | None = None,
                       opensim_defects: bool = True) -> ForceLines:
    """Points of application and directions of the muscle tensions on each body.

    Pass ``geometry`` or ``kinematics`` already computed for ``q`` to avoid
    recomputing the forward kinematics (and, with ``geometry``, the wraps).
    """
    if geometry is not None:
        pts, kin, wp = geometry.points, geometry.kinematics, geometry.wraps
    elif kinematics is not None:
        kin = kinematics
        pts = path_points(model, kin)
        wp = _wraps(model, kin, pts, kernels, opensim_defects)
    else:
        geo = muscle_geometry(model, q, moment_arms=False, kernels=kernels, opensim_defects=opensim_defects)
        pts, kin, wp = geo.points, geo.kinematics, geo.wraps
    table = path_table(model)
    F, P = pts.active.shape
    direction = np.zeros((F, P, 3))
    has = pts.prev >= 0
    # pull towards the previous point: -unit at this point; towards the next: +unit at the next
    direction -= np.where(has[..., None], pts.unit, 0.0)
    fr, ii = np.nonzero(has)
    np.add.at(direction, (fr, pts.prev[fr, ii]), pts.unit[fr, ii])
    muscle, body, position, active = table.muscle, table.body, pts.position, pts.active
    if wp is not None:
        from bonemech.geometry.wrap.path import wrap_table, wrapped_directions

        wt = wrap_table(model)
        wd = wrapped_directions(model, wp)
        mine = np.isin(table.muscle, wp.muscles)
        direction[:, mine] = wd[:, :P][:, mine]
        ob = wt.pw_object
        origin = np.einsum("fgij,gj->fgi", kin.R[:, wt.obj_body[ob]], wt.obj_p[ob]) + kin.p[:, wt.obj_body[ob]]
        slot_pos = np.where(wp.slot_active[..., None], wp.position[:, P:], np.repeat(origin, 2, axis=1))
        pw_muscle = np.repeat(wt.muscles, wt.n_wraps)
        muscle = np.concatenate([table.muscle, np.repeat(pw_muscle, 2)])
        body = np.concatenate([table.body, wt.el_body[P:]])
        position = np.concatenate([pts.position, slot_pos], axis=1)
        direction = np.concatenate([direction, np.where(wp.slot_active[..., None], wd[:, P:], 0.0)], axis=1)
        active = np.concatenate([pts.active, wp.slot_active], axis=1)
    Rb = kin.R[:, body]
    local = np.einsum("fpji,fpj->fpi", Rb, position - kin.p[:, body])
    dloc = np.einsum("fpji,fpj->fpi", Rb, direction)
    return ForceLines(
        muscle=muscle,
        body=body,
        position=position,
        local=local,
        direction=direction,
        direction_local=dloc,
        active=active,
    )
