"""Limb-collapse study, the exact threshold: the largest load factor with an equilibrium within
the bounds, by one linear program in (activations, controls, k), and the limiting muscles from
its dual values (conventions: :mod:`bonemech.studies.collapse`).
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np

from bonemech.errors import BonemechError
from bonemech.studies.collapse_setup import CollapseSetup, collapse_setup

__all__ = ["LPThreshold", "collapse_threshold_lp"]

_K_CAP = 1000.0  # the LP looks for a threshold below this many body weights


# ------------------------------------------------------------------------ the LP
@dataclass(frozen=True)
class LPThreshold:
    """The exact collapse threshold of a setup.

    ``factor`` k* (body weights; NaN when even k = ``lower`` is infeasible, ``inf`` when no
    threshold lies below the search cap), ``lower`` the smallest feasible k (>= 0),
    ``force`` k* BW in N, ``activations`` (M,) and ``controls`` (A,) at k*, ``limiting``
    muscle names ranked by ``sensitivity`` (dk*/dF_max of each, in BW per N, from the
    dual value of the upper activation bound), ``saturated`` muscles at their upper bound at
    k*, ``limiting_groups`` their groups (most sensitive first), ``seconds`` solve time.
    """

    factor: float
    lower: float
    force: float
    activations: np.ndarray
    controls: np.ndarray
    limiting: tuple[str, ...]
    sensitivity: tuple[float, ...]
    saturated: tuple[str, ...]
    limiting_groups: tuple[str, ...]
    status: str
    seconds: float


def _lp(setup: CollapseSetup, maximise: bool = True):
    from scipy.optimize import linprog

    M, A = setup.moment_arms.shape[0], len(setup.actuator_names)
    # equality: R^T (passive + a cap) + S^T (f e) - k tau_1 = 0
    Bm = setup.moment_arms.T * setup.capacity[None, :]
    Ba = setup.S.T * setup.optimal_force[None, :] if A else np.zeros((len(setup.unlocked), 0))
    Aeq = np.hstack([Bm, Ba, -setup.tau_1[:, None]])
    beq = -setup.moment_arms.T @ setup.passive
    lo = np.r_[setup.min_activation, setup.min_control, 0.0]
    hi = np.r_[setup.max_activation, setup.max_control, _K_CAP]
    Aub = bub = None
    tol = setup.residual_tolerance
    if A and tol is not None:
        if isinstance(tol, str):  # |f e| <= h k
            h = setup.hicks_limits(1.0)
            rows = np.zeros((2 * A, M + A + 1))
            for r in range(A):
                rows[2 * r, M + r], rows[2 * r, -1] = setup.optimal_force[r], -h[r]
                rows[2 * r + 1, M + r], rows[2 * r + 1, -1] = -setup.optimal_force[r], -h[r]
            Aub, bub = rows, np.zeros(2 * A)
        else:
            lim = tol / setup.optimal_force
            lo[M:M + A] = np.maximum(lo[M:M + A], -lim)
            hi[M:M + A] = np.minimum(hi[M:M + A], lim)
    # scale the rows so HiGHS sees numbers near 1
    s = np.maximum(np.abs(Aeq).max(axis=1), 1e-12)
    c = np.zeros(M + A + 1)
    c[-1] = -1.0 if maximise else 1.0
    res = linprog(c, A_ub=Aub, b_ub=bub, A_eq=Aeq / s[:, None], b_eq=beq / s,
                  bounds=np.column_stack([lo, np.where(np.isfinite(hi), hi, None)]), method="highs")
    return res, M, A


def collapse_threshold_lp(setup_or_model, pose=None, **kwargs) -> LPThreshold:
    """Largest load factor k with an equilibrium within the bounds (one linear program).

    Call with a :class:`CollapseSetup`, or with ``(model, pose, **collapse_setup options)``.
    """
    setup = setup_or_model if isinstance(setup_or_model, CollapseSetup) else collapse_setup(
        setup_or_model, pose, **kwargs)
    t0 = _time.perf_counter()
    res, M, A = _lp(setup, True)
    if res.status == 2:  # infeasible at every k >= 0
        return LPThreshold(np.nan, np.nan, np.nan, np.full(M, np.nan), np.full(A, np.nan), (), (), (), (),
                           "infeasible at every load", _time.perf_counter() - t0)
    if res.status != 0:
        raise BonemechError(f"collapse threshold LP failed: {res.message}")
    lo_res, _, _ = _lp(setup, False)
    kmin = float(lo_res.x[-1]) if lo_res.status == 0 else 0.0
    x = res.x
    k = float(x[-1])
    a = x[:M]
    if k >= _K_CAP * (1 - 1e-9):
        return LPThreshold(np.inf, kmin, np.inf, a, x[M:M + A], (), (), (), (),
                           f"no threshold below {_K_CAP:g} BW", _time.perf_counter() - t0)
    # dual of the upper bounds: d(-k)/d(a_max_j); a muscle's F_max scales its capacity,
    # so dk/dF_max_j = -marginal_j * a_max_j / F_max_j (per N of maximal isometric force)
    marg = np.asarray(res.upper.marginals[:M], dtype=float)
    sens = -marg / np.maximum(setup.max_isometric_force, 1e-12)
    order = [j for j in np.argsort(-sens) if sens[j] > 1e-12 * max(1.0, np.abs(sens).max())]
    sat = tuple(setup.muscle_names[j] for j in np.flatnonzero(setup.active & (a >= setup.max_activation - 1e-7)))
    status = "optimal" if k > 1e-9 else "no positive load is sustainable"
    groups = []
    for j in order:
        g = setup.groups[j]
        if g not in groups:
            groups.append(g)
    return LPThreshold(
        factor=k, lower=kmin, force=k * setup.body_weight, activations=a, controls=x[M:M + A],
        limiting=tuple(setup.muscle_names[j] for j in order), sensitivity=tuple(float(sens[j]) for j in order),
        saturated=sat, limiting_groups=tuple(groups), status=status, seconds=_time.perf_counter() - t0)


