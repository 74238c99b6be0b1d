"""The per-frame static-optimization problem, as arrays.

Shapes (time-first): ``F`` frames, ``M`` muscles, ``C`` unlocked coordinates,
``A`` reserve/residual actuators, ``N = M + A`` stacked unknowns.

At frame ``k`` the unknowns are the activations ``a`` (M,) and the actuator
controls ``e`` (A,), stacked as ``x = [a; e]``. Muscle force is
``F = passive + a * capacity`` (N) and actuator force is ``e * optimal_force``
(N or N m). The equilibrium of every unlocked coordinate ``i``,

    sum_j R[k, j, i] F_j + sum_r S[k, r, i] optimal_force_r e_r + tau_passive[k, i] = tau[k, i],

is linear in ``x``: ``B_k x = c_k`` with

    B_k = [R_k^T diag(capacity_k) | S_k^T diag(optimal_force)]   (C, N)
    c_k = tau_k - tau_passive_k - R_k^T passive_k                (C,)

Moment arms follow OpenSim's sign, ``r = -dL/dq`` (Sherman, Seth & Delp 2013,
"What is a moment arm?"), so a positive muscle force with a positive moment arm
produces a positive generalized force. This is the problem of Crowninshield &
Brand (1981) and of OpenSim's StaticOptimization analysis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from bonemech.errors import DataError

__all__ = ["ActuatorControls", "StaticOptimizationProblem", "actuator_controls", "static_optimization_problem"]


def _as_array(name: str, value, shape: tuple[int, ...], dims: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{name}: expected a numeric array of shape {dims} = {shape}, "
                        f"found {type(value).__name__}") from None
    if arr.shape != shape:
        raise DataError(f"{name}: expected shape {dims} = {shape}, found {arr.shape}; "
                        f"check the order of the axes (time first)")
    return arr


def _check_finite(name: str, arr: np.ndarray, columns: Sequence[str] | None = None,
                  allow_inf: bool = False) -> None:
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if not bad.any():
        return
    idx = np.argwhere(bad)[0]
    what = "NaN" if np.isnan(arr[tuple(idx)]) else "infinite value"
    if arr.ndim == 1:
        col = columns[idx[0]] if columns is not None else str(idx[0])
        raise DataError(f"{name}: {what} at column {col!r} (index {idx[0]}); "
                        f"{int(bad.sum())} bad value(s) in all; fill or drop them before solving")
    where = f"frame {idx[0]}"
    if arr.ndim >= 2 and columns is not None:
        where += f", column {columns[idx[-1]]!r} (index {idx[-1]})"
    elif arr.ndim >= 2:
        where += f", index {tuple(int(i) for i in idx[1:])}"
    raise DataError(f"{name}: {what} at {where}; {int(bad.sum())} bad value(s) in all; "
                    f"fill or drop those frames before solving")


@dataclass(frozen=True, eq=False)
class StaticOptimizationProblem:
    """Arrays of a static-optimization problem over ``F`` frames.

    Parameters
    ----------
    time : ndarray, shape (F,)
        Time stamps, s.
    moment_arms : ndarray, shape (F, M, C)
        ``R[k, j, i]``, moment arm of muscle ``j`` about coordinate ``i``, m (dimensionless
        for translational coordinates), ``r = -dL/dq``.
    passive : ndarray, shape (F, M)
        Passive (activation-independent) muscle force, N.
    capacity : ndarray, shape (F, M)
        Active force at full activation, N (``F = passive + a * capacity``).
    tau : ndarray, shape (F, C)
        Inverse-dynamics generalized forces, N m or N.
    actuator_map : ndarray, shape (F, A, C), optional
        ``S[k, r, i]``: generalized force on coordinate ``i`` per unit force of actuator ``r``
        (1 at its coordinate for a CoordinateActuator). Default: no actuators.
    optimal_force : ndarray, shape (A,)
        Actuator optimal force, N or N m (control = force / optimal force, OpenSim's convention).
    min_control, max_control : ndarray, shape (A,)
        Actuator control bounds (may be infinite).
    tau_passive : ndarray, shape (F, C), optional
        Passive generalized forces (ligaments, passive joint moments); default 0.
    min_activation, max_activation : ndarray, shape (M,)
        Activation bounds; default 0 and 1 (OpenSim muscles often use ``min_control = 0.01``).
    max_isometric_force : ndarray, shape (M,), optional
        ``F_max`` of each muscle, N; needed by the normalised force cost.
    muscle_names, coordinate_names, actuator_names : tuple of str
        Names; default ``muscle_0``, ... .
    invalid_frames : {"raise", "mark"}
        What a NaN or infinite value in a per-frame array (moment arms, passive, capacity,
        tau, tau_passive, actuator map) does: ``"raise"`` a :class:`DataError`;
        ``"mark"`` that frame, whose bad values become 0 and whose reason (array, muscle or
        coordinate, time) goes into ``frame_errors``: the solver reports it infeasible
        with that reason and the other frames are solved.
    frame_errors : ndarray of str (F,), optional
        Per frame, why its data cannot be solved ("" for a good frame). Filled by
        ``invalid_frames="mark"``; may also be given (e.g. with the coordinates outside
        their range that caused it).
    """

    time: np.ndarray
    moment_arms: np.ndarray
    passive: np.ndarray
    capacity: np.ndarray
    tau: np.ndarray
    actuator_map: np.ndarray | None = None
    optimal_force: np.ndarray | None = None
    min_control: np.ndarray | None = None
    max_control: np.ndarray | None = None
    tau_passive: np.ndarray | None = None
    min_activation: np.ndarray | None = None
    max_activation: np.ndarray | None = None
    max_isometric_force: np.ndarray | None = None
    muscle_names: tuple[str, ...] = field(default=())
    coordinate_names: tuple[str, ...] = field(default=())
    actuator_names: tuple[str, ...] = field(default=())
    invalid_frames: str = "raise"
    frame_errors: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        try:
            R = np.asarray(self.moment_arms, dtype=float)
        except (TypeError, ValueError):
            raise DataError("moment_arms: expected a numeric array of shape (n_frames, n_muscles, "
                            f"n_coords), found {type(self.moment_arms).__name__}") from None
        if R.ndim != 3:
            raise DataError(f"moment_arms: expected 3 axes (n_frames, n_muscles, n_coords), "
                            f"found shape {R.shape}")
        F, M, C = R.shape
        if F == 0 or C == 0:
            raise DataError(f"moment_arms: need at least one frame and coordinate, found shape {R.shape}")
        set_("moment_arms", R)
        set_("time", _as_array("time", self.time, (F,), "(n_frames,)"))
        if F > 1 and (np.diff(self.time) <= 0).any():
            k = int(np.argmax(np.diff(self.time) <= 0))
            raise DataError(f"time: expected strictly increasing stamps, found {self.time[k + 1]!r} "
                            f"after {self.time[k]!r} at frame {k + 1}")
        set_("passive", _as_array("passive", self.passive, (F, M), "(n_frames, n_muscles)"))
        set_("capacity", _as_array("capacity", self.capacity, (F, M), "(n_frames, n_muscles)"))
        set_("tau", _as_array("tau", self.tau, (F, C), "(n_frames, n_coords)"))
        tp = np.zeros((F, C)) if self.tau_passive is None else self.tau_passive
        set_("tau_passive", _as_array("tau_passive", tp, (F, C), "(n_frames, n_coords)"))

        if self.actuator_map is None:
            S = np.zeros((F, 0, C))
        else:
            S = np.asarray(self.actuator_map, dtype=float)
            if S.ndim != 3 or S.shape[0] != F or S.shape[2] != C:
                raise DataError(f"actuator_map: expected shape (n_frames, n_actuators, n_coords) = "
                                f"({F}, A, {C}), found {S.shape}")
        set_("actuator_map", S)
        A = S.shape[1]
        if M + A == 0:
            raise DataError("moment_arms/actuator_map: need at least one muscle or actuator, found none")
        of = np.ones(A) if self.optimal_force is None else self.optimal_force
        set_("optimal_force", _as_array("optimal_force", of, (A,), "(n_actuators,)"))
        lo = np.full(A, -np.inf) if self.min_control is None else self.min_control
        hi = np.full(A, np.inf) if self.max_control is None else self.max_control
        set_("min_control", _as_array("min_control", lo, (A,), "(n_actuators,)"))
        set_("max_control", _as_array("max_control", hi, (A,), "(n_actuators,)"))
        amin = np.zeros(M) if self.min_activation is None else self.min_activation
        amax = np.ones(M) if self.max_activation is None else self.max_activation
        set_("min_activation", _as_array("min_activation", amin, (M,), "(n_muscles,)"))
        set_("max_activation", _as_array("max_activation", amax, (M,), "(n_muscles,)"))
        if self.max_isometric_force is not None:
            set_("max_isometric_force", _as_array("max_isometric_force", self.max_isometric_force,
                                                  (M,), "(n_muscles,)"))

        for attr, n, stem in (("muscle_names", M, "muscle"), ("coordinate_names", C, "coord"),
                              ("actuator_names", A, "actuator")):
            names = tuple(str(s) for s in getattr(self, attr)) or tuple(f"{stem}_{i}" for i in range(n))
            if len(names) != n:
                raise DataError(f"{attr}: expected {n} names (one per {stem}), found {len(names)}")
            if len(set(names)) != n:
                dup = sorted({s for s in names if names.count(s) > 1})
                raise DataError(f"{attr}: names must be unique, found duplicates {dup}")
            set_(attr, names)

        mus, crd, act = self.muscle_names, self.coordinate_names, self.actuator_names
        _check_finite("time", self.time)
        if self.invalid_frames not in ("raise", "mark"):
            raise DataError(f"invalid_frames: expected 'raise' or 'mark', found {self.invalid_frames!r}")
        errs = np.full(F, "", dtype=object)
        if self.frame_errors is not None:
            fe = np.asarray(self.frame_errors, dtype=object)
            if fe.shape != (F,):
                raise DataError(f"frame_errors: expected shape (n_frames,) = ({F},), found {fe.shape}")
            errs[:] = [str(e) for e in fe]
        per_frame = (("moment_arms", R, "moment arm of muscle {j} about {c}"),
                     ("passive", self.passive, "passive force of muscle {j}"),
                     ("capacity", self.capacity, "active force capacity of muscle {j}"),
                     ("tau", self.tau, "inverse-dynamics generalized force at {c}"),
                     ("tau_passive", self.tau_passive, "passive generalized force at {c}"),
                     ("actuator_map", S, "generalized force of actuator {a} at {c}"))
        if self.invalid_frames == "raise":
            for name, arr, _ in per_frame:
                cols = mus if name in ("passive", "capacity") else crd if name.startswith("tau") else None
                _check_finite(name, arr, cols)
        else:
            fixed = {}
            for name, arr, what in per_frame:
                bad = ~np.isfinite(arr)
                if not bad.any():
                    continue
                arr = np.where(bad, 0.0, arr)
                fixed[name] = arr
                for k in np.flatnonzero(bad.reshape(F, -1).any(axis=1)):
                    idx = np.argwhere(bad[k])[0]
                    val = getattr(self, name)[k][tuple(idx)] if name != "moment_arms" else R[k][tuple(idx)]
                    j = c = a = ""
                    if name in ("passive", "capacity"):
                        j = repr(mus[idx[0]])
                    elif name == "moment_arms":
                        j, c = repr(mus[idx[0]]), repr(crd[idx[1]])
                    elif name == "actuator_map":
                        a, c = repr(act[idx[0]]), repr(crd[idx[1]])
                    else:
                        c = repr(crd[idx[0]])
                    msg = f"t = {self.time[k]:.6g} s: {what.format(j=j, c=c, a=a)} is {float(val)!r}"
                    errs[k] = f"{errs[k]}; {msg}" if errs[k] else msg
            for name, arr in fixed.items():
                set_(name, arr)
                if name == "moment_arms":
                    R = arr
                if name == "actuator_map":
                    S = arr
        set_("frame_errors", errs.astype(str))
        _check_finite("optimal_force", self.optimal_force, act)
        _check_finite("min_control", self.min_control, act, allow_inf=True)
        _check_finite("max_control", self.max_control, act, allow_inf=True)
        _check_finite("min_activation", self.min_activation, mus)
        _check_finite("max_activation", self.max_activation, mus)
        if (self.capacity < 0).any():
            k, j = np.argwhere(self.capacity < 0)[0]
            raise DataError(f"capacity: expected >= 0 N, found {self.capacity[k, j]!r} at frame {k}, "
                            f"muscle {mus[j]!r}")
        if (self.optimal_force <= 0).any():
            r = int(np.argmax(self.optimal_force <= 0))
            raise DataError(f"optimal_force: expected > 0, found {self.optimal_force[r]!r} for "
                            f"actuator {act[r]!r}")
        for lo_name, hi_name, names in (("min_control", "max_control", act),
                                        ("min_activation", "max_activation", mus)):
            lo_, hi_ = getattr(self, lo_name), getattr(self, hi_name)
            if (lo_ > hi_).any():
                r = int(np.argmax(lo_ > hi_))
                raise DataError(f"{lo_name}/{hi_name}: expected {lo_name} <= {hi_name}, found "
                                f"{lo_[r]!r} > {hi_[r]!r} for {names[r]!r}")
        if self.max_isometric_force is not None:
            _check_finite("max_isometric_force", self.max_isometric_force, mus)
            if (self.max_isometric_force <= 0).any():
                j = int(np.argmax(self.max_isometric_force <= 0))
                raise DataError(f"max_isometric_force: expected > 0 N, found "
                                f"{self.max_isometric_force[j]!r} for muscle {mus[j]!r}")

    # --- sizes -----------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self.moment_arms.shape[0]

    @property
    def n_muscles(self) -> int:
        return self.moment_arms.shape[1]

    @property
    def n_coords(self) -> int:
        return self.moment_arms.shape[2]

    @property
    def n_actuators(self) -> int:
        return self.actuator_map.shape[1]

    @property
    def n_unknowns(self) -> int:
        return self.n_muscles + self.n_actuators

    # --- the linear equality B x = c and the box -------------------------------------------
    def equality(self, frames=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """Equilibrium as ``B x = c`` for the given frames.

        Returns
        -------
        B : ndarray, shape (n, C, N)
            Generalized force per unit activation (N m) and per unit control.
        c : ndarray, shape (n, C)
            Generalized force the activations and controls must produce, N m or N.
        """
        R = self.moment_arms[frames]
        S = self.actuator_map[frames]
        M = R.shape[1]
        # the same products as [R * capacity, S * optimal_force], written once into B (n, C, N)
        B = np.empty((R.shape[0], R.shape[2], M + S.shape[1]))
        np.multiply(np.swapaxes(R, 1, 2), self.capacity[frames][:, None, :], out=B[:, :, :M])
        np.multiply(np.swapaxes(S, 1, 2), self.optimal_force[None, None, :], out=B[:, :, M:])
        c = (self.tau[frames] - self.tau_passive[frames]
             - np.einsum("kjc,kj->kc", R, self.passive[frames]))
        return B, c

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of ``x = [a; e]``, shape (N,)."""
        return np.concatenate([self.min_activation, self.min_control])

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of ``x = [a; e]``, shape (N,)."""
        return np.concatenate([self.max_activation, self.max_control])

    def muscle_forces(self, activations: np.ndarray) -> np.ndarray:
        """Muscle forces ``passive + a * capacity``, N, shape (F, M)."""
        return self.passive + activations * self.capacity

    def residual(self, activations: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """Equilibrium residual ``sum R F + S f e + tau_passive - tau``, shape (F, C)."""
        Fm = self.muscle_forces(activations)
        return (np.einsum("kjc,kj->kc", self.moment_arms, Fm)
                + np.einsum("krc,kr->kc", self.actuator_map, controls * self.optimal_force)
                + self.tau_passive - self.tau)

    def subset(self, frames) -> "StaticOptimizationProblem":
        """The same problem restricted to some frames (index array or slice)."""
        idx = np.arange(self.n_frames)[frames]
        return StaticOptimizationProblem(
            time=self.time[idx], moment_arms=self.moment_arms[idx], passive=self.passive[idx],
            capacity=self.capacity[idx], tau=self.tau[idx], actuator_map=self.actuator_map[idx],
            optimal_force=self.optimal_force, min_control=self.min_control,
            max_control=self.max_control, tau_passive=self.tau_passive[idx],
            min_activation=self.min_activation, max_activation=self.max_activation,
            max_isometric_force=self.max_isometric_force, muscle_names=self.muscle_names,
            coordinate_names=self.coordinate_names, actuator_names=self.actuator_names,
            frame_errors=self.frame_errors[idx])


@dataclass(frozen=True)
class ActuatorControls:
    """The actuators of a problem (residuals, reserves): ``names`` (A,), ``optimal_force`` (A,)
    N or N m, control bounds ``min_control``, ``max_control`` (A,), and ``map`` (F, A, C) or
    (A, C): generalized force on each coordinate (all the model's) per unit actuator force."""

    names: tuple[str, ...]
    optimal_force: np.ndarray
    min_control: np.ndarray
    max_control: np.ndarray
    map: np.ndarray


def actuator_controls(model, actuators, kinematics) -> ActuatorControls | None:
    """:class:`ActuatorControls` of the enabled actuators of an
    :class:`~bonemech.io.actuators.ActuatorSet` at the poses ``kinematics`` (F frames);
    None when it has none enabled (:func:`bonemech.mechanics.actuators.actuator_map`)."""
    from bonemech.mechanics.actuators import actuator_map, enabled_arrays

    if actuators is None:
        return None
    names, fopt, cmin, cmax = enabled_arrays(actuators)
    if not names:
        return None
    return ActuatorControls(names, fopt, cmin, cmax, actuator_map(model, actuators, kinematics))


def static_optimization_problem(
    time: np.ndarray,
    moment_arms: np.ndarray,
    tau: np.ndarray,
    bounds,
    *,
    muscles=slice(None),
    coordinates=slice(None),
    actuators: ActuatorControls | None = None,
    tau_passive: np.ndarray | None = None,
    min_activation: np.ndarray | None = None,
    max_activation: np.ndarray | None = None,
    max_isometric_force: np.ndarray | None = None,
    muscle_names: Sequence[str] = (),
    coordinate_names: Sequence[str] = (),
    invalid_frames: str = "raise",
) -> StaticOptimizationProblem:
    """The static-optimization problem of muscle force bounds, actuators and the equilibrium of
    the chosen coordinates: the one builder of the workflows and the studies.

    Parameters
    ----------
    time : ndarray (F,)
        s.
    moment_arms : ndarray (F, M, C)
        Moment arms of all muscles about all coordinates, m (``r = -dL/dq``).
    tau : ndarray (F, C)
        Inverse-dynamics generalized forces, N m or N.
    bounds : ForceBounds or (passive, capacity)
        Muscle forces ``F = passive + a * capacity`` (F, M) N: a
        :class:`~bonemech.muscle.bounds.ForceBounds` (its ``passive`` and ``active_capacity``)
        or the two arrays.
    muscles : index, optional
        The muscles taking part (indices, boolean mask or slice of the M); default all.
    coordinates : index, optional
        The coordinates whose equilibrium holds (e.g. the unlocked, independent ones); default all.
    actuators : ActuatorControls, optional
        Residual and reserve actuators; their ``map`` is over all C coordinates.
    tau_passive : ndarray (F, C'), optional
        Passive generalized forces of the chosen coordinates (ligaments), N m or N.
    min_activation, max_activation, max_isometric_force : ndarray (M',), optional
        Of the chosen muscles (defaults: 0, 1, none).
    muscle_names, coordinate_names : sequence of str
        Of the chosen muscles and coordinates.
    invalid_frames : {"raise", "mark"}
        See :class:`StaticOptimizationProblem`.

    Returns
    -------
    StaticOptimizationProblem
    """
    if hasattr(bounds, "active_capacity"):
        passive, capacity = bounds.passive, bounds.active_capacity
    else:
        passive, capacity = bounds
    passive, capacity = np.asarray(passive), np.asarray(capacity)
    R = np.asarray(moment_arms)[:, muscles][:, :, coordinates]
    S = None
    if actuators is not None:
        S = np.asarray(actuators.map)
        S = S[..., coordinates] if S.ndim == 3 else np.broadcast_to(S[:, coordinates], (R.shape[0],) +
                                                                       S[:, coordinates].shape)
    return StaticOptimizationProblem(
        time=time,
        moment_arms=R,
        passive=passive[:, muscles],
        capacity=capacity[:, muscles],
        tau=np.asarray(tau)[:, coordinates],
        actuator_map=S,
        optimal_force=actuators.optimal_force if actuators is not None else None,
        min_control=actuators.min_control if actuators is not None else None,
        max_control=actuators.max_control if actuators is not None else None,
        tau_passive=tau_passive,
        min_activation=min_activation,
        max_activation=max_activation,
        max_isometric_force=max_isometric_force,
        muscle_names=tuple(muscle_names),
        coordinate_names=tuple(coordinate_names),
        actuator_names=tuple(actuators.names) if actuators is not None else (),
        invalid_frames=invalid_frames,
    )
