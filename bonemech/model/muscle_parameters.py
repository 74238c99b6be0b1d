"""Hill-type muscle parameters of a model, as arrays over muscles.

Shapes: every array has shape (n_muscles,). Units: SI (N, m, s, rad).
``model_class`` keeps the OpenSim class the muscle came from
(``Thelen2003Muscle``, ``Millard2012EquilibriumMuscle``, ``DeGrooteFregly2016Muscle``,
``Schutte1993Muscle_Deprecated``, ``Delp1990Muscle_Deprecated``, ...): it picks the
default curve family. ``curve_parameters`` holds the per-muscle curve
parameters read from the file (e.g. Thelen's ``FmaxTendonStrain``), one list
entry (a dict) per muscle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class MuscleParameters:
    names: tuple[str, ...]
    model_class: tuple[str, ...]
    max_isometric_force: np.ndarray  # N
    optimal_fiber_length: np.ndarray  # m
    tendon_slack_length: np.ndarray  # m
    pennation_angle_at_optimal: np.ndarray  # rad
    max_contraction_velocity: np.ndarray  # optimal fibre lengths per second
    activation_time_constant: np.ndarray  # s
    deactivation_time_constant: np.ndarray  # s
    minimum_activation: np.ndarray  # dimensionless
    curve_parameters: tuple[dict, ...] = field(default_factory=tuple)

    @property
    def n_muscles(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            from bonemech.errors import ModelError

            raise ModelError(f"no muscle named {name!r}; the model has: {', '.join(self.names)}") from None

    def subset(self, idx) -> "MuscleParameters":
        idx = np.atleast_1d(np.asarray(idx))
        take = lambda a: np.asarray(a)[idx].copy()
        return MuscleParameters(
            names=tuple(self.names[i] for i in idx),
            model_class=tuple(self.model_class[i] for i in idx),
            max_isometric_force=take(self.max_isometric_force),
            optimal_fiber_length=take(self.optimal_fiber_length),
            tendon_slack_length=take(self.tendon_slack_length),
            pennation_angle_at_optimal=take(self.pennation_angle_at_optimal),
            max_contraction_velocity=take(self.max_contraction_velocity),
            activation_time_constant=take(self.activation_time_constant),
            deactivation_time_constant=take(self.deactivation_time_constant),
            minimum_activation=take(self.minimum_activation),
            curve_parameters=tuple(self.curve_parameters[i] for i in idx) if self.curve_parameters else (),
        )
