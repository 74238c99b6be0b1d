"""The bending-moment criterion and the range of bending that coordination allows.

Bending terms (Munih & Kralj 1996, eq. 2): the net bending moments of the
chosen bones at their stations, ``M_n = A F + b``, stacked over bones, stations
and the two bending components (3D; one component, ``bending_y``, for a
sagittal 2D model), for the QP layer's ``bending`` cost (least squares of M_n
under joint equilibrium and force bounds, their eqs. 3-4).

Shapes: F frames, T terms (= n_bones x n_stations x n_components), M muscles.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from bonemech.bones.definition import Bone
from bonemech.bones.section_loads import (COMPONENTS, build_context, frame_rows, section_load_matrix, stations_array,
                                          trial_frames)
from bonemech.errors import DataError
from bonemech.model.model import Model

BENDING_COMPONENTS = {"3d": ("bending_x", "bending_y"), "sagittal": ("bending_y",), "frontal": ("bending_x",)}


@dataclass(frozen=True)
class BendingTerms:
    """``A`` (F, T, M) N m per N, ``b`` (F, T) N m, and what each term is."""

    A: np.ndarray
    b: np.ndarray
    bone: tuple[str, ...]
    station: np.ndarray
    component: tuple[str, ...]


def bending_terms(
    model: Model,
    q: np.ndarray | None = None,
    qdot: np.ndarray | None = None,
    qddot: np.ndarray | None = None,
    time: np.ndarray | None = None,
    bones: Sequence[Bone] | None = None,
    *,
    stations: int | Sequence[float] = 21,
    plane: str = "3d",
    external_loads=None,
    chunk: int = 200,
) -> BendingTerms:
    """Bending-moment terms of ``bones`` in their linear form, frames in chunks (memory).

    Called as ``bending_terms(model, q, qdot, qddot, time, bones, ...)`` or
    ``bending_terms(trial, bones, ...)`` with a :class:`~bonemech.mechanics.trial.Trial`, whose
    frames, external loads (unless ``external_loads`` is given) and kinematics are used.
    """
    from bonemech.mechanics.trial import Trial

    if isinstance(model, Trial):
        if qdot is not None or qddot is not None or time is not None:
            raise DataError("bending_terms(trial, bones): a Trial carries its frames; give only the bones")
        bones = q if bones is None else bones
        q = None
    model, q, qdot, qddot, time, external_loads, kin, bm = trial_frames(model, q, qdot, qddot, time, external_loads)
    if bones is None:
        raise DataError("bending_terms: expected the bones (Bone definitions, bonemech.bones.definition)")
    if plane not in BENDING_COMPONENTS:
        raise DataError(f"bending plane must be one of {', '.join(BENDING_COMPONENTS)}, found {plane!r}")
    comps = BENDING_COMPONENTS[plane]
    ci = [COMPONENTS.index(c) for c in comps]
    s = stations_array(stations)
    F = np.asarray(q).shape[0]
    nT = len(bones) * s.size * len(ci)
    A = np.empty((F, nT, model.n_muscles))
    b = np.empty((F, nT))
    for lo in range(0, F, chunk):
        hi = min(F, lo + chunk)
        reuse = {} if kin is None else {"kinematics": frame_rows(kin, lo, hi), "body_motion": frame_rows(bm, lo, hi)}
        ctx = build_context(model, q[lo:hi], qdot[lo:hi], qddot[lo:hi], np.asarray(time)[lo:hi],
                            external_loads=external_loads, **reuse)
        parts_A, parts_b = [], []
        for bone in bones:
            Ab, bb = section_load_matrix(ctx, bone, s)  # (f, S, 6, M), (f, S, 6)
            parts_A.append(Ab[:, :, ci, :].reshape(hi - lo, -1, model.n_muscles))
            parts_b.append(bb[:, :, ci].reshape(hi - lo, -1))
        A[lo:hi] = np.concatenate(parts_A, axis=1)
        b[lo:hi] = np.concatenate(parts_b, axis=1)
    labels_bone = tuple(bn.name for bn in bones for _ in s for _ in ci)
    labels_station = np.array([x for _ in bones for x in s for _ in ci])
    labels_comp = tuple(c for _ in bones for _ in s for c in comps)
    return BendingTerms(A, b, labels_bone, labels_station, labels_comp)


@dataclass(frozen=True)
class BendingRange:
    """Smallest and largest value (N m) of one section-load component that any
    feasible muscle pattern can produce, at each requested frame."""

    time: np.ndarray
    minimum: np.ndarray
    maximum: np.ndarray
    status: np.ndarray


def bending_range(problem, A_row: np.ndarray, b_row: np.ndarray) -> BendingRange:
    """Two linear programs per frame: min and max of ``A_row F + b_row`` subject to
    joint equilibrium and the force/control bounds of ``problem``
    (a :class:`~bonemech.qp.problem.StaticOptimizationProblem`).

    ``A_row`` (F, M) N m per N, ``b_row`` (F,) N m. Frames whose equilibrium has
    no solution within the bounds get NaN and status ``infeasible``.
    """
    from scipy.optimize import linprog

    F, M = problem.n_frames, problem.n_muscles
    A_row = np.asarray(A_row, float)
    b_row = np.asarray(b_row, float)
    if A_row.shape != (F, M) or b_row.shape != (F,):
        raise DataError(f"bending_range: expected A_row ({F}, {M}) and b_row ({F},), found {A_row.shape}, {b_row.shape}")
    lo, hi = problem.lower, problem.upper
    Beq, ceq = problem.equality(np.arange(F))
    mn = np.full(F, np.nan)
    mx = np.full(F, np.nan)
    st = np.empty(F, dtype=object)
    N = Beq.shape[2]
    for k in range(F):  # one small LP per frame and direction: HiGHS is fast enough
        # value = A_row (passive + a * capacity) + b: linear in the activations only
        c = np.zeros(N)
        c[:M] = A_row[k] * problem.capacity[k]
        off = float(A_row[k] @ problem.passive[k] + b_row[k])
        bounds = list(zip(np.broadcast_to(lo, (F, N))[k] if np.ndim(lo) > 1 else lo,
                          np.broadcast_to(hi, (F, N))[k] if np.ndim(hi) > 1 else hi))
        bounds = [(None if not np.isfinite(l) else float(l), None if not np.isfinite(h) else float(h)) for l, h in bounds]
        r1 = linprog(c, A_eq=Beq[k], b_eq=ceq[k], bounds=bounds, method="highs")
        r2 = linprog(-c, A_eq=Beq[k], b_eq=ceq[k], bounds=bounds, method="highs")
        if r1.status == 0 and r2.status == 0:
            mn[k], mx[k], st[k] = r1.fun + off, -r2.fun + off, "optimal"
        else:
            st[k] = "infeasible" if 2 in (r1.status, r2.status) else f"failed: {r1.message or r2.message}"
    return BendingRange(np.asarray(problem.time), mn, mx, st.astype(str))
