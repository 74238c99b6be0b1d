"""Per-frame static optimization: problem arrays, cost terms, solvers, results.

Shapes are time-first (``F`` frames, ``M`` muscles, ``C`` coordinates, ``A`` actuators); see
:mod:`bonemech.qp.problem` for the equations.
"""

from bonemech.qp.costs import (COSTS, ActivationCost, BendingCost, CompositeCost, Cost, ForceCost,
                               MinMaxCost, ReserveCost, parse_cost, register_cost)
from bonemech.qp.problem import StaticOptimizationProblem
from bonemech.qp.results import StaticOptimizationResult
from bonemech.qp.solve import solve_static_optimization
from bonemech.qp.solvers import available_solvers

__all__ = [
    "COSTS", "ActivationCost", "BendingCost", "CompositeCost", "Cost", "ForceCost", "MinMaxCost",
    "ReserveCost", "StaticOptimizationProblem", "StaticOptimizationResult", "available_solvers",
    "parse_cost", "register_cost", "solve_static_optimization",
]
