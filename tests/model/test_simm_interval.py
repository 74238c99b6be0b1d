"""The sorted-search interval lookup of SimmSpline against OpenSim's bisection, run as a
plain loop: the same interval for every argument, knots and their neighbours included."""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.model.functions import SimmSpline, _bisect_simm, _bisect_simm_loop


def _bisect_scalar(knots, x):
    """SimmSpline::calcValue's bisection for one argument, written as OpenSim writes it."""
    n = knots.size
    i, j = 0, n
    while True:
        k = (i + j) // 2
        hi = knots[k + 1] if k + 1 < n else np.inf
        if x < knots[k]:
            j = k
        elif x > hi:
            i = k
        else:
            return min(k, n - 2)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 8, 13, 21])
def test_interval_matches_bisection(n):
    rng = np.random.default_rng(n)
    knots = np.sort(rng.choice(np.linspace(-2.0, 3.0, 301), n, replace=False))
    x = np.concatenate([rng.uniform(knots[0], knots[-1], 400), knots, np.nextafter(knots, np.inf),
                        np.nextafter(knots, -np.inf)])
    x = np.clip(x, knots[0], knots[-1])
    fast = _bisect_simm(knots, x)
    loop = np.array([_bisect_scalar(knots, v) for v in x])
    assert np.array_equal(fast, loop)
    assert np.array_equal(_bisect_simm_loop(knots, x), loop)


def test_spline_values_at_knots_take_the_bisection_interval():
    # a spline whose one-sided derivatives at the knots differ in round-off: the value
    # and slope at each knot come from the interval the bisection picks
    x = np.array([0.0, 0.3, 0.35, 1.1, 1.2, 2.0, 2.5])
    f = SimmSpline(x, np.sin(3 * x))
    k = np.array([_bisect_scalar(x, v) for v in x])
    dx = x - x[k]
    b, c, d = f._b[k], f._c[k], f._d[k]
    assert np.array_equal(f(x, 1)[1:-1], (b + dx * (2.0 * c + 3.0 * dx * d))[1:-1])
