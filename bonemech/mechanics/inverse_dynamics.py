"""Inverse dynamics of the tree: generalized forces from motion, gravity and external loads.

Shapes: F frames, C coordinates, B bodies. ``tau`` (F, C): N m for rotational
coordinates, N for translational ones, the generalized force that the joints'
actuators would have to supply (OpenSim InverseDynamicsTool's output, which
excludes muscle forces).

Method. For each coordinate k the twist (omega_k, v_k) of the bodies it moves
(see :mod:`bonemech.geometry.kinematics`) maps the net wrench a body needs to
follow the motion onto that coordinate, by the principle of virtual power:

    tau_k = sum_b A_kb (omega_k . M_b + v_k . F_b),
    F_b = m_b (a_b - g) - F_ext,b,
    M_b = I_b alpha_b + w_b x I_b w_b + c_b x m_b (a_b - g) - (T_ext,b + r_ext x F_ext,b),

moments about the ground origin. Body accelerations use the time derivative of
the twists along the trajectory, taken by a central difference of the twists
at q +- h qdot (step h = 1e-5 s, error about 1e-10 relative).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bonemech.errors import DataError
from bonemech.geometry.kinematics import (advance_coordinates, check_coordinates, complete_coordinates,
                                          forward_kinematics, function_based_bias_defect)
from bonemech.mechanics.body_wrenches import com_inertial_wrench
from bonemech.model.model import Model

_H = 1e-5


@dataclass(frozen=True)
class BodyLoads:
    """External loads resolved on bodies, in ground: ``force`` (F, B, 3) N and
    ``moment`` (F, B, 3) N m about the ground origin; ``per_force`` lists each
    force as ``(body, wrench (F, 6) about the origin, point (F, 3))`` in ground."""

    force: np.ndarray
    moment: np.ndarray
    per_force: tuple = ()


def external_body_loads(model: Model, external_loads, time: np.ndarray, kin) -> BodyLoads:
    """Resolve an :class:`~bonemech.io.external_loads.ExternalLoads` onto bodies.

    Forces, points and torques expressed in a body frame are turned to ground
    with that body's pose; a force without a point acts at its body's origin.
    """
    F = time.size
    B = model.n_bodies
    force = np.zeros((F, B, 3))
    moment = np.zeros((F, B, 3))
    if external_loads is None:
        return BodyLoads(force, moment)
    src = getattr(external_loads, "path", None) or "external loads"
    per = []
    for s in external_loads.sample(time):
        try:
            b = model.body_index(s.applied_to_body)
        except Exception:
            raise DataError(
                f"{src}: ExternalForce {s.name!r} is applied to body {s.applied_to_body!r}, which model "
                f"{model.name!r} does not have; bodies: {', '.join(model.body_names)}"
            ) from None

        def to_ground(vec, frame, is_point):
            if frame in ("ground", model.bodies[0].name, ""):
                return vec
            try:
                fb = model.body_index(frame)
            except Exception:
                raise DataError(
                    f"{src}: ExternalForce {s.name!r} is expressed in {frame!r}, which is not a body of the model"
                ) from None
            out = np.einsum("fij,fj->fi", kin.R[:, fb], vec)
            return out + kin.p[:, fb] if is_point else out

        f = to_ground(s.force, s.force_expressed_in_body, False)
        t = to_ground(s.torque, s.force_expressed_in_body, False)
        if s.specifies_point:
            pnt = to_ground(s.point, s.point_expressed_in_body, True)
        else:
            pnt = kin.p[:, b]
        m_o = t + np.cross(pnt, f)
        force[:, b] += f
        moment[:, b] += m_o
        per.append((b, np.concatenate([f, m_o], axis=-1), pnt))
    return BodyLoads(force, moment, tuple(per))


@dataclass(frozen=True)
class BodyMotion:
    """Body accelerations in ground: ``omega`` and ``alpha`` (F, B, 3) angular
    velocity and acceleration, ``com`` (F, B, 3) centre-of-mass position and
    ``com_acc`` (F, B, 3) its acceleration."""

    omega: np.ndarray
    alpha: np.ndarray
    com: np.ndarray
    com_acc: np.ndarray
    R: np.ndarray
    p: np.ndarray


def body_motion(model: Model, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray, *,
                opensim_defects: bool = True, kinematics=None) -> BodyMotion:
    """Angular velocities/accelerations and centre-of-mass accelerations of all bodies.

    With ``opensim_defects`` (default) the accelerations below a CustomJoint whose
    rotations turn at several rates carry the error OpenSim 4.6 (Simbody's
    function-based mobilizer) makes in their velocity-dependent part
    (:func:`bonemech.geometry.kinematics.function_based_bias_defect`), so that inverse
    dynamics, static optimization and joint reactions give OpenSim's numbers; False
    gives the exact accelerations. ``kinematics``: ``forward_kinematics(model, q)`` if
    already computed (e.g. the geometry's), reused when its coordinates are these."""
    q = check_coordinates(model, q)
    qdot = check_coordinates(model, qdot, "qdot")
    qddot = check_coordinates(model, qddot, "qddot")
    if not (q.shape == qdot.shape == qddot.shape):
        raise DataError(f"q, qdot, qddot must have the same shape, found {q.shape}, {qdot.shape}, {qddot.shape}")
    q, qdot, qddot = complete_coordinates(model, q, qdot, qddot)
    reuse = (kinematics is not None and kinematics.omega is not None and kinematics.q.shape == q.shape
             and np.array_equal(kinematics.q, q))
    kin = kinematics if reuse else forward_kinematics(model, q)
    # the twists at q + h qdot and q - h qdot in one pass over the frames (2F rows)
    F = q.shape[0]
    kpm = forward_kinematics(model, np.concatenate([advance_coordinates(model, q, qdot, _H),
                                                    advance_coordinates(model, q, qdot, -_H)]))
    wdot = (kpm.omega[:F] - kpm.omega[F:]) / (2 * _H)
    vdot = (kpm.vel[:F] - kpm.vel[F:]) / (2 * _H)
    AT = model.coordinate_affects_body.astype(float).T  # (B, C)
    # spatial velocity/acceleration of each body about the ground origin: the sums over the
    # coordinates that move each body, as (B, C) @ (F, C, 3) products
    w = AT @ (kin.omega * qdot[..., None])
    v = AT @ (kin.vel * qdot[..., None])
    alpha = AT @ (kin.omega * qddot[..., None]) + AT @ (wdot * qdot[..., None])
    vo_dot = AT @ (kin.vel * qddot[..., None]) + AT @ (vdot * qdot[..., None])
    if opensim_defects:
        da, dv = function_based_bias_defect(model, kin, qdot)
        alpha = alpha + da
        vo_dot = vo_dot + dv
    com_local = np.array([b.com for b in model.bodies])  # (B, 3)
    c = np.einsum("fbij,bj->fbi", kin.R, com_local) + kin.p
    vc = v + np.cross(w, c)
    ac = vo_dot + np.cross(alpha, c) + np.cross(w, vc)
    return BodyMotion(omega=w, alpha=alpha, com=c, com_acc=ac, R=kin.R, p=kin.p), kin


_body_motion = body_motion  # inverse_dynamics' keyword of that name hides the function


def inverse_dynamics(
    model: Model,
    q: np.ndarray,
    qdot: np.ndarray,
    qddot: np.ndarray,
    *,
    time: np.ndarray | None = None,
    external_loads=None,
    gravity: np.ndarray | None = None,
    opensim_defects: bool = True,
    kinematics=None,
    body_motion: BodyMotion | None = None,
) -> np.ndarray:
    """Generalized forces (F, C) that reproduce the motion.

    Parameters
    ----------
    model : Model
    q, qdot, qddot : ndarray (F, C)
        Coordinates (rad, m) and their first and second time derivatives.
    time : ndarray (F,), optional
        Needed with ``external_loads``.
    external_loads : ExternalLoads, optional
        From :func:`bonemech.io.external_loads.read_external_loads`.
    gravity : ndarray (3,), optional
        Overrides the model's gravity (m/s^2).
    opensim_defects : bool
        Accelerations as OpenSim 4.6 computes them (see :func:`body_motion`).
    kinematics : Kinematics, optional
        ``forward_kinematics(model, q)`` already computed (e.g. ``muscle_geometry(...).kinematics``),
        reused when its coordinates are ``q`` (completed); otherwise computed here.
    body_motion : BodyMotion, optional
        :func:`body_motion` of these frames already computed (with ``kinematics``, which it then
        needs; e.g. a :class:`~bonemech.mechanics.trial.Trial`'s), used as it is.
    """
    if body_motion is not None and kinematics is not None:
        bm, kin = body_motion, kinematics
    else:
        bm, kin = _body_motion(model, q, qdot, qddot, opensim_defects=opensim_defects, kinematics=kinematics)
    F = bm.omega.shape[0]
    g = model.gravity if gravity is None else np.asarray(gravity, dtype=float)
    if external_loads is not None:
        if time is None:
            raise DataError("inverse_dynamics: external_loads need the frame times (time=...)")
        time = np.asarray(time, dtype=float)
        if time.shape != (F,):
            raise DataError(f"time: expected shape ({F},), found {time.shape}")
    ext = external_body_loads(model, external_loads, time if time is not None else np.zeros(F), kin)
    mass = np.array([b.mass for b in model.bodies])  # (B,)
    Ic = np.array([b.inertia for b in model.bodies])  # (B, 3, 3)
    lin, rot = com_inertial_wrench(mass, Ic, bm.R, bm.com_acc - g, bm.omega, bm.alpha)
    Fb = lin - ext.force
    Mb = rot + np.cross(bm.com, lin) - ext.moment
    A = model.coordinate_affects_body.astype(float)
    tau = np.einsum("cb,fcd,fbd->fc", A, kin.omega, Mb) + np.einsum("cb,fcd,fbd->fc", A, kin.vel, Fb)
    if model.couplers:
        # a dependent coordinate's generalized force is carried by its independent one
        from bonemech.geometry.kinematics import coupling_matrix

        T = coupling_matrix(model, kin.q)
        tau_ind = np.einsum("fc,fci->fi", tau, T)
        for c in model.couplers:
            tau_ind[:, c.dependent] = 0.0
        tau = tau_ind
    return tau


def generalized_force_labels(model: Model) -> list[str]:
    """OpenSim's column names: ``<coordinate>_moment`` or ``<coordinate>_force``."""
    return [f"{c.name}_moment" if c.is_rotational else f"{c.name}_force" for c in model.coordinates]


def run_inverse_dynamics(
    model: Model,
    coordinates,
    *,
    external_loads=None,
    lowpass: float | None = None,
    time_range: tuple[float, float] | None = None,
):
    """Inverse dynamics of a trial file, as OpenSim's InverseDynamicsTool runs it.

    Returns ``(time (F,), tau (F, C), labels)``.
    """
    from bonemech.io.external_loads import ExternalLoads, read_external_loads
    from bonemech.io.motion import read_motion

    mo = read_motion(model, coordinates, lowpass=lowpass, time_range=time_range)
    el = external_loads
    if el is not None and not isinstance(el, ExternalLoads):
        el = read_external_loads(Path(el))
    tau = inverse_dynamics(model, mo.q, mo.qdot, mo.qddot, time=mo.time, external_loads=el)
    return mo.time, tau, generalized_force_labels(model)
