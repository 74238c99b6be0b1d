"""Natural interpolating splines (cubic and quintic) through samples, in plain numpy.

The natural spline of degree 2m - 1 through ``(x_i, y_i)`` is the interpolant that minimises
the integral of ``f^(m)(x)^2`` over ``[x_0, x_(n-1)]`` (Schoenberg; de Boor, *A Practical Guide
to Splines*, 2001, ch. XIII): a piecewise polynomial of degree 2m - 1 with breakpoints at the
samples, continuous up to derivative 2m - 2, whose derivatives m .. 2m - 2 vanish at both
ends. Cubic (m = 2): ``f'' = 0`` at the ends; quintic (m = 3): ``f''' = f'''' = 0``. These are
the interpolating splines OpenSim's ``GCVSpline`` fits with zero error variance (degree 3
for external loads, degree 5 for the coordinates in InverseDynamicsTool and AnalyzeTool),
and what ``scipy.interpolate.CubicSpline(..., bc_type="natural")`` and
``make_interp_spline(..., k=5)`` with those end conditions build.

They are computed here without scipy because importing ``scipy.interpolate`` costs more
than the whole static optimization of a walking trial: the unknown derivatives at the
samples minimise a quadratic energy, so they solve a symmetric positive definite block
tridiagonal system (1 x 1 blocks for the cubic, 2 x 2 for the quintic), solved by block
elimination without pivoting (stable for such systems), one pass over the samples for all
columns at once.

Shapes: ``x`` (n,), strictly increasing; ``y`` (n, ...), any trailing shape (the columns).
"""

from __future__ import annotations

import numpy as np

from bonemech.errors import DataError

__all__ = ["natural_cubic", "natural_quintic_derivatives", "NaturalCubicSpline", "solve_block_tridiagonal", "median"]


def _check(x, y, min_points: int, what: str):
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 1 or y.ndim < 1 or y.shape[0] != x.shape[0]:
        raise DataError(f"{what}: x must be 1-D (n,) and y (n, ...); found {x.shape} and {y.shape}")
    if x.shape[0] < min_points:
        raise DataError(f"{what}: needs at least {min_points} samples, found {x.shape[0]}")
    h = np.diff(x)
    if not (h > 0).all():
        raise DataError(f"{what}: x must be strictly increasing")
    return x, y, h


def _inverse(D):
    """Inverses of a stack of 1 x 1 or 2 x 2 blocks (m, k, k)."""
    if D.shape[1] == 1:
        return 1.0 / D
    a, b, c, d = D[:, 0, 0], D[:, 0, 1], D[:, 1, 0], D[:, 1, 1]
    det = a * d - b * c
    return np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2) / det[:, None, None]


def solve_block_tridiagonal(D, L, U, b):
    """Solve ``L_i z_(i-1) + D_i z_i + U_i z_(i+1) = b_i`` (i = 0 .. n-1) by block cyclic reduction.

    Parameters
    ----------
    D, L, U : ndarray, shape (n, k, k), k in {1, 2}
        Diagonal, lower and upper blocks (``L[0]`` and ``U[n-1]`` are ignored).
    b : ndarray, shape (n, k, c)
        Right-hand sides (c columns).

    Returns
    -------
    z : ndarray, shape (n, k, c)

    Notes
    -----
    Odd rows are eliminated level by level (log2 n vectorised steps instead of a loop over the
    rows). That is Gaussian elimination in odd-even order, which needs no pivoting when the
    matrix is symmetric positive definite, as the spline systems here are.
    """
    n, k = D.shape[0], D.shape[1]
    if n == 1:
        return _inverse(D) @ b
    if n == 2:
        A = np.block([[D[0], U[0]], [L[1], D[1]]])
        return np.linalg.solve(A, b.reshape(2 * k, -1)).reshape(b.shape)
    L, U = L.copy(), U.copy()
    L[0] = 0.0
    U[-1] = 0.0
    if n % 2 == 0:  # a decoupled identity row makes the count odd: evens at both ends
        eye = np.eye(k)[None]
        D = np.concatenate([D, eye])
        L = np.concatenate([L, 0.0 * eye])
        U = np.concatenate([U, 0.0 * eye])
        b = np.concatenate([b, np.zeros((1,) + b.shape[1:])])
    Ev, Od = slice(0, None, 2), slice(1, None, 2)
    Dinv = _inverse(D[Od])  # (m - 1, k, k)
    Le, Ue, Lo, Uo = L[Ev], U[Ev], L[Od], U[Od]
    lw = Le[1:] @ Dinv  # row 2e times inv(D) of its left odd neighbour (e >= 1)
    uw = Ue[:-1] @ Dinv  # row 2e times inv(D) of its right odd neighbour (e <= m - 2)
    D2, b2 = D[Ev].copy(), b[Ev].copy()
    D2[1:] -= lw @ Uo
    D2[:-1] -= uw @ Lo
    b2[1:] -= lw @ b[Od]
    b2[:-1] -= uw @ b[Od]
    L2 = np.zeros_like(D2)
    U2 = np.zeros_like(D2)
    L2[1:] = -lw @ Lo
    U2[:-1] = -uw @ Uo
    ze = solve_block_tridiagonal(D2, L2, U2, b2)
    z = np.empty_like(b)
    z[Ev] = ze
    z[Od] = Dinv @ (b[Od] - Lo @ ze[:-1] - Uo @ ze[1:])
    return z[:n]


# --- cubic: second derivatives M from h_(i-1) M_(i-1) + 2 (h_(i-1) + h_i) M_i + h_i M_(i+1) = 6 (s_i - s_(i-1)),
# M_0 = M_(n-1) = 0, with s_i the slope of interval i (the classical tridiagonal, diagonally dominant)
def _cubic_moments(x, y, h):
    n = x.shape[0]
    cols = y.reshape(n, -1)
    M = np.zeros_like(cols)
    if n < 3:
        return M
    s = (cols[1:] - cols[:-1]) / h[:, None]
    rhs = 6.0 * (s[1:] - s[:-1])  # interior rows (n - 2, columns)
    D = (2.0 * (h[:-1] + h[1:]))[:, None, None]
    off = np.zeros_like(D)
    off[:-1, 0, 0] = h[1:-1]  # coupling of interior rows k and k + 1
    L = np.concatenate([np.zeros((1, 1, 1)), off[:-1]])
    M[1:-1] = solve_block_tridiagonal(D, L, off, rhs[:, None, :])[:, 0, :]
    return M


class NaturalCubicSpline:
    """The natural interpolating cubic spline through ``(x, y)``; call it on times to sample it.

    Parameters
    ----------
    x : array_like, shape (n,), n >= 2
        Strictly increasing sample positions (e.g. times, s).
    y : array_like, shape (n, ...)
        Samples; every trailing column gets its own spline.

    Notes
    -----
    With two samples the spline is the straight line through them. Evaluating outside
    ``[x[0], x[-1]]`` continues the end polynomials (callers clip to the range).
    """

    def __init__(self, x, y):
        x, y, h = _check(x, y, 2, "natural cubic spline")
        self.x, self._shape = x, y.shape[1:]
        cols = y.reshape(x.shape[0], -1)
        M = _cubic_moments(x, y, h)
        hh = h[:, None]
        # local power form on interval j: y_j + b s + c s^2 + d s^3, s = t - x_j
        self._c = np.stack([cols[:-1], (cols[1:] - cols[:-1]) / hh - hh * (2.0 * M[:-1] + M[1:]) / 6.0,
                            0.5 * M[:-1], (M[1:] - M[:-1]) / (6.0 * hh)])

    def __call__(self, t) -> np.ndarray:
        """Values at ``t`` (m,): shape (m, ...)."""
        t = np.asarray(t, dtype=float)
        j = np.clip(np.searchsorted(self.x, t, side="right") - 1, 0, self.x.shape[0] - 2)
        s = (t - self.x[j])[..., None]
        a, b, c, d = (k[j] for k in self._c)
        return (a + s * (b + s * (c + s * d))).reshape(t.shape + self._shape)


def natural_cubic(x, y) -> NaturalCubicSpline:
    """The natural interpolating cubic spline through ``(x, y)`` (see :class:`NaturalCubicSpline`)."""
    return NaturalCubicSpline(x, y)


# --- quintic ----------------------------------------------------------------------------------
# On an interval of length h with t = s / h in [0, 1] and the end values (y, dy = h f', ddy = h^2 f''),
# the quintic Hermite polynomial is y0 + dy0 t + ddy0 t^2 / 2 + a3 t^3 + a4 t^4 + a5 t^5 with
# (a3, a4, a5) = _A @ (y0, dy0, ddy0, y1, dy1, ddy1); its energy int_0^h f'''(s)^2 ds is
# h^-5 a^T _G a, with _G = int_0^1 w w^T dt for w = (6, 24 t, 60 t^2).
_A = np.array([[-10.0, -6.0, -1.5, 10.0, -4.0, 0.5],
               [15.0, 8.0, 1.5, -15.0, 7.0, -1.0],
               [-6.0, -3.0, -0.5, 6.0, -3.0, 0.5]])
_G = np.array([[36.0, 72.0, 120.0], [72.0, 192.0, 360.0], [120.0, 360.0, 720.0]])
_K = _A.T @ _G @ _A  # (6, 6): energy of one interval in its local Hermite values


def median(x: np.ndarray) -> float:
    """The median of the values of ``x``, bit for bit ``float(np.median(x))`` (the middle value,
    or the mean ``(a + b) / 2`` of the two middle ones), without the import of ``numpy.ma`` that
    the first ``np.median`` of a process costs (~60 ms)."""
    v = np.asarray(x, dtype=float).ravel()
    n = v.size
    if n == 0 or np.isnan(v).any():
        return float(np.median(v))
    k = n // 2
    if n % 2:
        return float(np.partition(v, k)[k])
    part = np.partition(v, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2.0)


def natural_quintic_derivatives(x, y) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivatives at the samples of the natural interpolating quintic spline.

    Parameters
    ----------
    x : array_like, shape (n,), n >= 3
        Strictly increasing sample positions.
    y : array_like, shape (n, ...)
        Samples; every trailing column gets its own spline.

    Returns
    -------
    d1, d2 : ndarray, shape of ``y``
        ``f'(x_i)`` and ``f''(x_i)`` (units of y per unit of x, and per unit squared). The spline
        interpolates, so ``f(x_i) = y_i``.

    Notes
    -----
    The unknowns ``z_i = (H f'(x_i), H^2 f''(x_i))``, with H the median spacing, minimise the sum
    over the intervals of ``r^-5 w^T S K S w`` (``r = h / H``, ``w`` the interval's Hermite
    values, ``S = diag(1, r, r^2, 1, r, r^2)``); the minimiser's derivatives 3 and 4 vanish at
    the ends (the natural end conditions) and are continuous inside. The normal equations are
    block tridiagonal with 2 x 2 blocks.
    """
    x, y, h = _check(x, y, 3, "natural quintic spline")
    n = x.shape[0]
    shape = y.shape
    cols = y.reshape(n, -1)
    H = median(h)
    r = h / H
    sc = np.stack([np.ones_like(r), r, r * r, np.ones_like(r), r, r * r], axis=1)  # (n-1, 6)
    K = _K[None] * (sc[:, :, None] * sc[:, None, :]) * r[:, None, None] ** -5  # (n-1, 6, 6)
    # block rows of the gradient: knot i is the right end (local 3, 4, 5) of interval i-1 and the
    # left end (local 0, 1, 2) of interval i
    D = np.zeros((n, 2, 2))
    D[:-1] += K[:, 1:3, 1:3]
    D[1:] += K[:, 4:6, 4:6]
    U = K[:, 1:3, 4:6]  # coupling of z_i (left) with z_(i+1) (right) in interval i: (n-1, 2, 2)
    rhs = np.zeros((n, 2, cols.shape[1]))
    rhs[:-1] -= K[:, 1:3, 0, None] * cols[:-1, None, :] + K[:, 1:3, 3, None] * cols[1:, None, :]
    rhs[1:] -= K[:, 4:6, 0, None] * cols[:-1, None, :] + K[:, 4:6, 3, None] * cols[1:, None, :]
    L = np.concatenate([np.zeros((1, 2, 2)), np.swapaxes(U, 1, 2)])  # the matrix is symmetric
    Z = solve_block_tridiagonal(D, L, np.concatenate([U, np.zeros((1, 2, 2))]), rhs)
    d1 = (Z[:, 0] / H).reshape(shape)
    d2 = (Z[:, 1] / (H * H)).reshape(shape)
    return d1, d2
