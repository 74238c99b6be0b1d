"""Wrenches on every body: inertial, gravity, external loads, muscles and actuators.

Shapes: F frames, B bodies, M muscles, P path points (all muscles). A wrench is
``(force (3,), moment (3,))`` in ground, the moment taken about the ground
origin; arrays are (F, B, 6) with force first.

``net`` = inertial - applied: what the rest of the model must supply to a body
for it to follow the motion. Summed over a subtree it is the total load the
joint above that subtree transmits to it (Newton-Euler on the subtree), which is
how joint reactions and section loads are computed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonemech.errors import DataError
from bonemech.geometry.paths import ForceLines
from bonemech.model.model import Model


def _wrench(force: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(..., 6) wrench of a force (..., 3) acting at a point (..., 3): moment about the origin."""
    return np.concatenate([force, np.cross(point, force)], axis=-1)


def com_inertial_wrench(mass, inertia, R, acc, omega, alpha) -> tuple[np.ndarray, np.ndarray]:
    """Newton-Euler inertial wrench of rigid bodies about their centres of mass, in ground.

    ``force = m a`` and ``moment = I_G alpha + omega x (I_G omega)`` with ``I_G = R I R^T``
    the inertia about the centre of mass expressed in ground. Leading dimensions ``...`` (e.g.
    (F, B) or (F,)) broadcast.

    Parameters
    ----------
    mass : float or ndarray (...)
        kg.
    inertia : ndarray (..., 3, 3)
        About the centre of mass, in the body frame, kg m^2.
    R : ndarray (..., 3, 3)
        Body orientation in ground.
    acc : ndarray (..., 3)
        Acceleration of the centre of mass (gravity subtracted where the caller wants it), m/s^2.
    omega, alpha : ndarray (..., 3)
        Angular velocity (rad/s) and acceleration (rad/s^2) in ground.

    Returns
    -------
    force, moment : ndarray (..., 3)
        N and N m (the moment about the centre of mass).
    """
    IG = np.einsum("...ij,...jk,...lk->...il", R, inertia, R)
    Iw = np.einsum("...ij,...j->...i", IG, omega)
    moment = np.einsum("...ij,...j->...i", IG, alpha) + np.cross(omega, Iw)
    return np.asarray(mass, dtype=float)[..., None] * acc, moment


def inertial_wrenches(model: Model, bm, gravity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Inertial wrench (F, B, 6) (rate of change of momentum) and gravity wrench (F, B, 6).

    ``bm`` is a :class:`~bonemech.mechanics.inverse_dynamics.BodyMotion`.
    """
    g = model.gravity if gravity is None else np.asarray(gravity, dtype=float)
    mass = np.array([b.mass for b in model.bodies])
    Ic = np.array([b.inertia for b in model.bodies])
    lin, rot = com_inertial_wrench(mass, Ic, bm.R, bm.com_acc, bm.omega, bm.alpha)
    ang = rot + np.cross(bm.com, lin)
    inertial = np.concatenate([lin, ang], axis=-1)
    wg = mass[None, :, None] * np.broadcast_to(g, bm.com.shape)
    grav = _wrench(wg, bm.com)
    return inertial, grav


def muscle_unit_wrenches(lines: ForceLines) -> np.ndarray:
    """(F, P, 6): the wrench each path point's pull puts on its body per unit tension."""
    return _wrench(lines.direction, lines.position)


def muscle_body_wrenches(model: Model, lines: ForceLines, tension: np.ndarray) -> np.ndarray:
    """(F, B, 6) muscle wrenches on every body for tensions (F, M) in N."""
    tension = np.asarray(tension, dtype=float)
    F = lines.position.shape[0]
    if tension.shape != (F, model.n_muscles):
        raise DataError(f"muscle forces: expected shape ({F}, {model.n_muscles}), found {tension.shape}")
    out = np.zeros((F, model.n_bodies, 6))
    if lines.body.size == 0:  # a model without muscles
        return out
    w = muscle_unit_wrenches(lines) * tension[:, lines.muscle][..., None]
    order = np.argsort(lines.body, kind="stable")
    bodies = lines.body[order]
    first = np.flatnonzero(np.r_[True, bodies[1:] != bodies[:-1]])
    summed = np.add.reduceat(np.ascontiguousarray(np.transpose(w[:, order], (1, 0, 2))), first, axis=0)
    out[:, bodies[first]] = np.transpose(summed, (1, 0, 2))
    return out


@dataclass(frozen=True)
class BodyWrenches:
    """Per-body wrenches (F, B, 6), ground axes, moments about the ground origin."""

    inertial: np.ndarray
    gravity: np.ndarray
    external: np.ndarray
    muscles: np.ndarray
    actuators: np.ndarray

    @property
    def net(self) -> np.ndarray:
        """inertial - applied (F, B, 6)."""
        return self.inertial - self.gravity - self.external - self.muscles - self.actuators


def subtree_matrix(model: Model) -> np.ndarray:
    """(B, B) float: ``S[r, b] = 1`` when body b is r or lies below r in the tree."""
    return model._ancestors.T.astype(float)
