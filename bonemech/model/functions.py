"""OpenSim ``Function`` types as immutable, vectorised evaluators.

OpenSim drives joint transforms (``TransformAxis``), moving path points and
coupler constraints with one-argument functions. Each class here evaluates the
value and the first and second derivative exactly as OpenSim 4.6 does,
including its behaviour at and beyond the end knots, for any array of
arguments::

    f = SimmSpline([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 1.0])
    f(q)            # value, same shape as q
    f(q, deriv=1)   # df/dq
    f(q, deriv=2)   # d2f/dq2

Shapes: ``x`` may have any shape ``S`` (a scalar gives a 0-d array); the
result has shape ``S``. Units are those of the model: the argument is a
coordinate value (rad or m), the result a rotation (rad), a translation (m) or
a coupled coordinate value.

:func:`function_from_xml` builds a function from an ``.osim`` element of either
the OpenSim 4.x layout (``<SimmSpline name="function">``) or the 3.x layout
(``<function><SimmSpline>...</SimmSpline></function>``).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Callable

import numpy as np

from bonemech.errors import DataError, ModelError

__all__ = [
    "Function",
    "Constant",
    "LinearFunction",
    "PolynomialFunction",
    "SimmSpline",
    "NaturalCubicSpline",
    "GCVSpline",
    "PiecewiseLinearFunction",
    "PiecewiseConstantFunction",
    "StepFunction",
    "Sine",
    "MultiplierFunction",
    "function_from_xml",
    "SUPPORTED_TYPES",
]

# OpenSim/Common/SimmMacros.h: knot spacings are floored at TINY_NUMBER and an
# argument within ROUNDOFF_ERROR of an end knot counts as that knot.
_TINY_NUMBER = 1e-7
_ROUNDOFF_ERROR = 2e-13


def _fmt(a: np.ndarray, limit: int = 6) -> str:
    """Short text of a 1-d array for ``__repr__``."""
    vals = [f"{v:.6g}" for v in a[:limit]]
    if a.size > limit:
        vals.append("...")
    return "[" + ", ".join(vals) + "]"


def _frozen(a) -> np.ndarray:
    """Copy ``a`` into a read-only 1-d float array."""
    arr = np.array(a, dtype=float).reshape(-1)
    arr.setflags(write=False)
    return arr


class Function(ABC):
    """A one-argument OpenSim function ``y = f(x)``; immutable.

    Call it as ``f(x, deriv=0)`` with ``x`` of any shape; ``deriv`` is 0 for
    the value, 1 or 2 for the first or second derivative.
    """

    __slots__ = ()

    def __call__(self, x: np.ndarray | float, deriv: int = 0) -> np.ndarray:
        """Evaluate elementwise.

        Parameters
        ----------
        x : array_like, shape S
            Arguments (the coordinate value, in the model's units).
        deriv : {0, 1, 2}
            0 gives f(x), 1 gives df/dx, 2 gives d2f/dx2.

        Returns
        -------
        numpy.ndarray, shape S
        """
        if deriv not in (0, 1, 2) or isinstance(deriv, bool):
            raise DataError(
                f"{type(self).__name__}: argument deriv must be 0, 1 or 2, found {deriv!r}"
            )
        try:
            xa = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise DataError(
                f"{type(self).__name__}: argument x must be numbers (array_like of float), "
                f"found {type(x).__name__}"
            ) from None
        return self._eval(xa, int(deriv))

    @abstractmethod
    def _eval(self, x: np.ndarray, deriv: int) -> np.ndarray:
        """Evaluate on a float array (``deriv`` already checked)."""

    @property
    def is_constant(self) -> bool:
        """True only for :class:`Constant`."""
        return False

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __delattr__(self, name):
        raise AttributeError(f"{type(self).__name__} is immutable")

    def _set(self, **kw) -> None:
        for k, v in kw.items():
            object.__setattr__(self, k, v)


# ---------------------------------------------------------------------------
# Closed-form functions
# ---------------------------------------------------------------------------


class Constant(Function):
    """``f(x) = value`` (OpenSim/Common/Constant.h); derivatives are zero."""

    __slots__ = ("value",)

    def __init__(self, value: float):
        self._set(value=float(value))

    def _eval(self, x, deriv):
        return np.full(x.shape, self.value if deriv == 0 else 0.0)

    @property
    def is_constant(self) -> bool:
        return True

    def __repr__(self):
        return f"Constant({self.value!r})"


class LinearFunction(Function):
    """``f(x) = slope * x + intercept`` (OpenSim/Common/LinearFunction.h).

    OpenSim stores ``<coefficients>slope intercept</coefficients>``.
    """

    __slots__ = ("slope", "intercept")

    def __init__(self, slope: float = 1.0, intercept: float = 0.0):
        self._set(slope=float(slope), intercept=float(intercept))

    def _eval(self, x, deriv):
        if deriv == 0:
            return self.slope * x + self.intercept
        return np.full(x.shape, self.slope if deriv == 1 else 0.0)

    def __repr__(self):
        return f"LinearFunction(slope={self.slope!r}, intercept={self.intercept!r})"


class PolynomialFunction(Function):
    """``f(x) = c[0] x^(n-1) + ... + c[n-2] x + c[n-1]``.

    The order of ``coefficients`` is OpenSim's (OpenSim/Common/PolynomialFunction.h,
    which wraps SimTK::Function::Polynomial): highest power first.
    """

    __slots__ = ("coefficients",)

    def __init__(self, coefficients):
        c = _frozen(coefficients)
        if c.size == 0:
            raise ModelError("PolynomialFunction: coefficients must hold at least one number, found none")
        self._set(coefficients=c)

    def _eval(self, x, deriv):
        c = np.polyder(self.coefficients, deriv) if deriv else self.coefficients
        # Horner's scheme, elementwise over x.
        out = np.full(x.shape, c[0] if c.size else 0.0)
        for ci in c[1:]:
            out = out * x + ci
        return out

    def __repr__(self):
        return f"PolynomialFunction({_fmt(self.coefficients)})"


class Sine(Function):
    """``f(x) = amplitude * sin(omega * x + phase) + offset`` (OpenSim/Common/Sine.h)."""

    __slots__ = ("amplitude", "omega", "phase", "offset")

    def __init__(self, amplitude: float = 1.0, omega: float = 1.0, phase: float = 0.0,
                 offset: float = 0.0):
        self._set(amplitude=float(amplitude), omega=float(omega), phase=float(phase),
                  offset=float(offset))

    def _eval(self, x, deriv):
        arg = self.omega * x + self.phase
        if deriv == 0:
            return self.amplitude * np.sin(arg) + self.offset
        if deriv == 1:
            return self.amplitude * self.omega * np.cos(arg)
        return -self.amplitude * self.omega**2 * np.sin(arg)

    def __repr__(self):
        return (f"Sine(amplitude={self.amplitude!r}, omega={self.omega!r}, "
                f"phase={self.phase!r}, offset={self.offset!r})")


class StepFunction(Function):
    """Smooth step from ``start_value`` to ``end_value`` (OpenSim/Common/StepFunction.h).

    Evaluated as SimTK::Function::Step: with ``t = (x - start_time) /
    (end_time - start_time)`` clipped to [0, 1], ``f = y0 + (y1 - y0) s(t)``
    where ``s(t) = t^3 (10 - 15 t + 6 t^2)`` (C2-continuous quintic). Outside
    [start_time, end_time] the value is constant and the derivatives are zero.
    """

    __slots__ = ("start_time", "end_time", "start_value", "end_value")

    def __init__(self, start_time: float = 0.0, end_time: float = 1.0,
                 start_value: float = 0.0, end_value: float = 1.0):
        if not end_time > start_time:
            raise ModelError(
                f"StepFunction: end_time must be greater than start_time, found "
                f"start_time={start_time}, end_time={end_time}; swap or correct them"
            )
        self._set(start_time=float(start_time), end_time=float(end_time),
                  start_value=float(start_value), end_value=float(end_value))

    def _eval(self, x, deriv):
        h = self.end_time - self.start_time
        dy = self.end_value - self.start_value
        t = np.clip((x - self.start_time) / h, 0.0, 1.0)
        inside = (x > self.start_time) & (x < self.end_time)
        if deriv == 0:
            return self.start_value + dy * t**3 * (10.0 + t * (-15.0 + 6.0 * t))
        if deriv == 1:
            ds = 30.0 * t**2 * (1.0 - t) ** 2
            return np.where(inside, dy * ds / h, 0.0)
        d2s = 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t)
        return np.where(inside, dy * d2s / h**2, 0.0)

    def __repr__(self):
        return (f"StepFunction(start_time={self.start_time!r}, end_time={self.end_time!r}, "
                f"start_value={self.start_value!r}, end_value={self.end_value!r})")


class MultiplierFunction(Function):
    """``f(x) = scale * g(x)`` (OpenSim/Common/MultiplierFunction.cpp).

    OpenSim's model scaling wraps joint and path-point functions in these;
    they may nest.
    """

    __slots__ = ("function", "scale")

    def __init__(self, function: Function, scale: float = 1.0):
        if not isinstance(function, Function):
            raise ModelError(
                f"MultiplierFunction: function must be a bonemech Function, found "
                f"{type(function).__name__}"
            )
        self._set(function=function, scale=float(scale))

    def _eval(self, x, deriv):
        return self.scale * self.function._eval(x, deriv)

    def __repr__(self):
        return f"MultiplierFunction({self.function!r}, scale={self.scale!r})"


# ---------------------------------------------------------------------------
# Knot-based functions
# ---------------------------------------------------------------------------


def _check_knots(cls: str, x, y, min_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate knot arrays; raise ModelError naming the problem and the fix."""
    try:
        xa = np.array(x, dtype=float).reshape(-1)
        ya = np.array(y, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ModelError(f"{cls}: x and y must be numbers") from None
    if xa.size != ya.size:
        raise ModelError(
            f"{cls}: x and y must have the same length, found {xa.size} x values and "
            f"{ya.size} y values; give one y per x"
        )
    if xa.size < min_points:
        raise ModelError(
            f"{cls}: needs at least {min_points} points, found {xa.size}"
        )
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise ModelError(f"{cls}: x and y must be finite, found nan or inf")
    if xa.size > 1 and np.any(np.diff(xa) <= 0.0):
        i = int(np.argmax(np.diff(xa) <= 0.0))
        raise ModelError(
            f"{cls}: x must be strictly increasing, found x[{i}]={xa[i]:.17g} >= "
            f"x[{i + 1}]={xa[i + 1]:.17g}; sort the points and remove duplicates"
        )
    xa.setflags(write=False)
    ya.setflags(write=False)
    return xa, ya


def _bisect_simm(knots: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Interval index k with knots[k] <= x <= knots[k+1], as SimmSpline finds it.

    Strictly between two knots the interval is unique and a sorted search finds it;
    only an argument equal to an interior knot, where OpenSim's bisection may stop on
    either side, goes through that bisection (:func:`_bisect_simm_loop`). ``x`` must
    lie in [knots[0], knots[-1]].
    """
    n = knots.size
    k = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, n - 2)
    tie = (x == knots[k]) & (k > 0)
    if tie.any():
        k[tie] = _bisect_simm_loop(knots, x[tie])
    return k


def _bisect_simm_loop(knots: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Interval index k with knots[k] <= x <= knots[k+1], by SimmSpline's bisection.

    OpenSim's SimmSpline::calcValue bisects with ``k = (i + j) // 2`` from
    ``i = 0, j = n`` and stops at the first interval that contains ``x``
    (closed on both ends). At an interior knot that may be the interval on
    either side; repeating the same bisection picks the same one, so values
    at knots match OpenSim bit for bit. ``x`` must lie in [knots[0], knots[-1]].
    """
    n = knots.size
    # Pad so that knots[k + 1] exists for k = n - 1 (never selected for
    # in-range x, but evaluated by the vectorised comparison).
    kp = np.append(knots, np.inf)
    lo = np.zeros(x.shape, dtype=np.intp)
    hi = np.full(x.shape, n, dtype=np.intp)
    k = (lo + hi) // 2
    todo = np.ones(x.shape, dtype=bool)
    for _ in range(2 * n.bit_length() + 4):
        k = np.where(todo, (lo + hi) // 2, k)
        below = x < kp[k]
        above = ~below & (x > kp[k + 1])
        hi = np.where(todo & below, k, hi)
        lo = np.where(todo & above, k, lo)
        todo &= below | above
        if not todo.any():
            break
    return np.minimum(k, n - 2)


class _SimmCubic(Function):
    """Shared evaluation of OpenSim's SIMM-style cubic splines.

    Holds per-knot coefficients b, c, d so that on [x_k, x_k+1]
    ``f = y_k + b_k dx + c_k dx^2 + d_k dx^3`` with ``dx = x - x_k``. Beyond
    the end knots the spline continues as the tangent line at that knot (zero
    second derivative); within ROUNDOFF_ERROR of an end knot the knot's own
    value and derivatives are returned.
    """

    __slots__ = ("x", "y", "_b", "_c", "_d")

    def __init__(self, x, y):
        xa, ya = _check_knots(type(self).__name__, x, y, 2)
        b, c, d = _simm_coefficients(xa, ya)
        for a in (b, c, d):
            a.setflags(write=False)
        self._set(x=xa, y=ya, _b=b, _c=c, _d=d)

    def _eval(self, x, deriv):
        xk, yk, b, c, d = self.x, self.y, self._b, self._c, self._d
        n = xk.size
        xv = x.reshape(-1)
        # Interior: polynomial of the interval found by OpenSim's bisection.
        inside = (xv >= xk[0]) & (xv <= xk[-1])
        k = np.zeros(xv.shape, dtype=np.intp)
        if n >= 3:  # with 2 knots OpenSim always uses interval 0
            k[inside] = _bisect_simm(xk, xv[inside])
        dx = xv - xk[k]
        if deriv == 0:
            out = yk[k] + dx * (b[k] + dx * (c[k] + dx * d[k]))
        elif deriv == 1:
            out = b[k] + dx * (2.0 * c[k] + 3.0 * dx * d[k])
        else:
            out = 2.0 * c[k] + 6.0 * dx * d[k]
        # End knots (checked after the out-of-range test, as in OpenSim).
        at0 = np.abs(xv - xk[0]) <= _ROUNDOFF_ERROR
        at1 = ~at0 & (np.abs(xv - xk[-1]) <= _ROUNDOFF_ERROR)
        end = (yk[0], yk[-1]) if deriv == 0 else (b[0], b[-1]) if deriv == 1 else (2 * c[0], 2 * c[-1])
        out = np.where(at0, end[0], np.where(at1, end[1], out))
        # Tangent-line extrapolation.
        left, right = xv < xk[0], xv > xk[-1]
        if deriv == 0:
            lv, rv = yk[0] + (xv - xk[0]) * b[0], yk[-1] + (xv - xk[-1]) * b[-1]
        elif deriv == 1:
            lv, rv = b[0], b[-1]
        else:
            lv = rv = 0.0
        out = np.where(left, lv, np.where(right, rv, out))
        return out.reshape(x.shape)

    def __repr__(self):
        return f"{type(self).__name__}(x={_fmt(self.x)}, y={_fmt(self.y)})"


def _simm_coefficients(x: np.ndarray, y: np.ndarray):
    """Cubic-spline coefficients of OpenSim's SimmSpline::calcCoefficients.

    This is the Forsythe-Malcolm-Moler spline: an interpolating C2 cubic
    whose third derivative at each end equals the third divided difference
    of the four end points (for 3 points, the single parabola through
    them; for 2 points, the line). Solves the symmetric tridiagonal system for
    s_i = f''(x_i) / 6.

    Returns
    -------
    b, c, d : numpy.ndarray, shape (n,)
        Coefficients of dx, dx^2, dx^3 on each interval (index n-1 is the
        last knot: b = slope there, c = f''/2 there).
    """
    n = x.size
    h = np.maximum(_TINY_NUMBER, np.diff(x))
    if n == 2:
        s = (y[1] - y[0]) / h[0]
        return np.full(2, s), np.zeros(2), np.zeros(2)
    delta = np.diff(y) / h  # first divided differences, (n-1,)
    diag = np.empty(n)
    rhs = np.empty(n)
    diag[1:-1] = 2.0 * (h[:-1] + h[1:])
    rhs[1:-1] = delta[1:] - delta[:-1]
    diag[0], diag[-1] = -h[0], -h[-1]
    rhs[0] = rhs[-1] = 0.0
    if n > 3:
        # Ends: third derivative from divided differences of four points.
        dd2 = rhs[1:-1] / np.maximum(_TINY_NUMBER, x[2:] - x[:-2])  # (n-2,)
        rhs[0] = (dd2[1] - dd2[0]) * h[0] ** 2 / max(_TINY_NUMBER, x[3] - x[0])
        rhs[-1] = -(dd2[-1] - dd2[-2]) * h[-1] ** 2 / max(_TINY_NUMBER, x[-1] - x[-4])
    s = _solve_sym_tridiagonal(diag, h, rhs)
    b = np.empty(n)
    b[:-1] = delta - h * (s[1:] + 2.0 * s[:-1])
    b[-1] = delta[-1] + h[-1] * (s[-2] + 2.0 * s[-1])
    d = np.empty(n)
    d[:-1] = (s[1:] - s[:-1]) / h
    d[-1] = d[-2]
    return b, 3.0 * s, d


def _solve_sym_tridiagonal(diag: np.ndarray, off: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve a symmetric tridiagonal system by Gaussian elimination without pivoting.

    The same elimination order as OpenSim's spline code, so the rounding
    matches too. ``diag`` (n,), ``off`` (n-1,), ``rhs`` (n,).
    """
    n = diag.size
    bb = diag.copy()
    cc = rhs.copy()
    for i in range(1, n):
        t = off[i - 1] / bb[i - 1]
        bb[i] -= t * off[i - 1]
        cc[i] -= t * cc[i - 1]
    s = np.empty(n)
    s[-1] = cc[-1] / bb[-1]
    for i in range(n - 2, -1, -1):
        s[i] = (cc[i] - off[i] * s[i + 1]) / bb[i]
    return s


class PiecewiseLinearFunction(Function):
    """OpenSim's ``PiecewiseLinearFunction`` (OpenSim/Common/PiecewiseLinearFunction.cpp).

    Straight lines between the knots, continued beyond the end knots with the
    slope of the end segment. The first derivative at an interior knot is the
    slope of the segment OpenSim's bisection picks; the second derivative is 0.

    Parameters
    ----------
    x : array_like, shape (n,), n >= 2
        Strictly increasing knots.
    y : array_like, shape (n,)
        Values at the knots.
    """

    __slots__ = ("x", "y", "_b")

    def __init__(self, x, y):
        xa, ya = _check_knots(type(self).__name__, x, y, 2)
        b = np.diff(ya) / np.maximum(_TINY_NUMBER, np.diff(xa))
        b = np.append(b, b[-1])
        b.setflags(write=False)
        self._set(x=xa, y=ya, _b=b)

    def _eval(self, x, deriv):
        xk, yk, b = self.x, self.y, self._b
        if deriv == 2:
            return np.zeros(x.shape)
        xv = x.reshape(-1)
        inside = (xv >= xk[0]) & (xv <= xk[-1])
        k = np.zeros(xv.shape, dtype=np.intp)
        k[inside] = _bisect_simm(xk, xv[inside])
        # Outside the range k = 0 or n - 1 gives the end line (b[n-1] = b[n-2]).
        k[xv > xk[-1]] = xk.size - 1
        at0 = np.abs(xv - xk[0]) <= _ROUNDOFF_ERROR
        at1 = ~at0 & (np.abs(xv - xk[-1]) <= _ROUNDOFF_ERROR)
        k[at0 & inside] = 0
        k[at1 & inside] = xk.size - 1
        if deriv == 1:
            out = b[k]
        else:
            out = yk[k] + (xv - xk[k]) * b[k]
            out = np.where(at0 & inside, yk[0], np.where(at1 & inside, yk[-1], out))
        return out.reshape(x.shape)

    def __repr__(self):
        return f"PiecewiseLinearFunction(x={_fmt(self.x)}, y={_fmt(self.y)})"


class PiecewiseConstantFunction(Function):
    """OpenSim's ``PiecewiseConstantFunction`` (OpenSim/Common/PiecewiseConstantFunction.cpp).

    Between knots x_k and x_k+1 the value is y_k (held from the left knot);
    before the first knot it is y_0 and from the last knot on y_n-1. At an
    interior knot the value is that of the interval OpenSim's bisection picks.
    All derivatives are 0.

    Parameters
    ----------
    x : array_like, shape (n,), n >= 1
        Strictly increasing knots.
    y : array_like, shape (n,)
        Values.
    """

    __slots__ = ("x", "y")

    def __init__(self, x, y):
        xa, ya = _check_knots(type(self).__name__, x, y, 1)
        self._set(x=xa, y=ya)

    def _eval(self, x, deriv):
        if deriv:
            return np.zeros(x.shape)
        xk, yk = self.x, self.y
        xv = x.reshape(-1)
        low = (xv < xk[0]) | (np.abs(xv - xk[0]) <= _ROUNDOFF_ERROR)
        high = ~low & ((xv > xk[-1]) | (np.abs(xv - xk[-1]) <= _ROUNDOFF_ERROR))
        mid = ~low & ~high & ~np.isnan(xv)
        out = np.where(low, yk[0], yk[-1])
        if mid.any():
            out[mid] = yk[_bisect_simm(xk, xv[mid])]
        out[np.isnan(xv)] = np.nan
        return out.reshape(x.shape)

    def __repr__(self):
        return f"PiecewiseConstantFunction(x={_fmt(self.x)}, y={_fmt(self.y)})"


class SimmSpline(_SimmCubic):
    """OpenSim's ``SimmSpline`` (OpenSim/Common/SimmSpline.cpp).

    The interpolating cubic spline of SIMM: end conditions take the third
    derivative from divided differences of the four end points; 3 points
    give a parabola and 2 points a line. Beyond the end knots it extrapolates
    along the end tangent (second derivative 0 there).

    Parameters
    ----------
    x : array_like, shape (n,), n >= 2
        Strictly increasing knots.
    y : array_like, shape (n,)
        Values at the knots.
    """

    __slots__ = ()


class NaturalCubicSpline(_SimmCubic):
    """OpenSim's ``NaturalCubicSpline``: evaluated exactly as :class:`SimmSpline`.

    Despite its name the old OpenSim class was the SIMM spline; OpenSim 4.x
    reads ``<NaturalCubicSpline>`` (and the older ``<natCubicSpline>``) as a
    SimmSpline (``Object::renameType`` in
    OpenSim/Common/RegisterTypes_osimCommon.cpp), so this class does the same.
    """

    __slots__ = ()


class GCVSpline(Function):
    """OpenSim's ``GCVSpline`` in its interpolating form (OpenSim/Common/GCVSpline.cpp).

    OpenSim fits SimTK::SplineFitter (Woltring's GCVSPL). With
    ``error_variance = 0`` the fit is the interpolating natural spline of odd
    degree 2m-1 (m = half order): derivatives m .. 2m-2 vanish at both end
    knots. Beyond the end knots it continues as the end knot's Taylor
    polynomial of degree m-1 (constant for degree 1, the tangent line for
    degree 3, a parabola for degree 5), as SimTK::Spline does; that
    extension already applies at the last knot (so a degree-1 spline has slope
    0 there, as in OpenSim). Smoothing (error variance other than 0) is not
    supported. Degree 7 interpolation is ill-conditioned: with widely spread
    knots OpenSim's GCVSPL and this fit can differ in the 6th digit.

    Parameters
    ----------
    degree : {1, 3, 5, 7}
        Spline degree (OpenSim clamps other values to 1..7 via the half order).
    x : array_like, shape (n,), n >= degree + 1
        Strictly increasing knots.
    y : array_like, shape (n,)
        Values at the knots.
    error_variance : float
        Must be 0 (interpolation).
    """

    __slots__ = ("degree", "x", "y", "_spline", "_left", "_right")

    def __init__(self, degree: int, x, y, error_variance: float = 0.0):
        half = (int(degree) + 1) // 2
        # OpenSim's GCVSpline::setDegree clamps the half order to 1..4.
        half = min(max(half, 1), 4)
        deg = 2 * half - 1
        if error_variance != 0.0:
            raise ModelError(
                f"GCVSpline: error_variance {error_variance!r} asks for GCV smoothing, which "
                f"bonemech does not support; only error_variance 0 (interpolation) is "
                f"supported. Refit the data in OpenSim and store the knots as a SimmSpline, "
                f"or set error_variance to 0"
            )
        xa, ya = _check_knots("GCVSpline", x, y, deg + 1)
        from scipy.interpolate import make_interp_spline

        if deg == 1:
            spl = make_interp_spline(xa, ya, k=1)
        else:
            nat = [(j, 0.0) for j in range(half, deg)]
            spl = make_interp_spline(xa, ya, k=deg, bc_type=(nat, nat))
        # Taylor coefficients f^(j)(end) / j!, j < m, of the extension polynomials.
        fact = np.array([math.factorial(j) for j in range(half)], dtype=float)
        left = np.array([float(spl(xa[0], j)) for j in range(half)]) / fact
        right = np.array([float(spl(xa[-1], j)) for j in range(half)]) / fact
        left[0], right[0] = ya[0], ya[-1]
        self._set(degree=deg, x=xa, y=ya, _spline=spl, _left=left, _right=right)

    def _eval(self, x, deriv):
        xk = self.x
        xv = x.reshape(-1)
        out = np.asarray(self._spline(np.clip(xv, xk[0], xk[-1]), deriv), dtype=float)
        # SimTK::Spline switches to the right extension at the last knot itself
        # (visible for degree 1, whose slope there is 0 in OpenSim).
        for mask, x0, taylor in ((xv < xk[0], xk[0], self._left), (xv >= xk[-1], xk[-1], self._right)):
            if mask.any():
                # deriv-th derivative of sum_j taylor[j] (x - x0)^j.
                dx = xv[mask] - x0
                val = np.zeros(dx.shape)
                for j in range(len(taylor) - 1, deriv - 1, -1):
                    coef = taylor[j] * math.factorial(j) / math.factorial(j - deriv)
                    val = val * dx + coef
                out[mask] = val
        return out.reshape(x.shape)

    def __repr__(self):
        return f"GCVSpline(degree={self.degree}, x={_fmt(self.x)}, y={_fmt(self.y)})"


# ---------------------------------------------------------------------------
# XML
# ---------------------------------------------------------------------------


def _numbers(node, tag: str, *, required: bool = True, default=None) -> np.ndarray | None:
    """Whitespace-separated numbers of child ``tag`` of ``node``."""
    child = node.find(tag)
    if child is None:
        if required:
            raise ModelError(
                f"{node.describe()}: missing <{tag}> element; expected {_TAG_HELP.get(tag, tag)}"
            )
        return default
    text = child.text.replace(",", " ")
    try:
        return np.array([float(t) for t in text.split()], dtype=float)
    except ValueError:
        bad = next(t for t in text.split() if not _is_float(t))
        raise ModelError(
            f"{child.describe()} in {node.describe()}: expected numbers, found {bad!r}; "
            f"fix the text of <{tag}>"
        ) from None


def _scalar(node, tag: str, default: float | None) -> float:
    vals = _numbers(node, tag, required=default is None, default=None)
    if vals is None:
        return float(default)
    if vals.size != 1:
        child = node.find(tag)
        raise ModelError(
            f"{child.describe()} in {node.describe()}: expected one number, found {vals.size}"
        )
    return float(vals[0])


def _is_float(t: str) -> bool:
    try:
        float(t)
    except ValueError:
        return False
    return True


_TAG_HELP = {
    "x": "the knot abscissae, e.g. <x>0 1 2</x>",
    "y": "the knot values, e.g. <y>0 1 0</y>",
    "value": "one number, e.g. <value>0</value>",
    "coefficients": "numbers, e.g. <coefficients>1 0</coefficients>",
}


def _wrap(node, build: Callable[[], Function]) -> Function:
    """Run a constructor and put the element's name and line into its ModelError."""
    try:
        return build()
    except ModelError as exc:
        msg = str(exc)
        # The constructor's message starts with "<ClassName>: "; replace that by the element.
        _, _, rest = msg.partition(": ")
        raise ModelError(f"{node.describe()}: {rest or msg}") from None


def _xy(node) -> tuple[np.ndarray, np.ndarray]:
    return _numbers(node, "x"), _numbers(node, "y")


def _parse_constant(node):
    return Constant(_scalar(node, "value", 0.0))


def _parse_linear(node):
    c = _numbers(node, "coefficients", required=False, default=np.array([1.0, 0.0]))
    if c.size != 2:
        raise ModelError(
            f"{node.describe()}: <coefficients> must hold 2 numbers (slope intercept), "
            f"found {c.size}"
        )
    return LinearFunction(c[0], c[1])


def _parse_polynomial(node):
    c = _numbers(node, "coefficients", required=False, default=np.array([1.0]))
    return _wrap(node, lambda: PolynomialFunction(c))


def _parse_multiplier(node):
    inner = node.find("function")
    if inner is None:
        # Tolerate a function element placed directly inside.
        direct = [c for c in node.children if c.tag in _PARSERS]
        if len(direct) != 1:
            raise ModelError(
                f"{node.describe()}: expected a <function> element holding the function "
                f"to scale, found none"
            )
        inner = direct[0]
    return MultiplierFunction(function_from_xml(inner), _scalar(node, "scale", 1.0))


def _parse_xy(cls):
    def parse(node):
        x, y = _xy(node)
        return _wrap(node, lambda: cls(x, y))

    return parse


def _parse_gcv(node):
    x, y = _xy(node)
    if node.find("degree") is not None:  # bonemech's own spelling
        degree = _scalar(node, "degree", None)
    else:  # OpenSim stores the half order m; degree = 2 m - 1
        half = _scalar(node, "half_order", None)
        if half != int(half) or not 1 <= half <= 4:
            raise ModelError(
                f"{node.find('half_order').describe()} in {node.describe()}: expected an "
                f"integer half order 1..4 (degree 1, 3, 5 or 7), found {half:g}"
            )
        degree = 2 * int(half) - 1
    if degree not in (1, 3, 5, 7):
        raise ModelError(f"{node.describe()}: expected degree 1, 3, 5 or 7, found {degree:g}")
    ev = _scalar(node, "error_variance", 0.0)
    return _wrap(node, lambda: GCVSpline(int(degree), x, y, ev))


def _parse_step(node):
    args = (_scalar(node, "transition_start_time", 0.99), _scalar(node, "transition_end_time", 1.01),
            _scalar(node, "start_value", 0.0), _scalar(node, "end_value", 1.0))
    return _wrap(node, lambda: StepFunction(*args))


def _parse_sine(node):
    return Sine(_scalar(node, "amplitude", 1.0), _scalar(node, "omega", 1.0),
                _scalar(node, "phase", 0.0), _scalar(node, "offset", 0.0))


_PARSERS: dict[str, Callable] = {
    "Constant": _parse_constant,
    "LinearFunction": _parse_linear,
    "PolynomialFunction": _parse_polynomial,
    "SimmSpline": _parse_xy(SimmSpline),
    # OpenSim 4.x reads both old names as SimmSpline (RegisterTypes_osimCommon.cpp).
    "NaturalCubicSpline": _parse_xy(NaturalCubicSpline),
    "natCubicSpline": _parse_xy(NaturalCubicSpline),
    "GCVSpline": _parse_gcv,
    "PiecewiseLinearFunction": _parse_xy(PiecewiseLinearFunction),
    "PiecewiseConstantFunction": _parse_xy(PiecewiseConstantFunction),
    "StepFunction": _parse_step,
    "Sine": _parse_sine,
    "MultiplierFunction": _parse_multiplier,
}

#: Tags :func:`function_from_xml` understands.
SUPPORTED_TYPES: tuple[str, ...] = tuple(sorted(_PARSERS))


def function_from_xml(node) -> Function:
    """Build a :class:`Function` from an ``.osim`` element.

    Parameters
    ----------
    node : bonemech.io.xml.Node
        Either the function element itself (tag ``SimmSpline``,
        ``MultiplierFunction``, ...; OpenSim 4.x writes
        ``<SimmSpline name="function">``) or a wrapper element (``<function>``,
        ``<x_location>``, ``<coupled_coordinates_function>``, ... as OpenSim
        3.x writes them) that holds exactly one function element.

    Returns
    -------
    Function

    Raises
    ------
    ModelError
        For an unknown function type, a wrapper without exactly one function,
        or malformed content; the message names the element, its name, the
        file and the line.
    """
    parser = _PARSERS.get(node.tag)
    if parser is not None:
        return parser(node)
    supported = ", ".join(SUPPORTED_TYPES)
    if _is_object_tag(node.tag):
        # An object element (OpenSim class names are CamelCase) of a type we lack.
        raise ModelError(
            f"{node.describe()}: unknown function type '{node.tag}'; supported types: {supported}"
        )
    # A property wrapper (lower-case tag, the 3.x layout) around one function element.
    kids = list(node.children)
    if len(kids) != 1:
        found = ", ".join(f"<{c.tag}>" for c in kids) or "none"
        raise ModelError(
            f"{node.describe()}: expected {'exactly ' if kids else ''}one function element "
            f"inside (one of {supported}), found {len(kids) or 'none'}"
            f"{' (' + found + ')' if kids else ''}"
        )
    only = kids[0]
    if only.tag in _PARSERS:
        return _PARSERS[only.tag](only)
    if _is_object_tag(only.tag):
        raise ModelError(
            f"{only.describe()}: unknown function type '{only.tag}'; supported types: {supported}"
        )
    raise ModelError(
        f"{node.describe()}: expected one function element inside (one of {supported}), "
        f"found <{only.tag}> ({only.where()})"
    )


def _is_object_tag(tag: str) -> bool:
    """OpenSim object (class) elements start upper-case; properties are lower_case."""
    return tag[:1].isupper()

