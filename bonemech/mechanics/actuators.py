"""Generalized forces of reserve and residual actuators, per unit actuator force.

``actuator_map(model, actuators, kin)`` returns ``S`` (F, A, C): the generalized
force on coordinate i produced by one unit of force (N or N m) of actuator r, at
every frame. Actuator force = control * optimal_force (OpenSim's convention).

- CoordinateActuator: 1 at its coordinate.
- PointActuator: a force along ``direction`` (ground if ``force_is_global``,
  else the body frame; normalised as OpenSim does) at ``point`` (body frame, or
  a ground location taken on the body when ``point_is_global``): by virtual
  power, S_k = (v_k + omega_k x P) . d for the coordinates that move the body.
- TorqueActuator: a torque about ``axis`` (ground if ``torque_is_global``, else
  bodyA's frame) on bodyA and the opposite torque on bodyB: S_k = omega_k . t
  (A) - omega_k . t (B).
"""

from __future__ import annotations

import numpy as np

from bonemech.errors import DataError
from bonemech.geometry.kinematics import Kinematics
from bonemech.model.model import Model


def _body(model: Model, name: str, act, src: str) -> int:
    if name in model.body_names:
        return model.body_index(name)
    if name in ("ground", ""):
        return 0
    raise DataError(
        f"{src}: actuator {act.name!r} refers to body {name!r}, which model {model.name!r} does not have; "
        f"bodies: {', '.join(model.body_names)}"
    )


def actuator_geometry(model: Model, a, kin: Kinematics, src: str = "actuators"):
    """Where and how a Point or Torque actuator acts, per unit force, in ground.

    Returns ``("point", body, direction (F, 3), point (F, 3))`` or
    ``("torque", bodyA, bodyB or None, axis (F, 3))``.
    """
    from bonemech.io.actuators import PointActuator, TorqueActuator

    F = kin.q.shape[0]
    if isinstance(a, PointActuator):
        b = _body(model, a.body, a, src)
        d = np.asarray(a.direction, dtype=float)
        n = np.linalg.norm(d)
        if n == 0:
            raise DataError(f"{src}: PointActuator {a.name!r} has a zero direction")
        d = d / n  # OpenSim normalises the direction
        dG = np.broadcast_to(d, (F, 3)) if a.force_is_global else kin.R[:, b] @ d
        pt = np.asarray(a.point, dtype=float)
        PG = np.broadcast_to(pt, (F, 3)) if a.point_is_global else kin.R[:, b] @ pt + kin.p[:, b]
        return "point", b, dG, PG
    if isinstance(a, TorqueActuator):
        ba = _body(model, a.bodyA, a, src)
        ax = np.asarray(a.axis, dtype=float)
        n = np.linalg.norm(ax)
        if n == 0:
            raise DataError(f"{src}: TorqueActuator {a.name!r} has a zero axis")
        ax = ax / n
        tG = np.broadcast_to(ax, (F, 3)) if a.torque_is_global else kin.R[:, ba] @ ax
        bb = _body(model, a.bodyB, a, src) if a.bodyB else None
        return "torque", ba, bb, tG
    raise DataError(f"{src}: actuator {a.name!r} of type {type(a).__name__} has no body load")


def actuator_map(model: Model, actuators, kin: Kinematics) -> np.ndarray:
    """``S`` (F, A, C): generalized force per unit force of each enabled actuator."""
    from bonemech.io.actuators import CoordinateActuator

    acts = [a for a in actuators.actuators if a.enabled]
    src = actuators.path or "actuators"
    F = kin.q.shape[0]
    C = model.n_coordinates
    A = model.coordinate_affects_body.astype(float)
    S = np.zeros((F, len(acts), C))
    for r, a in enumerate(acts):
        if isinstance(a, CoordinateActuator):
            if a.coordinate not in model.coordinate_names:
                raise DataError(
                    f"{src}: CoordinateActuator {a.name!r} acts on coordinate {a.coordinate!r}, which model "
                    f"{model.name!r} does not have"
                )
            S[:, r, model.coordinate_index(a.coordinate)] = 1.0
            continue
        kind, *geo = actuator_geometry(model, a, kin, src)
        if kind == "point":
            b, dG, PG = geo
            lin = kin.vel + np.cross(kin.omega, PG[:, None, :])  # (F, C, 3)
            S[:, r, :] = np.einsum("fcd,fd->fc", lin, dG) * A[:, b]
        else:
            ba, bb, tG = geo
            proj = np.einsum("fcd,fd->fc", kin.omega, tG)
            S[:, r, :] = proj * A[:, ba]
            if bb is not None:
                S[:, r, :] -= proj * A[:, bb]
    return S


def actuator_body_loads(model: Model, actuators, kin: Kinematics, forces: np.ndarray, com: np.ndarray | None = None):
    """Body loads of the enabled Point and Torque actuators for forces (F, A).

    Returns a list of ``(body, wrench (F, 6) about the ground origin, point (F, 3))``;
    a pure torque's point is its body's centre of mass (``com`` (F, B, 3)) or origin.
    CoordinateActuators are generalized (mobility) forces and give no body load.
    """
    from bonemech.io.actuators import CoordinateActuator

    acts = [a for a in actuators.actuators if a.enabled]
    src = actuators.path or "actuators"
    F = kin.q.shape[0]
    f = np.asarray(forces, dtype=float)
    if f.shape != (F, len(acts)):
        raise DataError(f"actuator forces: expected shape ({F}, {len(acts)}), found {f.shape}")
    out = []
    for r, a in enumerate(acts):
        if isinstance(a, CoordinateActuator):
            continue
        kind, *geo = actuator_geometry(model, a, kin, src)
        if kind == "point":
            b, dG, PG = geo
            fv = dG * f[:, r, None]
            out.append((b, np.concatenate([fv, np.cross(PG, fv)], axis=-1), PG))
        else:
            ba, bb, tG = geo
            t = tG * f[:, r, None]
            z = np.zeros_like(t)
            for body, sign in ((ba, 1.0), (bb, -1.0)):
                if body is None:
                    continue
                P = com[:, body] if com is not None else kin.p[:, body]
                out.append((body, np.concatenate([z, sign * t], axis=-1), P))
    return out


def enabled_arrays(actuators):
    """Names, optimal forces and control bounds of the enabled actuators."""
    acts = [a for a in actuators.actuators if a.enabled]
    return (
        tuple(a.name for a in acts),
        np.array([a.optimal_force for a in acts], dtype=float),
        np.array([a.min_control for a in acts], dtype=float),
        np.array([a.max_control for a in acts], dtype=float),
    )
