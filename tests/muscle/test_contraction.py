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
