"""Muscle paths over wrap surfaces: ``GeometryPath::applyWrapObjects`` of OpenSim 4.6.

Source: opensim-core ``OpenSim/Simulation/Model/GeometryPath.cpp``
(computePath, applyWrapObjects, calcPathLengthChange,
calcLengthAfterPathComputation, computeLengtheningSpeed, produceForces),
``Wrap/PathWrap.cpp``, ``Wrap/WrapObject.cpp`` (wrapPathSegment) and
``MomentArmSolver.cpp``, at the 4.6 release.

Shapes
------
F frames, M muscles, C coordinates, P path points of all muscles (as in
:mod:`bonemech.geometry.paths`), G PathWraps of all muscles together, Mw
muscles that have PathWraps, E = P + 2 G path *elements*: the path points
followed by two tangent points per PathWrap (element ``P + 2 g`` is the
tangent point r1 of PathWrap g, ``P + 2 g + 1`` its r2; both sit on the wrap
object's body).

The algorithm, as OpenSim runs it for each muscle and frame (every step is
vectorised over frames and muscles; only the passes, the PathWraps of a path
and the segments of a path are loops):

1. the path starts as the active path points;
2. each PathWrap in turn (list order): its tangent points are taken out of
   the path; if its wrap object is active, the first and last *active* points
   of its ``range`` (1-based, counting inactive conditional points; values
   below 1 mean first/last) delimit the segments it may wrap (no active point
   there: OpenSim stops applying wraps for that path altogether); each
   segment of that stretch (except one between two tangent points of the same
   wrap object) goes through the kernel; the first MANDATORY_WRAP wins,
   otherwise the WRAPPED segment with the least path-length change
   (``calcPathLengthChange``); the two tangent points, fixed on the wrap
   body, are inserted into the path;
3. with two or more PathWraps, the passes repeat (up to 8) until the total
   length changes by less than 0.5 mm; after the first pass, if the first
   PathWrap gave NO_WRAP and the second INSIDE_RADIUS, their order is swapped
   (OpenSim's codes are those of the *last* segment each one tried);
4. the length sums the straight segments and, between the two tangent points
   of a wrap object, the kernel's wrap length.

Moment arms follow MomentArmSolver: the generalized forces of a unit tension
applied, as ``GeometryPath::produceForces`` applies it, between consecutive
points of the final path on different bodies (tangent points fixed on the wrap
body), plus the MovingPathPoint terms; they are not derivatives of the
length, and differ from -dL/dq where OpenSim's tangent points are not exact.
The lengthening speed is OpenSim's sum over the path's segments of the
relative velocity of their end points along the segment (a tangent point
moves with its wrap body).

OpenSim defect reproduced by default (``opensim_defects=True``): a tangent
point is an OpenSim ``Point`` whose ground location is cached
(``Point::getLocationInGround``, a Stage::Position cache variable) the first
time it is asked for, and ``PathWrapPoint::setLocation`` does not invalidate
that cache. When a path has several PathWraps, a tangent point placed in one
pass and moved in a later one keeps, for every use of its *ground* location,
the place where it was first inserted: the path-length changes that choose
between segments, the convergence test, the final length, the directions of
the forces (hence the moment arms) and the segment directions of the
lengthening speed. The kernels' inputs, the points where the forces act and
the velocities use the current location. bonemech keeps both: the current
location (``position``) and OpenSim's cached one (``located``).
``opensim_defects=False`` uses the current location everywhere, and replaces
each kernel that declares a corrected variant (``kernel.corrected``, e.g. the
sphere's far-side arc length) by that variant.

OpenSim's previous-wrap memory (``PathWrap::getPreviousWrap``) is kept per
PathWrap and frame, updated and reset where OpenSim does it, and handed to
the kernels that read it (see the contract in :mod:`bonemech.geometry.wrap`).
In OpenSim 4.6 it cannot change a result: every kernel multiplies the
previous tangent points by ``previousWrap.factor``, which
``WrapResult::operator=`` always resets to NaN, and the cylinder, sphere,
ellipsoid and torus overwrite c1 and sv before reading them. The cylinder
and sphere kernels declare it (``uses_previous = False``): the memory is then
not kept, and the candidate segments of a PathWrap go through the kernel in
one call. Each frame therefore starts from a fresh PathWrap, and results do
not depend on the order in which frames are evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonemech.errors import ModelError
from bonemech.geometry.wrap import (
    INSIDE_RADIUS,
    KERNELS,
    MANDATORY_WRAP,
    NO_WRAP,
    QUADRANTS,
    WRAPPED,
    SurfaceRows,
    WrapLine,
)
from bonemech.geometry.wrap.wrapmath import cross, quiet
from bonemech.model.model import Model

METHOD_NAMES = ("hybrid", "midpoint", "axial")
# GeometryPath::applyWrapObjects: passes and convergence threshold (m)
MAX_PASSES = 8
CONVERGENCE = 0.0005


@dataclass(frozen=True)
class WrapTable:
    """The PathWraps of a model as flat arrays (compiled once per model)."""

    muscles: np.ndarray  # (Mw,) muscles with PathWraps
    n_wraps: np.ndarray  # (Mw,)
    first_wrap: np.ndarray  # (Mw,) global index of each muscle's first PathWrap
    pw_object: np.ndarray  # (G,) wrap object index
    pw_method: tuple  # (G,) method names
    pw_first: np.ndarray  # (G,) OpenSim's wrapStart (0-based index into the muscle's points)
    pw_last: np.ndarray  # (G,) wrapEnd
    n_points: int  # P
    max_points: int  # largest number of points of a wrapped muscle
    length_max: int  # longest possible path: points + 2 per PathWrap
    el_body: np.ndarray  # (E,) body of each element
    el_object: np.ndarray  # (E,) wrap object of a tangent point, -1 for a path point
    obj_body: np.ndarray  # (O,)
    obj_R: np.ndarray  # (O, 3, 3) wrap frame in its body
    obj_p: np.ndarray  # (O, 3)
    obj_active: np.ndarray  # (O,) bool
    obj_kind: tuple  # (O,)
    obj_kind_code: np.ndarray  # (O,) index into kind_names
    kind_names: tuple
    obj_dims: np.ndarray  # (O, 3) sizes, NaN-padded
    pw_method_code: np.ndarray  # (G,) index into METHOD_NAMES
    muscle_points: np.ndarray  # (Mw, max_points) point indices of each wrapped muscle (-1 after its last)
    local_body: np.ndarray  # (E,) index of each element's body among its muscle's bodies
    muscle_bodies: np.ndarray  # (Mw, Bl) bodies of each wrapped muscle's elements (padded with 0)
    obj_axis: np.ndarray  # (O,)
    obj_sign: np.ndarray  # (O,)


def wrap_table(model: Model) -> WrapTable:
    """The model's :class:`WrapTable` (built on first use, then cached)."""
    cache = model.extras.setdefault("_cache", {})
    if "wraps" in cache:
        return cache["wraps"]
    from bonemech.geometry.paths import path_table

    table = path_table(model)
    P = int(table.body.size)
    mus, nw, first, obj, meth, lo, hi = [], [], [], [], [], [], []
    for m, mu in enumerate(model.muscles):
        if not mu.wraps:
            continue
        mus.append(m)
        nw.append(len(mu.wraps))
        first.append(len(obj))
        npts = len(mu.points)
        for w in mu.wraps:
            obj.append(w.wrap_object)
            meth.append(w.method)
            a, b = w.range
            lo.append(0 if a < 1 else a - 1)
            hi.append(npts - 1 if b < 1 else b - 1)
    G = len(obj)
    wo = model.wrap_objects
    el_body = np.concatenate([table.body, np.repeat([wo[o].body for o in obj], 2).astype(int)])
    el_object = np.concatenate([np.full(P, -1), np.repeat(np.array(obj, dtype=int), 2)]).astype(int)
    npts = [len(model.muscles[m].points) for m in mus]
    axes = [QUADRANTS[o.quadrant] for o in wo]
    kind_names = tuple(sorted({o.kind for o in wo}))
    # the bodies each wrapped muscle's elements can lie on
    el_muscle = np.concatenate([table.muscle, np.repeat(np.repeat(mus, nw), 2).astype(int)])
    local_body = np.zeros(el_body.size, dtype=int)
    mb = []
    for m in mus:
        els = np.flatnonzero(el_muscle == m)
        bl = sorted(set(el_body[els].tolist()))
        mb.append(bl)
        local_body[els] = [bl.index(b) for b in el_body[els]]
    Bl = max((len(b) for b in mb), default=1)
    mpts = -np.ones((len(mus), max(npts, default=0)), dtype=int)
    for i, m in enumerate(mus):
        mpts[i, : npts[i]] = np.arange(table.start[m], table.start[m + 1])
    muscle_bodies = np.zeros((len(mus), Bl), dtype=int)
    for i, bl in enumerate(mb):
        muscle_bodies[i, : len(bl)] = bl
    dims = np.full((len(wo), 3), np.nan)
    for n, o in enumerate(wo):
        dims[n, : len(o.dimensions)] = o.dimensions
    wt = WrapTable(
        muscles=np.array(mus, dtype=int),
        n_wraps=np.array(nw, dtype=int),
        first_wrap=np.array(first, dtype=int),
        pw_object=np.array(obj, dtype=int),
        pw_method=tuple(meth),
        pw_first=np.array(lo, dtype=int),
        pw_last=np.array(hi, dtype=int),
        n_points=P,
        max_points=max(npts, default=0),
        length_max=max((n + 2 * w for n, w in zip(npts, nw)), default=0),
        el_body=el_body.astype(int),
        el_object=el_object,
        obj_body=np.array([o.body for o in wo], dtype=int),
        obj_R=np.array([o.R for o in wo], dtype=float).reshape(-1, 3, 3),
        obj_p=np.array([o.p for o in wo], dtype=float).reshape(-1, 3),
        obj_active=np.array([o.active for o in wo], dtype=bool),
        obj_kind=tuple(o.kind for o in wo),
        obj_kind_code=np.array([kind_names.index(o.kind) for o in wo], dtype=int),
        kind_names=kind_names,
        obj_dims=dims,
        pw_method_code=np.array([METHOD_NAMES.index(mt) for mt in meth], dtype=int),
        muscle_points=mpts,
        local_body=local_body,
        muscle_bodies=muscle_bodies,
        obj_axis=np.array([a for a, _ in axes], dtype=int),
        obj_sign=np.array([s for _, s in axes], dtype=int),
    )
    assert G == wt.pw_object.size
    cache["wraps"] = wt
    return wt


def _corrected(kernel):
    """A kernel's variant without OpenSim's defects: its ``corrected`` attribute, or the
    kernel called with ``opensim_defects=False`` when it takes that keyword."""
    if hasattr(kernel, "corrected"):
        return kernel.corrected
    import functools
    import inspect

    try:
        takes = "opensim_defects" in inspect.signature(kernel).parameters
    except (TypeError, ValueError):  # pragma: no cover - builtins
        takes = False
    if not takes:
        return kernel
    fixed = functools.partial(kernel, opensim_defects=False)
    for attr in ("batched", "uses_previous"):
        if hasattr(kernel, attr):
            setattr(fixed, attr, getattr(kernel, attr))
    return fixed


def resolve_kernels(model: Model, kernels: dict | None = None, opensim_defects: bool = True) -> dict:
    """Kernel per wrap class used by the model's active wrap objects; a
    :class:`ModelError` names any wrap object whose class has no kernel.
    Without ``opensim_defects`` a registered kernel with a ``corrected``
    variant is replaced by it (explicit ``kernels`` are used as given)."""
    table = dict(KERNELS)
    if not opensim_defects:
        table = {k: _corrected(v) for k, v in table.items()}
    if kernels:
        table.update(kernels)
    wt = wrap_table(model)
    missing = []
    for g, o in enumerate(wt.pw_object):
        kind = wt.obj_kind[o]
        if wt.obj_active[o] and kind not in table:
            mu = model.muscles[wt.muscles[np.searchsorted(wt.first_wrap, g, side="right") - 1]]
            missing.append(f"{kind} {model.wrap_objects[o].name!r} (muscle {mu.name!r})")
    if missing:
        have = ", ".join(sorted(table)) or "none"
        raise ModelError(
            f"{model.source or model.name}: no wrap kernel for " + "; ".join(sorted(set(missing)))
            + f"; kernels available: {have}. Deactivate those wrap objects (<active>false</active>) "
            "or use a bonemech version that computes them"
        )
    return table


@dataclass(frozen=True)
class WrappedPaths:
    """Final paths of the muscles that have PathWraps.

    muscles : ndarray (Mw,)
        Muscle indices.
    path : ndarray (F, Mw, L) int
        Element ids of each final path in order (-1 after its end).
    count : ndarray (F, Mw) int
        Number of elements of each path.
    position : ndarray (F, E, 3)
        Ground positions of all elements (tangent points: where they were
        last placed; meaningful only where ``slot_active``).
    located : ndarray (F, E, 3)
        The ground positions OpenSim uses for distances and directions: the
        same as ``position`` except for tangent points, which keep the place
        where they were first inserted (see the module docstring); equal to
        ``position`` with ``opensim_defects=False``.
    slot_local : ndarray (F, 2G, 3)
        Tangent points in the frame of their wrap object's body (m).
    slot_length : ndarray (F, 2G)
        OpenSim's wrap length of each tangent point (0 for r1, the arc for r2).
    slot_active : ndarray (F, 2G) bool
        The tangent point is in the final path.
    length : ndarray (F, Mw)
        Path lengths (m).
    """

    muscles: np.ndarray
    path: np.ndarray
    count: np.ndarray
    position: np.ndarray
    located: np.ndarray
    slot_local: np.ndarray
    slot_length: np.ndarray
    slot_active: np.ndarray
    length: np.ndarray


def _remove(path, plen, rows, first_slot):
    """Take elements first_slot, first_slot + 1 out of path rows ``rows``."""
    sub = path[rows]
    hit = (sub == first_slot[:, None]) | (sub == first_slot[:, None] + 1)
    nh = hit.sum(axis=1)
    if not nh.any():
        return
    order = np.argsort(hit, axis=1, kind="stable")
    sub = np.take_along_axis(sub, order, axis=1)
    newlen = plen[rows] - nh
    sub[np.arange(sub.shape[1])[None, :] >= newlen[:, None]] = -1
    path[rows] = sub
    plen[rows] = newlen


def _insert(path, plen, rows, pos, first_slot):
    """Insert elements first_slot, first_slot + 1 at position pos of path rows ``rows``."""
    sub = path[rows]
    L = sub.shape[1]
    cols = np.arange(L)[None, :]
    src = np.where(cols < pos[:, None], cols, cols - 2)
    new = np.take_along_axis(sub, np.clip(src, 0, L - 1), axis=1)
    new = np.where(cols == pos[:, None], first_slot[:, None], new)
    new = np.where(cols == pos[:, None] + 1, first_slot[:, None] + 1, new)
    path[rows] = new
    plen[rows] += 2


def _path_length(wt, path, plen, epos, slot_len, frame):
    """calcLengthAfterPathComputation for the given path rows (frame of each row)."""
    L = path.shape[1]
    if L < 2:
        return np.zeros(path.shape[0])
    P = wt.n_points
    E = epos.shape[1]
    ok = (np.arange(1, L)[None, :]) < plen[:, None]
    el = np.maximum(path, 0)
    X = epos.reshape(-1, 3)[(frame * E)[:, None] + el]
    d = X[:, 1:] - X[:, :-1]
    dist = np.sqrt(np.einsum("rjk,rjk->rj", d, d))
    a, b = el[:, :-1], el[:, 1:]
    oa = wt.el_object[a]
    arc = (oa >= 0) & (oa == wt.el_object[b])
    if arc.any():
        dist = np.where(arc, slot_len.reshape(-1)[(frame * (E - P))[:, None] + np.maximum(b - P, 0)], dist)
    return np.where(ok, dist, 0.0).sum(axis=1)


class _NoPrevious:
    """Stands for the previous-wrap memory when no kernel reads it."""

    kept = False

    def get(self, f, g):
        return None

    def keep(self, *args):
        pass

    def reset(self, *args):
        pass


class _Previous:
    """OpenSim's previous-wrap memory of every (frame, PathWrap), in one array:
    columns code, flag, r1 (3), r2 (3), length, c1 (3), sv (3), factor."""

    kept = True

    def __init__(self, F, G):
        self.a = np.zeros((F, G, 16))
        self.reset(slice(None), slice(None))
        self.a[:, :, 9:12] = np.nan  # c1 of a fresh WrapResult
        self.a[:, :, 15] = np.nan  # factor, always NaN (WrapResult::operator=)

    def get(self, f, g) -> WrapLine:
        v = self.a[f, g]
        return WrapLine(code=v[:, 0].astype(int), flag=v[:, 1] != 0, r1=v[:, 2:5], r2=v[:, 5:8], length=v[:, 8],
                        c1=v[:, 9:12], sv=v[:, 12:15], factor=v[:, 15])

    def keep(self, f, g, code, flag, r1, r2, length, c1, sv):
        self.a[f, g] = np.concatenate(
            [code[:, None], flag[:, None], r1, r2, length[:, None], c1, sv, np.full((code.size, 1), np.nan)], axis=1)

    def reset(self, f, g):
        """PathWrap::resetPreviousWrap: r1, r2, sv = -inf, length 0; c1 untouched."""
        v = self.a[f, g]
        v[..., 0:2] = 0.0
        v[..., 2:8] = -np.inf
        v[..., 8] = 0.0
        v[..., 12:15] = -np.inf
        self.a[f, g] = v


class _Memo:
    """Kernel results by segment: (frame, PathWrap, end elements) and the two end points
    in the wrap frame, which must be equal bit for bit for a result to be taken again.
    Valid only for kernels that do not read the previous wrap: their result is a
    function of the PathWrap and these points alone (so any stored match is valid, and
    nothing stored needs replacing)."""

    def __init__(self, G, E):
        self._dims = (G, E)
        self.chunks = []  # (sorted keys, x, results) per call

    def key(self, f, g, e1, e2):
        G, E = self._dims
        return ((f.astype(np.int64) * G + g) * E + e1) * E + e2

    def lookup(self, key, x):
        """(found (n,) bool, results of the found rows: a tuple of arrays over all n rows,
        or None when nothing was found)."""
        found = np.zeros(key.size, dtype=bool)
        out = None
        for keys, xs, res in reversed(self.chunks):
            at = np.minimum(np.searchsorted(keys, key), keys.size - 1)
            hit = ~found & (keys[at] == key) & np.all(xs[at] == x, axis=1)
            if not hit.any():
                continue
            if out is None:
                out = tuple(np.zeros((key.size,) + a.shape[1:], dtype=a.dtype) for a in res)
            h = np.flatnonzero(hit)
            for a, b in zip(out, res):
                a[h] = b[at[h]]
            found |= hit
        return found, out

    def add(self, key, x, out):
        order = np.argsort(key, kind="stable")
        self.chunks.append((key[order], x[order], tuple(np.asarray(a)[order] for a in out)))


def _kernel_call(wt, objects, table, kind, gg, p1, p2, prev, single):
    """Run the kernel of ``kind`` on rows with PathWraps ``gg`` (grouped by object when not batched)."""
    kern = table[kind]
    obj = wt.pw_object[gg]
    mcode = wt.pw_method_code[gg]
    if getattr(kern, "batched", False):
        k = int(np.sum(~np.isnan(wt.obj_dims[obj[:1]]))) if obj.size else 1
        rows = SurfaceRows(dimensions=wt.obj_dims[obj, :k], wrap_axis=wt.obj_axis[obj], wrap_sign=wt.obj_sign[obj])
        if mcode.size and np.all(mcode == mcode[0]):
            meth = METHOD_NAMES[mcode[0]]
        else:
            meth = np.array(METHOD_NAMES, dtype=object)[mcode]
        return kern(rows, meth, p1, p2, prev, single)
    out = None
    for o in np.unique(obj):
        s = np.flatnonzero(obj == o)
        for me in np.unique(mcode[s]):
            t = s[mcode[s] == me]
            res = kern(objects[o], METHOD_NAMES[me], p1[t], p2[t], None if prev is None else prev.take(t), single[t])
            if out is None:
                out = {f: np.empty((len(gg),) + np.shape(getattr(res, f))[1:], dtype=np.asarray(getattr(res, f)).dtype)
                       for f in ("code", "flag", "r1", "r2", "length", "c1", "sv", "factor")}
            for f in out:
                out[f][t] = getattr(res, f)
    return WrapLine(**out)


@quiet
def apply_wraps(model: Model, kin, pts, kernels: dict | None = None, *, opensim_defects: bool = True) -> WrappedPaths:
    """Final paths, tangent points and lengths of the muscles with PathWraps.

    Parameters
    ----------
    model : Model
    kin : Kinematics
        Body poses (F frames).
    pts : PathPoints
        The path points at those frames (:func:`bonemech.geometry.paths.path_points`).
    kernels : dict, optional
        Wrap class -> kernel, overriding :data:`bonemech.geometry.wrap.KERNELS`
        (e.g. ``{"WrapSphere": wrap_sphere_corrected}``).
    opensim_defects : bool
        Reproduce OpenSim's stale tangent-point locations and kernel defects
        (default); False computes the geometry as intended (module docstring).
    """
    from bonemech.geometry.paths import path_table

    wt = wrap_table(model)
    table = path_table(model)
    ktable = resolve_kernels(model, kernels, opensim_defects)
    F = kin.q.shape[0]
    Mw = wt.muscles.size
    P = wt.n_points
    G = wt.pw_object.size
    L = wt.length_max
    epos = np.zeros((F, P + 2 * G, 3))
    epos[:, :P] = pts.position
    gpos = epos.copy()  # what OpenSim's getLocationInGround returns (module docstring)
    cached = np.zeros((F, 2 * G), dtype=bool)
    stale = bool(opensim_defects)
    slot_local = np.full((F, 2 * G, 3), np.nan)
    slot_len = np.zeros((F, 2 * G))
    # wrap frames in ground
    ob = wt.obj_body
    RB, pB = kin.R[:, ob], kin.p[:, ob]  # the wrap objects' bodies
    RG = RB @ wt.obj_R  # (F, O, 3, 3) the wrap frames in ground
    pG = np.einsum("fbij,bj->fbi", RB, wt.obj_p) + pB

    # previous-wrap memory per (frame, PathWrap), from OpenSim's fresh PathWrap;
    # not kept when no kernel in use reads it
    used = {wt.obj_kind[o] for o in wt.pw_object if wt.obj_active[o]}
    if any(getattr(ktable[k], "uses_previous", True) is not False for k in used):
        prev = _Previous(F, G)
        memo = None
    else:
        prev = _NoPrevious()
        # a later pass often gives a PathWrap a segment it already wrapped (the other
        # PathWraps did not move its ends): the kernel's result is then taken again
        memo = _Memo(G, P + 2 * G) if int(wt.n_wraps.max(initial=0)) > 1 else None

    Rn = F * Mw
    fr = np.repeat(np.arange(F), Mw)
    mi = np.tile(np.arange(Mw), F)
    path = np.full((Rn, max(L, 1)), -1, dtype=int)
    # the active path points of each muscle, in order
    mp = wt.muscle_points
    act = pts.active[:, np.maximum(mp, 0)] & (mp >= 0)  # (F, Mw, Pmax)
    order = np.argsort(~act, axis=-1, kind="stable")
    ids = np.take_along_axis(np.broadcast_to(mp, act.shape), order, axis=-1)
    plen = act.sum(axis=-1).reshape(Rn)
    ids = np.where(np.arange(mp.shape[1]) < plen.reshape(F, Mw)[..., None], ids, -1)
    path[:, : mp.shape[1]] = ids.reshape(Rn, -1)

    W_row = wt.n_wraps[mi]
    Wmax = int(wt.n_wraps.max(initial=0))
    order = np.tile(np.arange(max(Wmax, 1)), (Rn, 1))
    result = np.zeros((Rn, max(Wmax, 1)), dtype=int)
    done = np.zeros(Rn, dtype=bool)
    last = np.full(Rn, np.inf)
    passes = np.where(W_row < 2, 1, MAX_PASSES)
    single = W_row == 1
    mstart = table.start[wt.muscles]  # (Mw,)
    mnp = table.start[wt.muscles + 1] - mstart
    Pmax = wt.max_points
    objects = model.wrap_objects
    for kk in range(MAX_PASSES):
        live = ~done & (kk < passes)
        if not live.any():
            break
        for w in range(Wmax):
            rr = np.flatnonzero(live & ~done & (W_row > w))
            if rr.size == 0:
                continue
            result[rr, w] = NO_WRAP
            g = wt.first_wrap[mi[rr]] + order[rr, w]
            if kk > 0:  # a PathWrap's tangent points can be in the path only from the second pass on
                _remove(path, plen, rr, P + 2 * g)
            on = wt.obj_active[wt.pw_object[g]]
            rr, g = rr[on], g[on]
            if rr.size == 0:
                continue
            # first and last active points of the PathWrap's range
            i_m = mi[rr]
            j = np.arange(Pmax)[None, :]
            inr = (j >= wt.pw_first[g][:, None]) & (j <= wt.pw_last[g][:, None]) & (j < mnp[i_m][:, None])
            pid = np.minimum(mstart[i_m][:, None] + j, P - 1)
            cand = inr & pts.active[fr[rr][:, None], pid]
            has = cand.any(axis=1)
            done[rr[~has]] = True  # OpenSim returns from applyWrapObjects
            rr, g, cand, i_m = rr[has], g[has], cand[has], i_m[has]
            if rr.size == 0:
                continue
            smp = mstart[i_m] + np.argmax(cand, axis=1)
            emp = mstart[i_m] + (Pmax - 1 - np.argmax(cand[:, ::-1], axis=1))
            sub = path[rr]
            start = np.argmax(sub == smp[:, None], axis=1)
            end = np.argmax(sub == emp[:, None], axis=1)
            _wrap_one(wt, objects, ktable, kk, w, rr, g, start, end, path, plen, fr, epos, gpos, cached, stale,
                      RG, pG, RB, pB, prev, slot_local, slot_len, result, single, memo)
        # end of a pass: the convergence test of the paths with several wraps
        lr = np.flatnonzero(live & ~done & (W_row > 1))
        if lr.size:
            length = _path_length(wt, path[lr], plen[lr], gpos, slot_len, fr[lr])
            conv = np.abs(length - last[lr]) < CONVERGENCE
            done[lr[conv]] = True
            last[lr[~conv]] = length[~conv]
            if kk == 0 and Wmax > 1:
                sw = lr[~conv & (W_row[lr] > 1)]
                sw = sw[(result[sw, 0] == NO_WRAP) & (result[sw, 1] == INSIDE_RADIUS)]
                if sw.size:
                    order[sw, 0], order[sw, 1] = 1, 0
                    _remove(path, plen, sw, P + 2 * wt.first_wrap[mi[sw]])
        done |= (kk + 1) >= passes

    length = _path_length(wt, path, plen, gpos, slot_len, fr).reshape(F, Mw)
    path = path.reshape(F, Mw, -1)
    plen = plen.reshape(F, Mw)
    slot_active = np.zeros((F, 2 * G), dtype=bool)
    f_idx, i_idx, j_idx = np.nonzero(path >= P)
    slot_active[f_idx, path[f_idx, i_idx, j_idx] - P] = True
    return WrappedPaths(
        muscles=wt.muscles, path=path, count=plen, position=epos, located=gpos, slot_local=slot_local,
        slot_length=slot_len, slot_active=slot_active, length=length,
    )


def _to_ground(R, p, x):
    """R x + p for rows (n, 3, 3), (n, 3), (n, 3)."""
    return np.einsum("nij,nj->ni", R, x) + p


def _wrap_one(wt, objects, ktable, kk, w, rr, g, start, end, path, plen, fr, epos, gpos, cached, stale,
              RG, pG, RB, pB, prev, slot_local, slot_len, result, single, memo=None):
    """One PathWrap over its candidate segments for path rows ``rr`` (OpenSim's loop over pt1).

    ``memo``: a :class:`_Memo` of the kernel results of earlier passes (kernels that do
    not read the previous wrap only), or None."""
    P = wt.n_points
    n = rr.size
    obj = wt.pw_object[g]
    best_j = np.full(n, -1)
    best = np.zeros((n, 14))  # r1, r2 (body frame), g1, g2 (ground), length, flag
    min_change = np.full(n, np.inf)
    broken = np.zeros(n, dtype=bool)
    f_r = fr[rr]
    kinds = wt.obj_kind_code[obj]
    J = int(end.max(initial=0))

    def segment(j, s):
        """Rows s that try segment j (not two tangent points of one object) and its ends."""
        e1 = path[rr[s], j]
        e2 = path[rr[s], j + 1]
        o1, o2 = wt.el_object[e1], wt.el_object[e2]
        ok = (o1 < 0) | (o2 < 0) | (o1 != o2)
        return (s, e1, e2) if ok.all() else (s[ok], e1[ok], e2[ok])

    def run(s, e1, e2):
        """wrapPathSegment on rows s: the kernels' results and the wrap frames."""
        f = f_r[s]
        gs = g[s]
        os_ = obj[s]
        R = RG[f, os_]
        p = pG[f, os_]
        # the end points into the wrap object's frame
        x1 = np.einsum("nji,nj->ni", R, epos[f, e1] - p)
        x2 = np.einsum("nji,nj->ni", R, epos[f, e2] - p)
        pv = prev.get(f, gs)
        ks = kinds[s]

        def kernels(t):
            """The kernels' results on rows s[t]."""
            kt = ks[t]
            if kt.min() == kt.max():
                res = _kernel_call(wt, objects, ktable, wt.kind_names[kt[0]], gs[t], x1[t], x2[t],
                                   None if pv is None else pv.take(t), single[rr[s[t]]])
                return (res.code, res.flag, res.r1, res.r2, res.length, res.c1, res.sv)
            out = (np.zeros(t.size, dtype=int), np.zeros(t.size, dtype=bool), np.full((t.size, 3), np.nan),
                   np.full((t.size, 3), np.nan), np.zeros(t.size), np.zeros((t.size, 3)), np.zeros((t.size, 3)))
            for kc in np.unique(kt):
                u = np.flatnonzero(kt == kc)
                res = _kernel_call(wt, objects, ktable, wt.kind_names[kc], gs[t[u]], x1[t[u]], x2[t[u]],
                                   None if pv is None else pv.take(t[u]), single[rr[s[t[u]]]])
                for a, v in zip(out, (res.code, res.flag, res.r1, res.r2, res.length, res.c1, res.sv)):
                    a[u] = v
            return out

        if memo is None:
            out = kernels(np.arange(s.size))
        else:
            key = memo.key(f, gs, e1, e2)
            x = np.concatenate([x1, x2], axis=1)
            found, out = memo.lookup(key, x)
            miss = np.flatnonzero(~found)
            if out is None:
                out = kernels(miss)
            elif miss.size:
                for a, v in zip(out, kernels(miss)):
                    a[miss] = v
            # only the paths with several PathWraps run the same segment again in a later pass
            new = miss[~single[rr[s[miss]]]]
            if new.size:
                memo.add(key[new], x[new], tuple(a[new] for a in out))
        return (f, gs, os_, R, p) + out

    # Kernels that never read the previous wrap see the same input whatever the
    # segments before gave: all the segments of this PathWrap go in one call
    # (those after a mandatory wrap are computed, then ignored as OpenSim skips them).
    batch = all(getattr(ktable[wt.kind_names[k]], "uses_previous", True) is False for k in np.unique(kinds))
    if batch and J > 1:
        segs = [segment(j, np.flatnonzero((start <= j) & (j < end))) for j in range(J)]
        cut = np.cumsum([0] + [sg[0].size for sg in segs])
        allres = run(*(np.concatenate([sg[i] for sg in segs]) for i in range(3)))
    for j in range(J):
        if batch and J > 1:
            s, e1, e2 = segs[j]
            res = [a[cut[j] : cut[j + 1]] for a in allres]
            keep = ~broken[s]
            if not keep.all():
                s, e1, e2, res = s[keep], e1[keep], e2[keep], [a[keep] for a in res]
            if s.size == 0:
                continue
            f, gs, os_, R, p, code, flag, r1, r2, ln, c1, sv = res
        else:
            s = np.flatnonzero((start <= j) & (j < end) & ~broken)
            if s.size == 0:
                continue
            s, e1, e2 = segment(j, s)
            if s.size == 0:
                continue
            f, gs, os_, R, p, code, flag, r1, r2, ln, c1, sv = run(s, e1, e2)
        result[rr[s], w] = code
        hit = np.flatnonzero(code >= WRAPPED)
        if hit.size == 0:
            continue
        # the tangent points in ground: wrapPathSegment returns them in the body
        # frame where aFlag is set, and leaves them in the wrap frame otherwise
        # (they are then taken as body-frame points)
        fl = flag[hit]
        fh, oh = f[hit], os_[hit]
        g1 = _to_ground(R[hit], p[hit], r1[hit])
        g2 = _to_ground(R[hit], p[hit], r2[hit])
        if not fl.all():
            Rb, pb = RB[fh, oh], pB[fh, oh]
            g1 = np.where(fl[:, None], g1, _to_ground(Rb, pb, r1[hit]))
            g2 = np.where(fl[:, None], g2, _to_ground(Rb, pb, r2[hit]))
        mand = code[hit] == MANDATORY_WRAP
        wrp = ~mand
        better = np.zeros(hit.size, dtype=bool)
        if wrp.any():
            # calcPathLengthChange, with OpenSim's cached ground locations of the end points
            G1, G2 = gpos[fh, e1[hit]], gpos[fh, e2[hit]]
            lh = ln[hit]
            change = (np.linalg.norm(G1 - g1, axis=-1) + lh + np.linalg.norm(G2 - g2, axis=-1)
                      - np.linalg.norm(G1 - G2, axis=-1))
            better = wrp & (change < min_change[s[hit]])
            min_change[s[hit[better]]] = change[better]
        take = mand | better
        if take.any():
            th = hit[take]
            ts = s[th]
            best_j[ts] = j
            Ro, po = wt.obj_R[os_[th]], wt.obj_p[os_[th]]
            ft = fl[take][:, None]
            best[ts, 0:3] = np.where(ft, _to_ground(Ro, po, r1[th]), r1[th])
            best[ts, 3:6] = np.where(ft, _to_ground(Ro, po, r2[th]), r2[th])
            best[ts, 6:9] = g1[take]
            best[ts, 9:12] = g2[take]
            best[ts, 12] = ln[th]
            best[ts, 13] = fl[take]
            broken[s[hit[mand]]] = True
            # PathWrap::setPreviousWrap (WrapResult::operator= resets factor to NaN)
            if prev.kept:
                prev.keep(f[th], gs[th], code[th], flag[th], r1[th], r2[th], ln[th], c1[th], sv[th])
    # OpenSim inserts the best wrap only if it has wrap points, which the kernels
    # fill exactly where they set aFlag: a best wrap without the flag still
    # blocked the segments after it (mandatory, or a smaller length change),
    # but no tangent points go into the path
    got = (best_j >= 0) & (best[:, 13] != 0)
    # PathWrap::resetPreviousWrap where nothing wrapped (c1 is left as it was)
    if not got.all():
        prev.reset(f_r[~got], g[~got])
    if not got.any():
        return
    rows = rr[got]
    f = f_r[got]
    s1 = 2 * g[got]
    b = best[got]
    slot_local[f, s1] = b[:, 0:3]
    slot_local[f, s1 + 1] = b[:, 3:6]
    slot_len[f, s1] = 0.0
    slot_len[f, s1 + 1] = b[:, 12]
    epos[f, P + s1] = b[:, 6:9]
    epos[f, P + s1 + 1] = b[:, 9:12]
    # OpenSim's Point caches its ground location at first use and setLocation
    # does not invalidate it (module docstring): the first insertion sticks
    for k in (0, 1):
        fresh = ~cached[f, s1 + k] if stale else np.ones(f.size, dtype=bool)
        gpos[f[fresh], P + s1[fresh] + k] = epos[f[fresh], P + s1[fresh] + k]
        cached[f, s1 + k] = True
    _insert(path, plen, rows, best_j[got] + 1, P + s1)


# SimTK::SignificantReal: GeometryPath::produceForces treats closer points as coincident
SIGNIFICANT_REAL = np.finfo(float).eps ** 0.875


@dataclass(frozen=True)
class PathPairs:
    """Consecutive elements of the final paths (J = L - 1 pairs per path).

    ``first``/``second`` (F, Mw, J) element ids; ``valid`` (F, Mw, J);
    ``unit`` (F, Mw, J, 3) from first to second (zero where invalid or
    coincident); ``distance`` (F, Mw, J); ``arc`` (F, Mw, J): both are tangent
    points of the same wrap object (the pair spans the surface);
    ``cross_body`` (F, Mw, J): valid and on different bodies.
    """

    first: np.ndarray
    second: np.ndarray
    valid: np.ndarray
    unit: np.ndarray
    distance: np.ndarray
    arc: np.ndarray
    cross_body: np.ndarray


@quiet
def _gather(arr: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """arr[f, idx[f, ...]] for arr (F, E, k) and idx (F, ...): (F, ..., k)."""
    F, E = arr.shape[:2]
    flat = arr.reshape(F * E, *arr.shape[2:])
    off = (np.arange(F) * E).reshape((F,) + (1,) * (idx.ndim - 1))
    return flat[idx + off]


def path_pairs(model: Model, wp: WrappedPaths) -> PathPairs:
    wt = wrap_table(model)
    F, Mw, L = wp.path.shape
    J = max(L - 1, 0)
    e1 = wp.path[..., :J]
    e2 = wp.path[..., 1 : J + 1]
    valid = (np.arange(J)[None, None, :] + 1) < wp.count[..., None]
    a = np.where(valid, e1, 0)
    b = np.where(valid, e2, 0)
    X = _gather(wp.located, np.maximum(wp.path[..., : J + 1], 0))  # (F, Mw, J + 1, 3)
    d = X[..., 1:, :] - X[..., :-1, :]
    dist = np.sqrt(np.einsum("fmjd,fmjd->fmj", d, d))
    ok = valid & (dist >= SIGNIFICANT_REAL)
    unit = np.where(ok[..., None], d / np.where(ok, dist, 1.0)[..., None], 0.0)
    oa, ob = wt.el_object[a], wt.el_object[b]
    arc = valid & (oa >= 0) & (oa == ob)
    cross = valid & (wt.el_body[a] != wt.el_body[b])
    return PathPairs(first=a, second=b, valid=valid, unit=unit, distance=np.where(valid, dist, 0.0), arc=arc,
                     cross_body=cross)


def _moving_hits(model, wp):
    """For each moving point of a wrapped muscle: (point, frames, wrapped-muscle index, position in path)."""
    from bonemech.geometry.paths import path_table

    table = path_table(model)
    wt = wrap_table(model)
    out = []
    mw_of = {int(m): i for i, m in enumerate(wt.muscles)}
    for pnt in table.moving:
        i = mw_of.get(int(table.muscle[pnt]))
        if i is None:
            continue
        f, j = np.nonzero(wp.path[:, i, :] == pnt)
        out.append((pnt, f, i, j))
    return out


@quiet
def wrapped_moment_arms(model: Model, kin, wp: WrappedPaths, pairs: PathPairs | None = None) -> np.ndarray:
    """MomentArmSolver's generalized forces of a unit tension, (F, Mw, C), every
    coordinate treated as independent (couplings are folded in by the caller)."""
    from bonemech.geometry.paths import _moving_local, path_table

    pairs = path_pairs(model, wp) if pairs is None else pairs
    wt = wrap_table(model)
    F, Mw, J = pairs.valid.shape
    C = model.n_coordinates
    if J == 0 or C == 0:
        return np.zeros((F, Mw, C))
    # the unit tension's forces, as produceForces applies them: +u at the first
    # point and -u at the second of every segment between two bodies, acting at
    # the points' current locations. Summed into a wrench per muscle and body
    # (moment about the ground origin), they give the generalized forces
    # r_k = sum_b A[k, b] (v_k . F_b + w_k . M_b) (v_k, w_k: the twist of k)
    Bl = wt.muscle_bodies.shape[1]
    f, i, j = np.nonzero(pairs.cross_body)
    wrench = np.zeros((F * Mw * Bl, 6))
    if f.size:
        u = pairs.unit[f, i, j]
        a, b = pairs.first[f, i, j], pairs.second[f, i, j]
        row = (f * Mw + i) * Bl
        keys = np.concatenate([row + wt.local_body[a], row + wt.local_body[b]])
        vals = np.concatenate([np.concatenate([u, cross(wp.position[f, a], u)], axis=1),
                               -np.concatenate([u, cross(wp.position[f, b], u)], axis=1)])
        for c in range(6):
            wrench[:, c] = np.bincount(keys, weights=vals[:, c], minlength=F * Mw * Bl)
    wrench = wrench.reshape(F, Mw * Bl, 6)
    twist = np.ascontiguousarray(np.concatenate([kin.vel, kin.omega], axis=-1).transpose(0, 2, 1))  # (F, 6, C)
    T = wrench @ twist
    Aloc = model.coordinate_affects_body.T[wt.muscle_bodies]  # (Mw, Bl, C)
    r = np.einsum("fmlc,mlc->fmc", T.reshape(F, Mw, Bl, C), Aloc.astype(float))
    hits = _moving_hits(model, wp)
    if hits:
        table = path_table(model)
        dloc = _moving_local(model, table, kin.q, deriv=1)
        for pnt, f, i, j in hits:
            m = table.muscle[pnt]
            pt = model.muscles[m].points[pnt - table.start[m]]
            Rb = kin.R[f, table.body[pnt]]  # (n, 3, 3)
            # as the second point of pair j - 1 and the first of pair j (produceForces)
            has_prev = j > 0
            jp = np.maximum(j - 1, 0)
            u_in = np.where((has_prev & pairs.cross_body[f, i, jp])[:, None], pairs.unit[f, i, jp], 0.0)
            jn = np.minimum(j, J - 1)
            has_next = (j + 1) < wp.count[f, i]
            u_out = np.where((has_next & pairs.cross_body[f, i, jn])[:, None], pairs.unit[f, i, jn], 0.0)
            for ax in range(3):
                k = pt.moving_coordinates[ax]
                if k < 0:
                    continue
                dP = Rb[:, :, ax] * dloc[pnt][f, ax][:, None]
                r[f, i, k] += np.einsum("ni,ni->n", u_out - u_in, dP)
    return r


@quiet
def wrapped_speeds(model: Model, kin, wp: WrappedPaths, qdot: np.ndarray, pairs: PathPairs | None = None) -> np.ndarray:
    """computeLengtheningSpeed (F, Mw): the sum over the path's segments of the
    relative velocity of their ends along the segment (m/s).

    A segment on one body whose ends are where OpenSim locates them and that
    has no moving point adds nothing (its direction is normal to the relative
    velocity of its ends) and is skipped."""
    from bonemech.geometry.paths import _moving_local, path_table

    pairs = path_pairs(model, wp) if pairs is None else pairs
    wt = wrap_table(model)
    table = path_table(model)
    F, Mw, J = pairs.valid.shape
    out = np.zeros((F, Mw))
    if J == 0:
        return out
    moving = np.zeros(wt.el_body.size, dtype=bool)
    moving[list(table.moving)] = True
    # only tangent points can be where OpenSim no longer locates them
    stale = np.zeros(wp.position.shape[:2], dtype=bool)  # (F, E)
    P = wt.n_points
    stale[:, P:] = np.any(wp.located[:, P:] != wp.position[:, P:], axis=-1)
    a, b = pairs.first, pairs.second
    ff = np.arange(F)[:, None, None]
    use = pairs.valid & (pairs.cross_body | moving[a] | moving[b] | stale[ff, a] | stale[ff, b])
    f, i, j = np.nonzero(use)
    if f.size == 0:
        return out
    a, b = a[f, i, j], b[f, i, j]
    AT = model.coordinate_affects_body.astype(float).T  # (B, C)
    tw = np.concatenate([AT @ (qdot[..., None] * kin.vel), AT @ (qdot[..., None] * kin.omega)], axis=-1)  # (F, B, 6)
    ta, tb = tw[f, wt.el_body[a]], tw[f, wt.el_body[b]]
    va = ta[:, :3] + cross(ta[:, 3:], wp.position[f, a])  # a tangent point moves with its wrap body
    vb = tb[:, :3] + cross(tb[:, 3:], wp.position[f, b])
    if table.moving:
        dloc = _moving_local(model, table, kin.q, deriv=1)
        for pnt in table.moving:
            pt = model.muscles[table.muscle[pnt]].points[pnt - table.start[table.muscle[pnt]]]
            qd = np.stack([qdot[:, k] if k >= 0 else np.zeros(F) for k in pt.moving_coordinates], axis=1)
            vloc = np.einsum("fij,fj->fi", kin.R[:, table.body[pnt]], dloc[pnt] * qd)  # (F, 3)
            va[a == pnt] += vloc[f[a == pnt]]
            vb[b == pnt] += vloc[f[b == pnt]]
    dv = vb - va
    along = np.einsum("nd,nd->n", pairs.unit[f, i, j], dv)
    # Point::calcSpeedBetween: coincident ends give the relative speed
    coinc = pairs.distance[f, i, j] < np.finfo(float).eps
    if coinc.any():
        along = np.where(coinc, np.sqrt(np.einsum("nd,nd->n", dv, dv)), along)
    np.add.at(out, (f, i), along)
    return out


@quiet
def wrapped_directions(model: Model, wp: WrappedPaths, pairs: PathPairs | None = None) -> np.ndarray:
    """(F, E, 3): the pull of a unit tension on each element of a wrapped path,
    toward its neighbours in the final path.

    Between two bodies the pull has OpenSim's direction (``produceForces``,
    from the ground locations OpenSim uses); along a segment on one body
    (a via point, a tangent point and a point of the wrap body) it follows the
    segment's current ends, so that it cancels on the rigid body as it
    should; the two tangent points of a wrap object pull only along their
    straight segments (the arc between them lies on the wrap body and adds
    no load of its own)."""
    pairs = path_pairs(model, wp) if pairs is None else pairs
    F, Mw, J = pairs.valid.shape
    E = wp.position.shape[1]
    out = np.zeros((F, E, 3))
    if J == 0:
        return out
    use = pairs.valid & ~pairs.arc
    f, i, j = np.nonzero(use)
    a, b = pairs.first[f, i, j], pairs.second[f, i, j]
    u = pairs.unit[f, i, j]
    same = ~pairs.cross_body[f, i, j]
    if same.any():
        d = wp.position[f[same], b[same]] - wp.position[f[same], a[same]]
        nd = np.linalg.norm(d, axis=-1)
        u[same] = np.where((nd >= SIGNIFICANT_REAL)[:, None], d / nd[:, None], 0.0)
    np.add.at(out, (f, a), u)
    np.add.at(out, (f, b), -u)
    return out
