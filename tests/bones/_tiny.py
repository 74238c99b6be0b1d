"""Tiny models for the bone tests, written as small OpenSim 4 .osim files with the
builders of tests/geometry/test_paths.py, and helpers that do the rigid-body
algebra of the checks independently of bonemech.bones.

Conventions of the cantilever models: the bone's body frame has its x axis along
the bone, from the proximal joint centre (the body origin, pinned to ground) to
the distal one at (L, 0, 0); ground y is up. With ``anterior=(0, 1, 0)`` the bone
frame is: x = body y (up), y = body z, z = body x (along the bone).
"""

from __future__ import annotations

import numpy as np

from bonemech.io.osim import read_osim
from tests.geometry import test_paths as tiny

G = 9.80665
L = 0.4  # cantilever length, m
ZERO_INERTIA = (0, 0, 0, 0, 0, 0)


def load(tmp_path, name, text):
    return read_osim(tiny.write_model(tmp_path, name, text))


def cantilever_text(mass=0.0, com=(L / 2, 0, 0), gravity=(0, -G, 0), muscles=(), inertia=(0.01, 0.02, 0.02, 0, 0, 0),
                    distal=(L, 0, 0)) -> str:
    """ground -pin(hip, at the ground origin)-> bone -pin(knee, at ``distal``)-> tip (massless).

    A last muscle ``dummy`` (ground -> tip) is always added and given zero tension in the
    tests: section loads of a model without muscles fail (see
    test_model_without_muscles_has_section_loads)."""
    dummy = tiny.muscle_xml("dummy", [tiny.point_xml("o", "/ground", (0.0, 0.2, 0.0)),
                                      tiny.point_xml("i", "/bodyset/tip", (0.0, 0.0, 0.0))])
    return tiny.model_xml(
        "cantilever",
        [tiny.body_xml("bone", mass, com, inertia if mass else ZERO_INERTIA),
         tiny.body_xml("tip", 0.0, (0, 0, 0), ZERO_INERTIA)],
        [tiny.pin_xml("hip", "/ground", "/bodyset/bone", "q_hip"),
         tiny.pin_xml("knee", "/bodyset/bone", "/bodyset/tip", "q_knee", parent_t=distal)],
        [*muscles, dummy],
        gravity=gravity,
    )


ROOT_COORDS = ("rx", "ry", "rz", "tx", "ty", "tz")
CHAIN_L = (0.42, 0.03, -0.02)  # distal joint centre of the chain's bone, in its body frame


def chain_text(side_branch: bool = False, muscles: bool = True) -> str:
    """A free-floating chain: root -(FreeJoint to ground), bone -(BallJoint to the root),
    tip -(PinJoint to the bone at CHAIN_L, its frame tilted). Muscles: m1 root -> via on the
    bone -> tip; m2 root -> bone (the one given an attachment region); m3 from a point on the
    bone beyond its distal joint centre (s > 1, like a gastrocnemius origin) to the tip; m4
    from a point on the bone above its proximal joint centre (s < 0) to the tip.
    ``side_branch`` adds a 'patella' pinned to the bone mid-shaft (a side branch of the tree)
    and a muscle m5 from the root over the patella to the tip."""
    free = tiny.joint_xml("FreeJoint", "free", "/ground", "/bodyset/root",
                          [tiny.coordinate_xml(n, (-10, 10)) for n in ROOT_COORDS])
    bodies = [
        tiny.body_xml("root", 8.0, (0.01, 0.05, 0.0), (0.1, 0.08, 0.06, 0.01, 0, 0.005)),
        tiny.body_xml("bone", 3.0, (0.17, -0.01, 0.02), (0.05, 0.01, 0.05, 0.002, 0.001, 0.003)),
        tiny.body_xml("tip", 1.2, (0.1, 0.02, 0), (0.01, 0.01, 0.01, 0, 0, 0)),
    ]
    joints = [
        free,
        tiny.joint_xml("BallJoint", "hip", "/bodyset/root", "/bodyset/bone",
                       [tiny.coordinate_xml(n) for n in ("h1", "h2", "h3")], parent_t=(0.05, -0.1, 0.08)),
        tiny.pin_xml("knee", "/bodyset/bone", "/bodyset/tip", "k", parent_t=CHAIN_L, parent_o=(0.1, 0.2, 0)),
    ]
    if side_branch:
        bodies.append(tiny.body_xml("patella", 0.6, (0.02, 0.01, 0), (0.001, 0.001, 0.001, 0, 0, 0)))
        joints.append(tiny.pin_xml("patellar", "/bodyset/bone", "/bodyset/patella", "p", parent_t=(0.25, 0.04, 0)))
    mus = []
    if muscles:
        P = tiny.point_xml
        mus = [
            tiny.muscle_xml("m1", [P("o", "/bodyset/root", (0.0, 0.05, 0.1)), P("v", "/bodyset/bone", (0.2, 0.03, 0.02)),
                                   P("i", "/bodyset/tip", (0.05, 0.02, 0))]),
            tiny.muscle_xml("m2", [P("o", "/bodyset/root", (-0.05, 0.0, 0.05)), P("i", "/bodyset/bone", (0.3, -0.02, 0.01))]),
            tiny.muscle_xml("m3", [P("o", "/bodyset/bone", (0.46, 0.04, 0.0)), P("i", "/bodyset/tip", (0.12, -0.02, 0.01))]),
            tiny.muscle_xml("m4", [P("o", "/bodyset/bone", (-0.03, 0.02, 0.01)), P("i", "/bodyset/tip", (0.08, 0.03, 0.0))]),
        ]
        if side_branch:  # a quadriceps-like muscle over the patella to the tip
            mus.append(tiny.muscle_xml("m5", [P("o", "/bodyset/root", (0.03, 0.06, 0.02)),
                                              P("v", "/bodyset/patella", (0.03, 0.02, 0.0)),
                                              P("i", "/bodyset/tip", (0.04, 0.03, 0.0))]))
    return tiny.model_xml("chain", bodies, joints, mus, gravity=(0, -G, 0))


def smooth_motion(model, n_frames=25, seed=0):
    """Sinusoids for every coordinate with their exact derivatives: (t, q, qdot, qddot)."""
    rng = np.random.default_rng(seed)
    C = model.n_coordinates
    t = np.linspace(0.0, 1.0, n_frames)
    a = rng.uniform(0.2, 0.8, C)
    w = rng.uniform(1.0, 6.0, C)
    ph = rng.uniform(0.0, 6.0, C)
    arg = w * t[:, None] + ph
    return t, a * np.sin(arg), a * w * np.cos(arg), -a * w**2 * np.sin(arg)


def root_actuators(model, extra=()):
    """Three ground-direction PointActuators and three ground-axis TorqueActuators on the
    root (enough to supply any wrench), followed by ``extra`` actuators."""
    from bonemech.io.actuators import ActuatorSet, PointActuator, TorqueActuator

    acts = [PointActuator(f"F{a}", "root", point=(0.02, -0.01, 0.03), direction=tuple(np.eye(3)[i]),
                          force_is_global=True) for i, a in enumerate("xyz")]
    acts += [TorqueActuator(f"M{a}", "root", axis=tuple(np.eye(3)[i]), torque_is_global=True)
             for i, a in enumerate("xyz")]
    return ActuatorSet(tuple(acts) + tuple(extra), name="balance")


def balancing_forces(model, aset, q, qdot, qddot, extra_forces):
    """Forces (F, 6 + E) of ``aset``: the given forces of the E extra actuators and the six
    root forces that make the root's generalized forces (inverse dynamics, muscles
    excluded: they are internal) exactly zero: S_root^T f = tau_root."""
    from bonemech.geometry.kinematics import forward_kinematics
    from bonemech.mechanics.actuators import actuator_map
    from bonemech.mechanics.inverse_dynamics import inverse_dynamics

    tau = inverse_dynamics(model, q, qdot, qddot)
    root = [model.coordinate_index(c) for c in ROOT_COORDS]
    S = actuator_map(model, aset, forward_kinematics(model, q))[:, :, root]  # (F, A, 6)
    fe = np.asarray(extra_forces, float).reshape(q.shape[0], -1)
    rhs = tau[:, root] - np.einsum("fac,fa->fc", S[:, 6:], fe)
    fr = np.stack([np.linalg.solve(S[k, :6].T, rhs[k]) for k in range(q.shape[0])])
    return np.concatenate([fr, fe], axis=1)


# --------------------------------------------------------------------------
# rigid-body algebra, independent of bonemech.bones
# --------------------------------------------------------------------------


def bone_axes_in_ground(kin, bone):
    """(F, 3, 3): columns are the bone's x, y, z axes in ground."""
    return np.einsum("fij,jk->fik", kin.R[:, bone.body], bone.R)


def station_in_ground(kin, bone, s):
    """(F, 3): the station point s of the bone in ground."""
    p = bone.proximal + s * (bone.distal - bone.proximal)
    return np.einsum("fij,j->fi", kin.R[:, bone.body], p) + kin.p[:, bone.body]


def to_bone(W, c, axes):
    """Wrench (F, 6) [force, moment about the ground origin] -> about c (F, 3), in ``axes``."""
    f, m = W[:, :3], W[:, 3:] - np.cross(c, W[:, :3])
    return np.concatenate([np.einsum("fji,fj->fi", axes, f), np.einsum("fji,fj->fi", axes, m)], axis=1)


def reaction_about_origin(r, kin, model):
    """A JointReaction in its frame -> wrench (F, 6) in ground about the ground origin."""
    b = model.body_index(r.in_frame)
    R, p = kin.R[:, b], kin.p[:, b]
    f = np.einsum("fij,fj->fi", R, r.force)
    m = np.einsum("fij,fj->fi", R, r.moment)
    P = np.einsum("fij,fj->fi", R, r.point) + p
    return np.concatenate([f, m + np.cross(P, f)], axis=1)


def muscle_points_wrench(lines, bone, tensions, select):
    """Wrench (F, 6) about the ground origin of the pulls of the muscle points on the
    bone for which ``select(fraction (F, P))`` is true."""
    on = np.flatnonzero(lines.body == bone.body)
    frac = bone.axial_fraction(lines.local[:, on])
    f = lines.direction[:, on] * tensions[:, lines.muscle[on], None]
    w = np.concatenate([f, np.cross(lines.position[:, on], f)], axis=-1)
    return (w * select(frac)[..., None]).sum(axis=1)
