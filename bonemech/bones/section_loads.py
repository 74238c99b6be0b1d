"""Section loads along bones: the internal wrench at each station.

At a station s of a bone (see :mod:`bonemech.bones.definition`), cut the bone
perpendicular to its axis. The section load is the wrench that the proximal
part transmits to the distal part, taken about the station's point on the axis
and expressed in the bone frame:

    [shear_x, shear_y, axial, bending_x, bending_y, torsion]   (N, N m)

- ``axial`` > 0: the proximal part pushes the distal part distally
  (compression); < 0: tension.
- ``bending_x``/``bending_y``: moments about the bone's x (anterior) and y
  axes; ``bending`` = their resultant; ``torsion`` about the axis.

It is the sum of every load on the distal side (Newton-Euler): the
rate-of-change of momentum minus gravity, external loads, muscle and actuator
forces, over the part of the bone beyond the cut (its mass lumped, uniform or
a truncated cone) and every body beyond the distal joint (muscles pulling on
those bodies act through the joint). From the proximal side the same section
load is minus the sum over everything proximal to the cut; the two differ by
the frame's dynamic inconsistency (the wrench left over on the whole model, i.e.
what ground would have to apply to the root), which is reported, not hidden.

Linear form (Munih & Kralj 1996, eq. 1: M_n = M~_mn F_T + M_g): for given
kinematics the section wrench is affine in the muscle tensions,
``W = A F + b`` with ``A`` (S, 6, M) the section wrench per newton of each
muscle and ``b`` (S, 6) gravity, inertia, external loads and actuators.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from bonemech.bones.definition import Bone
from bonemech.errors import DataError
from bonemech.mechanics.body_wrenches import BodyWrenches, muscle_unit_wrenches, subtree_matrix
from bonemech.model.model import Model

COMPONENTS = ("shear_x", "shear_y", "axial", "bending_x", "bending_y", "torsion")


def stations_array(stations: int | Sequence[float]) -> np.ndarray:
    if isinstance(stations, (int, np.integer)):
        if stations < 2:
            raise DataError(f"stations: need at least 2, found {stations}")
        return np.linspace(0.0, 1.0, int(stations))
    s = np.asarray(stations, dtype=float)
    if s.ndim != 1 or s.size == 0 or np.any((s < 0) | (s > 1)):
        raise DataError("stations: expected fractions of the bone length in [0, 1]")
    return s


@dataclass(frozen=True)
class BoneContext:
    """Everything about one frame set that the section loads of a bone need."""

    model: Model
    kin: object  # Kinematics (poses, twists)
    bm: object  # BodyMotion
    wrenches: BodyWrenches  # muscles part may be zero when only A is wanted
    lines: object  # ForceLines
    point_loads: dict  # body index -> list of (wrench (F, 6) about origin, point (F, 3) ground)


def _bone_frames(ctx: BoneContext, bone: Bone, s: np.ndarray):
    R = ctx.kin.R[:, bone.body]
    p = ctx.kin.p[:, bone.body]
    RGB = R @ bone.R  # (F, 3, 3)
    loc = bone.station_points(s)  # (S, 3)
    c = np.einsum("fij,sj->fsi", R, loc) + p[:, None, :]  # (F, S, 3)
    return RGB, c


def _to_section(W: np.ndarray, c: np.ndarray, RGB: np.ndarray) -> np.ndarray:
    """Wrenches (F, S, 6) about the ground origin -> about c (F, S, 3), bone frame."""
    Fv = W[..., :3]
    M = W[..., 3:] - np.cross(c, Fv)
    # v @ R gives R^T v for every station at once (a batched matmul, not an einsum)
    return np.concatenate([Fv @ RGB, M @ RGB], axis=-1)


def _portion_nonmuscle(ctx: BoneContext, bone: Bone, s: np.ndarray) -> np.ndarray:
    """inertial - gravity (F, S, 6) of the bone's own mass beyond each station."""
    model = ctx.model
    b = bone.body
    body = model.bodies[b]
    bm = ctx.bm
    F = bm.com.shape[0]
    S = s.size
    m = body.mass
    if m == 0:
        return np.zeros((F, S, 6))
    R = bm.R[:, b]
    c = bm.com[:, b]
    if bone.mass_distribution == "lumped":
        s_com = float(bone.axial_fraction(body.com))
        mD = np.where(s_com > s, m, 0.0)
        Pl = np.broadcast_to(body.com, (S, 3))
    else:
        mD, cen = bone.mass_beyond(s, m)
        # shift the axial distribution so the whole bone's centre of mass is the body's
        shift = body.com - bone.station_points(np.array([bone.whole_centroid()]))[0]
        Pl = bone.station_points(cen) + shift
    P = np.einsum("fij,sj->fsi", R, Pl) + bm.p[:, b][:, None, :]  # (F, S, 3)
    r = P - c[:, None, :]
    w = bm.omega[:, b][:, None, :]
    al = bm.alpha[:, b][:, None, :]
    aP = bm.com_acc[:, b][:, None, :] + np.cross(al, r) + np.cross(w, np.cross(w, r))
    lin = mD[None, :, None] * aP
    IG = R @ body.inertia @ np.transpose(R, (0, 2, 1))
    Iw = np.einsum("fij,fj->fi", IG, bm.omega[:, b])
    rot = np.einsum("fij,fj->fi", IG, bm.alpha[:, b]) + np.cross(bm.omega[:, b], Iw)
    frac = mD / m
    g = ctx.wrenches.gravity[:, b, :3] / m  # gravity acceleration used for this body
    grav = mD[None, :, None] * g[:, None, :]
    f = lin - grav
    mom = np.cross(P, f) + frac[None, :, None] * rot[:, None, :]
    return np.concatenate([f, mom], axis=-1)


def _region_points(ctx: BoneContext, bone: Bone, s: np.ndarray):
    """Muscle loads on the bone, split into plain points and attachment regions.

    A region applies to the muscle's origin or insertion on the bone (its first
    or last path point); via points on the same bone remain point loads.

    Returns ``(mus (Pb,), weight (F, S, Pb), uw (F, Pb, 6), regions)``: plain
    points with their unit-tension wrenches about the ground origin and a 0/1
    weight for "beyond the station"; ``regions`` is a list of ``(muscle, q (S,),
    uwS (F, S, 6))``: a region muscle's whole pull on the bone per unit tension,
    the fraction q attached beyond each station and the wrench of that part
    (acting at the centroid of the attached stretch beyond the station).
    """
    lines = ctx.lines
    on = np.flatnonzero(lines.body == bone.body)
    mus = lines.muscle[on]
    frac = bone.axial_fraction(lines.local[:, on])  # (F, Pb)
    regions = []
    keep = np.ones(on.size, dtype=bool)
    if bone.regions:
        R = ctx.kin.R[:, bone.body]
        zG = R @ bone.axis  # (F, 3)
        L = bone.length
        from bonemech.geometry.paths import path_table

        start = path_table(ctx.model).start
        # a region spreads the muscle's origin or insertion; via points stay points
        is_end = np.isin(on, start[:-1]) | np.isin(on, start[1:] - 1)
        for name, (s0, s1) in bone.regions.items():
            j = ctx.model.muscle_index(name)
            sel = np.flatnonzero((mus == j) & is_end)
            if sel.size == 0:
                continue
            keep[sel] = False
            q = np.clip((s1 - s) / (s1 - s0), 0.0, 1.0)
            sc = 0.5 * (np.maximum(s, s0) + s1)
            f = lines.direction[:, on[sel]].sum(axis=1)  # (F, 3) whole pull on the bone
            att = lines.position[:, on[sel]].mean(axis=1)
            s_att = frac[:, sel].mean(axis=1)
            Pg = att[:, None, :] + ((sc[None, :] - s_att[:, None]) * L)[..., None] * zG[:, None, :]
            fS = np.broadcast_to(f[:, None, :], Pg.shape)
            regions.append((j, q, np.concatenate([fS, np.cross(Pg, fS)], axis=-1)))
    on, mus, frac = on[keep], mus[keep], frac[:, keep]
    uw = muscle_unit_wrenches(lines)[:, on]  # (F, Pb, 6)
    weight = (frac[:, None, :] > s[None, :, None]).astype(float)  # (F, S, Pb)
    return mus, weight, uw, regions


def _point_loads_beyond(ctx: BoneContext, bone: Bone, s: np.ndarray) -> np.ndarray:
    """Applied external/actuator loads (F, S, 6) on the bone beyond each station."""
    F = ctx.kin.q.shape[0]
    out = np.zeros((F, s.size, 6))
    R = ctx.kin.R[:, bone.body]
    p = ctx.kin.p[:, bone.body]
    for W, P in ctx.point_loads.get(bone.body, []):
        loc = np.einsum("fji,fj->fi", R, P - p)
        fr = bone.axial_fraction(loc)  # (F,)
        out += (fr[:, None] > s[None, :])[..., None] * W[:, None, :]
    return out


def _distal_bodies(model: Model, bone: Bone) -> np.ndarray:
    S = subtree_matrix(model)
    return S[model.joints[bone.distal_joint].child]  # (B,)


def _side_branches(ctx: BoneContext, bone: Bone, s: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Bodies hanging off the bone by joints other than the distal one (a patella on a
    femur): ``(subtree (B,), weight (F, S))`` with weight 1 at stations proximal to
    that joint's centre, whose loads then reach the section through the bone."""
    model = ctx.model
    S = subtree_matrix(model)
    out = []
    R = ctx.kin.R[:, bone.body]
    p = ctx.kin.p[:, bone.body]
    for j, jt in enumerate(model.joints):
        if jt.parent != bone.body or j == bone.distal_joint:
            continue
        c = jt.child
        centre = np.einsum("fij,j->fi", ctx.kin.R[:, c], jt.child_p) + ctx.kin.p[:, c]  # joint centre, ground
        frac = bone.axial_fraction(np.einsum("fji,fj->fi", R, centre - p))  # (F,)
        out.append((S[c], (frac[:, None] > s[None, :]).astype(float)))
    return out


def section_load_matrix(ctx: BoneContext, bone: Bone, stations) -> tuple[np.ndarray, np.ndarray]:
    """Linear form ``W = A F + b`` of the section loads (distal side).

    Returns ``A`` (F, S, 6, M) per newton of muscle tension and ``b`` (F, S, 6),
    both in the bone frame about the station points. ``b`` excludes the muscles
    (``ctx.wrenches.muscles`` is not used).
    """
    s = stations_array(stations)
    model = ctx.model
    M = model.n_muscles
    RGB, c = _bone_frames(ctx, bone, s)
    F = c.shape[0]
    dist = _distal_bodies(model, bone)
    w = ctx.wrenches
    nonmus = w.inertial - w.gravity - w.external - w.actuators
    b = np.einsum("b,fbk->fk", dist, nonmus)[:, None, :] + _portion_nonmuscle(ctx, bone, s) - _point_loads_beyond(ctx, bone, s)
    # muscles: every point on a distal body, and the points on the bone beyond the station
    lines = ctx.lines
    uw = muscle_unit_wrenches(lines)  # (F, P, 6)
    on_dist = dist[lines.body] > 0
    A = np.zeros((F, s.size, 6, M))
    if on_dist.any():
        sub = np.zeros((F, M, 6))
        np.add.at(sub, (slice(None), lines.muscle[on_dist]), uw[:, on_dist])
        A -= np.transpose(sub, (0, 2, 1))[:, None, :, :]
    for sub, wgt in _side_branches(ctx, bone, s):
        b += wgt[..., None] * np.einsum("b,fbk->fk", sub, nonmus)[:, None, :]
        on_sub = sub[lines.body] > 0
        if on_sub.any():
            sb = np.zeros((F, M, 6))
            np.add.at(sb, (slice(None), lines.muscle[on_sub]), uw[:, on_sub])
            A -= wgt[:, :, None, None] * np.transpose(sb, (0, 2, 1))[:, None, :, :]
    mus, weight, uw, regions = _region_points(ctx, bone, s)
    if mus.size:
        E = np.zeros((mus.size, M))
        E[np.arange(mus.size), mus] = 1.0
        contrib = np.transpose(weight[..., None] * uw[:, None], (0, 1, 3, 2))  # (F, S, 6, Pb)
        A -= contrib @ E
    for j, q, uwS in regions:
        A[:, :, :, j] -= q[None, :, None] * uwS
    # shift moments to the station points and rotate into the bone frame
    bS = _to_section(b, c, RGB)
    Fv = A[:, :, :3, :]
    Mo = A[:, :, 3:, :] - np.cross(c[:, :, :, None], Fv, axis=2)
    RT = np.transpose(RGB, (0, 2, 1))[:, None]  # (F, 1, 3, 3)
    AS = np.concatenate([RT @ Fv, RT @ Mo], axis=2)
    return AS, bS


@dataclass(frozen=True)
class SectionLoads:
    """Section loads of several bones over frames.

    ``loads`` (F, n_bones, S, 6) from the distal side, ``proximal`` the same from
    the proximal side, ``inconsistency = loads - proximal``; components in
    :data:`COMPONENTS` order, bone frame, N and N m.
    """

    time: np.ndarray
    bones: tuple[str, ...]
    stations: np.ndarray
    loads: np.ndarray
    proximal: np.ndarray
    body_weight: float

    @property
    def inconsistency(self) -> np.ndarray:
        return self.loads - self.proximal

    @property
    def bending(self) -> np.ndarray:
        """Resultant bending moment (F, n_bones, S), N m."""
        return np.hypot(self.loads[..., 3], self.loads[..., 4])

    def component(self, name: str) -> np.ndarray:
        if name == "bending":
            return self.bending
        try:
            return self.loads[..., COMPONENTS.index(name)]
        except ValueError:
            raise DataError(f"unknown section-load component {name!r}; known: {', '.join(COMPONENTS + ('bending',))}") from None

    def to_dataframe(self, *, body_weights: bool = False):
        """Tidy table: one row per time, bone and station."""
        import pandas as pd

        F, nb, S, _ = self.loads.shape
        scale_f = 1.0 / self.body_weight if body_weights else 1.0
        cols = {
            "time": np.repeat(self.time, nb * S),
            "bone": np.tile(np.repeat(np.array(self.bones, dtype=object), S), F),
            "station": np.tile(self.stations, F * nb),
        }
        for k, name in enumerate(COMPONENTS):
            v = self.loads[..., k].reshape(-1) * scale_f
            cols[name] = v
        cols["bending"] = self.bending.reshape(-1) * scale_f
        cols["inconsistency_force"] = np.linalg.norm(self.inconsistency[..., :3], axis=-1).reshape(-1) * scale_f
        cols["inconsistency_moment"] = np.linalg.norm(self.inconsistency[..., 3:], axis=-1).reshape(-1) * scale_f
        df = pd.DataFrame(cols)
        df.attrs["units"] = "BW and BW m" if body_weights else "N and N m"
        return df


def section_loads_from_context(ctx: BoneContext, bones: Sequence[Bone], stations, tensions: np.ndarray, time) -> SectionLoads:
    """Section loads for given muscle tensions (F, M) (the context's muscle wrenches are ignored)."""
    s = stations_array(stations)
    model = ctx.model
    T = np.asarray(tensions, dtype=float)
    F = ctx.kin.q.shape[0]
    if T.shape != (F, model.n_muscles):
        raise DataError(f"muscle forces: expected shape ({F}, {model.n_muscles}), found {T.shape}")
    from bonemech.mechanics.body_wrenches import muscle_body_wrenches

    mus_w = muscle_body_wrenches(model, ctx.lines, T)
    w = ctx.wrenches
    # everything the model's bodies need, ground excluded (loads on ground are reactions)
    net_all = (w.inertial - w.gravity - w.external - w.actuators - mus_w)[:, 1:].sum(axis=1)  # (F, 6)
    loads = np.zeros((F, len(bones), s.size, 6))
    prox = np.zeros_like(loads)
    for i, bone in enumerate(bones):
        RGB, c = _bone_frames(ctx, bone, s)
        dist = _distal_bodies(model, bone)
        nonmus = w.inertial - w.gravity - w.external - w.actuators
        WD = np.einsum("b,fbk->fk", dist, nonmus - mus_w)[:, None, :]
        WD = WD + _portion_nonmuscle(ctx, bone, s) - _point_loads_beyond(ctx, bone, s)
        for sub, wgt in _side_branches(ctx, bone, s):
            WD = WD + wgt[..., None] * np.einsum("b,fbk->fk", sub, nonmus - mus_w)[:, None, :]
        mus, weight, uw, regions = _region_points(ctx, bone, s)
        if mus.size:
            WD = WD - weight @ (uw * T[:, mus, None])  # (F, S, Pb) @ (F, Pb, 6)
        for j, q, uwS in regions:
            WD = WD - (q[None, :, None] * T[:, j, None, None]) * uwS
        # proximal side: minus everything proximal to the cut (the complement)
        WP = -(net_all[:, None, :] - WD)
        loads[:, i] = _to_section(WD, c, RGB)
        prox[:, i] = _to_section(WP, c, RGB)
    bw = model.total_mass * float(np.linalg.norm(model.gravity))
    return SectionLoads(np.asarray(time, float), tuple(b.name for b in bones), s, loads, prox, bw)


def build_context(
    model: Model,
    q: np.ndarray,
    qdot: np.ndarray,
    qddot: np.ndarray,
    time: np.ndarray,
    *,
    external_loads=None,
    actuators=None,
    actuator_forces: np.ndarray | None = None,
    gravity: np.ndarray | None = None,
) -> BoneContext:
    """Kinematics, body motion, force lines and non-muscle body wrenches of a set of frames.

    ``actuators`` (an ActuatorSet) with ``actuator_forces`` (F, A) N or N m adds
    Point/Torque actuator loads (residuals); external loads come from an
    :class:`~bonemech.io.external_loads.ExternalLoads`.
    """
    from bonemech.geometry.paths import muscle_force_lines
    from bonemech.mechanics.body_wrenches import inertial_wrenches
    from bonemech.mechanics.inverse_dynamics import body_motion, external_body_loads

    bm, kin = body_motion(model, q, qdot, qddot)
    F = kin.q.shape[0]
    time = np.asarray(time, dtype=float)
    inertial, grav = inertial_wrenches(model, bm, gravity)
    ext = external_body_loads(model, external_loads, time, kin)
    external = np.concatenate([ext.force, ext.moment], axis=-1)
    point_loads: dict = {}
    for b, W, P in ext.per_force:
        point_loads.setdefault(int(b), []).append((W, P))
    acts = np.zeros((F, model.n_bodies, 6))
    if actuators is not None and actuator_forces is not None:
        from bonemech.mechanics.actuators import actuator_body_loads

        for b, W, P in actuator_body_loads(model, actuators, kin, actuator_forces, com=bm.com):
            acts[:, b] += W
            point_loads.setdefault(int(b), []).append((W, P))
    lines = muscle_force_lines(model, kin.q, kinematics=kin)  # the poses body_motion already computed
    wr = BodyWrenches(inertial, grav, external, np.zeros_like(inertial), acts)
    return BoneContext(model=model, kin=kin, bm=bm, wrenches=wr, lines=lines, point_loads=point_loads)


def section_loads(
    model: Model,
    q: np.ndarray,
    qdot: np.ndarray,
    qddot: np.ndarray,
    time: np.ndarray,
    muscle_forces: np.ndarray,
    bones: Sequence[Bone],
    *,
    stations: int | Sequence[float] = 51,
    external_loads=None,
    actuators=None,
    actuator_forces: np.ndarray | None = None,
) -> SectionLoads:
    """Section loads of ``bones`` for muscle tensions ``muscle_forces`` (F, M) N.

    See the module docstring for conventions; ``stations`` is a count (evenly
    spaced from 0 to 1) or the fractions themselves.
    """
    ctx = build_context(model, q, qdot, qddot, time, external_loads=external_loads, actuators=actuators,
                        actuator_forces=actuator_forces)
    return section_loads_from_context(ctx, bones, stations, muscle_forces, time)
