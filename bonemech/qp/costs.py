"""Cost terms of static optimization, their registry and the CLI parser.

Every cost acts on the stacked unknown ``x = [a; e]`` (N = M + A) of a
:class:`~bonemech.qp.problem.StaticOptimizationProblem` and is a small class
with one method, :meth:`Cost.terms`, that returns *primitive terms*:

- :class:`PowerTerm` ``sum_i coef[k, i] |x_i + shift[k, i]|^p`` (separable; quadratic when
  ``p = 2``, linear with an auxiliary variable when ``p = 1``);
- :class:`LeastSquaresTerm` ``||G_k x + h_k||^2`` (dense quadratic, e.g. bone bending);
- :class:`MaxTerm` ``weight * max_i x_i`` over a set of unknowns (min/max criterion,
  a linear program with one auxiliary variable).

From these the base class derives the quadratic-program terms
(:meth:`Cost.qp_terms`, ``0.5 x^T P x + q^T x + r``, qpsolvers' convention), a cvxpy
expression (:meth:`Cost.cvxpy_expression`) and the value (:meth:`Cost.value`), and the
solvers pick an exact method from the kinds of terms present.

Specification strings (CLI, config files): items separated by spaces or ``+``, each
``name`` or ``name:key=value,key=value``; ``weight=`` scales any item. Examples:
``activation:p=2 reserves`` (OpenSim's cost at exponent 2), ``activation:p=3,weights=volume``,
``force:p=2,normalized=true``, ``minmax:quadratic=0.01 reserves``.

References: Crowninshield & Brand 1981 (sum of stress^p); Rasmussen, Damsgaard & Voigt 2001
(min/max criterion, AnyBody); OpenSim StaticOptimizationTarget::objectiveFunc (sum over all
actuators of ``|control|^p`` with one exponent).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Mapping

import numpy as np

from bonemech.errors import DataError
from bonemech.io.values import SWITCH_BOOL, bool_value
from bonemech.qp.problem import StaticOptimizationProblem

__all__ = [
    "PowerTerm", "LeastSquaresTerm", "MaxTerm", "QPTerms", "Cost", "ActivationCost", "ForceCost",
    "MinMaxCost", "ReserveCost", "BendingCost", "CompositeCost", "COSTS", "register_cost",
    "parse_cost",
]


# --- primitive terms ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PowerTerm:
    """``sum_i coef[k, i] |x_i + shift[k, i]|^p + constant[k]``; coef (F, N) >= 0, shift (F, N)."""

    coef: np.ndarray
    shift: np.ndarray
    p: float
    constant: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class LeastSquaresTerm:
    """``||G_k x + h_k||^2``; G (F, T, N), h (F, T)."""

    G: np.ndarray
    h: np.ndarray


@dataclass(frozen=True, eq=False)
class MaxTerm:
    """``weight * max_{i in index} x_i``; index (n,) of unknowns."""

    weight: float
    index: np.ndarray


@dataclass(frozen=True, eq=False)
class QPTerms:
    """``0.5 x^T P x + q^T x + r`` per frame: P (n, N, N), q (n, N), r (n,)."""

    P: np.ndarray
    q: np.ndarray
    r: np.ndarray


def _power_value(t: PowerTerm, x: np.ndarray) -> np.ndarray:
    v = np.sum(t.coef * np.abs(x + t.shift) ** t.p, axis=1)
    return v if t.constant is None else v + t.constant


def terms_value(terms, x: np.ndarray) -> np.ndarray:
    """Value of primitive terms at ``x`` (F, N), shape (F,)."""
    out = np.zeros(x.shape[0])
    for t in terms:
        if isinstance(t, PowerTerm):
            out += _power_value(t, x)
        elif isinstance(t, LeastSquaresTerm):
            out += np.sum((np.einsum("ktn,kn->kt", t.G, x) + t.h) ** 2, axis=1)
        elif isinstance(t, MaxTerm):
            out += t.weight * np.max(x[:, t.index], axis=1)
    return out


# --- cost classes ------------------------------------------------------------------------------
class Cost:
    """Base class: a named cost with a weight; subclasses implement :meth:`terms`."""

    name: ClassVar[str] = ""

    def __init__(self, weight: float = 1.0):
        weight = float(weight)
        if not np.isfinite(weight) or weight < 0:
            raise DataError(f"{self.name}: weight must be a finite number >= 0, found {weight!r}")
        self.weight = weight

    def terms(self, problem: StaticOptimizationProblem) -> list:
        raise NotImplementedError

    def __add__(self, other: "Cost") -> "CompositeCost":
        return CompositeCost([self, other])

    def frames(self, rows) -> "Cost":
        """The cost of the frames ``rows`` of its problem (for ``problem.subset(rows)``): itself,
        unless it holds per-frame arrays (:class:`BendingCost`)."""
        return self

    @property
    def names(self) -> tuple[str, ...]:
        """The registry names of its terms, in order (one for a single cost)."""
        return (self.name,)

    def to_spec(self) -> str:
        """The specification of this cost (:func:`parse_cost` syntax) with its scalar
        parameters, e.g. ``reserves:p=2,weight=1``; array parameters (weights, bending
        matrices) are not written, so it describes a cost rather than rebuilding it."""
        pars = [f"{k}={v}" if isinstance(v, bool) else f"{k}={v:g}" for k, v in vars(self).items()
                if isinstance(v, (bool, int, float, np.number))]
        return self.name + (":" + ",".join(pars) if pars else "")

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not isinstance(v, np.ndarray))
        return f"{type(self).__name__}({args})"

    # derived interfaces -------------------------------------------------------------------
    def value(self, problem: StaticOptimizationProblem, activations, controls) -> np.ndarray:
        """Cost per frame at given activations (F, M) and controls (F, A), shape (F,)."""
        x = np.concatenate([np.asarray(activations, float), np.asarray(controls, float)], axis=1)
        return terms_value(self.terms(problem), x)

    @property
    def is_quadratic(self) -> bool:
        return False

    def qp_terms(self, problem: StaticOptimizationProblem, frames=slice(None)) -> QPTerms:
        """``0.5 x^T P x + q^T x + r`` for some frames (only for quadratic costs)."""
        return _qp_terms(self.terms(problem), problem, frames, self.name)

    def cvxpy_expression(self, x, problem: StaticOptimizationProblem, k: int):
        """cvxpy expression of the cost at frame ``k`` in the variable ``x`` (N,)."""
        return _cvxpy_expression(self.terms(problem), x, k)


def _qp_terms(terms, problem, frames, name) -> QPTerms:
    idx = np.arange(problem.n_frames)[frames]
    idx = np.atleast_1d(idx)
    n, N = idx.size, problem.n_unknowns
    P = np.zeros((n, N, N))
    q = np.zeros((n, N))
    r = np.zeros(n)
    diag = np.arange(N)
    for t in terms:
        if isinstance(t, PowerTerm) and t.p == 2:
            c, d = t.coef[idx], t.shift[idx]
            P[:, diag, diag] += 2 * c
            q += 2 * c * d
            r += np.sum(c * d * d, axis=1) + (0 if t.constant is None else t.constant[idx])
        elif isinstance(t, LeastSquaresTerm):
            G, h = t.G[idx], t.h[idx]
            P += 2 * np.einsum("ktn,ktm->knm", G, G)
            q += 2 * np.einsum("ktn,kt->kn", G, h)
            r += np.sum(h * h, axis=1)
        else:
            raise DataError(f"cost {name!r} is not quadratic (term {type(t).__name__}"
                            f"{'' if not isinstance(t, PowerTerm) else f' with p={t.p}'}); "
                            f"use cvxpy_expression or a convex solver")
    return QPTerms(P, q, r)


def _cvxpy_expression(terms, x, k):
    import cvxpy as cp

    expr = 0
    for t in terms:
        if isinstance(t, PowerTerm):
            c = t.coef[k]
            nz = np.flatnonzero(c)
            if nz.size:
                z = x[nz] + t.shift[k, nz]
                base = cp.abs(z)
                e = base if t.p == 1 else (cp.square(z) if t.p == 2 else cp.power(base, t.p))
                expr = expr + c[nz] @ e
            if t.constant is not None:
                expr = expr + float(t.constant[k])
        elif isinstance(t, LeastSquaresTerm):
            expr = expr + cp.sum_squares(t.G[k] @ x + t.h[k])
        elif isinstance(t, MaxTerm):
            expr = expr + t.weight * cp.max(x[t.index])
    return expr


def _check_p(name: str, p) -> float:
    try:
        p = float(p)
    except (TypeError, ValueError):
        raise DataError(f"{name}: p must be a number >= 1, found {p!r}") from None
    if not np.isfinite(p) or p < 1:
        raise DataError(f"{name}: p must be a finite number >= 1 (convex cost), found {p!r}")
    if p > MAX_EXPONENT:
        # a^p of an activation below 1 underflows to 0 long before: the cost would be flat
        raise DataError(f"{name}: p = {p:g} is too large; use 1 <= p <= {MAX_EXPONENT:g} (the literature uses 2 to "
                        f"10; 'minmax' is the limit p -> infinity)")
    return p


#: the largest exponent of a power cost term (0.5**100 is 8e-31: beyond it the cost is flat)
MAX_EXPONENT = 100.0


def _muscle_weights(name: str, weights, M: int) -> np.ndarray:
    if weights is None:
        return np.ones(M)
    w = np.asarray(weights, dtype=float)
    if w.shape != (M,):
        raise DataError(f"{name}: weights must have shape (n_muscles,) = ({M},), found {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise DataError(f"{name}: weights must be finite and >= 0, found min {np.nanmin(w)!r}")
    return w


class ActivationCost(Cost):
    """``weight * sum_i w_i a_i^p`` (Crowninshield & Brand 1981; OpenSim's ``activation_exponent``).

    Parameters
    ----------
    p : float >= 1
    weights : None, ndarray (M,) or "volume"
        Per-muscle weights. ``"volume"`` needs ``volume`` (M,), muscle volumes in m^3, and
        weighs by ``V_i / mean(V)`` (volume-weighted criterion; Happee 1994), so the weights
        are of order 1 beside the reserve cost.
    volume : ndarray (M,), optional
    """

    name = "activation"

    def __init__(self, p: float = 2.0, weights=None, weight: float = 1.0, volume=None):
        super().__init__(weight)
        self.p = _check_p(self.name, p)
        if isinstance(weights, str):
            if weights != "volume":
                raise DataError(f"activation: weights must be 'volume', an array or None, found {weights!r}")
            if volume is None:
                raise DataError("activation: weights='volume' needs muscle volumes; pass volume=<array (M,)> "
                                "(or arrays={'volume': ...} to parse_cost)")
            v = np.asarray(volume, dtype=float)
            if v.ndim != 1 or not np.isfinite(v).all() or (v <= 0).any():
                raise DataError(f"activation: volume must be a positive finite array (n_muscles,), found "
                                f"shape {v.shape}")
            weights = v / v.mean()
        self.weights = weights

    def terms(self, problem):
        M, N, F = problem.n_muscles, problem.n_unknowns, problem.n_frames
        coef = np.zeros((F, N))
        coef[:, :M] = self.weight * _muscle_weights(self.name, self.weights, M)
        return [PowerTerm(coef, np.zeros((F, N)), self.p)]

    @property
    def is_quadratic(self):
        return self.p == 2


class ForceCost(Cost):
    """``weight * sum_i (F_i / F_max_i)^p`` (``normalized=True``) or ``weight * sum_i F_i^p``.

    ``F = passive + a * capacity``; ``F_max`` is the problem's ``max_isometric_force``. As a
    power of ``a + passive / capacity`` the term stays separable.
    """

    name = "force"

    def __init__(self, p: float = 2.0, normalized: bool = True, weight: float = 1.0):
        super().__init__(weight)
        self.p = _check_p(self.name, p)
        self.normalized = bool(normalized)

    def terms(self, problem):
        M, N, F = problem.n_muscles, problem.n_unknowns, problem.n_frames
        if self.normalized:
            if problem.max_isometric_force is None:
                raise DataError("force: normalized=true needs the problem's max_isometric_force (n_muscles,); "
                                "set it or use force:normalized=false")
            scale = 1.0 / problem.max_isometric_force
        else:
            scale = np.ones(M)
        cap = problem.capacity
        coef = np.zeros((F, N))
        shift = np.zeros((F, N))
        active = cap > 0
        coef[:, :M] = self.weight * (cap * scale) ** self.p
        shift[:, :M] = np.divide(problem.passive, cap, out=np.zeros_like(cap), where=active)
        # muscles without active capacity contribute a constant (their passive force)
        const = self.weight * np.sum(np.where(active, 0.0, np.abs(problem.passive * scale) ** self.p), axis=1)
        return [PowerTerm(coef, shift, self.p, const)]

    @property
    def is_quadratic(self):
        return self.p == 2


class MinMaxCost(Cost):
    """``weight * max_i a_i`` (+ ``quadratic * sum_i a_i^2``): the min/max criterion.

    Rasmussen, Damsgaard & Voigt 2001 (AnyBody): minimising the largest activation spreads
    the load evenly, solved as a linear program with an auxiliary bound ``t >= a_i``. The small
    quadratic blend makes the solution unique.
    """

    name = "minmax"

    def __init__(self, quadratic: float = 0.0, weight: float = 1.0):
        super().__init__(weight)
        quadratic = float(quadratic)
        if not np.isfinite(quadratic) or quadratic < 0:
            raise DataError(f"minmax: quadratic must be finite and >= 0, found {quadratic!r}")
        self.quadratic = quadratic

    def terms(self, problem):
        M, N, F = problem.n_muscles, problem.n_unknowns, problem.n_frames
        out = [MaxTerm(self.weight, np.arange(M))]
        if self.quadratic > 0:
            coef = np.zeros((F, N))
            coef[:, :M] = self.weight * self.quadratic
            out.append(PowerTerm(coef, np.zeros((F, N)), 2.0))
        return out


class ReserveCost(Cost):
    """``weight * sum_r w_r |e_r|^p`` on the actuator controls ``e = force / optimal_force``.

    With ``p`` equal to the activation exponent, ``activation:p=P reserves:p=P`` is exactly
    OpenSim's StaticOptimization cost (all actuators, ``|control|^P``).
    """

    name = "reserves"

    def __init__(self, p: float = 2.0, weight: float = 1.0, weights=None):
        super().__init__(weight)
        self.p = _check_p(self.name, p)
        self.weights = weights

    def terms(self, problem):
        M, A, N, F = problem.n_muscles, problem.n_actuators, problem.n_unknowns, problem.n_frames
        w = np.ones(A) if self.weights is None else np.asarray(self.weights, dtype=float)
        if w.shape != (A,) or not np.isfinite(w).all() or (w < 0).any():
            raise DataError(f"reserves: weights must be finite, >= 0 and of shape (n_actuators,) = ({A},), "
                            f"found shape {w.shape}")
        coef = np.zeros((F, N))
        coef[:, M:] = self.weight * w
        return [PowerTerm(coef, np.zeros((F, N)), self.p)]

    @property
    def is_quadratic(self):
        return self.p == 2


class BendingCost(Cost):
    """``weight * ||W (A_k F + b_k)||^2``: bone-load terms linear in the muscle forces.

    Parameters
    ----------
    A : ndarray, shape (F, T, M)
        Bone load (e.g. bending moment at a station, N m) per newton of muscle force.
    b : ndarray, shape (F, T)
        Load from everything else (gravity, external and joint loads), N m.
    W : ndarray, shape (T,) or (T, T), optional
        Weights (diagonal or full); default identity.

    With ``F = passive + a * capacity`` this is ``||G a + h||^2`` with
    ``G = W A diag(capacity)`` and ``h = W (A passive + b)``, a quadratic in ``a``
    (Munih & Kralj 1996 minimise the net bending moment the same way).
    """

    name = "bending"

    def __init__(self, A, b, W=None, weight: float = 1.0):
        super().__init__(weight)
        A = np.asarray(A, dtype=float)
        b = np.asarray(b, dtype=float)
        if A.ndim != 3:
            raise DataError(f"bending: A must have shape (n_frames, n_terms, n_muscles), found {A.shape}")
        if b.shape != A.shape[:2]:
            raise DataError(f"bending: b must have shape (n_frames, n_terms) = {A.shape[:2]}, found {b.shape}")
        T = A.shape[1]
        if W is None:
            W = np.eye(T)
        W = np.asarray(W, dtype=float)
        if W.shape == (T,):
            W = np.diag(W)
        if W.shape != (T, T):
            raise DataError(f"bending: W must have shape (n_terms,) or (n_terms, n_terms) with n_terms={T}, "
                            f"found {W.shape}")
        for nm, arr in (("A", A), ("b", b), ("W", W)):
            if not np.isfinite(arr).all():
                raise DataError(f"bending: {nm} has non-finite values")
        self.A, self.b, self.W = A, b, W

    def terms(self, problem):
        F, M, N = problem.n_frames, problem.n_muscles, problem.n_unknowns
        if self.A.shape[0] != F or self.A.shape[2] != M:
            raise DataError(f"bending: A must have shape (n_frames, n_terms, n_muscles) = "
                            f"({F}, T, {M}), found {self.A.shape}")
        s = np.sqrt(self.weight)
        W = self.W
        off = W - np.diag(np.diag(W))
        if not off.any():  # diagonal (the usual case, identity by default): scale rows, no product
            d = np.diag(W)
            WA = self.A if np.all(d == 1.0) else self.A * d[None, :, None]
            Wb = self.b if np.all(d == 1.0) else self.b * d[None, :]
        else:
            WA = np.einsum("st,ktm->ksm", W, self.A)
            Wb = np.einsum("st,kt->ks", W, self.b)
        G = np.zeros((F, WA.shape[1], N))
        G[:, :, :M] = s * WA * problem.capacity[:, None, :]
        h = s * (np.einsum("ksm,km->ks", WA, problem.passive) + Wb)
        return [LeastSquaresTerm(G, h)]

    @property
    def is_quadratic(self):
        return True

    def frames(self, rows):
        rows = np.atleast_1d(np.arange(self.A.shape[0])[rows])
        return BendingCost(self.A[rows], self.b[rows], self.W, self.weight)


class CompositeCost(Cost):
    """Sum of costs."""

    name = "composite"

    def __init__(self, costs):
        super().__init__(1.0)
        flat = []
        for c in costs:
            flat.extend(c.costs if isinstance(c, CompositeCost) else [c])
        if not flat:
            raise DataError("cost: empty specification; give at least one term, e.g. 'activation:p=2 reserves'")
        self.costs = flat

    def terms(self, problem):
        return [t for c in self.costs for t in c.terms(problem)]

    @property
    def is_quadratic(self):
        return all(c.is_quadratic for c in self.costs)

    def frames(self, rows):
        return CompositeCost([c.frames(rows) for c in self.costs])

    @property
    def names(self):
        return tuple(c.name for c in self.costs)

    def to_spec(self):
        return " ".join(c.to_spec() for c in self.costs)

    def __repr__(self):
        return " + ".join(repr(c) for c in self.costs)


# --- registry and parser -----------------------------------------------------------------------
COSTS: dict[str, type[Cost]] = {}


def register_cost(cls: type[Cost]) -> type[Cost]:
    """Add a cost class to the registry under ``cls.name``."""
    COSTS[cls.name] = cls
    return cls


for _c in (ActivationCost, ForceCost, MinMaxCost, ReserveCost, BendingCost):
    register_cost(_c)

_ARRAY_KEYS = {"activation": ("weights",), "reserves": ("weights",), "bending": ("A", "b", "W")}  # ordered: errors name the first missing
_BENDING_DEFAULTS = {"A": "bending_A", "b": "bending_b"}


def _parse_value(text: str):
    flag = bool_value(text, SWITCH_BOOL)
    if flag is not None:
        return flag
    try:
        return float(text)
    except ValueError:
        return text


def parse_cost(spec: "str | Cost", arrays: Mapping[str, np.ndarray] | None = None) -> Cost:
    """Build a cost from a specification string.

    Parameters
    ----------
    spec : str or Cost
        E.g. ``"activation:p=2 reserves"``, ``"activation:p=3,weights=volume + reserves:p=3"``,
        ``"minmax:quadratic=0.01 reserves"``. A :class:`Cost` is returned unchanged.
    arrays : mapping of str to ndarray, optional
        Named arrays referred to by values, e.g. ``{"volume": V}`` for ``weights=volume``,
        ``{"bending_A": A, "bending_b": b}`` for ``bending``.

    Returns
    -------
    Cost
        A single cost or a :class:`CompositeCost`.
    """
    if isinstance(spec, Cost):
        return spec
    if not isinstance(spec, str):
        raise DataError(f"cost: expected a specification string or a Cost, found {type(spec).__name__}")
    arrays = dict(arrays or {})
    items = [s for s in spec.replace("+", " ").split() if s]
    costs = []
    for item in items:
        name, _, rest = item.partition(":")
        if name not in COSTS:
            raise DataError(f"cost: unknown term {name!r} in {spec!r}; known terms: {sorted(COSTS)}")
        kwargs = {}
        for pair in filter(None, rest.split(",")):
            key, eq, val = pair.partition("=")
            if not eq or not key:
                raise DataError(f"cost: expected key=value in {item!r}, found {pair!r}")
            kwargs[key] = _parse_value(val)
        if name == "bending":
            for k, default in _BENDING_DEFAULTS.items():
                kwargs.setdefault(k, default)
        for key in _ARRAY_KEYS.get(name, ()):
            v = kwargs.get(key)
            if isinstance(v, str) and not (name == "activation" and v == "volume"):
                if v not in arrays:
                    raise DataError(f"cost: {item!r} refers to array {v!r} for {key}=, but it was not "
                                    f"given; pass arrays={{{v!r}: ...}} (given: {sorted(arrays)})")
                kwargs[key] = arrays[v]
        if name == "activation" and kwargs.get("weights") == "volume":
            kwargs["volume"] = arrays.get("volume")
        try:
            costs.append(COSTS[name](**kwargs))
        except TypeError as exc:
            raise DataError(f"cost: bad parameters in {item!r}: {exc}") from None
    if not costs:
        raise DataError(f"cost: empty specification {spec!r}; give at least one term, e.g. "
                        f"'activation:p=2 reserves'")
    return costs[0] if len(costs) == 1 else CompositeCost(costs)
