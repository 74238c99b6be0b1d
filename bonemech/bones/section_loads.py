"""Section loads along bones: the internal wrench at each station.

At a station of a bone (see :mod:`bonemech.bones.definition`), cut the bone by
the plane through the station's point on the axis, perpendicular to the axis.
The section load is the wrench that the proximal part transmits to the distal
part, taken about the station's point and expressed in the bone frame:

    [shear_x, shear_y, axial, bending_x, bending_y, torsion]   (N, N m)

- ``axial`` > 0: the proximal part pushes the distal part distally
  (compression); < 0: tension.
- ``bending_x``/``bending_y``: moments about the bone's x (anterior) and y
  axes (frontal- and sagittal-plane bending in the gait models); ``bending`` =
  their resultant; ``torsion`` about the axis.

Which loads are on which side of a station at axial fraction s (the rule
``bonemech bones --explain BONE`` prints for each bone):

- the proximal joint (its reaction from the parent body) is proximal of every
  station, the distal joint (the child body and everything beyond it, their
  inertia, gravity, external loads and every muscle point on them) distal of
  every station, including the stations at the joint centres;
- loads applied to the bone itself (muscle path points, wrap contacts, point
  loads of external forces and actuators, side-branch joints such as a
  patella's) are distal when their axial fraction is greater than s, proximal
  when smaller, wherever they lie: a point above the proximal joint centre
  (s < 0: gait2392's quadriceps insertions on the tibia) is proximal of every
  station, a point beyond the distal one (s > 1: the gastrocnemius origins on
  the femur) distal of every station;
- a load exactly in a station's plane counts on the side of the nearer end of
  the span the stations divide (proximal for fractions <= 0.5 of it, distal
  above). A station exactly at a joint centre therefore reports the load just
  inside the bone from that joint: at s = 0 the proximal joint's reaction plus
  every load on the bone at or above the joint centre's plane; at s = 1 the
  distal joint's load on the child body minus every load on the bone at or
  beyond its plane;
- the bone's own mass: the part beyond the station (lumped, uniform or conical,
  see the definition module);
- an attachment region spreads a muscle's origin or insertion: the fraction q
  of it beyond the station (Munih & Kralj 1996).

Stations are fractions of a span of the axis: ``"bone"`` (0 = proximal,
1 = distal joint centre), a named region of the bone (the diaphysis, ...), or
``"attachments"``: at every frame, from the most proximal to the most distal
muscle attachment (path point, wrap contact or attachment region's end) on the
bone between its joint centres, so that its first station reports the load just
distal of the first attachment (that attachment on the proximal side) and its
last station the load just proximal of the last one (on the distal side).

It is the sum of every load on the distal side (Newton-Euler): the
rate-of-change of momentum minus gravity, external loads, muscle and actuator
forces. From the proximal side the same section load is minus the sum over
everything proximal to the cut; the two differ by the frame's dynamic
inconsistency (the wrench left over on the whole model, i.e. what ground would
have to apply to the root), which is reported, not hidden.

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
from bonemech.mechanics.body_wrenches import BodyWrenches, com_inertial_wrench, muscle_unit_wrenches, subtree_matrix
from bonemech.model.model import Model

COMPONENTS = ("shear_x", "shear_y", "axial", "bending_x", "bending_y", "torsion")
FORCE_COMPONENTS = ("shear_x", "shear_y", "axial")


def stations_array(stations: int | Sequence[float], region: str = "bone") -> np.ndarray:
    """Station fractions (S,) of a span: a count (evenly spaced from 0 to 1) or the fractions."""
    if isinstance(stations, (int, np.integer)):
        if stations < 2:
            raise DataError(f"stations: need at least 2, found {stations}")
        return np.linspace(0.0, 1.0, int(stations))
    s = np.asarray(stations, dtype=float)
    if s.ndim != 1 or s.size == 0:
        raise DataError("stations: expected a count or a list of fractions")
    bad = s[~((s >= 0) & (s <= 1))]
    if bad.size:
        where = "of the bone length" if region == "bone" else f"of the region {region!r}"
        raise DataError(
            f"stations {', '.join(f'{v:g}' for v in bad[:5])} lie outside the region: expected fractions {where} "
            "in [0, 1] (0 its proximal end, 1 its distal end)"
        )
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


def _beyond(frac: np.ndarray, s: np.ndarray, tie_distal: np.ndarray) -> np.ndarray:
    """True where an axial fraction lies on the distal side of a station (ties: see the module docstring)."""
    return np.where(tie_distal, frac >= s, frac > s)


def _replaced_by_regions(ctx: BoneContext, bone: Bone, on: np.ndarray) -> dict:
    """muscle index -> selection (into ``on``) of its origin/insertion points that an
    attachment region of the bone replaces (via points stay points)."""
    if not bone.regions:
        return {}
    from bonemech.geometry.paths import path_table

    start = path_table(ctx.model).start
    mus = ctx.lines.muscle[on]
    is_end = np.isin(on, start[:-1]) | np.isin(on, start[1:] - 1)
    out = {}
    for name in bone.regions:
        j = ctx.model.muscle_index(name)
        sel = np.flatnonzero((mus == j) & is_end)
        if sel.size:
            out[j] = sel
    return out


def attachment_span(ctx: BoneContext, bone: Bone) -> tuple[np.ndarray, np.ndarray]:
    """Axial fractions (F,), (F,) of the first and last muscle attachment on the bone
    between its joint centres (0 <= s <= 1) at each frame: active path points (and wrap
    contacts) on the bone's body and the ends of its attachment regions."""
    lines = ctx.lines
    on = np.flatnonzero(lines.body == bone.body)
    frac = bone.axial_fraction(lines.local[:, on])  # (F, Pb)
    use = np.asarray(lines.active[:, on], dtype=bool) & (frac >= 0.0) & (frac <= 1.0)
    for j, sel in _replaced_by_regions(ctx, bone, on).items():
        use[:, sel] = False
    lo = np.where(use, frac, np.inf).min(axis=1) if on.size else np.full(frac.shape[0], np.inf)
    hi = np.where(use, frac, -np.inf).max(axis=1) if on.size else np.full(frac.shape[0], -np.inf)
    for name, (s0, s1) in bone.regions.items():
        if np.any(lines.muscle[on] == ctx.model.muscle_index(name)):
            lo, hi = np.minimum(lo, s0), np.maximum(hi, s1)
    if not np.all(np.isfinite(lo)):
        k = int(np.flatnonzero(~np.isfinite(lo))[0])
        raise DataError(
            f"bone {bone.name!r}: no muscle attachment between its joint centres at frame {k}; "
            "region 'attachments' needs at least one (use region 'bone' or a named region)"
        )
    return lo, hi


def station_positions(ctx: BoneContext, bone: Bone, stations, region: str = "bone") -> tuple[np.ndarray, np.ndarray]:
    """Axial fractions (F, S) of the bone's length at which the stations (fractions of
    ``region``) lie at each frame, and the tie side (S,): True where a load exactly in a
    station's plane counts as distal (the nearer end of the span)."""
    u = stations_array(stations, region)
    F = ctx.kin.q.shape[0]
    if region == "attachments":
        a, b = attachment_span(ctx, bone)
        a, b = a[:, None], b[:, None]
    else:
        a, b = bone.span(region)
    # (1 - u) a + u b: the span's ends exactly at u = 0 and u = 1
    s = np.broadcast_to((1.0 - u) * a + u * b, (F, u.size)).copy()
    return s, u > 0.5


def _bone_frames(ctx: BoneContext, bone: Bone, s: np.ndarray):
    R = ctx.kin.R[:, bone.body]
    p = ctx.kin.p[:, bone.body]
    RGB = R @ bone.R  # (F, 3, 3)
    loc = bone.station_points(s)  # (F, S, 3)
    c = np.einsum("fij,fsj->fsi", R, loc) + p[:, None, :]  # (F, S, 3)
    return RGB, c


def _to_section(W: np.ndarray, c: np.ndarray, RGB: np.ndarray) -> np.ndarray:
    """Wrenches (F, S, 6) about the ground origin -> about c (F, S, 3), bone frame."""
    Fv = W[..., :3]
    M = W[..., 3:] - np.cross(c, Fv)
    # v @ R gives R^T v for every station at once (a batched matmul, not an einsum)
    return np.concatenate([Fv @ RGB, M @ RGB], axis=-1)


def _portion_nonmuscle(ctx: BoneContext, bone: Bone, s: np.ndarray, tie: np.ndarray) -> np.ndarray:
    """inertial - gravity (F, S, 6) of the bone's own mass beyond each station (s (F, S))."""
    model = ctx.model
    b = bone.body
    body = model.bodies[b]
    bm = ctx.bm
    F, S = s.shape
    m = body.mass
    if m == 0:
        return np.zeros((F, S, 6))
    R = bm.R[:, b]
    c = bm.com[:, b]
    if bone.mass_distribution == "lumped":
        s_com = float(bone.axial_fraction(body.com))
        mD = np.where(_beyond(s_com, s, tie), m, 0.0)
        Pl = np.broadcast_to(body.com, (F, S, 3))
    else:
        mD, cen = bone.mass_beyond(s, m)
        # shift the axial distribution so the whole bone's centre of mass is the body's
        shift = body.com - bone.station_points(np.array([bone.whole_centroid()]))[0]
        Pl = bone.station_points(cen) + shift
    P = np.einsum("fij,fsj->fsi", R, Pl) + bm.p[:, b][:, None, :]  # (F, S, 3)
    r = P - c[:, None, :]
    w = bm.omega[:, b][:, None, :]
    al = bm.alpha[:, b][:, None, :]
    aP = bm.com_acc[:, b][:, None, :] + np.cross(al, r) + np.cross(w, np.cross(w, r))
    lin = mD[..., None] * aP
    _, rot = com_inertial_wrench(m, body.inertia, R, bm.com_acc[:, b], bm.omega[:, b], bm.alpha[:, b])
    frac = mD / m
    g = ctx.wrenches.gravity[:, b, :3] / m  # gravity acceleration used for this body
    grav = mD[..., None] * g[:, None, :]
    f = lin - grav
    mom = np.cross(P, f) + frac[..., None] * rot[:, None, :]
    return np.concatenate([f, mom], axis=-1)


def _region_points(ctx: BoneContext, bone: Bone, s: np.ndarray, tie: np.ndarray):
    """Muscle loads on the bone, split into plain points and attachment regions.

    A region applies to the muscle's origin or insertion on the bone (its first
    or last path point); via points on the same bone remain point loads.

    Returns ``(mus (Pb,), weight (F, S, Pb), uw (F, Pb, 6), regions)``: plain
    points with their unit-tension wrenches about the ground origin and a 0/1
    weight for "beyond the station"; ``regions`` is a list of ``(muscle, q (F, S),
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
    replaced = _replaced_by_regions(ctx, bone, on)
    if replaced:
        R = ctx.kin.R[:, bone.body]
        zG = R @ bone.axis  # (F, 3)
        L = bone.length
        for j, sel in replaced.items():
            s0, s1 = bone.regions[ctx.model.muscle_names[j]]
            keep[sel] = False
            q = np.clip((s1 - s) / (s1 - s0), 0.0, 1.0)  # (F, S)
            sc = 0.5 * (np.maximum(s, s0) + s1)
            f = lines.direction[:, on[sel]].sum(axis=1)  # (F, 3) whole pull on the bone
            att = lines.position[:, on[sel]].mean(axis=1)
            s_att = frac[:, sel].mean(axis=1)
            Pg = att[:, None, :] + ((sc - s_att[:, None]) * L)[..., None] * zG[:, None, :]
            fS = np.broadcast_to(f[:, None, :], Pg.shape)
            regions.append((j, q, np.concatenate([fS, np.cross(Pg, fS)], axis=-1)))
    on, mus, frac = on[keep], mus[keep], frac[:, keep]
    uw = muscle_unit_wrenches(lines)[:, on]  # (F, Pb, 6)
    weight = _beyond(frac[:, None, :], s[:, :, None], tie[None, :, None]).astype(float)  # (F, S, Pb)
    return mus, weight, uw, regions


def _point_loads_beyond(ctx: BoneContext, bone: Bone, s: np.ndarray, tie: np.ndarray) -> np.ndarray:
    """Applied external/actuator loads (F, S, 6) on the bone beyond each station."""
    F = ctx.kin.q.shape[0]
    out = np.zeros((F, s.shape[1], 6))
    R = ctx.kin.R[:, bone.body]
    p = ctx.kin.p[:, bone.body]
    for W, P in ctx.point_loads.get(bone.body, []):
        loc = np.einsum("fji,fj->fi", R, P - p)
        fr = bone.axial_fraction(loc)  # (F,)
        out += _beyond(fr[:, None], s, tie[None, :])[..., None] * W[:, None, :]
    return out


def _distal_bodies(model: Model, bone: Bone) -> np.ndarray:
    S = subtree_matrix(model)
    return S[model.joints[bone.distal_joint].child]  # (B,)


def side_branch_joints(model: Model, bone: Bone) -> list[int]:
    """Joints whose parent is the bone, other than its distal joint (a patella on a femur)."""
    return [j for j, jt in enumerate(model.joints) if jt.parent == bone.body and j != bone.distal_joint]


def _side_branches(ctx: BoneContext, bone: Bone, s: np.ndarray, tie: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Bodies hanging off the bone by joints other than the distal one (a patella on a
    femur): ``(subtree (B,), weight (F, S))`` with weight 1 at stations proximal to
    that joint's centre, whose loads then reach the section through the bone."""
    model = ctx.model
    S = subtree_matrix(model)
    out = []
    R = ctx.kin.R[:, bone.body]
    p = ctx.kin.p[:, bone.body]
    for j in side_branch_joints(model, bone):
        jt = model.joints[j]
        c = jt.child
        centre = np.einsum("fij,j->fi", ctx.kin.R[:, c], jt.child_p) + ctx.kin.p[:, c]  # joint centre, ground
        frac = bone.axial_fraction(np.einsum("fji,fj->fi", R, centre - p))  # (F,)
        out.append((S[c], _beyond(frac[:, None], s, tie[None, :]).astype(float)))
    return out


def section_load_matrix(ctx: BoneContext, bone: Bone, stations, region: str = "bone") -> tuple[np.ndarray, np.ndarray]:
    """Linear form ``W = A F + b`` of the section loads (distal side).

    Returns ``A`` (F, S, 6, M) per newton of muscle tension and ``b`` (F, S, 6),
    both in the bone frame about the station points (``stations`` fractions of
    ``region``). ``b`` excludes the muscles (``ctx.wrenches.muscles`` is not used).
    """
    s, tie = station_positions(ctx, bone, stations, region)
    model = ctx.model
    M = model.n_muscles
    RGB, c = _bone_frames(ctx, bone, s)
    F = c.shape[0]
    dist = _distal_bodies(model, bone)
    w = ctx.wrenches
    nonmus = w.inertial - w.gravity - w.external - w.actuators
    b = (np.einsum("b,fbk->fk", dist, nonmus)[:, None, :] + _portion_nonmuscle(ctx, bone, s, tie)
         - _point_loads_beyond(ctx, bone, s, tie))
    # muscles: every point on a distal body, and the points on the bone beyond the station
    lines = ctx.lines
    uw = muscle_unit_wrenches(lines)  # (F, P, 6)
    on_dist = dist[lines.body] > 0
    A = np.zeros((F, s.shape[1], 6, M))
    if on_dist.any():
        sub = np.zeros((F, M, 6))
        np.add.at(sub, (slice(None), lines.muscle[on_dist]), uw[:, on_dist])
        A -= np.transpose(sub, (0, 2, 1))[:, None, :, :]
    for sub, wgt in _side_branches(ctx, bone, s, tie):
        b += wgt[..., None] * np.einsum("b,fbk->fk", sub, nonmus)[:, None, :]
        on_sub = sub[lines.body] > 0
        if on_sub.any():
            sb = np.zeros((F, M, 6))
            np.add.at(sb, (slice(None), lines.muscle[on_sub]), uw[:, on_sub])
            A -= wgt[:, :, None, None] * np.transpose(sb, (0, 2, 1))[:, None, :, :]
    mus, weight, uw, regions = _region_points(ctx, bone, s, tie)
    if mus.size:
        E = np.zeros((mus.size, M))
        E[np.arange(mus.size), mus] = 1.0
        contrib = np.transpose(weight[..., None] * uw[:, None], (0, 1, 3, 2))  # (F, S, 6, Pb)
        A -= contrib @ E
    for j, q, uwS in regions:
        A[:, :, :, j] -= q[:, :, None] * uwS
    # shift moments to the station points and rotate into the bone frame
    bS = _to_section(b, c, RGB)
    Fv = A[:, :, :3, :]
    Mo = A[:, :, 3:, :] - np.cross(c[:, :, :, None], Fv, axis=2)
    RT = np.transpose(RGB, (0, 2, 1))[:, None]  # (F, 1, 3, 3)
    AS = np.concatenate([RT @ Fv, RT @ Mo], axis=2)
    return AS, bS


def edge_frames(time: np.ndarray, fraction: float = 0.02, span: tuple[float, float] | None = None) -> np.ndarray:
    """Frames (F,) bool in the first and last ``fraction`` of a trial's duration, where the
    splines that give velocities and accelerations have end effects. ``span`` (t0, t1):
    the whole trial's time span when ``time`` is a part of it (default: its own ends)."""
    t = np.asarray(time, dtype=float)
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    if not 0.0 <= fraction < 0.5:
        raise DataError(f"edge fraction must be in [0, 0.5), found {fraction}")
    t0, t1 = (t[0], t[-1]) if span is None else (float(span[0]), float(span[1]))
    d = t1 - t0
    return (t < t0 + fraction * d) | (t > t1 - fraction * d)


@dataclass(frozen=True)
class SectionLoads:
    """Section loads of several bones over frames.

    ``loads`` (F, n_bones, S, 6) from the distal side, ``proximal`` the same from
    the proximal side, ``inconsistency = loads - proximal``; components in
    :data:`COMPONENTS` order, bone frame, N and N m. ``stations`` (S,) are the
    fractions of ``region`` asked for; ``position`` (F, n_bones, S) the axial
    fractions of each bone's length where they lie (they move with the frames
    only for the ``attachments`` region). ``body_weight`` = model mass x ``|g|``, N.
    ``trial_span``: the recording's (t0, t1) when the frames are a time range of it
    (edge frames are the recording's first and last 2%).
    """

    time: np.ndarray
    bones: tuple[str, ...]
    stations: np.ndarray
    loads: np.ndarray
    proximal: np.ndarray
    body_weight: float
    position: np.ndarray | None = None
    region: str = "bone"
    trial_span: tuple[float, float] | None = None  # the whole trial's (t0, t1) when these frames are a part of it

    @property
    def inconsistency(self) -> np.ndarray:
        return self.loads - self.proximal

    @property
    def bending(self) -> np.ndarray:
        """Resultant bending moment (F, n_bones, S), N m."""
        return np.hypot(self.loads[..., 3], self.loads[..., 4])

    @property
    def positions(self) -> np.ndarray:
        """Axial fractions (F, n_bones, S) of the stations (``position`` or the stations)."""
        if self.position is not None:
            return self.position
        F, nb, S, _ = self.loads.shape
        return np.broadcast_to(self.stations, (F, nb, S))

    def edge(self, fraction: float = 0.02) -> np.ndarray:
        """Frames (F,) in the first and last ``fraction`` of the trial (see :func:`edge_frames`)."""
        return edge_frames(self.time, fraction, self.trial_span)

    def component(self, name: str) -> np.ndarray:
        if name == "bending":
            return self.bending
        try:
            return self.loads[..., COMPONENTS.index(name)]
        except ValueError:
            raise DataError(f"unknown section-load component {name!r}; known: {', '.join(COMPONENTS + ('bending',))}") from None

    def to_dataframe(self, *, units: str = "N", body_weights: bool = False):
        """Tidy table: one row per time, bone and station.

        ``units``: "N" (N and N m), "BW" (BW and BW m), "BW.cm" or "BW.mm" (see
        :func:`bonemech.bones.units.unit_system`); ``body_weights=True`` is "BW".
        Columns: time, bone, station (fraction of the region), the components,
        bending, the inconsistency's force and moment norms, position (fraction
        of the bone's length) and edge_frame (first or last 2% of the trial).
        ``attrs["units"]`` holds the force and moment units.
        """
        import pandas as pd

        from bonemech.bones.units import unit_system

        u = unit_system("BW" if body_weights else units, self.body_weight)
        F, nb, S, _ = self.loads.shape
        cols = {
            "time": np.repeat(self.time, nb * S),
            "bone": np.tile(np.repeat(np.array(self.bones, dtype=object), S), F),
            "station": np.tile(self.stations, F * nb),
        }
        for k, name in enumerate(COMPONENTS):
            cols[name] = self.loads[..., k].reshape(-1) * (u.force_scale if k < 3 else u.moment_scale)
        cols["bending"] = self.bending.reshape(-1) * u.moment_scale
        cols["inconsistency_force"] = np.linalg.norm(self.inconsistency[..., :3], axis=-1).reshape(-1) * u.force_scale
        cols["inconsistency_moment"] = np.linalg.norm(self.inconsistency[..., 3:], axis=-1).reshape(-1) * u.moment_scale
        cols["position"] = self.positions.reshape(-1)
        cols["edge_frame"] = np.repeat(self.edge(), nb * S)
        df = pd.DataFrame(cols)
        df.attrs["units"] = {"force": u.force, "moment": u.moment}
        df.attrs["region"] = self.region
        return df

    def write(self, out, *, units: str = "N") -> list:
        """Write ``<bone>.csv`` per bone into the folder ``out`` (the tables of ``bonemech bones``
        and ``bonemech so --bones``): the rows of :meth:`to_dataframe`, the values of frames
        without a solution empty. ``units`` "N" keeps the plain column names (N and N m); in
        body weights ("BW", "BW.cm", "BW.mm") every load column names its unit, e.g.
        ``axial [BW]``, ``bending_y [BW cm]``. Each file is written atomically
        (:func:`bonemech.io.outputs.atomic_file`). The figures are drawn by the results that
        hold these loads (:meth:`bonemech.workflows.BoneLoadsReport.write`).

        Returns
        -------
        list of Path
        """
        from pathlib import Path

        from bonemech.io.outputs import atomic_file, write_csv

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        df = self.to_dataframe(units=units)
        u = df.attrs["units"]
        if u["force"] != "N":
            ren = {c: f"{c} [{u['force'] if c in FORCE_COMPONENTS or c == 'inconsistency_force' else u['moment']}]"
                   for c in df.columns if c not in ("time", "bone", "station", "position", "edge_frame")}
            df = df.rename(columns=ren)
        files = []
        for bone in self.bones:
            f = out / f"{bone}.csv"
            with atomic_file(f) as tmp:
                write_csv(df[df["bone"] == bone], tmp)
            files.append(f)
        return files


def section_loads_from_context(ctx: BoneContext, bones: Sequence[Bone], stations, tensions: np.ndarray, time,
                               *, region: str = "bone") -> SectionLoads:
    """Section loads for given muscle tensions (F, M) (the context's muscle wrenches are ignored),
    at ``stations`` (a count or fractions) of ``region`` of every bone."""
    u = stations_array(stations, region)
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
    loads = np.zeros((F, len(bones), u.size, 6))
    prox = np.zeros_like(loads)
    position = np.zeros((F, len(bones), u.size))
    for i, bone in enumerate(bones):
        s, tie = station_positions(ctx, bone, u, region)
        position[:, i] = s
        RGB, c = _bone_frames(ctx, bone, s)
        dist = _distal_bodies(model, bone)
        nonmus = w.inertial - w.gravity - w.external - w.actuators
        WD = np.einsum("b,fbk->fk", dist, nonmus - mus_w)[:, None, :]
        WD = WD + _portion_nonmuscle(ctx, bone, s, tie) - _point_loads_beyond(ctx, bone, s, tie)
        for sub, wgt in _side_branches(ctx, bone, s, tie):
            WD = WD + wgt[..., None] * np.einsum("b,fbk->fk", sub, nonmus - mus_w)[:, None, :]
        mus, weight, uw, regions = _region_points(ctx, bone, s, tie)
        if mus.size:
            WD = WD - weight @ (uw * T[:, mus, None])  # (F, S, Pb) @ (F, Pb, 6)
        for j, q, uwS in regions:
            WD = WD - (q[..., None] * T[:, j, None, None]) * uwS
        # proximal side: minus everything proximal to the cut (the complement)
        WP = -(net_all[:, None, :] - WD)
        loads[:, i] = _to_section(WD, c, RGB)
        prox[:, i] = _to_section(WP, c, RGB)
    bw = model.total_mass * float(np.linalg.norm(model.gravity))
    return SectionLoads(np.asarray(time, float), tuple(b.name for b in bones), u, loads, prox, bw,
                        position=position, region=region)


def frame_rows(value, lo: int, hi: int):
    """Frames ``lo:hi`` of a frame-first dataclass (Kinematics, BodyMotion): every array field
    sliced on its first axis, other fields (None) as they are."""
    import dataclasses

    return dataclasses.replace(value, **{f.name: getattr(value, f.name)[lo:hi] for f in dataclasses.fields(value)
                                         if isinstance(getattr(value, f.name), np.ndarray)})


def trial_frames(model, q, qdot, qddot, time, external_loads):
    """``(model, q, qdot, qddot, time, external_loads, kinematics, body_motion)`` of the
    arguments of a function that takes either (model, q, qdot, qddot, time) or a
    :class:`~bonemech.mechanics.trial.Trial` (whose kinematics are then reused; ``external_loads``
    None takes the trial's)."""
    from bonemech.mechanics.trial import Trial

    if not isinstance(model, Trial):
        return model, q, qdot, qddot, time, external_loads, None, None
    t = model
    mo = t.motion
    el = t.external_loads if external_loads is None else external_loads
    return t.model, mo.q, mo.qdot, mo.qddot, mo.time, el, t.kinematics, t.body_motion


def build_context(
    model: Model,
    q: np.ndarray | None = None,
    qdot: np.ndarray | None = None,
    qddot: np.ndarray | None = None,
    time: np.ndarray | None = None,
    *,
    external_loads=None,
    actuators=None,
    actuator_forces: np.ndarray | None = None,
    gravity: np.ndarray | None = None,
    kinematics=None,
    body_motion=None,
) -> BoneContext:
    """Kinematics, body motion, force lines and non-muscle body wrenches of a set of frames.

    ``model`` is a Model (with ``q``, ``qdot``, ``qddot`` (F, C) and ``time`` (F,)) or a
    :class:`~bonemech.mechanics.trial.Trial` (its frames, external loads and kinematics).
    ``actuators`` (an ActuatorSet) with ``actuator_forces`` (F, A) N or N m adds
    Point/Torque actuator loads (residuals); external loads come from an
    :class:`~bonemech.io.external_loads.ExternalLoads`. ``kinematics`` and ``body_motion``
    (both, of these frames) are used instead of computing them.
    """
    from bonemech.geometry.paths import muscle_force_lines
    from bonemech.mechanics.body_wrenches import inertial_wrenches
    from bonemech.mechanics.inverse_dynamics import external_body_loads
    from bonemech.mechanics.inverse_dynamics import body_motion as _body_motion

    model, q, qdot, qddot, time, external_loads, tk, tb = trial_frames(model, q, qdot, qddot, time, external_loads)
    kinematics = tk if kinematics is None else kinematics
    body_motion = tb if body_motion is None else body_motion
    if kinematics is not None and body_motion is not None:
        bm, kin = body_motion, kinematics
    else:
        bm, kin = _body_motion(model, q, qdot, qddot)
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
    qdot: np.ndarray | None = None,
    qddot: np.ndarray | None = None,
    time: np.ndarray | None = None,
    muscle_forces: np.ndarray | None = None,
    bones: Sequence[Bone] | None = None,
    *,
    stations: int | Sequence[float] = 51,
    region: str = "bone",
    external_loads=None,
    actuators=None,
    actuator_forces: np.ndarray | None = None,
) -> SectionLoads:
    """Section loads of ``bones`` for muscle tensions ``muscle_forces`` (F, M) N.

    Called as ``section_loads(model, q, qdot, qddot, time, muscle_forces, bones, ...)`` or
    ``section_loads(trial, muscle_forces, bones, ...)`` with a
    :class:`~bonemech.mechanics.trial.Trial` (whose frames, external loads and kinematics are
    used). See the module docstring for conventions; ``stations`` is a count (evenly
    spaced from 0 to 1) or the fractions themselves, of ``region``: "bone" (joint
    centre to joint centre), "attachments" or a named region of the bones
    ("diaphysis", ...).
    """
    from bonemech.mechanics.trial import Trial

    if isinstance(model, Trial):
        if muscle_forces is not None or time is not None or qddot is not None:
            raise DataError("section_loads(trial, muscle_forces, bones): a Trial carries its frames; give only the "
                            "muscle forces and the bones")
        muscle_forces, bones, q, qdot = q, qdot, None, None
        time = model.time
    stations_array(stations, region)  # refuse bad stations before the kinematics
    ctx = build_context(model, q, qdot, qddot, time, external_loads=external_loads, actuators=actuators,
                        actuator_forces=actuator_forces)
    return section_loads_from_context(ctx, bones, stations, muscle_forces, time, region=region)
