"""Joint reaction loads, as OpenSim's JointReaction analysis reports them.

For a joint with child body c, Newton-Euler on the subtree below the joint
gives the total wrench the joint transmits to the child:

    W = sum over bodies b in the subtree of (inertial_b - gravity_b - external_b
        - muscles_b - actuators_b),

taken at the joint centre (the origin of the joint's child frame) and expressed
in the frame asked for. On the parent the load is equal and opposite, taken at
the origin of the joint's parent frame. Shapes: F frames; each joint gives
force (F, 3) N, moment (F, 3) N m and the point (F, 3) m where the load acts,
expressed in the chosen frame (OpenSim's ``_fx ... _mz, _px ... _pz`` columns).

Convention: CoordinateActuator forces are mobility forces: a CoordinateActuator
on the joint's own coordinates is counted in the transmitted wrench (it is part
of what the joint carries); the reaction then equals OpenSim's when no such
actuator acts on that joint, as in the gait2392 static-optimization setup.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from bonemech.errors import DataError
from bonemech.mechanics.body_wrenches import BodyWrenches, subtree_matrix
from bonemech.model.model import Model


@dataclass(frozen=True)
class JointReaction:
    joint: str
    on_body: str
    in_frame: str
    force: np.ndarray
    moment: np.ndarray
    point: np.ndarray

    def labels(self) -> list[str]:
        stem = f"{self.joint}_on_{self.on_body}_in_{self.in_frame}"
        return [f"{stem}_{c}" for c in ("fx", "fy", "fz", "mx", "my", "mz", "px", "py", "pz")]

    def table(self) -> np.ndarray:
        return np.concatenate([self.force, self.moment, self.point], axis=1)


def joint_reactions(
    model: Model,
    kin,
    wrenches: BodyWrenches,
    joints: Sequence[str],
    *,
    on: str | Sequence[str] = "child",
    frame: str | Sequence[str] = "child",
) -> list[JointReaction]:
    """Reaction loads of ``joints`` from per-body wrenches.

    Parameters
    ----------
    model : Model
    kin : Kinematics
        Body poses of the frames (``R``, ``p``).
    wrenches : BodyWrenches
    joints : sequence of str
        Joint names.
    on : "child" or "parent" (one for all joints or one per joint)
    frame : "child", "parent" or "ground" (one for all joints or one per joint)
    """
    joints = list(joints)
    ons = [on] * len(joints) if isinstance(on, str) else list(on)
    frames = [frame] * len(joints) if isinstance(frame, str) else list(frame)
    if len(ons) != len(joints) or len(frames) != len(joints):
        raise DataError(
            f"joint reactions: give one 'on' and one 'frame' for all joints or one per joint "
            f"({len(joints)} joints, {len(ons)} 'on', {len(frames)} 'frame')"
        )
    net = wrenches.net
    S = subtree_matrix(model)
    out = []
    for name, o, fr in zip(joints, ons, frames):
        if o not in ("child", "parent"):
            raise DataError(f"joint reactions: 'on' must be child or parent, found {o!r} for joint {name!r}")
        if fr not in ("child", "parent", "ground"):
            raise DataError(f"joint reactions: frame must be child, parent or ground, found {fr!r} for joint {name!r}")
        jt = model.joints[model.joint_index(name)]
        W = np.einsum("b,fbk->fk", S[jt.child], net)  # on the child, about the ground origin
        Fo, Mo = W[:, :3], W[:, 3:]
        Rc, pc = kin.R[:, jt.child], kin.p[:, jt.child]
        Rp, pp = kin.R[:, jt.parent], kin.p[:, jt.parent]
        if o == "child":
            point = pc + np.einsum("fij,j->fi", Rc, jt.child_p)  # joint centre, ground
            force = Fo
            body = model.bodies[jt.child].name
        else:
            point = pp + np.einsum("fij,j->fi", Rp, jt.parent_p)
            force = -Fo
            Mo = -Mo
            body = model.bodies[jt.parent].name
        moment = Mo - np.cross(point, force)
        if fr == "ground":
            R, org, fname = np.broadcast_to(np.eye(3), Rc.shape), np.zeros_like(pc), model.bodies[0].name
        elif fr == "child":
            R, org, fname = Rc, pc, model.bodies[jt.child].name
        else:
            R, org, fname = Rp, pp, model.bodies[jt.parent].name
        RT = np.transpose(R, (0, 2, 1))
        out.append(
            JointReaction(
                joint=name,
                on_body=body,
                in_frame=fname,
                force=np.einsum("fij,fj->fi", RT, force),
                moment=np.einsum("fij,fj->fi", RT, moment),
                point=np.einsum("fij,fj->fi", RT, point - org),
            )
        )
    return out
