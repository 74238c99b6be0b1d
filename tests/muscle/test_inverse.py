"""Inverse muscle dynamics: a forward simulation with a known excitation, inverted."""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.errors import DataError
from bonemech.muscle.activation import activation_step
from bonemech.muscle.contraction import integrate_contraction
from bonemech.muscle.inverse import excitation_from_activation, inverse_muscle_dynamics
from tests.muscle._dynamics_fixtures import tiny_params


@pytest.mark.parametrize("form", ["thelen", "constant"])
def test_inverse_of_forward_returns_its_excitation(form):
    p = tiny_params(4)
    t = np.arange(0.0, 0.6, 0.005)
    l = (p.tendon_slack_length + p.optimal_fiber_length)[None, :] + 0.015 * np.sin(2 * np.pi * 1.5 * t)[:, None]
    rng = np.random.default_rng(7)
    u = np.repeat(rng.uniform(0.0, 1.0, (t.size // 8 + 1, 4)), 8, axis=0)[: t.size]
    fwd = integrate_contraction(p, l, t, u, activation_form=form)
    inv = inverse_muscle_dynamics(p, l, t, fwd.tendon_force, activation_form=form)
    # the inversion undoes the discretisation exactly, so only root-finding error remains
    np.testing.assert_allclose(inv.fiber_length, fwd.fiber_length, atol=1e-9)
    np.testing.assert_allclose(inv.activation, fwd.activation, atol=1e-7)
    np.testing.assert_allclose(inv.excitation[:-1], u[:-1], atol=1e-5)
    assert inv.feasible.all()


def test_unreachable_activation_flagged():
    u, ok = excitation_from_activation(0.1, 0.99, 0.001, 0.01, 0.04)
    assert not ok and u == pytest.approx(1.0, abs=1e-12)
    a1 = activation_step(0.1, 0.37, 0.01, 0.01, 0.04)
    u, ok = excitation_from_activation(0.1, a1, 0.01, 0.01, 0.04)
    assert ok and u == pytest.approx(0.37, abs=1e-12)


def test_inverse_shape_error():
    p = tiny_params(2)
    with pytest.raises(DataError, match=r"tendon_force must have shape \(n_frames, n_muscles\) = \(3, 2\); found shape \(3, 4\)"):
        inverse_muscle_dynamics(p, np.ones((3, 2)) * 0.3, np.arange(3.0), np.ones((3, 4)))
