"""Inverse muscle dynamics: tendon force -> fibre length -> activation -> excitation.

Shapes: ``tendon_force`` and ``l_mtu`` (n_frames, n_muscles) in N and m, ``time``
(n_frames,) in s. Munih & Kralj (1996, seed 004) computed the neural excitation u
of their bending-optimal forces this way ("inverse muscular activation dynamics").

Each step inverts exactly the discretisation that
:func:`bonemech.muscle.contraction.integrate_contraction` integrates:

1. tendon length from the tendon curve's inverse, ``l_T = l_s f_T^-1(F / F_max)``;
   fibre length from the fixed-height pennation geometry,
   ``l_M = sqrt(h^2 + (l_MTU - l_T)^2)``;
2. fibre velocity by the same backward difference as the forward scheme;
3. activation from ``F = F_max (a f_L f_V(v, a) + f_PE) cos(alpha)`` (bisection in a,
   because Thelen's f_V depends on a);
4. excitation u[k] on [t_k, t_{k+1}) from a[k] -> a[k+1] by inverting the exact
   activation step (bisection in u; a[k+1] increases monotonically with u).

So a forward simulation with a known excitation, inverted, returns that excitation
to the root-finding tolerance (about 1e-8), not only to O(dt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonemech.muscle.activation import activation_step, check_frames_muscles, time_constants
from bonemech.muscle.contraction import check_lengths, get_curves, validate
from bonemech.muscle.pennation import along_tendon_length, fiber_length_from_along_tendon, parallelogram_height

_BISECT = 60


def fiber_length_from_tendon_force(params, curves, l_mtu, tendon_force) -> np.ndarray:
    """Fibre length (m) carrying ``tendon_force`` (N) at musculotendon length ``l_mtu`` (m).

    A zero (or negative) force leaves the tendon at its slack length.
    """
    F0 = np.asarray(params.max_isometric_force, float)
    ls = np.asarray(params.tendon_slack_length, float)
    h = parallelogram_height(params)
    lt = ls * curves.tendon_force_length_inverse(np.maximum(tendon_force, 0.0) / F0)
    x = np.maximum(l_mtu - lt, 0.0)
    return fiber_length_from_along_tendon(x, h)


def activation_from_force(params, curves, fiber_length, fiber_velocity, force) -> tuple[np.ndarray, np.ndarray]:
    """Activation giving fibre force along the tendon ``force`` (N), by bisection.

    Returns (activation clipped to [0, 1], feasible) where ``feasible`` is False
    when the force is below the passive force or above the a = 1 force.
    """
    lo = np.asarray(params.optimal_fiber_length, float)
    F0 = np.asarray(params.max_isometric_force, float)
    h = parallelogram_height(params)
    lm = np.maximum(fiber_length, h * (1 + 1e-12))
    cos_a = along_tendon_length(lm, h) / lm
    ln = lm / lo
    fl = curves.active_force_length(ln)
    fpe = curves.passive_force_length(ln)
    vn = fiber_velocity / (np.asarray(params.max_contraction_velocity, float) * lo)
    target = force / (F0 * cos_a) - fpe  # = a f_L f_V(v, a)
    g = lambda a: a * fl * curves.force_velocity(vn, 0, a) - target
    a_lo, a_hi = np.zeros_like(target), np.ones_like(target)
    g_lo, g_hi = g(a_lo), g(a_hi)
    feasible = (g_lo <= 1e-9) & (g_hi >= -1e-9)
    for _ in range(_BISECT):
        mid = 0.5 * (a_lo + a_hi)
        up = g(mid) < 0
        a_lo = np.where(up, mid, a_lo)
        a_hi = np.where(up, a_hi, mid)
    a = 0.5 * (a_lo + a_hi)
    a = np.where(g_hi < 0, 1.0, np.where(g_lo > 0, 0.0, a))
    return a, feasible


def excitation_from_activation(a0, a1, dt, tau_act, tau_deact, form="thelen", a_min=0.0):
    """Constant excitation u in [0, 1] that takes activation a0 to a1 in dt (s).

    Inverts :func:`bonemech.muscle.activation.activation_step` by bisection.
    Returns (u, feasible): ``feasible`` is False where a1 is outside what u = 0
    or u = 1 can reach (u is then clipped to 0 or 1).
    """
    a0, a1 = np.broadcast_arrays(np.asarray(a0, float), np.asarray(a1, float))
    step = lambda u: activation_step(a0, u, dt, tau_act, tau_deact, form, a_min)
    r_lo, r_hi = step(np.zeros_like(a0)), step(np.ones_like(a0))
    tol = 1e-9
    feasible = (a1 >= r_lo - tol) & (a1 <= r_hi + tol)
    u_lo, u_hi = np.zeros_like(a0), np.ones_like(a0)
    for _ in range(_BISECT):
        mid = 0.5 * (u_lo + u_hi)
        up = step(mid) < a1
        u_lo = np.where(up, mid, u_lo)
        u_hi = np.where(up, u_hi, mid)
    return 0.5 * (u_lo + u_hi), feasible


@dataclass
class InverseResult:
    """Output of :func:`inverse_muscle_dynamics`; arrays (n_frames, n_muscles).

    ``excitation[k]`` acts on [t_k, t_{k+1}); its last row repeats the one
    before (the last interval has no end). ``feasible`` is False where the
    force needs an activation outside [0, 1] or an excitation outside [0, 1].
    """

    fiber_length: np.ndarray  # m
    fiber_velocity: np.ndarray  # m/s
    activation: np.ndarray
    excitation: np.ndarray
    feasible: np.ndarray


def inverse_muscle_dynamics(
    params,
    l_mtu,
    time,
    tendon_force,
    *,
    curves=None,
    fiber_velocity0=None,
    tau_act=None,
    tau_deact=None,
    activation_form: str = "thelen",
) -> InverseResult:
    """Fibre length, activation and excitation behind a tendon-force trajectory.

    Parameters
    ----------
    params : MuscleParameters
    l_mtu : (n_frames, n_muscles), m
    time : (n_frames,), s
    tendon_force : (n_frames, n_muscles), N
    curves : CurveSet, optional
    fiber_velocity0 : (n_muscles,), m/s, optional
        Fibre velocity at frame 0 (default 0: the forward scheme starts from
        isometric equilibrium).
    tau_act, tau_deact, activation_form : as in :mod:`bonemech.muscle.activation`
    """
    validate(params)
    curves = get_curves(params, curves)
    l, _, t = check_lengths(params, l_mtu, None, time)
    F = np.asarray(tendon_force, float)
    check_frames_muscles("tendon_force", F, l.shape[0], params.n_muscles)
    ta, td = time_constants(params, tau_act, tau_deact)
    lm = fiber_length_from_tendon_force(params, curves, l, F)
    v = np.zeros_like(lm)
    v[1:] = np.diff(lm, axis=0) / np.diff(t)[:, None]
    if fiber_velocity0 is not None:
        v[0] = fiber_velocity0
    a, ok_a = activation_from_force(params, curves, lm, v, F)
    a_min = np.asarray(params.minimum_activation, float)
    u = np.empty_like(a)
    ok_u = np.ones_like(ok_a)
    # all steps at once: each u[k] depends only on a[k] and a[k+1]
    u[:-1], ok_u[:-1] = excitation_from_activation(
        np.maximum(a[:-1], a_min), a[1:], np.diff(t)[:, None], ta, td, activation_form, a_min
    )
    u[-1] = u[-2] if len(u) > 1 else np.nan
    return InverseResult(lm, v, a, u, ok_a & ok_u)
