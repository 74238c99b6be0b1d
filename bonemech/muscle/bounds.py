"""Muscle force bounds for static optimization: F = passive + a * active_capacity.

Shapes: inputs ``l_mtu``, ``v_mtu`` (n_frames, n_muscles) in m and m/s, ``time``
(n_frames,) in s; every bound (n_frames, n_muscles) in N along the tendon, with
``force_min = passive`` and ``force_max = passive + active_capacity`` (a in [0, 1]).

Modes (``MODES`` maps the name to its function):

``"constant"``
    F in [0, F_max]: no force-length-velocity, rigid tendon -- the "static-muscle"
    model of Wiseman, Charles & Hutchinson (2024, seed 003).
``"rigid_flv"``
    OpenSim StaticOptimization with ``use_muscle_physiology``: rigid-tendon fibre
    length and velocity, capacity ``F_max f_L f_V cos(alpha)`` at a = 1 as each
    muscle class's ``calcInextensibleTendonActiveFiberForce`` computes it, OpenSim's
    defects included (:func:`static_optimization_capacity`; option
    ``opensim_defects=False`` corrects them; matches OpenSim 4.6 to 1e-10 F_max,
    tests/muscle/test_bounds.py). The passive fibre force is
    excluded, as OpenSim's static optimization does, unless
    ``include_passive=True`` adds ``F_max f_PE cos(alpha)``.
``"equilibrium"``
    Elastic tendon, fibre and tendon in equilibrium at a = 0 (force_min) and
    a = 1 (force_max), the "dynamic-muscle" model of seed 003; with ``v_mtu``
    OpenSim's stiffness-sharing fibre speed is used (``velocity=False`` for
    isometric). The elastic modes always include the passive force: it is part
    of the tendon force.
``"hill_integrated"``
    Munih & Kralj (1996, seed 004): tendon forces from integrating activation and
    contraction dynamics through the whole motion with u = 0 (F_Tmin) and u = 1
    (F_Tmax). Options ``start`` ("steady": each run starts at its own steady
    activation, 0-floor or 1; "rest": both start at the minimum activation),
    ``tau_act``, ``tau_deact``, ``activation_form``.
``"reachable"``
    Bounds that respect activation dynamics between frames: the forces reachable
    within one step from the previous frame's state with u = 0 and u = 1. Needs
    the solved forces of the previous frames, so the QP layer drives the bounds
    frame by frame. Two tendon models (option ``tendon``):

    * ``"rigid"`` (the default, :class:`RigidReachableBounds`): ``rigid_flv``'s
      force-length-velocity capacity at each frame, with the activation restricted to
      [a(u=0), a(u=1)] one step after the previous frame's activation (exact
      activation step, :func:`bonemech.muscle.activation.activation_step`); frame 0
      has OpenSim's static range [a_min, 1]. So it is ``rigid_flv`` plus
      activation dynamics: every frame it solves, ``rigid_flv`` solves too.
    * ``"elastic"`` (:class:`ReachableBounds`): the state is activation and fibre
      length, the step integrates contraction dynamics (backward-Euler fibre)
      with u = 0 and u = 1 -- slower, and much tighter (an elastic tendon lets
      the force rise only as fast as the fibre can shorten).

    ``force_bounds(..., mode="reachable", forces=F)`` replays a solved force
    trajectory F (n_frames, n_muscles) and returns the bounds each frame had.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bonemech.errors import DataError
from bonemech.muscle.activation import activation_step, check_frames_muscles, time_constants
from bonemech.muscle.contraction import (
    _Residual,
    _solve_fiber_length,
    check_lengths,
    equilibrium_fiber_length,
    fiber_forces,
    get_curves,
    integrate_contraction,
    rigid_tendon_fiber_kinematics,
    validate,
)
from bonemech.muscle.inverse import (
    activation_from_force,
    excitation_from_activation,
    fiber_length_from_tendon_force,
)


@dataclass
class ForceBounds:
    """Bounds of every muscle at every frame, N along the tendon, (n_frames, n_muscles).

    F = passive + a * active_capacity for a in [0, 1];
    force_min = passive, force_max = passive + active_capacity.
    ``extras`` holds mode-specific arrays (fibre lengths, ...).
    """

    mode: str
    passive: np.ndarray
    active_capacity: np.ndarray
    force_min: np.ndarray
    force_max: np.ndarray
    extras: dict = field(default_factory=dict)


def _from_min_max(mode, fmin, fmax, extras) -> ForceBounds:
    return ForceBounds(mode, fmin, fmax - fmin, fmin, fmax, extras)


# ------------------------------------------------------------------- modes
def _constant(params, l, v, t, curves, include_passive, **opts):
    F0 = np.broadcast_to(np.asarray(params.max_isometric_force, float), l.shape).copy()
    z = np.zeros_like(F0)
    return ForceBounds("constant", z, F0, z.copy(), F0.copy(), {})


def static_optimization_capacity(params, curves, l_mtu, v_mtu, *, opensim_defects: bool = True):
    """Active force at a = 1 along the tendon with a rigid tendon, as each OpenSim 4.6
    muscle class's ``calcInextensibleTendonActiveFiberForce`` computes it (the muscle
    strength StaticOptimization uses with ``use_muscle_physiology``).

    Fibre length ``sqrt(h^2 + (l_MTU - l_s)^2)``, or the pennation model's minimum when
    the along-tendon length is below the minimum's projection
    (MuscleFixedWidthPennationModel::calcFiberLength; De Groote-Fregly muscles take the
    square root always), fibre velocity ``v_MTU cos(alpha)``, then per class:

    * Thelen2003Muscle: ``F_max f_L f_V cos(alpha)``, 0 when the fibre is at or
      below the pennation model's minimum length (Thelen2003Muscle.cpp).
    * Millard2012 muscles: ``F_max f_L f_V cos(alpha')``, 0 at or below the muscle's
      minimum fibre length. OpenSim's calcActiveFiberForceAlongTendon
      (Millard2012EquilibriumMuscle.cpp) evaluates the pennation angle at the
      *normalised* fibre length, ``alpha' = asin(h / (l_M / l_o))``, not at the
      fibre length: a defect (cos(alpha') is nearly 1, so short, pennated fibres come
      out up to ~45% stronger than their geometry allows). Matched by default;
      ``opensim_defects=False`` uses ``alpha`` at the fibre length.
    * DeGrooteFregly2016Muscle: ``F_max f_L f_V``, the active force along the
      *fibre* (MuscleDynamicsInfo::activeFiberForce, DeGrooteFregly2016Muscle.cpp),
      not projected on the tendon: a defect, matched by default; corrected with
      ``opensim_defects=False`` (times cos(alpha)).

    Returns
    -------
    capacity, fiber_length, cos_pennation, fiber_velocity : ndarray (n_frames, n_muscles)
        N along the tendon, m, -, m/s (cos_pennation and fiber_velocity of the
        fibre's true pennation angle).
    """
    from bonemech.muscle.pennation import (fiber_length_from_along_tendon, minimum_fiber_length,
                                           minimum_fiber_length_along_tendon, parallelogram_height,
                                           pennation_angle, pennation_minimum_fiber_length)

    l = np.asarray(l_mtu, float)
    lo = np.asarray(params.optimal_fiber_length, float)
    F0 = np.asarray(params.max_isometric_force, float)
    vmax = np.asarray(params.max_contraction_velocity, float)
    h = parallelogram_height(params)
    fam = np.asarray(curves.family)
    millard, degroote = fam == "millard2012", fam == "degroote2016"
    pen_min = pennation_minimum_fiber_length(params)
    x = l - np.asarray(params.tendon_slack_length, float)
    root = fiber_length_from_along_tendon(x, h)
    lm = np.where(degroote | (x >= minimum_fiber_length_along_tendon(params)), root, pen_min)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_dg = np.where(root > 0, x / root, 1.0)
    cos_a = np.where(degroote, cos_dg, np.cos(pennation_angle(lm, params)))
    vf = np.asarray(v_mtu, float) * cos_a
    ln = lm / lo
    fl = curves.active_force_length(ln)
    fv = curves.force_velocity(vf / (vmax * lo), 0, 1.0)
    if opensim_defects:
        # Millard: pennation at the normalised length (see above); De Groote: along the fibre
        cos_f = np.where(millard, np.cos(pennation_angle(ln, params)), cos_a)
        cos_f = np.where(degroote, 1.0, cos_f)
    else:
        cos_f = cos_a
    lmin = np.where(millard, minimum_fiber_length(params, curves), pen_min)
    alive = degroote | (lm > lmin)
    cap = np.where(alive, F0 * fl * fv * cos_f, 0.0)
    return cap, lm, cos_a, vf


def _rigid_flv(params, l, v, t, curves, include_passive, opensim_defects=True, **opts):
    if v is None:
        raise DataError("mode 'rigid_flv' needs v_mtu (n_frames, n_muscles) in m/s")
    from bonemech.muscle.contraction import passive_force_along_tendon
    from bonemech.muscle.pennation import minimum_fiber_length

    cap, lm, cos_a, vf = static_optimization_capacity(params, curves, l, v, opensim_defects=opensim_defects)
    lo = np.asarray(params.optimal_fiber_length, float)
    # OpenSim's fibre is 0 long when an unpennated muscle is shorter than its tendon (the
    # pennation model's minimum h / sin(max angle) is 0): the passive force takes the
    # class's minimum fibre length instead, never 0 (0/0 in the pennation angle)
    lm_p = np.maximum(lm, np.maximum(minimum_fiber_length(params, curves), 1e-9 * lo))
    fpe = passive_force_along_tendon(params, curves, lm_p)
    passive = fpe if include_passive else np.zeros_like(lm)
    extras = dict(
        fiber_length=lm, norm_fiber_length=lm / lo, cos_pennation=cos_a,
        fiber_velocity=vf, passive_force=fpe,
    )
    return ForceBounds("rigid_flv", passive, cap, passive, passive + cap, extras)


def _equilibrium(params, l, v, t, curves, include_passive, velocity=True, **opts):
    vv = v if velocity else None
    lm0 = equilibrium_fiber_length(params, curves, l, 0.0, vv)
    lm1 = equilibrium_fiber_length(params, curves, l, 1.0, vv)
    f0 = fiber_forces(params, curves, lm0, 0.0, None, l).tendon_force
    f1 = fiber_forces(params, curves, lm1, 1.0, None, l).tendon_force
    return _from_min_max("equilibrium", f0, f1, dict(fiber_length_min=lm0, fiber_length_max=lm1))


def _hill_integrated(params, l, v, t, curves, include_passive, start="steady", tau_act=None,
                     tau_deact=None, activation_form="thelen", **opts):
    if t is None:
        raise DataError("mode 'hill_integrated' needs time (n_frames,) in s")
    if start not in ("steady", "rest"):
        raise DataError(f"start must be 'steady' or 'rest'; found {start!r}")
    n = params.n_muscles
    a_min = np.asarray(params.minimum_activation, float)
    # both excitations in one integration: stack them as 2 n columns
    p2 = params.subset(np.r_[np.arange(n), np.arange(n)])
    c2 = _stack_curves(curves, p2)
    u = np.r_[np.zeros(n), np.ones(n)]
    a0 = np.r_[a_min, a_min if start == "rest" else np.ones(n)]
    res = integrate_contraction(p2, np.hstack([l, l]), t, u, curves=c2, a0=a0, tau_act=_dup(tau_act, n),
                                tau_deact=_dup(tau_deact, n), activation_form=activation_form)
    ft = res.tendon_force
    return _from_min_max("hill_integrated", ft[:, :n], ft[:, n:], dict(
        fiber_length_min=res.fiber_length[:, :n], fiber_length_max=res.fiber_length[:, n:],
        activation_min=res.activation[:, :n], activation_max=res.activation[:, n:]))


def _dup(x, n):
    if x is None or np.ndim(x) == 0:
        return x
    x = np.asarray(x, float)
    if x.shape != (n,):
        raise DataError(f"time constant overrides must be scalars or shape ({n},); found shape {x.shape}")
    return np.r_[x, x]


def _stack_curves(curves, p2):
    if hasattr(curves, "repeated"):  # curve sets that stack themselves (bonemech.muscle.tiled.TiledCurves)
        return curves.repeated(2)
    from bonemech.muscle.curves import curves_for

    fam = tuple(curves.family) * 2 if hasattr(curves, "family") else None
    return curves_for(p2, fam)


def _reachable(params, l, v, t, curves, include_passive, forces=None, tendon="rigid", **opts):
    if forces is None:
        raise DataError(
            "mode 'reachable' needs the solved forces of the previous frames: pass forces= "
            "(n_frames, n_muscles) in N to replay a solution, or drive RigidReachableBounds / ReachableBounds "
            "frame by frame (bounds_at, then advance with the chosen force)"
        )
    if tendon not in ("rigid", "elastic"):
        raise DataError(f"tendon: expected 'rigid' or 'elastic', found {tendon!r}")
    F = np.asarray(forces, float)
    check_frames_muscles("forces", F, l.shape[0], params.n_muscles)
    if tendon == "rigid":
        rr = RigidReachableBounds(params, l, v, t, curves, include_passive=include_passive, **opts)
        out = np.empty((4,) + l.shape)
        a = None
        for k in range(l.shape[0]):  # sequential: frame k's range starts from frame k-1's activation
            out[:, k] = rr.bounds_at(k, a)
            a = rr.activation_of(k, F[k])
        return ForceBounds("reachable", out[0], out[1], out[2], out[3], {"tendon": "rigid"})
    rb = ReachableBounds(params, l, v, t, curves, **opts)
    out = np.empty((4,) + l.shape)
    out[:, 0] = rb.first_frame_bounds()
    st = rb.state_from_force(0, F[0])
    for k in range(1, l.shape[0]):  # sequential: frame k starts from the state after frame k-1
        out[:, k] = rb.bounds_at(k, st)
        st = rb.advance(k, st, F[k])
    return ForceBounds("reachable", out[0], out[1], out[2], out[3], {})


MODES = {
    "constant": _constant,
    "rigid_flv": _rigid_flv,
    "equilibrium": _equilibrium,
    "hill_integrated": _hill_integrated,
    "reachable": _reachable,
}


def force_bounds(params, l_mtu, v_mtu=None, time=None, mode: str = "rigid_flv", *, curves=None,
                 include_passive: bool = False, **options) -> ForceBounds:
    """Force bounds of every muscle at every frame (see the module docstring for modes).

    Parameters
    ----------
    params : MuscleParameters
    l_mtu : (n_frames, n_muscles), m
    v_mtu : (n_frames, n_muscles), m/s (lengthening positive)
    time : (n_frames,), s (needed by "hill_integrated" and "reachable")
    mode : one of ``MODES``
    curves : CurveSet, optional (default: the family of each muscle's class)
    include_passive : bool
        "rigid_flv" only: add the passive fibre force as ``passive``.
    **options : mode options (see the module docstring)

    Raises
    ------
    ModelError for nonsense parameters (naming the muscle); DataError for
    mismatched shapes (naming the argument and the shapes) or a missing input.
    """
    if mode not in MODES:
        raise DataError(f"unknown bounds mode {mode!r}; expected one of {', '.join(MODES)}")
    validate(params)
    l, v, t = check_lengths(params, l_mtu, v_mtu, time)
    if mode != "constant":
        curves = get_curves(params, curves)
    return MODES[mode](params, l, v, t, curves, include_passive, **options)


# --------------------------------------------------------------- reachable
class RigidReachableBounds:
    """Reachable bounds with a rigid tendon: ``rigid_flv`` plus activation dynamics.

    At frame k the force is ``passive[k] + a * capacity[k]`` (the rigid_flv capacity,
    OpenSim's ``use_muscle_physiology``) with ``a`` in ``activation_range(k, a_prev)``:
    [a(u=0), a(u=1)] after one step of ``t_k - t_{k-1}`` from the previous frame's
    activation ``a_prev`` (exact step of :func:`~bonemech.muscle.activation.activation_step`;
    the minimum activation is the floor). Frame 0 (or ``a_prev=None``) has the static range
    [minimum activation, 1]: the muscles start able to produce the first frame's moments.

    Parameters
    ----------
    params, l_mtu (n_frames, n_muscles) m, v_mtu (n_frames, n_muscles) m/s, time (n_frames,) s,
    curves, include_passive : as for ``rigid_flv``
    tau_act, tau_deact, activation_form : see :mod:`bonemech.muscle.activation`
    """

    def __init__(self, params, l_mtu, v_mtu, time, curves=None, *, include_passive: bool = False, tau_act=None,
                 tau_deact=None, activation_form: str = "thelen"):
        validate(params)
        self.params = params
        self.curves = get_curves(params, curves)
        l, v, t = check_lengths(params, l_mtu, v_mtu, time)
        if t is None or t.size < 1:
            raise DataError("RigidReachableBounds needs time (n_frames,)")
        if v is None:
            raise DataError("RigidReachableBounds needs v_mtu (n_frames, n_muscles) in m/s")
        rig = _rigid_flv(params, l, v, t, self.curves, include_passive)
        self.passive, self.capacity = rig.passive, rig.active_capacity
        self.time = t
        self.tau_act, self.tau_deact = time_constants(params, tau_act, tau_deact)
        self.form = activation_form
        self.a_min = np.asarray(params.minimum_activation, float)
        self._u01 = np.array([[0.0], [1.0]])

    def activation_range(self, k: int, a_prev=None):
        """(a_lo, a_hi), each (n_muscles,), at frame k from the activation ``a_prev`` at k-1."""
        if k == 0 or a_prev is None:
            return self.a_min.copy(), np.ones_like(self.a_min)
        dt = self.time[k] - self.time[k - 1]
        a = np.asarray(a_prev, float)
        # u = 0 and u = 1 in one call (rows 0 and 1)
        both = activation_step(np.broadcast_to(a, (2, a.size)), self._u01, dt, self.tau_act, self.tau_deact,
                               self.form, self.a_min)
        lo, hi = both[0], both[1]
        return lo, np.maximum(hi, lo)

    def bounds_at(self, k: int, a_prev=None):
        """(passive, capacity, force_min, force_max) at frame k, each (n_muscles,) in N."""
        lo, hi = self.activation_range(k, a_prev)
        pas, cap = self.passive[k], self.capacity[k]
        return pas, cap, pas + lo * cap, pas + hi * cap

    def activation_of(self, k: int, force) -> np.ndarray:
        """The activation carrying tendon force ``force`` (n_muscles,) N at frame k (clipped to
        [minimum activation, 1]; a muscle without capacity keeps the minimum)."""
        F = np.asarray(force, float)
        cap = self.capacity[k]
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(cap > 0, (F - self.passive[k]) / cap, self.a_min)
        return np.clip(np.nan_to_num(a, nan=0.0), self.a_min, 1.0)


@dataclass
class MuscleState:
    """Activation and fibre length (m) of every muscle, (n_muscles,) each."""

    activation: np.ndarray
    fiber_length: np.ndarray


class ReachableBounds:
    """Frame-by-frame bounds that respect activation and contraction dynamics.

    From the state at frame k-1 (activation, fibre length), holding u = 0 or
    u = 1 over [t_{k-1}, t_k] gives the least and the largest tendon force at
    frame k; the step is the one :func:`integrate_contraction` takes (exact
    activation, backward-Euler fibre). Frame 0 starts from ``initial_state()``
    placed at frame 0's length, with step t_1 - t_0. Static optimization does not start
    there (minimum activation cannot produce a walking trial's first moments): frame 0 has the
    static equilibrium range (:meth:`first_frame_bounds`: fibre and tendon in equilibrium at
    a = 0 and a = 1, OpenSim's stiffness-shared fibre speed), and the state after frame 0 is
    the equilibrium state carrying the force solved there (:meth:`state_from_force`), so the
    muscles start in equilibrium and able to produce the first frame's moments. ``bounds_at`` returns
    (passive, capacity, force_min, force_max) with passive = force_min and
    capacity = force_max - force_min, so F = passive + s * capacity, s in [0, 1]
    (s is the fraction of the reachable range, not the activation).

    Parameters
    ----------
    params, l_mtu (n_frames, n_muscles), v_mtu (n_frames, n_muscles) or None (frame 0's fibre
    speed), time (n_frames,), curves
    tau_act, tau_deact, activation_form : see :mod:`bonemech.muscle.activation`
    """

    def __init__(self, params, l_mtu, v_mtu, time, curves=None, *, tau_act=None, tau_deact=None,
                 activation_form: str = "thelen"):
        validate(params)
        self.params = params
        self.curves = get_curves(params, curves)
        self.l_mtu, self.v_mtu, self.time = check_lengths(params, l_mtu, v_mtu, time)
        if self.time is None or self.time.size < 2:
            raise DataError("ReachableBounds needs time (n_frames,) with at least 2 frames")
        self.tau_act, self.tau_deact = time_constants(params, tau_act, tau_deact)
        self.form = activation_form
        self.a_min = np.asarray(params.minimum_activation, float)
        self._res = _Residual(params, self.curves)  # solver constants, built once

    def _dt(self, k):
        return self.time[1] - self.time[0] if k == 0 else self.time[k] - self.time[k - 1]

    def initial_state(self, activation=None) -> MuscleState:
        """Isometric equilibrium at frame 0 with ``activation`` (default minimum)."""
        a = self.a_min.copy() if activation is None else np.broadcast_to(
            np.asarray(activation, float), (self.params.n_muscles,)).copy()
        lm = _solve_fiber_length(self.params, self.curves, self.l_mtu[0], a, _res=self._res)
        return MuscleState(a, lm)

    def first_frame_bounds(self):
        """(passive, capacity, force_min, force_max) at frame 0: the equilibrium range
        (fibre and tendon in equilibrium at a = 0 and a = 1, with the stiffness-shared fibre
        speed when the musculotendon speed is known), each (n_muscles,) in N."""
        v0 = None if self.v_mtu is None else self.v_mtu[:1]
        lm0 = equilibrium_fiber_length(self.params, self.curves, self.l_mtu[:1], 0.0, v0)
        lm1 = equilibrium_fiber_length(self.params, self.curves, self.l_mtu[:1], 1.0, v0)
        f0 = fiber_forces(self.params, self.curves, lm0, 0.0, None, self.l_mtu[:1]).tendon_force[0]
        f1 = fiber_forces(self.params, self.curves, lm1, 1.0, None, self.l_mtu[:1]).tendon_force[0]
        f1 = np.maximum(f1, f0)
        return f0, f1 - f0, f0, f1

    def state_from_force(self, k: int, force) -> MuscleState:
        """The equilibrium state carrying tendon force ``force`` (n_muscles,) N at frame k:
        fibre length from the tendon force, activation from the fibre force at the
        stiffness-shared fibre speed (zero speed when the musculotendon speed is unknown),
        clipped to [minimum activation, 1]."""
        F = np.asarray(force, float)
        check_frames_muscles("force", F[None, :] if F.ndim == 1 else F, 1, self.params.n_muscles)
        l = self.l_mtu[k]
        lm = fiber_length_from_tendon_force(self.params, self.curves, l, F)
        if self.v_mtu is None:
            v = np.zeros_like(lm)
        else:
            from bonemech.muscle.contraction import _shared_fiber_speed

            _, _, v0 = rigid_tendon_fiber_kinematics(self.params, l, self.v_mtu[k])
            a0, _ = activation_from_force(self.params, self.curves, lm, v0, F)
            v = _shared_fiber_speed(self.params, self.curves, l, lm, a0, self.v_mtu[k], v0)
        a, _ = activation_from_force(self.params, self.curves, lm, v, F)
        return MuscleState(np.clip(a, self.a_min, 1.0), lm)

    def _step(self, k, state, u):
        a1 = activation_step(state.activation, u, self._dt(k), self.tau_act, self.tau_deact, self.form,
                             self.a_min)
        lm1 = _solve_fiber_length(self.params, self.curves, self.l_mtu[k], a1, lm_prev=state.fiber_length,
                                  dt=self._dt(k), guess=state.fiber_length, _res=self._res)
        ft = fiber_forces(self.params, self.curves, lm1, a1, None, self.l_mtu[k]).tendon_force
        return a1, lm1, ft

    def bounds_at(self, k: int, state: MuscleState):
        """(passive, capacity, force_min, force_max) at frame k, each (n_muscles,) in N."""
        n = self.params.n_muscles
        u = np.r_[np.zeros(n), np.ones(n)]
        st2 = MuscleState(np.r_[state.activation, state.activation], np.r_[state.fiber_length, state.fiber_length])
        _, _, ft = self._step2(k, st2, u)
        fmin, fmax = ft[:n], ft[n:]
        return fmin, fmax - fmin, fmin, fmax

    def _step2(self, k, st2, u):
        # the same step for the doubled muscle set (u = 0 and u = 1 side by side)
        if not hasattr(self, "_p2"):
            n = self.params.n_muscles
            self._p2 = self.params.subset(np.r_[np.arange(n), np.arange(n)])
            self._c2 = _stack_curves(self.curves, self._p2)
            self._ta2, self._td2 = np.r_[self.tau_act, self.tau_act], np.r_[self.tau_deact, self.tau_deact]
            self._res2 = _Residual(self._p2, self._c2)
        p2, c2 = self._p2, self._c2
        a1 = activation_step(st2.activation, u, self._dt(k), self._ta2, self._td2, self.form,
                             np.r_[self.a_min, self.a_min])
        l2 = np.r_[self.l_mtu[k], self.l_mtu[k]]
        lm1 = _solve_fiber_length(p2, c2, l2, a1, lm_prev=st2.fiber_length, dt=self._dt(k),
                                  guess=st2.fiber_length, _res=self._res2)
        return a1, lm1, fiber_forces(p2, c2, lm1, a1, None, l2).tendon_force

    def advance(self, k: int, state: MuscleState, force) -> MuscleState:
        """State at frame k after applying tendon force ``force`` (n_muscles,) N at frame k.

        The excitation over the step is recovered by inverse dynamics (fibre
        length from the tendon force, activation from the fibre force,
        excitation from the activation change), clipped to [0, 1], and the step
        is then integrated forward with it, so the returned state is always a
        state the dynamics can reach (a force outside the bounds is projected
        onto the nearest bound).
        """
        F = np.asarray(force, float)
        check_frames_muscles("force", F[None, :] if F.ndim == 1 else F, 1, self.params.n_muscles)
        dt = self._dt(k)
        lm = fiber_length_from_tendon_force(self.params, self.curves, self.l_mtu[k], F)
        v = (lm - state.fiber_length) / dt
        a, _ = activation_from_force(self.params, self.curves, lm, v, F)
        u, _ = excitation_from_activation(state.activation, a, dt, self.tau_act, self.tau_deact, self.form,
                                          self.a_min)
        a1, lm1, _ = self._step(k, state, u)
        return MuscleState(a1, lm1)
