"""Contraction dynamics of a Hill-type muscle with an elastic (or rigid) tendon.

Shapes: musculotendon length ``l_mtu`` (n_frames, n_muscles) in m, lengthening
speed ``v_mtu`` (n_frames, n_muscles) in m/s, ``time`` (n_frames,) in s,
excitation and activation (n_frames, n_muscles). Forces in N, along the tendon.

Model (Zajac 1989; OpenSim's Thelen2003Muscle and Millard2012EquilibriumMuscle):
the tendon force ``F_T = F_max f_T(l_T / l_s)`` equals the fibre force along the
tendon ``F_max (a f_L(l_M / l_o) f_V(v_M / (v_max l_o)) + f_PE(l_M / l_o)) cos(alpha)``,
with the fixed-height pennation model ``l_M sin(alpha) = l_o sin(alpha_o)`` and
``l_MTU = l_T + l_M cos(alpha)`` (OpenSim's MuscleFixedWidthPennationModel).
For Thelen2003Muscle the force-velocity curve is activation dependent (Thelen
2003, eq. 6 scales the velocity by 0.25 + 0.75 a); the activation is passed to
``curves.force_velocity`` for that.

State: the fibre length. Integrating it by backward Euler makes each step one
scalar equation per muscle, ``F_T(l_M) = F_M(l_M, (l_M - l_M_prev) / dt) cos(alpha)``,
that uses only the forward curves: no inversion of the force-velocity curve,
which is singular at a = 0 or f_L = 0 -- exactly where Munih & Kralj's u = 0
bound lives -- and it stays stable however stiff the tendon (the step is
L-stable; a stiff tendon only makes the equation steeper). Tendon force as the
state (De Groote et al. 2016, explicit form) needs that inversion. Each step is
solved by a vectorised, bracketed Newton iteration over all muscles, started
from the quadratic extrapolation of the previous steps' fibre lengths and
stopped when every force residual is below 1e-9 F_max (then one more Newton
step, so the typical error is ~1e-13 F_max). The curves are evaluated through
per-family value-and-derivative kernels (``CurveSet._kernels``), and all work
that does not depend on the fibre state (brackets, activation-dependent
force-velocity constants, 1/dt) is done for all frames before the time loop:
about 3 residual evaluations a step on a gait-like 1 kHz trajectory
(benchmarks/bench_muscle_integration.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonemech.errors import DataError, SolverError
from bonemech.muscle.pennation import along_tendon_length, fiber_length_from_along_tendon, parallelogram_height
from bonemech.muscle.activation import (
    activation_step,
    check_frames_muscles,
    check_time,
    time_constants,
)

_NEWTON_MAXITER = 60


# ------------------------------------------------------------------ plumbing
def get_curves(params, curves=None):
    """The curve set to use: ``curves`` or the default family of ``params``."""
    if curves is not None:
        return curves
    from bonemech.muscle.curves import curves_for

    return curves_for(params)


def validate(params) -> None:
    """ModelError naming the muscle for nonsense Hill parameters
    (:func:`bonemech.muscle.pennation.validate_muscle_parameters`)."""
    from bonemech.muscle.pennation import validate_muscle_parameters

    validate_muscle_parameters(params)


def check_lengths(params, l_mtu, v_mtu=None, time=None):
    """Validate shapes; return float arrays (l_mtu, v_mtu or None, time or None)."""
    from bonemech.errors import expect_type
    from bonemech.model.muscle_parameters import MuscleParameters

    expect_type("params", params, MuscleParameters, "MuscleParameters (model.muscle_parameters)")
    try:
        l = np.asarray(l_mtu, dtype=float)
        if v_mtu is not None:
            np.asarray(v_mtu, dtype=float)
    except (TypeError, ValueError):
        raise DataError("l_mtu, v_mtu: expected numeric arrays (n_frames, n_muscles) in m and m/s") from None
    check_frames_muscles("l_mtu", l, None, params.n_muscles)
    v = None
    if v_mtu is not None:
        v = np.asarray(v_mtu, dtype=float)
        if v.shape != l.shape:
            raise DataError(
                f"v_mtu must have the shape of l_mtu {l.shape} (n_frames, n_muscles); found shape {v.shape}"
            )
    t = None if time is None else check_time(time, l.shape[0])
    if not np.all(np.isfinite(l)):
        raise DataError("l_mtu has non-finite values; musculotendon lengths must be finite (m)")
    return l, v, t


# --------------------------------------------------------------- muscle forces
@dataclass
class FiberForces:
    """Forces of a fibre state, all (n_frames, n_muscles), N along the tendon unless said."""

    fiber_length: np.ndarray  # m
    cos_pennation: np.ndarray
    tendon_force: np.ndarray
    active_along_tendon: np.ndarray  # a f_L f_V F_max cos(alpha)
    passive_along_tendon: np.ndarray  # f_PE F_max cos(alpha)
    capacity_along_tendon: np.ndarray  # f_L f_V F_max cos(alpha) (a = 1)


def rigid_tendon_fiber_kinematics(params, l_mtu, v_mtu=None):
    """Fibre length (m), cos(alpha) and fibre velocity (m/s) with a rigid tendon.

    ``l_M cos(alpha) = l_MTU - l_s`` with constant panel height h = l_o sin(alpha_o),
    so ``l_M = sqrt(h^2 + (l_MTU - l_s)^2)`` and ``v_M = v_MTU cos(alpha)``
    (OpenSim MuscleFixedWidthPennationModel::calcFiberLength / calcFiberVelocity
    with zero tendon velocity). Returns (l_M, cos_alpha, v_M or None).
    """
    h = parallelogram_height(params)
    x = l_mtu - np.asarray(params.tendon_slack_length, float)
    lm = fiber_length_from_along_tendon(x, h)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_a = np.where(lm > 0, x / lm, 1.0)
    v = None if v_mtu is None else v_mtu * cos_a
    return lm, cos_a, v


def passive_force_along_tendon(params, curves, lm) -> np.ndarray:
    """``F_max f_PE(l_M / l_o) cos(alpha)`` (N), as :func:`fiber_forces` computes it, alone."""
    h = parallelogram_height(params)
    lm = np.maximum(lm, h * (1 + 1e-12))
    cos_a = along_tendon_length(lm, h) / lm
    F0 = np.asarray(params.max_isometric_force, float)
    return F0 * curves.passive_force_length(lm / np.asarray(params.optimal_fiber_length, float)) * cos_a


def fiber_forces(params, curves, lm, activation, v_fiber=None, l_mtu=None) -> FiberForces:
    """Fibre and tendon forces for a given fibre length and velocity (all vectorised)."""
    lo = np.asarray(params.optimal_fiber_length, float)
    F0 = np.asarray(params.max_isometric_force, float)
    h = parallelogram_height(params)
    lm = np.maximum(lm, h * (1 + 1e-12))
    cos_a = along_tendon_length(lm, h) / lm
    ln = lm / lo
    fl = curves.active_force_length(ln)
    if v_fiber is None:
        fv = np.ones_like(ln)
    else:
        vn = v_fiber / (np.asarray(params.max_contraction_velocity, float) * lo)
        fv = curves.force_velocity(vn, 0, activation)
    fpe = curves.passive_force_length(ln)
    cap = F0 * fl * fv * cos_a
    if l_mtu is None:
        ft = np.full_like(lm, np.nan)
    else:
        lt = l_mtu - lm * cos_a
        ft = F0 * curves.tendon_force_length(lt / np.asarray(params.tendon_slack_length, float))
    return FiberForces(lm, cos_a, ft, activation * cap, F0 * fpe * cos_a, cap)


# ----------------------------------------------------------- the core solver
# Stopping rule of the Newton iteration: |F_T - F_M cos(alpha)| <= _RESIDUAL_TOL * F_max,
# after which one more Newton step is taken from the last evaluated point (quadratic
# convergence makes its error ~(residual)^2; where a curve has a kink the step is kept
# only inside the bracket, so the error stays <= ~2 * _RESIDUAL_TOL * F_max).
_RESIDUAL_TOL = 1e-9


class _PublicCurves:
    """Fused-kernel interface over any object with the public CurveSet methods
    (used when ``curves`` is not a :class:`bonemech.muscle.curves.CurveSet`)."""

    def __init__(self, curves):
        self.c = curves

    def _fl_fd(self, x):
        return self.c.active_force_length(x), self.c.active_force_length(x, 1)

    def _fpe_fd(self, x):
        return self.c.passive_force_length(x), self.c.passive_force_length(x, 1)

    def _ft_fd(self, lt):
        return self.c.tendon_force_length(lt), self.c.tendon_force_length(lt, 1)

    def _fv_prep(self, activation):
        return np.asarray(activation, float)[None]

    def _fv_fd(self, v, prep):
        return self.c.force_velocity(v, 0, prep[0]), self.c.force_velocity(v, 1, prep[0])


class _Residual:
    """Fibre-tendon equilibrium residual and its slope for a fixed set of muscles.

    Everything that does not change between Newton iterations or time steps is
    computed once here (parameter arrays, the per-family curve kernels of
    :meth:`bonemech.muscle.curves.CurveSet._kernels`); :meth:`__call__` evaluates

        r(l_M) = f_T(l_T / l_s) - (a f_L f_V + f_PE) cos(alpha)      (units of F_max)
        dr/dl_M = -f_T' / (l_s cos(alpha)) - dfm cos(alpha) - fm dcos(alpha)/dl_M

    with l_T = l_MTU - l_M cos(alpha) (so dl_T/dl_M = -1/cos(alpha)), on rows of
    shape (n_muscles,) or stacks (..., n_muscles).
    """

    def __init__(self, params, curves):
        self.lo = np.asarray(params.optimal_fiber_length, float)
        self.F0 = np.asarray(params.max_isometric_force, float)
        self.ls = np.asarray(params.tendon_slack_length, float)
        self.vmax_lo = np.asarray(params.max_contraction_velocity, float) * self.lo
        self.h = parallelogram_height(params)
        self.h2 = self.h * self.h
        self.inv_lo = 1.0 / self.lo
        self.inv_ls = 1.0 / self.ls
        groups = curves._kernels() if hasattr(curves, "_kernels") else [(None, _PublicCurves(curves))]
        self.groups = groups
        self.single = groups[0][1] if len(groups) == 1 and groups[0][0] is None else None

    def fv_prep(self, a):
        """Per-group activation data of the force-velocity kernels; a (..., n_muscles)."""
        if self.single is not None:
            return [self.single._fv_prep(a)]
        return [impl._fv_prep(a[..., idx]) for idx, impl in self.groups]

    def _curves(self, ln, tn, vn, preps):
        if self.single is not None:
            g = self.single
            fl, dfl = g._fl_fd(ln)
            fpe, dfpe = g._fpe_fd(ln)
            ft, dft = g._ft_fd(tn)
            fv, dfv = g._fv_fd(vn, preps[0]) if vn is not None else (None, None)
            return fl, dfl, fpe, dfpe, ft, dft, fv, dfv
        out = [np.empty(ln.shape) for _ in range(6 if vn is None else 8)]
        for (idx, g), prep in zip(self.groups, preps if preps is not None else [None] * len(self.groups)):
            vals = g._fl_fd(ln[..., idx]) + g._fpe_fd(ln[..., idx]) + g._ft_fd(tn[..., idx])
            if vn is not None:
                vals = vals + g._fv_fd(vn[..., idx], prep)
            for o, v in zip(out, vals):
                o[..., idx] = v
        return tuple(out) + ((None, None) if vn is None else ())

    def __call__(self, lm, tn0, a, preps=None, lm_prev=None, inv_dtv=None, fv_fixed=None):
        """(r, dr/dl_M): ``tn0`` = l_MTU / l_s; velocity from (lm - lm_prev) * inv_dtv
        (backward Euler, inv_dtv = 1 / (dt v_max l_o)) if ``lm_prev`` is given, else
        f_V = ``fv_fixed`` (held), else f_V = 1."""
        lm2 = lm * lm
        x = np.sqrt(np.maximum(lm2 - self.h2, 0.0))
        cos_a = x / lm
        ln = lm * self.inv_lo
        tn = tn0 - x * self.inv_ls
        vn = None if lm_prev is None else (lm - lm_prev) * inv_dtv
        fl, dfl, fpe, dfpe, ft, dft, fv, dfv = self._curves(ln, tn, vn, preps)
        afl = a * fl
        if vn is None:
            fv = 1.0 if fv_fixed is None else fv_fixed
            dfm = (a * dfl * fv + dfpe) * self.inv_lo
        else:
            dfm = (a * dfl * fv + dfpe) * self.inv_lo + afl * dfv * inv_dtv
        fm = afl * fv + fpe
        r = ft - fm * cos_a
        lm2 *= np.maximum(x, 1e-300)
        dcos = self.h2 / lm2  # d cos(alpha) / d l_M = h^2 / (l_M^2 x)
        dr = dft * self.inv_ls
        dr /= cos_a
        dr += dfm * cos_a
        dr += fm * dcos
        np.negative(dr, out=dr)
        return r, dr


def _bracket(res, l_mtu, shape):
    """Initial bracket [h, rigid-tendon length] of the fibre length (see _solve_fiber_length)."""
    lo, h = res.lo, res.h
    x = l_mtu - res.ls
    lm_hi = np.maximum(fiber_length_from_along_tendon(x, h), 1e-3 * lo) * (1 + 1e-12)
    lm_lo = np.broadcast_to(np.maximum(h * (1 + 1e-9), 1e-3 * lo), shape)
    return np.minimum(lm_lo, lm_hi * (1 - 1e-9)), lm_hi


def _newton(res, lm, lm_lo, lm_hi, args, names):
    """Bracketed Newton on ``res(lm, *args)``; lm, lm_lo, lm_hi are updated copies.

    The bracket shrinks with the sign of the residual (r > 0: fibre too short); a
    Newton step that leaves it, is not finite, or does not halve |r| (kinks of the
    curves) is replaced by bisection, for those muscles only. Converged muscles
    (|r| <= tol) are held; when all are, one last Newton step is taken (see
    ``_RESIDUAL_TOL``).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return _newton_loop(res, lm, lm_lo, lm_hi, args, names)


def _newton_loop(res, lm, lm_lo, lm_hi, args, names):
    tol = _RESIDUAL_TOL
    width_tol = 1e-13 * res.lo
    r_prev = None
    for _ in range(_NEWTON_MAXITER):
        r, dr = res(lm, *args)
        step = lm - r / dr
        pos = r > 0
        lm_lo = np.where(pos, lm, lm_lo)
        lm_hi = np.where(pos, lm_hi, lm)
        ar = np.abs(r)
        done = ar <= tol
        inside = (step > lm_lo) & (step < lm_hi)  # False for non-finite steps
        if done.all():
            return np.where(inside, step, lm)
        if np.all(done | (lm_hi - lm_lo <= width_tol)):
            return lm
        if r_prev is not None:
            inside &= ar <= 0.5 * r_prev
        r_prev = ar
        new = np.where(inside, step, 0.5 * (lm_lo + lm_hi))
        lm = np.where(done, lm, new)
    worst = np.unravel_index(np.argmax(np.abs(r)), r.shape)
    raise SolverError(
        f"fibre-tendon equilibrium did not converge for muscle {names[worst[-1]]!r} "
        f"(residual {r[worst] * res.F0[worst[-1]]:.3g} N after {_NEWTON_MAXITER} iterations); "
        "check its parameters and l_mtu"
    )


def _solve_fiber_length(params, curves, l_mtu, activation, lm_prev=None, dt=None, v_fixed=None, guess=None,
                        _res=None):
    """Solve F_T(l_M) = F_M(l_M, v) cos(alpha) for l_M, vectorised.

    Velocity: ``(l_M - lm_prev) / dt`` if ``lm_prev`` is given (backward Euler),
    else ``v_fixed`` (fixed during the solve), else 0 (f_V = 1, isometric).
    Bracketed Newton: the bracket [h, rigid-tendon length] always holds a root
    because the residual is >= 0 at the short end (cos(alpha) -> 0) and <= 0 at
    the long end (slack tendon); a Newton step leaving the bracket is replaced by
    bisection. Shapes broadcast over (..., n_muscles). Converged when the force
    residual is below ``_RESIDUAL_TOL`` F_max (then one more Newton step).
    """
    res = _Residual(params, curves) if _res is None else _res
    a = np.asarray(activation, float)
    shape = np.broadcast_shapes(np.shape(l_mtu), np.shape(a))
    l_mtu = np.broadcast_to(l_mtu, shape)
    a = np.broadcast_to(a, shape)
    lm_lo, lm_hi = _bracket(res, l_mtu, shape)
    lm = np.clip(np.broadcast_to(res.lo, shape) if guess is None else guess, lm_lo, lm_hi)
    tn0 = l_mtu * res.inv_ls
    if lm_prev is not None:
        args = (tn0, a, res.fv_prep(a), lm_prev, 1.0 / (dt * res.vmax_lo))
    elif v_fixed is not None:
        fv = np.empty(shape)
        for idx, g in res.groups:
            sl = Ellipsis if idx is None else (Ellipsis, idx)
            vi = np.broadcast_to(v_fixed / res.vmax_lo, shape)[sl]
            fv[sl] = g._fv_fd(vi, g._fv_prep(a[sl]))[0]
        args = (tn0, a, None, None, None, fv)
    else:
        args = (tn0, a)
    return _newton(res, lm, lm_lo, lm_hi, args, params.names)


# ---------------------------------------------------------------- public API
def equilibrium_fiber_length(params, curves, l_mtu, activation, v_mtu=None) -> np.ndarray:
    """Fibre length (n_frames, n_muscles), m, at fibre-tendon force equilibrium.

    Parameters
    ----------
    params : MuscleParameters
    curves : CurveSet or None (default family of ``params``)
    l_mtu : array_like (n_frames, n_muscles), m
    activation : array_like broadcastable to l_mtu
    v_mtu : array_like (n_frames, n_muscles), m/s, optional
        None: isometric equilibrium (f_V = 1). Given: the musculotendon speed is
        shared between fibre and tendon by their stiffnesses, ``v_M cos(alpha) =
        K_T / (K_T + K_M) v_MTU``, and f_V is evaluated at that fibre speed -- the
        heuristic of OpenSim's ``Thelen2003Muscle::initMuscleState`` (which then
        writes v_M = cos(alpha) * (fibre speed along the tendon), as done here).
    """
    validate(params)
    curves = get_curves(params, curves)
    l, v, _ = check_lengths(params, l_mtu, v_mtu)
    lm = _solve_fiber_length(params, curves, l, activation)
    if v is None:
        return lm
    # fixed point on the stiffness-shared fibre speed; OpenSim starts from v_MTU cos(alpha)
    _, cos_a, vf = rigid_tendon_fiber_kinematics(params, l, v)
    for _ in range(50):
        vf = _shared_fiber_speed(params, curves, l, lm, activation, v, vf)
        lm_new = _solve_fiber_length(params, curves, l, activation, v_fixed=vf, guess=lm)
        if np.max(np.abs(lm_new - lm) / params.optimal_fiber_length) < 1e-10:
            lm = lm_new
            break
        lm = lm_new
    return lm


def _shared_fiber_speed(params, curves, l_mtu, lm, activation, v_mtu, v_prev):
    """OpenSim's stiffness-sharing estimate of the fibre speed (m/s)."""
    lo = np.asarray(params.optimal_fiber_length, float)
    F0 = np.asarray(params.max_isometric_force, float)
    ls = np.asarray(params.tendon_slack_length, float)
    h = parallelogram_height(params)
    a = np.asarray(activation, float)
    x = along_tendon_length(lm, h)
    cos_a = x / lm
    ln = lm / lo
    # fibre stiffness along the tendon (OpenSim calcDFmDlce, calcDFmATDlce * cos(alpha)),
    # at the current fibre speed's f_V
    vmax_lo = np.asarray(params.max_contraction_velocity, float) * lo
    fv = curves.force_velocity(v_prev / vmax_lo, 0, a)
    fm = a * curves.active_force_length(ln) * fv + curves.passive_force_length(ln)
    dfm = F0 * (a * fv * curves.active_force_length(ln, 1) + curves.passive_force_length(ln, 1)) / lo
    dcos = h * h / (lm ** 3 * np.maximum(np.sqrt(np.maximum(1 - h * h / (lm * lm), 0)), 1e-300))
    km_at = (dfm * cos_a + F0 * fm * dcos) * cos_a
    kt = F0 * curves.tendon_force_length((l_mtu - x) / ls, 1) / ls
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(km_at + kt > 0, kt / (km_at + kt), 1.0)
    return cos_a * share * v_mtu


@dataclass
class ContractionResult:
    """Trajectory of :func:`integrate_contraction`; arrays (n_frames, n_muscles)."""

    time: np.ndarray  # (n_frames,), s
    excitation: np.ndarray
    activation: np.ndarray
    fiber_length: np.ndarray  # m
    fiber_velocity: np.ndarray  # m/s (backward difference; 0 at frame 0)
    tendon_force: np.ndarray  # N
    passive_force: np.ndarray  # N along the tendon, f_PE F_max cos(alpha)


def integrate_contraction(
    params,
    l_mtu,
    time,
    excitation,
    *,
    curves=None,
    v_mtu=None,
    a0=None,
    fiber_length0=None,
    rigid_tendon: bool = False,
    tau_act=None,
    tau_deact=None,
    activation_form: str = "thelen",
    substeps: int = 1,
) -> ContractionResult:
    """Integrate activation and contraction dynamics along a given l_MTU(t).

    Parameters
    ----------
    params : MuscleParameters
    l_mtu : (n_frames, n_muscles), m
    time : (n_frames,), s
    excitation : (n_frames, n_muscles) or (n_muscles,) or scalar
        Zero-order hold: u[k] acts on [t_k, t_{k+1}).
    curves : CurveSet, optional
    v_mtu : (n_frames, n_muscles), m/s, optional
        Only used with ``rigid_tendon`` (else the fibre speed follows from the
        integrated fibre length); default a backward difference of l_mtu.
    a0 : (n_muscles,), optional; default the minimum activation
    fiber_length0 : (n_muscles,), m, optional; default isometric equilibrium at a0
    rigid_tendon : bool
        Fibre length from geometry (l_T = l_s), force from the Hill relations.
    tau_act, tau_deact : overrides of the activation time constants (s)
    activation_form : {"thelen", "constant"}, see :mod:`bonemech.muscle.activation`
    substeps : int
        Backward-Euler steps per frame interval (l_MTU interpolated linearly).

    Returns
    -------
    ContractionResult

    Notes
    -----
    Activation is integrated exactly per step; the fibre length by backward
    Euler with the activation at the end of the step (first order in dt). The
    error is largest when activation jumps: for u stepping 0 -> 1 with
    tau_act = 10 ms, 100 Hz frames give up to ~11% of F_max during the rise
    (vs. Radau), falling below 0.5% once the activation settles; ``substeps=10`` brings the peak
    to 2.4% (tests/muscle/test_contraction.py).
    """
    validate(params)
    curves = get_curves(params, curves)
    l, v, t = check_lengths(params, l_mtu, v_mtu, time)
    n_f, n_m = l.shape
    u = np.broadcast_to(np.asarray(excitation, float), (n_f, n_m)) if np.ndim(excitation) < 2 else np.asarray(excitation, float)
    check_frames_muscles("excitation", u, n_f, n_m)
    ta, td = time_constants(params, tau_act, tau_deact)
    a_min = np.asarray(params.minimum_activation, float)
    a = np.empty((n_f, n_m))
    a[0] = a_min if a0 is None else np.broadcast_to(np.asarray(a0, float), (n_m,))
    dts = np.diff(t)
    if int(substeps) < 1:
        raise DataError(f"substeps must be an integer >= 1; found {substeps!r}")
    ns = int(substeps)
    for k in range(n_f - 1):
        a[k + 1] = activation_step(a[k], u[k], dts[k], ta, td, activation_form, a_min)

    if rigid_tendon:
        lm, _, vf = rigid_tendon_fiber_kinematics(params, l, v if v is not None else _backward_diff(l, t))
        ff = fiber_forces(params, curves, lm, a, vf)
        return ContractionResult(t, u, a, lm, vf, ff.active_along_tendon + ff.passive_along_tendon,
                                 ff.passive_along_tendon)

    res = _Residual(params, curves)
    lm0 = (
        _solve_fiber_length(params, curves, l[0], a[0], _res=res)
        if fiber_length0 is None
        else np.broadcast_to(np.asarray(fiber_length0, float), (n_m,))
    )
    if ns == 1:
        lf, af, dtf = l, a, dts
    else:  # the substep grid: l_MTU linear in each interval, activation stepped exactly
        frac = np.arange(1, ns + 1) / ns
        lf = np.empty(((n_f - 1) * ns + 1, n_m))
        af = np.empty_like(lf)
        lf[0], af[0] = l[0], a[0]
        ak = a[:-1]
        for j in range(ns):
            ak = activation_step(ak, u[:-1], (dts / ns)[:, None], ta, td, activation_form, a_min)
            lf[1 + j::ns] = l[:-1] + (l[1:] - l[:-1]) * frac[j]
            af[1 + j::ns] = ak
        dtf = np.repeat(dts / ns, ns)
    lm = _integrate_fiber_length(res, lf, af, dtf, lm0, params.names)[::ns]
    vf = _backward_diff(lm, t)
    ff = fiber_forces(params, curves, lm, a, None, l)
    return ContractionResult(t, u, a, lm, vf, ff.tendon_force, ff.passive_along_tendon)


def _integrate_fiber_length(res, l, a, dts, lm0, names):
    """Backward-Euler fibre lengths (n_steps, n_muscles) along l (n_steps, n_muscles)
    with activation a (n_steps, n_muscles) at the end of each step, steps dts (n_steps - 1,).

    Everything that does not depend on the fibre state is computed for all steps
    before the (sequential) time loop: brackets, l_MTU / l_s, 1 / (dt v_max l_o) and
    the activation data of the force-velocity curves. Each step starts from the
    quadratic extrapolation of the last three solutions (error O(dt^3) times the third
    derivative of l_M), clipped to the bracket.
    """
    n_s, n_m = l.shape
    lm_lo, lm_hi = _bracket(res, l, l.shape)
    tn0 = l * res.inv_ls
    inv_dtv = 1.0 / (dts[:, None] * res.vmax_lo)
    preps = res.fv_prep(a)
    lm = np.empty((n_s, n_m))
    lm[0] = lm0
    for k in range(n_s - 1):  # sequential in time
        if k >= 2:
            guess = lm[k] - lm[k - 1]
            guess *= 3.0
            guess += lm[k - 2]
        elif k >= 1:
            guess = 2.0 * lm[k] - lm[k - 1]
        else:
            guess = lm[0]
        lo_b, hi_b = lm_lo[k + 1], lm_hi[k + 1]
        guess = np.minimum(np.maximum(guess, lo_b), hi_b)
        lm[k + 1] = _newton(res, guess, lo_b, hi_b,
                            (tn0[k + 1], a[k + 1], [p[:, k + 1] for p in preps], lm[k], inv_dtv[k]), names)
    return lm


def _backward_diff(x, t):
    d = np.zeros_like(x)
    d[1:] = np.diff(x, axis=0) / np.diff(t)[:, None]
    return d
