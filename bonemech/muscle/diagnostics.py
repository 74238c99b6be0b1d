"""Fibre operating-range and passive-force diagnostics.

Shapes: fibre lengths and forces (n_frames, n_muscles); moment arms
``R (n_frames, n_muscles, n_coords)`` in m (OpenSim's sign, r = -dL/dq); passive
moments (n_frames, n_coords) in N m.

- Operating regions of the normalised fibre length (seed 001, after Arnold et al.):
  steep ascending < 0.75, shallow ascending 0.75-0.95, plateau 0.95-1.05,
  descending > 1.05.
- Fibres shorter than 0.25 l_opt lie below the base of the ascending limb
  (seed 002, Lai et al. 2017), where the model produces no active force.
- Net passive moment at each joint, tau_passive_i = sum_j R_ji F_passive_j
  (seed 002, Lai et al. 2017: spurious passive moments drive co-activation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonemech.errors import DataError
from bonemech.muscle.contraction import check_lengths, fiber_forces, get_curves, rigid_tendon_fiber_kinematics, validate

REGIONS = ("steep_ascending", "shallow_ascending", "plateau", "descending")
REGION_EDGES = (0.75, 0.95, 1.05)  # seed 001
SHORT_FIBER_LIMIT = 0.25  # l_opt, seed 002


def operating_region(norm_fiber_length) -> np.ndarray:
    """Region code per element: 0 steep ascending (< 0.75), 1 shallow ascending
    [0.75, 0.95), 2 plateau [0.95, 1.05], 3 descending (> 1.05). Names in ``REGIONS``."""
    x = np.asarray(norm_fiber_length, float)
    e0, e1, e2 = REGION_EDGES
    return np.where(x < e0, 0, np.where(x < e1, 1, np.where(x <= e2, 2, 3)))


def passive_moment(R, passive_force) -> np.ndarray:
    """Net passive moment (n_frames, n_coords), N m: tau_i = sum_j R_ji F_passive_j.

    Parameters
    ----------
    R : (n_frames, n_muscles, n_coords), m
    passive_force : (n_frames, n_muscles), N along the tendon
    """
    R = np.asarray(R, float)
    F = np.asarray(passive_force, float)
    if R.ndim != 3 or F.ndim != 2 or R.shape[:2] != F.shape:
        raise DataError(
            f"R must have shape (n_frames, n_muscles, n_coords) matching passive_force (n_frames, n_muscles); "
            f"found R {R.shape} and passive_force {F.shape}"
        )
    return np.einsum("fmc,fm->fc", R, F)


@dataclass
class FiberDiagnostics:
    """Per-frame fibre diagnostics, (n_frames, n_muscles) unless noted."""

    norm_fiber_length: np.ndarray
    region: np.ndarray  # codes into REGIONS
    too_short: np.ndarray  # bool, l_M < 0.25 l_opt
    passive_force: np.ndarray  # N along the tendon
    passive_moment: np.ndarray | None  # (n_frames, n_coords), N m, when R is given

    def region_fractions(self) -> dict:
        """Fraction of frames in each region, per muscle: name -> (n_muscles,)."""
        return {name: np.mean(self.region == i, axis=0) for i, name in enumerate(REGIONS)}


def fiber_diagnostics(params, l_mtu, *, fiber_length=None, R=None, curves=None) -> FiberDiagnostics:
    """Operating region, short-fibre flags, passive forces and passive moments.

    Parameters
    ----------
    params : MuscleParameters
    l_mtu : (n_frames, n_muscles), m
    fiber_length : (n_frames, n_muscles), m, optional
        E.g. from an elastic-tendon solution; default the rigid-tendon length.
    R : (n_frames, n_muscles, n_coords), m, optional
    curves : CurveSet, optional
    """
    validate(params)
    curves = get_curves(params, curves)
    l, _, _ = check_lengths(params, l_mtu)
    if fiber_length is None:
        lm, _, _ = rigid_tendon_fiber_kinematics(params, l)
    else:
        lm = np.asarray(fiber_length, float)
        if lm.shape != l.shape:
            raise DataError(f"fiber_length must have the shape of l_mtu {l.shape}; found shape {lm.shape}")
    ln = lm / np.asarray(params.optimal_fiber_length, float)
    fp = fiber_forces(params, curves, lm, 0.0).passive_along_tendon
    tau = None if R is None else passive_moment(R, fp)
    return FiberDiagnostics(ln, operating_region(ln), ln < SHORT_FIBER_LIMIT, fp, tau)
