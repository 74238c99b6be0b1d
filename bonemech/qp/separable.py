"""The structure-exploiting solver for separable strictly convex static-optimization costs.

Shapes: ``F`` frames, ``C`` equality rows (coordinates), ``N`` unknowns ``x = [a; e]``.

Costs ``sum_i c_i |x_i + d_i|^p_i`` (every unknown in one power term with ``p > 1``) with box
bounds and ``C`` equalities ``B x = c``, vectorised over frames (:func:`solve_separable`). The
rows and unknowns first split into the independent blocks of the sparsity pattern of ``B``
(OpenSim's pelvis residual actuators form a square block no muscle enters, solved directly). At
p = 2 the KKT map ``x(lambda) = clip(B^T lambda / (2 c) - d)`` is piecewise linear and a
semismooth Newton method on the concave dual with an exact line search reaches the KKT point in a
few steps, frames taken coarse-to-fine in time so that each starts from its solved neighbours'
multipliers. For other exponents a primal-dual interior point method (merit line search, so it
converges however flat ``x^10`` is) followed by an active-set crossover to the KKT point.
:func:`solve_quadratic_frame` is the p = 2 method for one frame (sequential modes).

It is registered as the solver ``"newton"`` in :mod:`bonemech.qp.solvers`.
"""

from __future__ import annotations

import numpy as np

from bonemech.errors import SolverError
from bonemech.qp.costs import PowerTerm

__all__ = ["separable_form", "solve_separable", "solve_quadratic_frame"]


def separable_form(terms, n_frames: int, n_unknowns: int):
    """Merge power terms into one ``c_i |x_i + d_i|^p_i`` per unknown.

    Returns
    -------
    (coef (F, N), shift (F, N), p (N,)) or None
        None when a term is not a power, when two different powers (or non-quadratic powers)
        act on the same unknown, or when some unknown has no strictly positive coefficient (the
        Newton path needs strict convexity in every unknown).
    """
    coef = np.zeros((n_frames, n_unknowns))
    shift = np.zeros((n_frames, n_unknowns))
    p = np.zeros(n_unknowns)
    for t in terms:
        if not isinstance(t, PowerTerm) or t.p <= 1:
            return None
        used = (t.coef > 0).any(axis=0)
        clash = used & (p > 0)
        if clash.any():
            if t.p != 2 or (p[clash] != 2).any():
                return None
            # sum of quadratics: c1 (x + d1)^2 + c2 (x + d2)^2 = (c1 + c2)(x + d)^2 + const
            cs = coef[:, clash] + t.coef[:, clash]
            shift[:, clash] = np.divide(coef[:, clash] * shift[:, clash] + t.coef[:, clash] * t.shift[:, clash],
                                        cs, out=np.zeros_like(cs), where=cs > 0)
            coef[:, clash] = cs
        new = used & ~clash
        coef[:, new] = t.coef[:, new]
        shift[:, new] = t.shift[:, new]
        p[new] = t.p
    if (p == 0).any() or (coef <= 0).any():
        return None
    return coef, shift, p


# --- the structure-exploiting path for separable costs -----------------------------------------
def _mv(A, v):
    """Batched matrix-vector product (F, m, n) @ (F, n) -> (F, m)."""
    return (A @ v[..., None])[..., 0]


def _vm(v, A):
    """Batched vector-matrix product (F, m) @ (F, m, n) -> (F, n), i.e. ``A^T v`` per frame."""
    return (v[:, None, :] @ A)[:, 0]


def _take(A, idx):
    """``A[idx]`` for a sorted index array, without the copy when it selects every frame."""
    return A if idx.size == A.shape[0] else A[idx]


def _solve(J, r):
    """Batched ``J^-1 r`` for (n, C, C) and (n, C); frames with a singular ``J`` get NaN."""
    try:
        return np.linalg.solve(J, r[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.full(r.shape, np.nan)
        for k in range(J.shape[0]):
            try:
                out[k] = np.linalg.solve(J[k], r[k])
            except np.linalg.LinAlgError:
                pass
        return out


def _inverse(J):
    """Batched inverse of (n, C, C); frames with a singular ``J`` get NaN."""
    try:
        return np.linalg.inv(J)
    except np.linalg.LinAlgError:
        out = np.full(J.shape, np.nan)
        for k in range(J.shape[0]):
            try:
                out[k] = np.linalg.inv(J[k])
            except np.linalg.LinAlgError:
                pass
        return out


def _components(B):
    """Blocks of the union sparsity pattern of ``B`` (F, C, N) over frames.

    Returns ``(blocks, lonely)``: a list of ``(rows, cols)`` index arrays whose rows share no
    unknown with another block's, and the unknowns that appear in no row.
    """
    C, N = B.shape[1:]
    pat = (B != 0).any(axis=0)
    # connected components of the bipartite graph rows-unknowns (a few dozen nodes: a plain search
    # rather than importing scipy.sparse.csgraph), labelled in order of their first node
    label = np.full(C + N, -1)
    n_labels = 0
    for start in range(C + N):
        if label[start] >= 0:
            continue
        label[start] = n_labels
        stack = [start]
        while stack:
            v = stack.pop()
            nbr = C + np.flatnonzero(pat[v]) if v < C else np.flatnonzero(pat[:, v - C])
            nbr = nbr[label[nbr] < 0]
            label[nbr] = n_labels
            stack.extend(nbr.tolist())
        n_labels += 1
    blocks = []
    for lab in np.unique(label[:C]):
        rows = np.flatnonzero(label[:C] == lab)
        cols = np.flatnonzero(label[C:] == lab)
        blocks.append((rows, cols))
    lonely = np.flatnonzero(~pat.any(axis=0))
    return blocks, lonely


class _Gram:
    """``B diag(D) B^T`` for stacks of frames, using the union sparsity pattern of ``B`` when that
    is sparse enough (muscles cross few coordinates), else a batched matmul."""

    def __init__(self, B):
        F, C, N = B.shape
        self.B, self.C = B, C
        pat = (B != 0).any(axis=0)
        a, b, i = [], [], []
        for j in range(N):
            rows = np.flatnonzero(pat[:, j])
            for u in range(rows.size):
                a.extend(rows[u:])
                b.extend([rows[u]] * (rows.size - u))
                i.extend([j] * (rows.size - u))
        a, b, i = (np.asarray(v, dtype=np.intp) for v in (a, b, i))
        self.sparse = 4 * a.size < C * C * N
        if self.sparse:
            self.i = i
            self.Q = B[:, a, i] * B[:, b, i]  # (F, T)
            off = a != b
            terms = np.concatenate([np.arange(a.size), np.flatnonzero(off)])
            entry = np.concatenate([a * C + b, (b * C + a)[off]])  # where each term adds, in J (C * C)
            # entry e of J sums its terms in increasing order; entries sorted by their number of
            # terms (most first), so that step k adds the k-th term of the first m[k] entries
            order = np.lexsort((terms, entry))
            entry, terms = entry[order], terms[order]
            pos, start, count = np.unique(entry, return_index=True, return_counts=True)
            by = np.argsort(-count, kind="stable")
            self.pos, self.count = pos[by], count[by]
            self.T = [terms[start[by][: int((count[by] > k).sum())] + k] for k in range(int(count.max()))]

    def __call__(self, D, frames):
        if self.sparse:
            X = _take(self.Q, frames) * D[:, self.i]
            acc = X[:, self.T[0]]
            for k in range(1, len(self.T)):
                acc[:, : self.T[k].size] += X[:, self.T[k]]
            out = np.zeros((X.shape[0], self.C * self.C))
            out[:, self.pos] = acc
            return out.reshape(-1, self.C, self.C)
        Bf = _take(self.B, frames)
        return (Bf * D[:, None, :]) @ np.swapaxes(Bf, 1, 2)


def _regularize(J, rowfull, rel=1e-12):
    """``J + rel * diag(rowfull)`` in place, and 1 on the diagonal of rows without any unknown, so
    that J is invertible when all unknowns of a constraint sit on their bounds."""
    C = J.shape[1]
    ar = np.arange(C)
    J[:, ar, ar] += np.where(rowfull > 0, rel * rowfull, 1.0)
    return J


def _exact_step(y, s, w2, sh, lo, hi, dr, dc):
    """Exact maximiser ``t > 0`` of the concave, piecewise-quadratic dual of a p = 2 problem along
    ``lambda + t d``, with ``y = B^T lambda``, ``s = B^T d`` (n, N), ``w2 = 2 coef``, ``dr = d . r(0)``
    and ``dc = d . c`` (n,). ``phi'(t) = d . c - sum_i s_i x_i(t)`` is piecewise linear and decreasing,
    with breakpoints where an unknown enters or leaves its bounds; frames without a breakpoint in
    (0, 1] take the Newton step t = 1."""
    n, N = y.shape
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ta = (w2 * (lo + sh) - y) / s
        tb = (w2 * (hi + sh) - y) / s
    pos = s > 0
    t_in = np.where(pos, ta, tb)   # the unknown becomes free (moving off a bound) ...
    t_out = np.where(pos, tb, ta)  # ... and reaches the other bound
    zero = (s == 0) | np.isnan(t_in) | np.isnan(t_out)
    t_in[zero] = np.inf
    t_out[zero] = np.inf
    t = np.ones(n)
    near = (((t_in > 0) & (t_in <= 1)) | ((t_out > 0) & (t_out <= 1))).any(axis=1)
    k = np.flatnonzero(near)
    if k.size == 0:
        return t
    t_in, t_out, g = t_in[k], t_out[k], (s[k] * s[k]) / w2[k]
    free0 = (t_in <= 0) & (t_out > 0)
    slope0 = -np.where(free0, g, 0.0).sum(axis=1)
    T = np.concatenate([t_in, t_out], axis=1)
    dS = np.concatenate([-g, g], axis=1)
    T = np.where(T > 0, T, np.inf)
    o = np.argsort(T, axis=1)
    T = np.take_along_axis(T, o, axis=1)
    dS = np.take_along_axis(dS, o, axis=1)
    fin = np.isfinite(T)
    start = np.concatenate([np.zeros((k.size, 1)), np.where(fin, T, 0.0)], axis=1)  # interval starts
    slope = slope0[:, None] + np.concatenate([np.zeros((k.size, 1)), np.cumsum(dS, axis=1)], axis=1)
    length = np.where(fin, start[:, 1:] - start[:, :-1], 0.0)
    val = dr[k, None] + np.concatenate([np.zeros((k.size, 1)), np.cumsum(slope[:, :-1] * length, axis=1)],
                                       axis=1)  # phi' at each interval start
    # phi' at each interval end; the last interval (and intervals after the last event) never end
    end = np.concatenate([np.where(fin, val[:, 1:], -np.inf), np.full((k.size, 1), -np.inf)], axis=1)
    j = np.argmax(end <= 0, axis=1)
    r = np.arange(k.size)
    v, sl, t0 = val[r, j], slope[r, j], start[r, j]
    with np.errstate(divide="ignore", invalid="ignore"):
        tk = t0 + np.where(sl < 0, np.maximum(v, 0.0) / -sl, np.inf)
    # an unbounded dual (an infeasible frame): take the Newton step and let the iteration limit act
    t[k] = np.where(np.isfinite(tk) & (tk > 0), tk, 1.0)
    return t


def _ssn_quadratic(B, c, w2, sh, lo, hi, gram, rowfull, tol_abs, frames, lam, max_iter):
    """Semismooth Newton with exact line search on the dual of a p = 2 block, for ``frames``.

    ``x(lambda) = clip(B^T lambda / (2 coef) - shift, lo, hi)`` is piecewise linear, so the Newton
    matrix ``B D B^T`` (``D`` = free indicator / (2 coef)) is exact on the current active set and
    the iteration stops after the active set settles, typically in 1-3 steps from a neighbouring
    frame's multipliers. Returns ``(x, lam, converged, iterations)`` for ``frames``.
    """
    n, N = frames.size, B.shape[2]
    lam = np.array(lam, dtype=float, copy=True)
    x = np.empty((n, N))
    conv = np.zeros(n, dtype=bool)
    extra = np.zeros(n, dtype=int)
    best = np.full(n, np.inf)
    act = np.arange(n)
    Y = _vm(lam, _take(B, frames))
    it = 0
    for it in range(1, max_iter + 1):
        fa = frames[act]
        Bfa = _take(B, fa)
        y = Y[act]
        xu = y / w2[fa] - sh[fa]
        xa = np.clip(xu, lo, hi)
        r = c[fa] - _mv(Bfa, xa)
        # converged at tol_abs, but a frame goes on (up to 3 steps, typically 1) to round-off:
        # once the active set is right a step is exact, and the cost is then exact too
        rmax = np.abs(r).max(axis=1)
        loose = rmax <= tol_abs[fa]
        extra[act] += loose
        ok = (rmax <= 1e-3 * tol_abs[fa]) | (extra[act] > 3)
        better = rmax < best[act]  # keep each frame's best iterate
        x[act[better]], best[act[better]] = xa[better], rmax[better]
        conv[act[loose & better]] = True
        if ok.all():
            break
        if ok.any():
            keep = ~ok
            act, fa, y, xu, r, Bfa = act[keep], fa[keep], y[keep], xu[keep], r[keep], Bfa[keep]
        D = ((xu > lo) & (xu < hi)) / w2[fa]
        J = _regularize(gram(D, fa), rowfull[fa])
        with np.errstate(all="ignore"):
            d = _solve(J, r)
            s = _vm(d, Bfa)
            t = _exact_step(y, s, w2[fa], sh[fa], lo, hi, np.einsum("kc,kc->k", d, r),
                            np.einsum("kc,kc->k", d, c[fa]))
            ln = lam[act] + t[:, None] * d
            yn = y + t[:, None] * s
        # multipliers that run away belong to infeasible frames (an unbounded dual): stop those
        fin = np.isfinite(ln).all(axis=1) & np.isfinite(yn).all(axis=1) & (np.abs(ln).max(axis=1) < 1e150)
        lam[act[fin]], Y[act[fin]] = ln[fin], yn[fin]
        act = act[fin]
    return x, lam, conv, it


def _interpolate_multipliers(lam, known, new):
    """Linear interpolation in frame index of ``lam[known]`` (known sorted) at frames ``new``."""
    pos = np.clip(np.searchsorted(known, new), 1, known.size - 1) if known.size > 1 else None
    if pos is None:
        return np.repeat(lam[known], new.size, axis=0)
    left, right = known[pos - 1], known[pos]
    wgt = np.clip((new - left) / (right - left), 0.0, 1.0)[:, None]
    return (1 - wgt) * lam[left] + wgt * lam[right]


def _unbounded_multipliers(B, c, w2, sh, gram, rowfull, frames):
    """Multipliers of the p = 2 problem without bounds: ``(B W B^T) lambda = c + B shift``, W = 1/(2 coef)."""
    J = _regularize(gram(1.0 / w2[frames], frames), rowfull[frames])
    return _solve(J, c[frames] + _mv(_take(B, frames), sh[frames]))


def _quadratic_block(B, c, w2, sh, lo, hi, tol_abs, lam0, max_iter, coarse=16):
    """All frames of a p = 2 block, coarse-to-fine in time: solve every 2^L-th frame from the
    unbounded multipliers, then the frames halfway between from the interpolated multipliers of
    their solved neighbours, halving the stride down to 1. Neighbouring frames of a trial share
    most of their active set, so most frames need one Newton step (and one check)."""
    F, C, N = B.shape
    gram = _Gram(B)
    # the diagonal of B W B^T with every unknown free: the scale of the regularisation
    rowfull = np.diagonal(gram(1.0 / w2, np.arange(F)), axis1=1, axis2=2).copy()
    lam = np.zeros((F, C))
    x = np.empty((F, N))
    conv = np.zeros(F, dtype=bool)
    iters = 0

    def run(frames, lam_start):
        nonlocal iters
        xs, ls, cs, it = _ssn_quadratic(B, c, w2, sh, lo, hi, gram, rowfull, tol_abs, frames,
                                        lam_start, max_iter)
        x[frames], lam[frames], conv[frames] = xs, ls, cs
        iters = max(iters, it)

    if lam0 is not None:
        run(np.arange(F), lam0)
        return x, lam, conv, iters
    stride = 1
    while F // (2 * stride) >= coarse:
        stride *= 2
    frames = np.unique(np.r_[np.arange(0, F, stride), F - 1])
    run(frames, _unbounded_multipliers(B, c, w2, sh, gram, rowfull, frames))
    done = np.zeros(F, dtype=bool)
    done[frames] = True
    while stride > 1:
        stride //= 2
        new = np.arange(0, F, stride)
        new = new[~done[new]]
        known = np.flatnonzero(done & conv)
        if known.size:
            start = _interpolate_multipliers(lam, known, new)
        else:
            start = _unbounded_multipliers(B, c, w2, sh, gram, rowfull, new)
        run(new, start)
        done[new] = True
    bad = np.flatnonzero(~conv)
    if bad.size and bad.size < F:
        # frames whose neighbours misled them: once more from the unbounded multipliers
        run(bad, _unbounded_multipliers(B, c, w2, sh, gram, rowfull, bad))
    return x, lam, conv, iters


def _power_derivatives(x, coef, shift, p):
    u = x + shift
    au = np.abs(u)
    g = coef * p * au ** (p - 1.0) * np.sign(u)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        H = coef * p * (p - 1.0) * au ** (p - 2.0)
    return g, np.where(np.isfinite(H), H, 1e300)


def _barrier_block(B, c, coef, shift, p, lo, hi, tol_abs, frames, *, x_start=None, margin_rel=0.1, gap_tol=1e-13,
                   rd_tol=1e-10, max_iter=200):
    """Primal-dual interior-point method on a separable block, vectorised over ``frames``.

    Each iteration solves the primal-dual Newton system of the barrier problem at
    ``mu_target = sigma * gap / m`` through one ``C x C`` matrix ``B Sigma^-1 B^T`` per frame
    (``Sigma = f'' + z/s``), then backtracks (Armijo) on the convex exact-penalty merit
    ``f - mu_target sum log s + nu |B x - c|_1``, for which that direction is a descent direction:
    so every frame converges however nonlinear ``f`` is (p = 10, where the dual map
    ``x(y) ~ y^(1/9)`` defeats Newton on the dual). Stops when ``max|B x - c| <= tol_abs``, the
    stationarity residual is below 1e-10 of the gradient scale and the duality gap is below
    ``gap_tol`` of the cost. ``x_start`` (len(frames), N), e.g. the p = 2 solution, is the starting
    point where finite (pushed ``margin_rel`` of the box width inside); elsewhere the start is
    the unbounded p = 2 point. Returns ``(x, lam, converged, iterations)`` for ``frames``.
    """
    n, N = frames.size, B.shape[2]
    Bf, cf, tolf = _take(B, frames), c[frames], tol_abs[frames]
    cof, shf = coef[frames], shift[frames]
    gram = _Gram(Bf)
    every = np.arange(n)
    flo, fhi = np.isfinite(lo), np.isfinite(hi)
    lo_, hi_ = np.where(flo, lo, 0.0), np.where(fhi, hi, 0.0)
    m = max(1, int(flo.sum() + fhi.sum()))
    # start: the unbounded p = 2 least-cost point, pushed into the box
    w2 = 2.0 * cof
    rowfull = np.diagonal(gram(1.0 / w2, every), axis1=1, axis2=2).copy()
    lam = _unbounded_multipliers(Bf, cf, w2, shf, gram, rowfull, every)
    x = _vm(lam, Bf) / w2 - shf
    width = np.where(flo & fhi, hi_ - lo_, np.inf)
    rel = np.full((n, 1), 0.1)
    if x_start is not None:
        good = np.isfinite(x_start).all(axis=1)
        x[good] = x_start[good]
        rel[good] = margin_rel
    margin = rel * np.where(np.isfinite(width), width, np.maximum(1.0, np.abs(np.where(flo, lo_, hi_))))
    x = np.clip(x, np.where(flo, lo_ + margin, -np.inf), np.where(fhi, hi_ - margin, np.inf))
    g, _ = _power_derivatives(x, cof, shf, p)
    z0 = np.maximum(np.abs(g).mean(axis=1, keepdims=True), 1e-300)
    zl, zu = np.where(flo, z0, 0.0), np.where(fhi, z0, 0.0)
    rp = cf - _mv(Bf, x)
    conv = np.zeros(n, dtype=bool)
    act = every
    it = 0

    def phi(xv, cofv, shfv, muv):
        with np.errstate(divide="ignore", invalid="ignore"):
            bar = (np.where(flo, np.log(np.where(flo, xv - lo_, 1.0)), 0.0)
                   + np.where(fhi, np.log(np.where(fhi, hi_ - xv, 1.0)), 0.0)).sum(axis=1)
        return np.sum(cofv * np.abs(xv + shfv) ** p, axis=1) - muv * bar

    # infeasible frames drive slacks to zero and multipliers to infinity: they are dropped below
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for it in range(1, max_iter + 1):
            xa, rpa, zla, zua = x[act], rp[act], zl[act], zu[act]
            cofa, shfa = cof[act], shf[act]
            g, H = _power_derivatives(xa, cofa, shfa, p)
            sl = np.where(flo, xa - lo_, 1.0)
            su = np.where(fhi, hi_ - xa, 1.0)
            Ba = _take(Bf, act)
            y = _vm(lam[act], Ba)
            rd = g - y - zla + zua
            gap = np.where(flo, sl * zla, 0.0).sum(axis=1) + np.where(fhi, su * zua, 0.0).sum(axis=1)
            fval = np.sum(cofa * np.abs(xa + shfa) ** p, axis=1)
            dscale = np.maximum(np.maximum(np.abs(g).max(axis=1), np.abs(y).max(axis=1)), 1e-300)
            ok = ((np.abs(rpa).max(axis=1) <= tolf[act]) & (gap <= gap_tol * np.maximum(fval, 1e-300))
                  & (np.abs(rd).max(axis=1) <= rd_tol * dscale))
            conv[act[ok]] = True
            keep = ~ok
            if not keep.any():
                break
            act, xa, rpa, zla, zua, cofa, shfa, g, H, sl, su, gap = (
                v[keep] for v in (act, xa, rpa, zla, zua, cofa, shfa, g, H, sl, su, gap))
            # drive the gap down only once (nearly) feasible: complementarity that converges ahead of
            # feasibility pins unknowns to bounds they must leave (an ill-conditioned B Sigma^-1 B^T)
            feas = np.abs(rpa).max(axis=1) <= 1e-6 * np.maximum(1.0, np.abs(cf[act]).max(axis=1))
            mut = np.where(feas, 0.1, 0.5) * gap / m
            mt = mut[:, None]
            grad = g - np.where(flo, mt / sl, 0.0) + np.where(fhi, mt / su, 0.0)
            Sig = H + np.where(flo, zla / sl, 0.0) + np.where(fhi, zua / su, 0.0)
            Sig = np.maximum(Sig, 1e-14 * H.max(axis=1, keepdims=True) + 1e-300)
            Si = 1.0 / Sig
            if not keep.all():
                Ba = Ba[keep]
            J = gram(Si, act)
            J = _regularize(J, np.diagonal(J, axis1=1, axis2=2).copy())
            # in increments of lambda, so that the right-hand side vanishes at the solution and the
            # regularisation and round-off of the C x C solve stay relative to the remaining error
            la = lam[act]
            rdt = grad - _vm(la, Ba)
            Jinv = _inverse(J)
            dl = _mv(Jinv, rpa + _mv(Ba, Si * rdt))
            dx = Si * (_vm(dl, Ba) - rdt)
            for _ in range(2):
                # iterative refinement: J is ill-conditioned once unknowns sit at their bounds
                # (Sigma^-1 -> 0), and B dx = B x - c must hold to round-off for feasibility
                dd = _mv(Jinv, rpa - _mv(Ba, dx))
                dl += dd
                dx += Si * _vm(dd, Ba)
            ln = la + dl
            dzl = np.where(flo, (mt - sl * zla - zla * dx) / sl, 0.0)
            dzu = np.where(fhi, (mt - su * zua + zua * dx) / su, 0.0)
            # longest step inside the box, then backtracking on the merit function
            with np.errstate(divide="ignore", invalid="ignore"):
                rx = np.concatenate([np.where(flo & (dx < 0), -sl / dx, np.inf),
                                     np.where(fhi & (dx > 0), su / dx, np.inf)], axis=1)
                rz = np.concatenate([np.where(dzl < 0, -zla / dzl, np.inf),
                                     np.where(dzu < 0, -zua / dzu, np.inf)], axis=1)
            alpha = np.minimum(1.0, 0.995 * rx.min(axis=1))
            alpha_z = np.minimum(1.0, 0.995 * rz.min(axis=1))
            nu = 2.0 * np.abs(ln).max(axis=1) + 1e-300
            r1 = np.abs(rpa).sum(axis=1)
            m0 = phi(xa, cofa, shfa, mut) + nu * r1
            slope = np.einsum("kn,kn->k", grad, dx) - nu * r1
            pending = np.ones(act.size, dtype=bool)
            for _ in range(60):
                idx = np.flatnonzero(pending)
                if idx.size == 0:
                    break
                a = alpha[idx]
                xt = xa[idx] + a[:, None] * dx[idx]
                mtr = phi(xt, cofa[idx], shfa[idx], mut[idx]) + nu[idx] * (1 - a) * r1[idx]
                good = np.isfinite(mtr) & (mtr <= m0[idx] + 1e-4 * a * np.minimum(slope[idx], 0.0)
                                           + 1e-13 * np.abs(m0[idx]))
                pending[idx[good]] = False
                alpha[idx[~good]] *= 0.5
            fin = np.isfinite(dx).all(axis=1) & np.isfinite(dl).all(axis=1) & np.isfinite(alpha)
            if not fin.all():  # a frame whose Newton system broke down (infeasible): give it up
                act, xa, rpa, zla, zua, dx, dl, ln, dzl, dzu, alpha, alpha_z, mt, mut = (
                    v[fin] for v in (act, xa, rpa, zla, zua, dx, dl, ln, dzl, dzu, alpha, alpha_z, mt, mut))
                if not act.size:
                    break
            a_ = alpha[:, None]
            xn = xa + a_ * dx
            x[act] = xn
            lam[act] = ln
            az = alpha_z[:, None]
            sln = np.where(flo, xn - lo_, 1.0)
            sun = np.where(fhi, hi_ - xn, 1.0)
            # keep z within a factor of the central value mu / s (as IPOPT does)
            zl[act] = np.where(flo, np.clip(zla + az * dzl, 1e-10 * mt / sln, 1e10 * mt / sln), 0.0)
            zu[act] = np.where(fhi, np.clip(zua + az * dzu, 1e-10 * mt / sun, 1e10 * mt / sun), 0.0)
            rp[act] = (1 - a_) * rpa
            full = alpha >= 1.0 - 1e-12
            if full.any():  # recompute the residual exactly once a full step restores feasibility
                k = act[full]
                rp[k] = cf[k] - _mv(Bf[k], x[k])
    return np.clip(x, lo, hi), lam, conv, it


def _active_set_polish(B, c, coef, shift, p, lo, hi, tol_abs, x, lam, max_iter=8, active_tol=1e-7, rounds=4):
    """Crossover from an interior point answer to the KKT point: fix the unknowns the interior
    point method left at a bound (within ``active_tol`` of the box width, with a multiplier of the
    right sign), take Newton steps on the others for ``min f s.t. B x = c`` (smooth there), move
    free unknowns that leave the box to their bound (and release bound ones whose multiplier has
    the wrong sign) for a few rounds, and keep a frame only when the result is KKT-exact: free
    unknowns inside the box, the bound multipliers ``z = f'(x) - B^T lambda`` of the right sign,
    stationarity and ``B x = c`` to round-off. This resolves the unknowns the cost barely
    determines (an activation of 0.05 weighs 1e-13 at p = 10), which an interior point method
    leaves wherever its tolerances stop it. Returns ``(x, lam, exact)``."""
    n, N = x.shape
    flo, fhi = np.isfinite(lo), np.isfinite(hi)
    width = np.where(flo & fhi, hi - lo, 1.0)
    g, _ = _power_derivatives(x, coef, shift, p)
    z = g - _vm(lam, B)
    at_lo = flo & (x - lo <= active_tol * width) & (z >= 0)
    at_hi = fhi & (hi - x <= active_tol * width) & (z <= 0)
    xa = np.where(at_lo, lo, np.where(at_hi, hi, x))
    la = np.array(lam, dtype=float, copy=True)
    exact = np.zeros(n, dtype=bool)
    todo = np.arange(n)
    with np.errstate(all="ignore"):
        for _ in range(rounds):
            Bt_, ct, cft, sht, lt, xt = _take(B, todo), c[todo], coef[todo], shift[todo], la[todo], xa[todo]
            free = ~(at_lo[todo] | at_hi[todo])
            gram = _Gram(Bt_)
            every = np.arange(todo.size)
            for _ in range(max_iter):
                g, H = _power_derivatives(xt, cft, sht, p)
                rp = ct - _mv(Bt_, xt)
                rd = np.where(free, g - _vm(lt, Bt_), 0.0)
                Si = np.where(free, 1.0 / np.maximum(H, 1e-300), 0.0)
                J = gram(Si, every)
                dl = _solve(_regularize(J, np.diagonal(J, axis1=1, axis2=2).copy()), rp + _mv(Bt_, Si * rd))
                dx = Si * (_vm(dl, Bt_) - rd)
                ok = np.isfinite(dx).all(axis=1) & np.isfinite(dl).all(axis=1)
                xt = np.where(ok[:, None], xt + dx, xt)
                lt = np.where(ok[:, None], lt + dl, lt)
            g, _ = _power_derivatives(xt, cft, sht, p)
            y = _vm(lt, Bt_)
            zt = g - y
            dscale = np.maximum(np.maximum(np.abs(g).max(axis=1), np.abs(y).max(axis=1)), 1e-300)[:, None]
            lo_t, hi_t = at_lo[todo], at_hi[todo]
            out_lo = free & flo & (xt < lo)
            out_hi = free & fhi & (xt > hi)
            wrong_lo = lo_t & (zt < -1e-12 * dscale)
            wrong_hi = hi_t & (zt > 1e-12 * dscale)
            ex = (np.isfinite(xt).all(axis=1) & (np.abs(ct - _mv(Bt_, xt)).max(axis=1) <= tol_abs[todo])
                  & (np.where(free, np.abs(zt), 0.0).max(axis=1) <= 1e-12 * dscale[:, 0])
                  & ~(out_lo | out_hi | wrong_lo | wrong_hi).any(axis=1))
            xa[todo], la[todo], exact[todo] = xt, lt, ex
            at_lo[todo] = (lo_t & ~wrong_lo) | out_lo
            at_hi[todo] = (hi_t & ~wrong_hi) | out_hi
            xa[todo] = np.where(at_lo[todo], lo, np.where(at_hi[todo], hi, np.clip(xt, lo, hi)))
            todo = todo[~ex]
            if not todo.size:
                break
    return np.where(exact[:, None], xa, x), np.where(exact[:, None], la, lam), exact


def _square_block(B, c, coef, shift, p, lo, hi, tol_abs):
    """A block with as many unknowns as rows (e.g. pelvis residual actuators that no muscle
    crosses): the equalities alone fix ``x``. Returns ``(x, lam, converged)``; frames whose unique
    solution leaves the bounds are not converged (infeasible)."""
    try:
        x = np.linalg.solve(B, c[..., None])[..., 0]
        xc = np.clip(x, lo, hi)
        g, _ = _power_derivatives(xc, coef, shift, p)
        lam = np.linalg.solve(np.swapaxes(B, 1, 2), g[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return None
    ok = np.isfinite(xc).all(axis=1) & (np.abs(c - _mv(B, xc)).max(axis=1) <= tol_abs)
    return np.where(ok[:, None], xc, 0.0), np.where(ok[:, None], lam, 0.0), ok


def solve_separable(B, c, coef, shift, p, lo, hi, *, lam0=None, tol=1e-10, max_iter=60, method="auto",
                    polish=True):
    """Solve ``min sum_i c_i |x_i + d_i|^p_i  s.t.  B x = c, lo <= x <= hi`` for all frames at once.

    The unknowns and rows first split into independent blocks of the union sparsity pattern of
    ``B`` (in OpenSim models the pelvis residual actuators form a block that no muscle enters):
    a square block is solved directly, unknowns in no row sit at their own minimum, and each other
    block goes to

    - ``p = 2`` everywhere: semismooth Newton on the dual with exact line search, frames taken
      coarse-to-fine in time so that each starts from its solved neighbours' multipliers (exact:
      the answer satisfies the KKT conditions to round-off on the final active set);
    - otherwise (or for ``p = 2`` frames that Newton did not finish): a primal-dual interior point
      method vectorised over frames, stopped at a relative duality gap of 1e-13.

    Parameters
    ----------
    B : ndarray, shape (F, C, N)
    c : ndarray, shape (F, C)
    coef, shift : ndarray, shape (F, N)
        ``coef > 0``.
    p : ndarray, shape (N,)
        Exponents, all > 1.
    lo, hi : ndarray, shape (N,)
        Bounds (may be infinite).
    lam0 : ndarray, shape (F, C), optional
        Starting multipliers for the p = 2 Newton iteration (warm start); default coarse-to-fine.
    tol : float
        Convergence when ``max|B x - c| <= tol * max(1, max|c|)`` per frame.
    method : {"auto", "newton", "ipm"}
        ``"auto"`` as above; ``"newton"`` leaves the frames that the p = 2 Newton iteration does not
        finish unconverged (for a caller with its own fallback, such as an active-set QP solver);
        ``"ipm"`` uses the interior point method for every block that is not square.

    Returns
    -------
    x : ndarray (F, N)
        Within the bounds exactly (clipped by construction).
    lam : ndarray (F, C)
        Equality multipliers (``f'(x) = B^T lambda`` on free unknowns).
    converged : ndarray of bool (F,)
    iterations : int
        The largest iteration count of any block.
    """
    B = np.asarray(B, dtype=float)
    c = np.asarray(c, dtype=float)
    F, C, N = B.shape
    p = np.broadcast_to(np.asarray(p, dtype=float), (N,))
    lo = np.broadcast_to(np.asarray(lo, dtype=float), (N,))
    hi = np.broadcast_to(np.asarray(hi, dtype=float), (N,))
    coef = np.broadcast_to(coef, (F, N))
    shift = np.broadcast_to(shift, (F, N))
    if method not in ("auto", "newton", "ipm"):
        raise SolverError(f"solve_separable: method must be 'auto', 'newton' or 'ipm', found {method!r}")
    tol_abs = tol * np.maximum(1.0, np.abs(c).max(axis=1)) if C else np.zeros(F)
    fixed = lo == hi
    if fixed.any():
        # unknowns with equal bounds are constants: move them to the right-hand side
        c = c - _mv(B[:, :, fixed], np.broadcast_to(lo[fixed], (F, int(fixed.sum()))))
        B = np.where(fixed, 0.0, B)
    x = np.empty((F, N))
    lam = np.zeros((F, C))
    conv = np.ones(F, dtype=bool)
    iters = 0
    blocks, lonely = _components(B)
    if lonely.size:  # each at the minimum of its own term (fixed unknowns at their bound)
        x[:, lonely] = np.clip(-shift[:, lonely], lo[lonely], hi[lonely])
    for rows, cols in blocks:
        if cols.size == 0:  # rows no unknown enters: 0 = c
            conv &= np.abs(c[:, rows]).max(axis=1) <= tol_abs
            continue
        whole = rows.size == C and cols.size == N
        Bb = B if whole else B[:, rows[:, None], cols[None, :]]
        cb = c if rows.size == C else c[:, rows]
        cof, shf, pb, lob, hib = coef[:, cols], shift[:, cols], p[cols], lo[cols], hi[cols]
        xb, lb = np.zeros((F, cols.size)), np.zeros((F, rows.size))
        okb = np.zeros(F, dtype=bool)
        if rows.size == cols.size:
            sq = _square_block(Bb, cb, cof, shf, pb, lob, hib, tol_abs)
            if sq is not None:
                xb, lb, okb = sq
        sq_ok = okb.copy()
        todo = np.flatnonzero(~okb)
        if todo.size:
            if (pb == 2).all() and method != "ipm":
                sub = todo if todo.size < F else slice(None)
                l0 = None if lam0 is None else np.asarray(lam0, dtype=float)[todo][:, rows]
                xq, lq, cq, it = _quadratic_block(Bb[sub], cb[sub], 2.0 * cof[sub], shf[sub], lob, hib,
                                                  tol_abs[todo], l0, max_iter)
                xb[todo], lb[todo], okb[todo] = xq, lq, cq
                iters = max(iters, it)
                todo = todo[~cq] if method == "auto" else todo[:0]
            if todo.size:
                xi, li, ci, it = _barrier_block(Bb, cb, cof, shf, pb, lob, hib, tol_abs, todo)
                xb[todo], lb[todo], okb[todo] = xi, li, ci
                iters = max(iters, it)
                todo = todo[~ci]
            if todo.size:
                # once more from the p = 2 answer (fast and exact): feasible, with a sensible active
                # set and multiplier scale, which keeps the interior point method well conditioned
                # where the default start let it pin unknowns to bounds too early
                x0, _, c0, _ = _quadratic_block(Bb[todo], cb[todo], 2.0 * cof[todo], shf[todo], lob, hib,
                                                tol_abs[todo], None, max_iter)
                x0[~c0] = np.nan
                if c0.any():
                    xi, li, ci, it = _barrier_block(Bb, cb, cof, shf, pb, lob, hib, tol_abs, todo, x_start=x0)
                    xb[todo[ci]], lb[todo[ci]], okb[todo[ci]] = xi[ci], li[ci], True
                    iters = max(iters, it)
        polished = ~sq_ok & okb  # the square block's answer is exact already
        if not (pb == 2).all() and polished.any() and polish:
            k = np.flatnonzero(polished)
            xb[k], lb[k], _ = _active_set_polish(_take(Bb, k), cb[k], cof[k], shf[k], pb, lob, hib, tol_abs[k],
                                                 xb[k], lb[k])
        x[:, cols], lam[:, rows] = xb, lb
        conv &= okb
    return x, lam, conv, iters




def _exact_step_1(y, s, w2, sh, lo, hi, dr):
    """:func:`_exact_step` for one frame (1-D arrays): the maximiser t > 0 of the dual along the
    direction, from the sorted breakpoints of the clipped unknowns (t = 1 without one in (0, 1])."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ta = (w2 * (lo + sh) - y) / s
        tb = (w2 * (hi + sh) - y) / s
    pos = s > 0
    t_in = np.where(pos, ta, tb)
    t_out = np.where(pos, tb, ta)
    bad = (s == 0) | np.isnan(t_in) | np.isnan(t_out)
    t_in[bad] = np.inf
    t_out[bad] = np.inf
    if not (((t_in > 0) & (t_in <= 1)) | ((t_out > 0) & (t_out <= 1))).any():
        return 1.0
    g = s * s / w2
    slope = -g[(t_in <= 0) & (t_out > 0)].sum()
    T = np.concatenate([t_in, t_out])
    dS = np.concatenate([-g, g])
    keep = (T > 0) & np.isfinite(T)
    T, dS = T[keep], dS[keep]
    o = np.argsort(T)
    T, dS = T[o], dS[o]
    starts = np.concatenate([[0.0], T])
    slopes = slope + np.concatenate([[0.0], np.cumsum(dS)])
    vals = dr + np.concatenate([[0.0], np.cumsum(slopes[:-1] * np.diff(starts))])  # phi' at interval starts
    ends = np.concatenate([vals[1:], [-np.inf]])
    j = int(np.argmax(ends <= 0))
    v, sl, t0 = vals[j], slopes[j], starts[j]
    tk = t0 + (max(v, 0.0) / -sl if sl < 0 else np.inf)
    return float(tk) if np.isfinite(tk) and tk > 0 else 1.0


def solve_quadratic_frame(B_k, c_k, coef_k, shift_k, lo, hi, *, lam0=None, tol=1e-10, max_iter=50):
    """One frame of ``min sum_i coef_i (x_i + shift_i)^2  s.t.  B x = c, lo <= x <= hi``.

    The same semismooth Newton method on the dual as the vectorised p = 2 path (exact line search,
    :func:`_exact_step_1`; the Newton matrix over the free unknowns only), for a single frame with little overhead: sequential modes (reachable
    bounds) solve frame after frame, each warm-started from the previous frame's multipliers
    ``lam0`` (C,), and then need 1-3 steps.

    Returns ``(x (N,), lam (C,), converged)``; ``x`` is within the bounds by construction.
    """
    B_k = np.asarray(B_k, float)
    C, N = B_k.shape
    w2 = 2.0 * np.asarray(coef_k, float)
    sh = np.asarray(shift_k, float)
    tol_abs = tol * max(1.0, float(np.abs(c_k).max())) if C else 0.0
    inv_w2 = 1.0 / w2
    rowfull = np.einsum("cn,n,cn->c", B_k, inv_w2, B_k)
    reg = np.where(rowfull > 0, 1e-12 * rowfull, 1.0)  # as _regularize

    def regular(J):
        J.flat[:: C + 1] += reg
        return J

    if lam0 is None or not np.all(np.isfinite(lam0)):
        J = regular((B_k / w2) @ B_k.T)
        try:
            lam = np.linalg.solve(J, c_k + B_k @ sh)
        except np.linalg.LinAlgError:
            return np.clip(-sh, lo, hi), np.zeros(C), False
    else:
        lam = np.array(lam0, float)
    y = lam @ B_k
    best_x, best_r, extra = None, np.inf, 0
    for _ in range(max_iter):
        xu = y / w2 - sh
        x = np.clip(xu, lo, hi)
        r = c_k - B_k @ x
        rmax = float(np.abs(r).max()) if C else 0.0
        if rmax < best_r:
            best_x, best_r = x, rmax
        if rmax <= tol_abs:
            extra += 1
            if rmax <= 1e-3 * tol_abs or extra > 3:  # once the active set is right, a step is exact
                break
        free = (xu > lo) & (xu < hi)
        Bf = B_k[:, free]
        J = regular((Bf * inv_w2[free]) @ Bf.T)
        try:
            d = np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            break
        s = d @ B_k
        t = _exact_step_1(y, s, w2, sh, lo, hi, float(d @ r))
        ln, yn = lam + t * d, y + t * s
        if not (np.all(np.isfinite(ln)) and np.abs(ln).max() < 1e150):
            break  # a runaway multiplier: an infeasible frame
        lam, y = ln, yn
    return best_x, lam, bool(best_r <= tol_abs)
