"""Contraction dynamics: backward Euler vs an explicit Radau solution, rigid tendon, stiff tendons."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bonemech.errors import DataError
from bonemech.muscle.activation import integrate_activation
from bonemech.muscle.contraction import (
    equilibrium_fiber_length,
    fiber_forces,
    integrate_contraction,
    rigid_tendon_fiber_kinematics,
)
from bonemech.muscle.curves import curves_for
from tests.muscle._dynamics_fixtures import tiny_params


def _traj(p, t):
    return (p.tendon_slack_length + p.optimal_fiber_length)[None, :] + 0.02 * np.sin(2 * np.pi * t)[:, None]


def test_backward_euler_matches_radau_on_the_explicit_ode():
    p = tiny_params(2)
    c = curves_for(p)
    t = np.arange(0.0, 0.5, 0.01)  # 100 Hz
    u = np.where(t < 0.2, 1.0, 0.3)[:, None] * np.ones((1, 2))
    res = integrate_contraction(p, _traj(p, t), t, u)
    a = integrate_activation(p, u, t)
    F0, lo, ls = p.max_isometric_force, p.optimal_fiber_length, p.tendon_slack_length
    h = lo * np.sin(p.pennation_angle_at_optimal)
    l_of = lambda tt: (ls + lo) + 0.02 * np.sin(2 * np.pi * tt)

    def rhs(tt, lm):
        k = min(np.searchsorted(t, tt, side="right") - 1, t.size - 2)
        # activation between frames from the same exact step as the integrator uses
        from bonemech.muscle.activation import activation_step
        ak = activation_step(a[k], u[k], tt - t[k], p.activation_time_constant, p.deactivation_time_constant)
        x = np.sqrt(lm * lm - h * h)
        ft = c.tendon_force_length((l_of(tt) - x) / ls)
        fv = (ft / (x / lm) - c.passive_force_length(lm / lo)) / (ak * c.active_force_length(lm / lo))
        return c.force_velocity_inverse(fv, ak) * p.max_contraction_velocity * lo

    ref = solve_ivp(rhs, [0, t[-1]], res.fiber_length[0], method="Radau", t_eval=t, rtol=1e-9, atol=1e-12, max_step=0.002)
    ft_ref = fiber_forces(p, c, ref.y.T, a, None, _traj(p, t)).tendon_force
    err = np.abs(res.tendon_force - ft_ref) / F0
    # first order: the error peaks during the fast activation rise (measured 0.114 F_max)
    # and again, smaller, after the excitation step at 0.2 s (measured 0.024 F_max)
    assert err.max() < 0.15 and err[-10:].max() < 0.005
    # substeps reduce it (10 substeps: peak about 5x smaller)
    res10 = integrate_contraction(p, _traj(p, t), t, u, substeps=10)
    err10 = np.abs(res10.tendon_force - ft_ref) / F0
    assert err10.max() < 0.03 and err10.max() < 0.25 * err.max()  # measured 0.024


def test_stiff_tendon_is_stable_and_tends_to_rigid():
    t = np.arange(0.0, 0.4, 0.01)
    base = tiny_params(2)
    stiff = tiny_params(2, curve_parameters=tuple(dict(d, FmaxTendonStrain=1e-4) for d in base.curve_parameters))
    l = _traj(base, t)
    u = np.full((t.size, 2), 0.8)
    el = integrate_contraction(stiff, l, t, u, a0=np.full(2, 0.8))
    rg = integrate_contraction(stiff, l, t, u, a0=np.full(2, 0.8), rigid_tendon=True)
    assert np.all(np.isfinite(el.tendon_force))
    lm_rigid, _, _ = rigid_tendon_fiber_kinematics(stiff, l)
    # the only difference is the tendon stretch, at most strain(F) * l_s with F <= 1.5 F_max
    np.testing.assert_allclose(el.fiber_length, lm_rigid, atol=1e-4 * 1.5 * stiff.tendon_slack_length.max())
    # rigid-tendon forces use the analytic v_MTU-free backward difference; compare mid-trajectory
    np.testing.assert_allclose(el.tendon_force[5:], rg.tendon_force[5:], rtol=0.03)


def test_isometric_start_is_equilibrium_and_stays_there():
    p = tiny_params(3)
    t = np.arange(0.0, 0.2, 0.01)
    l = np.tile(_traj(p, t)[:1], (t.size, 1))
    a0 = np.array([0.2, 0.5, 0.9])
    u = np.tile(a0, (t.size, 1))
    res = integrate_contraction(p, l, t, u, a0=a0, activation_form="constant")
    lm_eq = equilibrium_fiber_length(p, None, l[:1], a0)
    np.testing.assert_allclose(res.fiber_length, np.tile(lm_eq, (t.size, 1)), atol=1e-10)


def test_contraction_shape_errors():
    p = tiny_params(2)
    with pytest.raises(DataError, match=r"excitation must have shape \(n_frames, n_muscles\) = \(3, 2\); found shape \(3, 5\)"):
        integrate_contraction(p, np.full((3, 2), 0.3), np.arange(3.0), np.zeros((3, 5)))
    with pytest.raises(DataError, match="time must be finite and strictly increasing"):
        integrate_contraction(p, np.full((3, 2), 0.3), np.array([0.0, 0.0, 1.0]), 0.5)


# ------------------------------------------------- fast paths of the integrator
@pytest.mark.parametrize("family", ["thelen2003", "millard2012", "degroote2016"])
def test_fused_curve_kernels_equal_the_public_curves(family):
    """The integrator's internal value-and-derivative kernels reproduce CurveSet's methods."""
    p = tiny_params(4)
    c = curves_for(p, family)
    ((idx, impl),) = c._kernels()
    assert idx is None
    rng = np.random.default_rng(3)
    ln, lt = rng.uniform(0.2, 2.0, (60, 4)), rng.uniform(0.95, 1.1, (60, 4))
    v, a = rng.uniform(-1.5, 1.5, (60, 4)), rng.uniform(0.0, 1.0, (60, 4))
    v[0], lt[1], ln[2] = 0.0, 1.0, 1.0  # the kinks
    v[3] = -(0.25 + 0.75 * a[3])  # Thelen's shortening limit
    for kernel, x, public in ((impl._fl_fd, ln, c.active_force_length), (impl._fpe_fd, ln, c.passive_force_length),
                              (impl._ft_fd, lt, c.tendon_force_length)):
        f, df = kernel(x)
        np.testing.assert_allclose(f, public(x), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(df, public(x, 1), rtol=1e-13, atol=1e-15)
    f, df = impl._fv_fd(v, impl._fv_prep(a))
    np.testing.assert_allclose(f, c.force_velocity(v, 0, a), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(df, c.force_velocity(v, 1, a), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("family", [None, ["thelen2003", "millard2012", "degroote2016"]])
def test_integration_equals_a_brentq_backward_euler_reference(family):
    """Each backward-Euler step solved independently by scipy's brentq on the public curves:
    the vectorised Newton (predictor, per-family kernels, stopping at 1e-9 F_max plus a last
    Newton step) agrees to 1e-9 F_max, for one family and for mixed families."""
    from scipy.optimize import brentq

    p = tiny_params(3)
    c = curves_for(p, family)
    t = np.arange(0.0, 0.25, 0.005)
    l = _traj(p, t)
    u = np.where(t < 0.1, 1.0, 0.1)[:, None] * np.ones((1, 3))
    res = integrate_contraction(p, l, t, u, curves=c)
    F0, lo, ls = p.max_isometric_force, p.optimal_fiber_length, p.tendon_slack_length
    h = lo * np.sin(p.pennation_angle_at_optimal)
    vmax_lo = p.max_contraction_velocity * lo
    lm = res.fiber_length[0].copy()
    ref = np.empty_like(res.fiber_length)
    ref[0] = lm
    one = lambda f, x, i: f(np.where(np.arange(3) == i, x, 1.0))[i]  # one muscle of a CurveSet call

    for k in range(1, t.size):
        dt, a = t[k] - t[k - 1], res.activation[k]
        for i in range(3):
            def r(x):
                xx = np.sqrt(x * x - h[i] ** 2)
                fv = c.force_velocity(np.where(np.arange(3) == i, (x - lm[i]) / (dt * vmax_lo[i]), 0.0), 0, a)[i]
                fm = a[i] * one(c.active_force_length, x / lo[i], i) * fv + one(c.passive_force_length, x / lo[i], i)
                return one(c.tendon_force_length, (l[k, i] - xx) / ls[i], i) - fm * xx / x
            hi = np.sqrt(h[i] ** 2 + (l[k, i] - ls[i]) ** 2) * (1 + 1e-12)
            lm[i] = brentq(r, h[i] * (1 + 1e-9), hi, xtol=1e-15, rtol=1e-15)
        ref[k] = lm
    ft_ref = fiber_forces(p, c, ref, res.activation, None, l).tendon_force
    assert np.max(np.abs(res.tendon_force - ft_ref) / F0) < 1e-9  # measured ~1e-13
    np.testing.assert_allclose(res.fiber_length, ref, rtol=0, atol=1e-11)
