"""Random static-optimization problems for tests and benchmarks (no OpenSim needed).

A feasible problem is made by drawing activations and controls inside their bounds first and
computing ``tau`` from them, so a solution is known to exist; an infeasible one scales ``tau``
beyond what the bounds allow.
"""

from __future__ import annotations

import numpy as np

from bonemech.qp.problem import StaticOptimizationProblem

__all__ = ["random_problem"]


def random_problem(n_frames: int = 10, n_muscles: int = 12, n_coords: int = 4, n_actuators: int | None = None,
                   *, seed: int = 0, reserve_bound: float = np.inf, optimal_force: float = 1.0,
                   min_activation: float = 0.0, passive_scale: float = 20.0, smooth: bool = True,
                   infeasible_factor: float | None = None) -> StaticOptimizationProblem:
    """A random but realistic problem.

    Moment arms are a few cm (each muscle crosses 1 to 3 coordinates, with either sign),
    capacities 200 N to 3 kN, passive forces up to ``passive_scale`` N, one weak reserve per
    coordinate (``optimal_force`` N m per unit control, controls in ``[-reserve_bound, reserve_bound]``).

    Parameters
    ----------
    smooth : bool
        Frames vary smoothly in time (as in a gait trial) instead of independently.
    infeasible_factor : float, optional
        Scale ``tau`` by this factor after computing it from the draw, with ``reserve_bound`` finite,
        to make frames infeasible.
    """
    rng = np.random.default_rng(seed)
    F, M, C = n_frames, n_muscles, n_coords
    A = C if n_actuators is None else n_actuators
    cross = np.zeros((M, C), bool)
    for j in range(M):
        cross[j, rng.choice(C, size=min(C, rng.integers(1, 4)), replace=False)] = True
    # guarantee that every coordinate has muscles of both signs
    base = rng.uniform(0.01, 0.06, (M, C)) * rng.choice([-1.0, 1.0], (M, C)) * cross
    for i in range(C):
        js = rng.choice(M, size=min(M, 2), replace=False)
        base[js[0], i], base[js[-1], i] = 0.04, -0.04
    if smooth:
        phase = np.linspace(0, 2 * np.pi, F)[:, None, None]
        R = base[None] * (1 + 0.3 * np.sin(phase + rng.uniform(0, 2 * np.pi, (1, M, C))))
    else:
        R = base[None] * rng.uniform(0.7, 1.3, (F, M, C))
    fmax = rng.uniform(200, 3000, M)
    fl = rng.uniform(0.5, 1.0, (F, M)) if not smooth else 0.75 + 0.25 * np.sin(
        np.linspace(0, 2 * np.pi, F)[:, None] + rng.uniform(0, 2 * np.pi, M))
    capacity = fmax * fl
    passive = passive_scale * rng.uniform(0, 1, (F, M)) ** 3
    S = np.zeros((F, A, C))
    for r in range(A):
        S[:, r, r % C] = 1.0
    a = rng.uniform(min_activation, 0.6, (F, M)) * (rng.uniform(size=(F, M)) < 0.6)
    a = np.maximum(a, min_activation)
    bound = min(reserve_bound, 1e6)
    e = rng.uniform(-0.5, 0.5, (F, A)) * min(bound, 5.0)
    tau = (np.einsum("kjc,kj->kc", R, passive + a * capacity)
           + np.einsum("krc,kr->kc", S, e * optimal_force))
    if infeasible_factor is not None:
        tau = tau * infeasible_factor
    return StaticOptimizationProblem(
        time=np.arange(F) * 0.01, moment_arms=R, passive=passive, capacity=capacity, tau=tau,
        actuator_map=S, optimal_force=np.full(A, optimal_force), min_control=np.full(A, -reserve_bound),
        max_control=np.full(A, reserve_bound), min_activation=np.full(M, min_activation),
        max_isometric_force=fmax)
