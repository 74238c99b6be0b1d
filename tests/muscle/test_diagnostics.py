"""Fibre diagnostics: region edges (seed 001), short fibres (seed 002), passive moments."""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.errors import DataError
from bonemech.muscle.curves import curves_for
from bonemech.muscle.diagnostics import REGIONS, fiber_diagnostics, operating_region, passive_moment
from tests.muscle._dynamics_fixtures import tiny_params


def test_region_edges():
    x = np.array([0.2, 0.7499, 0.75, 0.9499, 0.95, 1.0, 1.05, 1.0501, 1.6])
    np.testing.assert_array_equal(operating_region(x), [0, 0, 1, 1, 2, 2, 2, 3, 3])
    assert REGIONS[2] == "plateau"


def test_fiber_diagnostics_against_hand_computation():
    p = tiny_params(2, pennation_angle_at_optimal=np.zeros(2))
    lo = p.optimal_fiber_length
    norm = np.array([[0.2, 1.0], [0.8, 1.3], [1.0, 1.6]])
    l = p.tendon_slack_length + norm * lo  # rigid tendon, no pennation: l_M = l_MTU - l_s
    R = np.zeros((3, 2, 2))
    R[:, 0, 0], R[:, 1, 0], R[:, 1, 1] = 0.05, -0.03, 0.02
    d = fiber_diagnostics(p, l, R=R)
    np.testing.assert_allclose(d.norm_fiber_length, norm, rtol=1e-12)
    np.testing.assert_array_equal(d.too_short, norm < 0.25)
    fpe = curves_for(p).passive_force_length(norm) * p.max_isometric_force
    np.testing.assert_allclose(d.passive_force, fpe, rtol=1e-12, atol=1e-9)
    # Thelen's passive curve reaches F_max at 60% strain (seed 002)
    assert d.passive_force[2, 1] == pytest.approx(p.max_isometric_force[1], rel=1e-9)
    expect = np.stack([0.05 * fpe[:, 0] - 0.03 * fpe[:, 1], 0.02 * fpe[:, 1]], axis=1)
    np.testing.assert_allclose(d.passive_moment, expect, rtol=1e-12, atol=1e-9)
    assert d.region_fractions()["descending"][1] == pytest.approx(2 / 3)


def test_passive_moment_shape_error():
    with pytest.raises(DataError, match=r"found R \(3, 2, 4\) and passive_force \(3, 5\)"):
        passive_moment(np.zeros((3, 2, 4)), np.zeros((3, 5)))
