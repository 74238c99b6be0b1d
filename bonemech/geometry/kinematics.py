"""Forward kinematics of the tree, vectorised over frames.

Shapes
------
F frames, B bodies (ground is body 0), C coordinates.

- ``q`` (F, C): coordinate values (rad or m), every coordinate of the model, in
  model order (dependent coordinates of couplers are filled in from their
  independent coordinate).
- ``R`` (F, B, 3, 3) and ``p`` (F, B, 3): body poses in ground; a point ``x`` in
  body b has ground coordinates ``R[:, b] @ x + p[:, b]``.
- ``omega`` (F, C, 3) and ``vel`` (F, C, 3): the twist that coordinate k gives
  the bodies it moves, per unit of its speed, in ground: the angular velocity and
  the velocity of the body point that coincides with the ground origin. A point
  ``P`` (ground coordinates) on a body moved by k moves with
  ``vel[:, k] + cross(omega[:, k], P)`` per unit ``qdot_k``. These are partial
  derivatives (coupled coordinates are treated as independent); use
  :func:`coupling_matrix` to fold dependent coordinates into independent ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonemech.errors import DataError
from bonemech.model.coupling import complete_coordinates  # noqa: F401  (re-exported)
from bonemech.model.model import Model


def _skew(a: np.ndarray) -> np.ndarray:
    x, y, z = a
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=float)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross(a, b)`` of (F, 3) arrays, the same operations without its axis handling
    (a fifth of the time of forward kinematics went there)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    out[:, 0] = a1 * b2 - a2 * b1
    out[:, 1] = a2 * b0 - a0 * b2
    out[:, 2] = a0 * b1 - a1 * b0
    return out


def axis_rotation(axis: np.ndarray, angle: np.ndarray, _K=None) -> np.ndarray:
    """Rotation matrices (F, 3, 3) about a fixed unit ``axis`` by ``angle`` (F,) (Rodrigues).
    ``_K``: ``(K, K @ K)`` of the axis, when already known."""
    K, K2 = (_skew(axis), None) if _K is None else _K
    if K2 is None:
        K2 = K @ K
    s = np.sin(angle)[:, None, None]
    c = np.cos(angle)[:, None, None]
    return _EYE3 + s * K + (1.0 - c) * K2


_EYE3 = np.eye(3)
_EYE3.setflags(write=False)


@dataclass(frozen=True)
class Kinematics:
    """Body poses and per-coordinate twists (see the module docstring for shapes)."""

    q: np.ndarray
    R: np.ndarray
    p: np.ndarray
    omega: np.ndarray | None
    vel: np.ndarray | None


def coupling_matrix(model: Model, q: np.ndarray) -> np.ndarray:
    """dq_full/dq (F, C, C): column i gives how every coordinate moves per unit
    of coordinate i when i is independent (dependent columns are zero)."""
    F, C = q.shape
    T = np.broadcast_to(np.eye(C), (F, C, C)).copy()
    for c in model.couplers:
        T[:, :, c.dependent] = 0.0
        T[:, c.dependent, c.independent] = c.scale_factor * c.function(q[:, c.independent], 1)
    return T


def check_coordinates(model: Model, q: np.ndarray, name: str = "q") -> np.ndarray:
    """``q`` as a float array (F, C) for ``model``; ArgumentError / DataError naming the argument."""
    from bonemech.errors import expect_type

    expect_type("model", model, Model, "a Model (bonemech.io.osim.read_osim)")
    if q is None or isinstance(q, (str, bytes)):
        expect_type(name, q, np.ndarray, f"an array (n_frames, {model.n_coordinates}) of coordinate values")
    try:
        q = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{name}: expected numbers, shape (n_frames, {model.n_coordinates}); found "
                        f"{type(q).__name__} that is not numeric") from None
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != model.n_coordinates:
        raise DataError(
            f"{name}: expected shape (n_frames, {model.n_coordinates}) (one column per coordinate of "
            f"{model.name!r}), found {q.shape}"
        )
    if not np.all(np.isfinite(q)):
        f, k = np.argwhere(~np.isfinite(q))[0]
        raise DataError(f"{name}: non-finite value at frame {f}, coordinate {model.coordinates[k].name!r}")
    return q


def _joint_plan(model: Model) -> list:
    """Per joint, its transform axes as ``(axis, constant, K)``: ``constant`` is the value
    (rad or m) of an axis without a coordinate, None for one driven by a coordinate; ``K``
    the skew matrix of a rotation's axis and its square (None for a translation);
    axes whose constant value is zero (identity rotations, null translations) are left
    out. Built on first use, then cached."""
    cache = model.extras.setdefault("_cache", {})
    if "joint_plan" not in cache:
        plan = []
        for jt in model.joints:
            axes = []
            for ax in jt.axes:
                K = _skew(ax.axis) if ax.kind == "rotation" else None
                K = None if K is None else (K, K @ K)
                if ax.coordinate >= 0:
                    axes.append((ax, None, K))
                    continue
                c = float(np.asarray(ax.function(np.zeros(1)), dtype=float).reshape(-1)[0])
                if c != 0.0:
                    axes.append((ax, c, K))
            plan.append(tuple(axes))
        cache["joint_plan"] = plan
    return cache["joint_plan"]


def forward_kinematics(model: Model, q: np.ndarray, *, twists: bool = True) -> Kinematics:
    """Body poses (and per-coordinate twists) for every frame.

    Parameters
    ----------
    model : Model
    q : ndarray (F, C)
        Coordinate values in model order (rad, m). Dependent coordinates are
        recomputed from their couplers.
    twists : bool
        Also compute ``omega`` and ``vel`` (F, C, 3).
    """
    q = check_coordinates(model, q)
    q, _, _ = complete_coordinates(model, q)
    F = q.shape[0]
    B = model.n_bodies
    C = model.n_coordinates
    R = np.empty((F, B, 3, 3))
    p = np.empty((F, B, 3))
    R[:, 0] = np.eye(3)
    p[:, 0] = 0.0
    omega = np.zeros((F, C, 3)) if twists else None
    vel = np.zeros((F, C, 3)) if twists else None
    for jt, axes in zip(model.joints, _joint_plan(model)):
        Rpb = R[:, jt.parent]
        ppb = p[:, jt.parent]
        RGF = Rpb @ jt.parent_R
        pGF = ppb + Rpb @ jt.parent_p
        RFM = None  # identity until the first rotation
        pFM = None  # zero until the first translation
        w_local = {}
        v_local = {}
        if jt.mobilizer is not None:
            RFM, pFM, Wm, Vm = jt.mobilizer(q[:, list(jt.coordinates)])
            for i, k in enumerate(jt.coordinates):
                w_local[k], v_local[k] = Wm[:, i], Vm[:, i]
        for ax, const, K in axes:
            if const is None:
                x = q[:, ax.coordinate]
                val = np.broadcast_to(np.asarray(ax.function(x), dtype=float), (F,))
            else:  # an axis without a coordinate: its value is the same at every frame
                val = np.broadcast_to(const, (F,))
            if ax.kind == "rotation":
                if twists and ax.coordinate >= 0:
                    d = np.broadcast_to(np.asarray(ax.function(x, 1), dtype=float), (F,))
                    # axis of this rotation, expressed in F (body-fixed sequence)
                    a_F = ax.axis if RFM is None else RFM @ ax.axis
                    w_local[ax.coordinate] = w_local.get(ax.coordinate, 0.0) + d[:, None] * a_F
                rot = axis_rotation(ax.axis, val, K)
                RFM = rot if RFM is None else RFM @ rot
            else:
                step = val[:, None] * ax.axis
                pFM = step if pFM is None else pFM + step
                if twists and ax.coordinate >= 0:
                    d = np.broadcast_to(np.asarray(ax.function(x, 1), dtype=float), (F,))
                    v_local[ax.coordinate] = v_local.get(ax.coordinate, 0.0) + d[:, None] * ax.axis
        RGM = RGF if RFM is None else RGF @ RFM
        pGM = pGF if pFM is None else pGF + np.einsum("fij,fj->fi", RGF, pFM)
        RGC = RGM @ jt.child_R.T
        pGC = pGM - RGC @ jt.child_p
        R[:, jt.child] = RGC
        p[:, jt.child] = pGC
        if twists:
            for k in jt.coordinates:
                w = np.einsum("fij,fj->fi", RGF, w_local[k]) if k in w_local else np.zeros((F, 3))
                vM = np.einsum("fij,fj->fi", RGF, v_local[k]) if k in v_local else np.zeros((F, 3))
                omega[:, k] = w
                vel[:, k] = vM - _cross(w, pGM)
    return Kinematics(q=q, R=R, p=p, omega=omega, vel=vel)


def advance_coordinates(model: Model, q: np.ndarray, qdot: np.ndarray, h: float) -> np.ndarray:
    """Coordinates (F, C) after moving for time ``h`` at speeds ``qdot``: ``q + h qdot``,
    except for joints with a mobilizer whose rotational speeds are angular velocities
    (Ball, Free, Ellipsoid, Scapulothoracic), which turn their Euler angles accordingly.
    Used for time derivatives of the twists along the motion."""
    out = q + h * qdot
    for jt in model.joints:
        adv = getattr(jt.mobilizer, "advance", None)
        if adv is not None:
            cols = list(jt.coordinates)
            out[:, cols] = adv(q[:, cols], qdot[:, cols], h)
    return out


def body_point_positions(kin: Kinematics, body: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Ground positions (F, P, 3) of points ``local`` (P, 3) or (F, P, 3) fixed in ``body`` (P,)."""
    Rb = kin.R[:, body]  # (F, P, 3, 3)
    if local.ndim == 2:
        return np.einsum("fpij,pj->fpi", Rb, local) + kin.p[:, body]
    return np.einsum("fpij,fpj->fpi", Rb, local) + kin.p[:, body]


def _subtree_bodies(model: Model, body: int) -> list[int]:
    """``body`` and every body below it in the tree."""
    out, stack = [], [body]
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(jt.child for jt in model.joints if jt.parent == b)
    return out


def function_based_bias_defect(model: Model, kin: Kinematics, qdot: np.ndarray):
    """The error OpenSim 4.6 makes in the velocity-dependent (bias) acceleration of
    bodies below a CustomJoint whose rotations turn at several rates.

    OpenSim builds a CustomJoint as Simbody's ``MobilizedBody::FunctionBased``. Its
    ``buildHdot`` (Simbody ``MobilizedBodyImpl.h``, ``FunctionBasedImpl::CacheInfo``)
    differentiates the columns ``W = [a1, R1 a2, R1 R2 a3]`` that map the three
    rotation rates to the angular velocity with ``Wdot = [0, V1 x W2, V2 x W3]``,
    where V1 and V2 should be the angular velocities of the first one and two
    rotations, but are taken as ``H u`` with the joint's *mobilities* (not its
    rotations) zeroed: V1 keeps only the first mobility (all of them for a
    one-coordinate joint), V2 drops the third. For joints whose i-th rotation is
    driven by the i-th coordinate (hip, pelvis, lumbar) that is exact; for a joint
    whose rotations all follow one coordinate (Rajagopal's ``walker_knee``) the
    angular acceleration of M in F is off by
    ``(V1 - w1) x W2 th2' + (V2 - w1 - w2) x W3 th3'`` (w_i = W_i th_i'), about 0.6
    rad/s^2 at 8 rad/s of knee flexion. The linear part (translations along axes fixed
    in F) is exact, so the error is a rigid acceleration about the origin of M, carried
    to every body below the joint.

    Parameters
    ----------
    model : Model
    kin : Kinematics
        ``forward_kinematics(model, q)`` (poses are used).
    qdot : ndarray (F, C)
        Coordinate speeds, dependent coordinates completed.

    Returns
    -------
    dalpha, dvel_origin : ndarray (F, B, 3)
        What OpenSim adds to each body's angular acceleration and to the acceleration
        of the body point at the ground origin, in ground (zeros where exact).
    """
    F, B = kin.q.shape[0], model.n_bodies
    dalpha = np.zeros((F, B, 3))
    dvo = np.zeros((F, B, 3))
    for jt in model.joints:
        if jt.kind != "CustomJoint":
            continue
        rots = [a for a in jt.axes if a.kind == "rotation"]
        if sum(a.coordinate >= 0 for a in rots) < 2 or any(a.slot < 0 for a in rots):
            continue  # one turning rotation: Wdot's terms vanish, OpenSim is exact
        N = len(jt.coordinates)
        W = {s: np.zeros((F, 3)) for s in range(3)}
        th = {s: np.zeros(F) for s in range(3)}
        use1 = {s: False for s in range(3)}
        use2 = {s: False for s in range(3)}
        RFs = np.broadcast_to(np.eye(3), (F, 3, 3))
        for a in rots:  # in slot order: constant-zero rotations that were dropped are identities
            x = kin.q[:, a.coordinate] if a.coordinate >= 0 else np.zeros(F)
            W[a.slot] = np.einsum("fij,j->fi", RFs, a.axis)
            if a.coordinate >= 0:
                th[a.slot] = np.broadcast_to(np.asarray(a.function(x, 1), dtype=float), (F,)) * qdot[:, a.coordinate]
                m = jt.coordinates.index(a.coordinate)
                use1[a.slot] = N == 1 or m == 0  # uv1: mobilities 1..N-1 zeroed
                use2[a.slot] = N <= 2 or m != 2  # uv2: mobility 2 zeroed when N > 2
            RFs = RFs @ axis_rotation(a.axis, np.broadcast_to(np.asarray(a.function(x), dtype=float), (F,)))
        w = {s: W[s] * th[s][:, None] for s in range(3)}
        V1 = sum(w[s] for s in range(3) if use1[s])
        V2 = sum(w[s] for s in range(3) if use2[s])
        d_F = np.cross(V1 - w[0], w[1]) + np.cross(V2 - w[0] - w[1], w[2])
        if not np.any(d_F):
            continue
        RGF = kin.R[:, jt.parent] @ jt.parent_R
        d = np.einsum("fij,fj->fi", RGF, d_F)
        pGM = np.einsum("fij,j->fi", kin.R[:, jt.child], jt.child_p) + kin.p[:, jt.child]
        for b in _subtree_bodies(model, jt.child):
            dalpha[:, b] += d
            dvo[:, b] -= np.cross(d, pGM)
    return dalpha, dvo
