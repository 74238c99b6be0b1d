"""Hill-type muscle curves, evaluated exactly as OpenSim 4.6 evaluates them.

Three curve families are provided, each a faithful re-implementation of the
normalised curves of an OpenSim muscle class:

``"degroote2016"``
    ``DeGrooteFregly2016Muscle`` (De Groote et al. 2016, Ann Biomed Eng 44(10);
    constants and the modifications to the published curves from
    opensim-core ``OpenSim/Actuators/DeGrooteFregly2016Muscle.h``).
``"thelen2003"``
    ``Thelen2003Muscle`` (Thelen 2003, J Biomech Eng 125(1); opensim-core
    ``OpenSim/Actuators/Thelen2003Muscle.cpp``: Gaussian active force-length,
    exponential passive force-length, Thelen's force-velocity relation inverted in
    closed form with OpenSim's linear extrapolation, exponential-then-linear tendon).
``"millard2012"``
    ``Millard2012EquilibriumMuscle`` / ``Millard2012AccelerationMuscle`` (Millard
    et al. 2013, J Biomech Eng 135(2)): OpenSim's ``SmoothSegmentedFunction``
    curves, quintic Bezier segments whose control points are built from the
    curve parameters (opensim-core ``OpenSim/Common/SmoothSegmentedFunctionFactory.cpp``,
    ``OpenSim/Common/SegmentedQuinticBezierToolkit.cpp`` and the curve classes in
    ``OpenSim/Actuators``), with linear extrapolation outside the curve's domain.

Which family evaluates which OpenSim muscle class is the table
:data:`bonemech.model.muscle_classes.MUSCLE_CLASSES`; the deprecated classes are
refused there (their curves are not reproduced here).

Shapes and units
----------------
Every curve method is elementwise and broadcasts over arrays whose **last axis
is muscles**: typically ``(n_frames, n_muscles)``, or ``(n_muscles,)``; a
scalar is broadcast to every muscle. All inputs and outputs are normalised
(dimensionless):

* ``lm_norm``: fibre length / ``optimal_fiber_length``;
* ``v_norm``: fibre lengthening velocity / (``max_contraction_velocity`` *
  ``optimal_fiber_length``), negative when shortening (OpenSim's sign);
* ``lt_norm``: tendon length / ``tendon_slack_length``;
* forces: force / ``max_isometric_force``.

``curve_parameters`` layout
---------------------------
``MuscleParameters.curve_parameters[i]`` is one dict per muscle with the
curve-related properties the .osim file gives for that muscle. Key names are
the XML tag names; values are floats (``bool`` for OpenSim booleans); one
nested dict per curve sub-element. A key absent from a dict means "OpenSim's
default" (given below; for Millard's optional curve parameters the default is
what OpenSim computes). :func:`curve_parameters_from_xml` builds the dict from
the muscle's XML element.

Thelen2003Muscle::

    {"FmaxTendonStrain": 0.033,        # default 0.04
     "FmaxMuscleStrain": 0.6,          # default 0.6
     "KshapeActive": 0.5,              # default 0.45
     "KshapePassive": 4.0,             # default 5.0
     "Af": 0.3,                        # default 0.25
     "Flen": 1.8,                      # default 1.4
     "fv_linear_extrap_threshold": 0.95,        # default 0.95
     "maximum_pennation_angle": 1.4706289}      # rad, default acos(0.1)

Millard2012EquilibriumMuscle (and Millard2012AccelerationMuscle)::

    {"ActiveForceLengthCurve": {
         "min_norm_active_fiber_length": 0.4441,   # defaults as in OpenSim 4.6
         "transition_norm_fiber_length": 0.73,
         "max_norm_active_fiber_length": 1.8123,
         "shallow_ascending_slope": 0.8616,
         "minimum_value": 0.1},
     "ForceVelocityCurve": {
         "concentric_slope_at_vmax": 0.0,
         "concentric_slope_near_vmax": 0.25,
         "isometric_slope": 5.0,
         "eccentric_slope_at_vmax": 0.0,
         "eccentric_slope_near_vmax": 0.15,
         "max_eccentric_velocity_force_multiplier": 1.4,
         "concentric_curviness": 0.6,
         "eccentric_curviness": 0.9},
     "FiberForceLengthCurve": {
         "strain_at_zero_force": 0.0,
         "strain_at_one_norm_force": 0.7,
         "stiffness_at_low_force": ...,      # optional: computed by OpenSim if absent
         "stiffness_at_one_norm_force": ..., # optional
         "curviness": ...},                  # optional
     "TendonForceLengthCurve": {
         "strain_at_one_norm_force": 0.049,
         "stiffness_at_one_norm_force": ..., # optional
         "norm_force_at_toe_end": ...,       # optional
         "curviness": ...},                  # optional
     "fiber_damping": 0.1,                   # Millard2012EquilibriumMuscle, default 0.1
     "maximum_pennation_angle": 1.4706289}   # rad, default acos(0.1)

DeGrooteFregly2016Muscle::

    {"active_force_width_scale": 1.0,               # default 1.0
     "passive_fiber_strain_at_one_norm_force": 0.6, # default 0.6
     "tendon_strain_at_one_norm_force": 0.049,      # default 0.049
     "fiber_damping": 0.0,                          # default 0.0
     "ignore_passive_fiber_force": False}           # default False
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from bonemech.errors import DataError, ModelError

__all__ = [
    "FAMILIES",
    "CurveSet",
    "curves_for",
    "default_family",
    "curve_parameters_from_xml",
]

#: Known curve family names.
FAMILIES = ("thelen2003", "millard2012", "degroote2016")

# Exponential curves (Thelen and De Groote passive fibre, De Groote tendon) overflow for
# absurd stretches (a coordinate far outside its range): OpenSim returns inf there. We cap
# the exponent so that every curve stays finite for any finite input, with room for the
# products and squares downstream (e^200 ~ 7e86); below the cap the curves are OpenSim's.
_EXP_CAP = 200.0


def _exp(z):
    """``exp(min(z, _EXP_CAP))``: OpenSim's value wherever it is finite and meaningful."""
    return np.exp(np.minimum(z, _EXP_CAP))


# curve parameters from a muscle's XML element: read by the model reader (io layer)
from bonemech.io.muscle_curves_xml import curve_parameters_from_xml  # noqa: E402,F401


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def _param(dicts: Sequence[dict], key: str, default: float, names, family: str) -> np.ndarray:
    """One parameter over a group of muscles as an array, with OpenSim's default."""
    vals = []
    for d, name in zip(dicts, names):
        v = d.get(key, default) if d else default
        try:
            vals.append(float(v))
        except (TypeError, ValueError):
            raise ModelError(
                f"muscle {name!r}: curve parameter {key!r} of family {family!r} must be a number, "
                f"found {v!r}; fix curve_parameters"
            ) from None
    return np.asarray(vals, dtype=float)


def _check_deriv(deriv, allowed=(0, 1)) -> int:
    if deriv not in allowed:
        raise DataError(f"argument deriv: expected one of {allowed}, found {deriv!r}")
    return int(deriv)


class _FusedKernels:
    """Internal fast path (used by :mod:`bonemech.muscle.contraction`): each curve's value
    and derivative from one call, on arrays whose last axis is this group's muscles, with
    no argument checks. ``_fv_prep(activation)`` returns an array of shape (m, *shape of
    activation) holding what the force-velocity curve needs from the activation, computed
    once outside a solver's inner loop; ``_fv_fd(v, prep)`` takes it. The defaults call the
    public methods; families override them with fused versions of the same formulas."""

    def _fl_fd(self, x):
        return self.active_force_length(x, 0), self.active_force_length(x, 1)

    def _fpe_fd(self, x):
        return self.passive_force_length(x, 0), self.passive_force_length(x, 1)

    def _ft_fd(self, lt):
        return self.tendon_force_length(lt, 0), self.tendon_force_length(lt, 1)

    def _fv_prep(self, activation):
        return np.asarray(activation, dtype=float)[None]

    def _fv_fd(self, v, prep):
        return self.force_velocity(v, 0, prep[0]), self.force_velocity(v, 1, prep[0])


# ---------------------------------------------------------------------------
# De Groote-Fregly 2016
# ---------------------------------------------------------------------------

# Active force-length: three Gaussian-like terms (b1, b2, b3, b4 per term), values
# of DeGrooteFregly2016Muscle.h (b11 adjusted there so that f(1) = 1).
_DG_B = np.array(
    [
        [0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465],
        [0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188],
        [0.1, 1.0, 0.353553390593274, 0.0],
    ]
)
_DG_KPE = 4.0  # passive exponential shape factor
_DG_C1, _DG_C2, _DG_C3 = 0.200, 1.0, 0.200  # tendon curve (c2 = 1, c3 = 0.2 as OpenSim)
# Force-velocity, d1 and d4 re-solved in OpenSim so that f(-1) = 0 and f(0) = 1.
_DG_D1, _DG_D2, _DG_D3, _DG_D4 = -0.3211346127989808, -8.149, -0.374, 0.8825327733249912
_DG_MIN_NORM_FIBER_LENGTH = 0.2


class _DeGroote(_FusedKernels):
    """De Groote-Fregly 2016 curves for a group of muscles (arrays over the group)."""

    name = "degroote2016"

    def __init__(self, dicts, names):
        p = lambda k, d: _param(dicts, k, d, names, self.name)
        self.width_scale = p("active_force_width_scale", 1.0)
        self.e0 = p("passive_fiber_strain_at_one_norm_force", 0.6)
        self.tendon_strain = p("tendon_strain_at_one_norm_force", 0.049)
        self.fiber_damping = p("fiber_damping", 0.0)
        self.ignore_passive = np.array([bool(d.get("ignore_passive_fiber_force", False)) for d in dicts])
        for arr, key in ((self.width_scale, "active_force_width_scale"),
                         (self.e0, "passive_fiber_strain_at_one_norm_force"),
                         (self.tendon_strain, "tendon_strain_at_one_norm_force")):
            bad = np.flatnonzero(~(arr > 0))
            if bad.size:
                i = bad[0]
                raise ModelError(
                    f"muscle {names[i]!r}: {key} must be > 0, found {arr[i]}; fix the model file"
                )
        # kT from the strain at one normalised force (DeGrooteFregly2016Muscle.cpp).
        self.kT = np.log((1.0 + _DG_C3) / _DG_C1) / (1.0 + self.tendon_strain - _DG_C2)

    def active_force_length(self, x, deriv):
        s = self.width_scale
        xs = (x - 1.0) / s + 1.0
        out = 0.0
        for b1, b2, b3, b4 in _DG_B:
            den = b3 + b4 * xs
            g = b1 * np.exp(-0.5 * (xs - b2) ** 2 / den**2)
            out = out + (g if deriv == 0 else g * (b2 - xs) * (b3 + b2 * b4) / den**3)
        return out if deriv == 0 else out / s

    def passive_force_length(self, x, deriv):
        e0, k = self.e0, _DG_KPE
        offset = np.exp(k * (_DG_MIN_NORM_FIBER_LENGTH - 1.0) / e0)
        denom = np.exp(k) - offset
        ex = _exp(k * (x - 1.0) / e0)
        out = (ex - offset) / denom if deriv == 0 else k * ex / (e0 * denom)
        return np.where(self.ignore_passive, 0.0, out)

    def force_velocity(self, v, deriv, activation):
        t = _DG_D2 * v + _DG_D3
        r = np.sqrt(t * t + 1.0)
        if deriv == 0:
            return _DG_D1 * np.log(t + r) + _DG_D4
        return _DG_D1 * _DG_D2 / r

    def force_velocity_inverse(self, fv, activation):
        z = np.clip((fv - _DG_D4) / _DG_D1, -_EXP_CAP, _EXP_CAP)
        return (np.sinh(z) - _DG_D3) / _DG_D2

    def tendon_force_length(self, lt, deriv):
        e = _DG_C1 * _exp(self.kT * (lt - _DG_C2))
        return e - _DG_C3 if deriv == 0 else self.kT * e

    def tendon_force_length_inverse(self, ft):
        return np.log((ft + _DG_C3) / _DG_C1) / self.kT + _DG_C2

    def min_norm_fiber_length(self):
        return np.full(self.kT.shape, _DG_MIN_NORM_FIBER_LENGTH)


# ---------------------------------------------------------------------------
# Thelen 2003
# ---------------------------------------------------------------------------

# Tendon toe region (Thelen2003Muscle.cpp calcfse): kToe = 3, Ftoe = 0.33; the toe
# strain and linear stiffness are the exact values behind Thelen's rounded 0.609*e0.
_TH_KTOE = 3.0
_TH_FTOE = 0.33
_E3 = math.exp(3.0)
_TH_ETOE_FACTOR = 99.0 * _E3 / (166.0 * _E3 - 67.0)  # eToe = factor * e0


class _Thelen(_FusedKernels):
    """Thelen 2003 curves as OpenSim's Thelen2003Muscle evaluates them."""

    name = "thelen2003"

    def __init__(self, dicts, names):
        p = lambda k, d: _param(dicts, k, d, names, self.name)
        self.e0_tendon = p("FmaxTendonStrain", 0.04)
        self.e0_muscle = p("FmaxMuscleStrain", 0.6)
        self.k_active = p("KshapeActive", 0.45)
        self.k_passive = p("KshapePassive", 5.0)
        self.af = p("Af", 0.25)
        self.flen = p("Flen", 1.4)
        self.fv_thresh = p("fv_linear_extrap_threshold", 0.95)
        # The checks of Thelen2003Muscle::extendFinalizeFromProperties.
        checks = (
            (self.e0_tendon > 0, "FmaxTendonStrain", "> 0"),
            (self.e0_muscle > 0, "FmaxMuscleStrain", "> 0"),
            (self.k_active > 0, "KshapeActive", "> 0"),
            (self.k_passive > 0, "KshapePassive", "> 0"),
            (self.af > 0, "Af", "> 0"),
            (self.flen > 1.0, "Flen", "> 1"),
            (self.fv_thresh > 1.0 / self.flen, "fv_linear_extrap_threshold", "> 1/Flen"),
        )
        for ok, key, what in checks:
            bad = np.flatnonzero(~ok)
            if bad.size:
                i = bad[0]
                val = getattr(self, {
                    "FmaxTendonStrain": "e0_tendon", "FmaxMuscleStrain": "e0_muscle",
                    "KshapeActive": "k_active", "KshapePassive": "k_passive", "Af": "af",
                    "Flen": "flen", "fv_linear_extrap_threshold": "fv_thresh"}[key])[i]
                raise ModelError(
                    f"muscle {names[i]!r}: Thelen2003Muscle {key} must be {what}, found {val}; "
                    f"fix the model file"
                )
        self.e_toe = _TH_ETOE_FACTOR * self.e0_tendon
        self.k_lin = 0.67 / (self.e0_tendon - self.e_toe)
        # constants of the fused kernels (_fl_fd, ...; the same formulas as the public methods)
        self._nk_active = -1.0 / self.k_active
        self._kpe_e0 = self.k_passive / self.e0_muscle
        self._pe_scale = 1.0 / (np.exp(self.k_passive) - 1.0)
        self._dpe_scale = self._kpe_e0 * self._pe_scale
        self._toe_rate = _TH_KTOE / self.e_toe
        self._toe_c = _TH_FTOE / (math.exp(_TH_KTOE) - 1.0)
        self._dtoe_c = self._toe_c * self._toe_rate

    # fused kernels (internal fast path, see _FusedKernels) ----------------------
    def _fl_fd(self, x):
        d = x - 1.0
        g = np.exp(d * d * self._nk_active)
        dg = d * g
        dg *= 2.0 * self._nk_active
        return g, dg

    def _fpe_fd(self, x):
        ex = _exp((x - 1.0) * self._kpe_e0)
        on = x > 1.0
        return np.where(on, (ex - 1.0) * self._pe_scale, 0.0), np.where(on, ex * self._dpe_scale, 0.0)

    def _ft_fd(self, lt):
        x = lt - 1.0
        et = self.e_toe
        ex = np.exp(np.minimum(x, et) * self._toe_rate)
        lin_ = x > et
        slack = x <= 0.0
        f = np.where(lin_, self.k_lin * (x - et) + _TH_FTOE, (ex - 1.0) * self._toe_c)
        df = np.where(lin_, self.k_lin, ex * self._dtoe_c)
        f[slack] = 0.0
        df[slack] = 0.0
        return f, df

    def _fv_prep(self, activation):
        k = self._k(np.asarray(activation, dtype=float))
        fv1, v1, s1 = self._ecc_limit(k)
        af, flen = self.af, self.flen
        c = 2.0 + 2.0 / af
        L = flen - 1.0
        kL = k * L
        return np.stack(np.broadcast_arrays(
            -k, k, v1, fv1, 1.0 / s1, kL, c, c * flen, k * (1.0 + 1.0 / af), c * kL * L, 1.0 / af))

    def _fv_fd(self, v, prep):
        mk, k, v1, fv1, is1, kL, c, cflen, kcon, ckLL, iaf = prep
        vc = np.minimum(np.maximum(v, mk), 0.0)  # shortening branch, v in (-k, 0]
        dc = k - vc * iaf
        ve = np.minimum(np.maximum(v, 0.0), v1)  # lengthening branch, v in (0, v1)
        de = kL + c * ve
        mid = v < v1
        f = np.where(mid, (cflen * ve + kL) / de, fv1 + (v - v1) * is1)
        df = np.where(mid, ckLL / (de * de), is1)
        neg = v <= 0.0
        np.copyto(f, (k + vc) / dc, where=neg)
        np.copyto(df, kcon / (dc * dc), where=neg)
        low = v <= mk
        f[low] = 0.0
        df[low] = 0.0
        return f, df

    # force-length -----------------------------------------------------------
    def active_force_length(self, x, deriv):
        d = x - 1.0
        g = np.exp(-d * d / self.k_active)
        return g if deriv == 0 else -2.0 * d / self.k_active * g

    def passive_force_length(self, x, deriv):
        kpe, e0 = self.k_passive, self.e0_muscle
        ex = _exp(kpe * (x - 1.0) / e0)
        val = (ex - 1.0) / (np.exp(kpe) - 1.0) if deriv == 0 else kpe / e0 * ex / (np.exp(kpe) - 1.0)
        return np.where(x > 1.0, val, 0.0)

    # tendon -----------------------------------------------------------------
    def tendon_force_length(self, lt, deriv):
        x = lt - 1.0
        et, kl = self.e_toe, self.k_lin
        c = _TH_FTOE / (math.exp(_TH_KTOE) - 1.0)
        ex = np.exp(_TH_KTOE * np.minimum(x, et) / et)
        if deriv == 0:
            toe, lin = c * (ex - 1.0), kl * (x - et) + _TH_FTOE
        else:
            toe, lin = c * _TH_KTOE / et * ex, kl + 0.0 * x
        return np.where(x > et, lin, np.where(x > 0.0, toe, 0.0))

    def tendon_force_length_inverse(self, ft):
        # Inverse of calcfse; zero or negative force gives the slack length (strain 0).
        et, kl = self.e_toe, self.k_lin
        c = _TH_FTOE / (math.exp(_TH_KTOE) - 1.0)
        f_toe = np.clip(ft, 0.0, _TH_FTOE)
        x_toe = et / _TH_KTOE * np.log1p(f_toe / c)
        x_lin = et + (ft - _TH_FTOE) / kl
        return 1.0 + np.where(ft > _TH_FTOE, x_lin, x_toe)

    # force-velocity ---------------------------------------------------------
    # OpenSim defines Thelen's relation as fibre velocity from force (calcdlceN):
    # v = k (fv - 1) / B(fv), k = 0.25 + 0.75 a, with B = 1 + fv/Af when shortening
    # and B = (2 + 2/Af) (Flen - fv) / (Flen - 1) when lengthening, extended linearly
    # for fv <= 0 and fv >= thresh*Flen. a*fal cancels in the normalised form.
    def _k(self, activation):
        return 0.25 + 0.75 * activation

    def _ecc_limit(self, k):
        """(fv1, v1, dv/dfv at fv1) at the start of the eccentric extrapolation."""
        af, flen = self.af, self.flen
        c = 2.0 + 2.0 / af
        fv1 = self.fv_thresh * flen
        B = c * (flen - fv1) / (flen - 1.0)
        dB = -c / (flen - 1.0)
        v1 = k * (fv1 - 1.0) / B
        slope = k / B - k * (fv1 - 1.0) / B**2 * dB
        return fv1, v1, slope

    def force_velocity_inverse(self, fv, activation):
        af, flen = self.af, self.flen
        k = self._k(activation)
        c = 2.0 + 2.0 / af
        fv1, v1, s1 = self._ecc_limit(k)
        s0 = k * (1.0 + 1.0 / af)  # slope at fv = 0 (B = 1, dB = 1/Af)
        fc = np.clip(fv, 0.0, 1.0)
        v_con = k * (fc - 1.0) / (1.0 + fc / af)
        fe = np.clip(fv, 1.0, fv1)
        v_ecc = k * (fe - 1.0) * (flen - 1.0) / (c * (flen - fe))
        return np.where(fv <= 0.0, -k + s0 * fv,
                        np.where(fv <= 1.0, v_con,
                                 np.where(fv < fv1, v_ecc, v1 + s1 * (fv - fv1))))

    def force_velocity(self, v, deriv, activation):
        af, flen = self.af, self.flen
        k = self._k(activation)
        c = 2.0 + 2.0 / af
        L = flen - 1.0
        fv1, v1, s1 = self._ecc_limit(k)
        # Shortening branch, v in (-k, 0]; OpenSim's calcfvInv clamps fv at 0 below.
        vc = np.clip(v, -k, 0.0)
        dc = k - vc / af
        # Lengthening branch, v in (0, v1).
        ve = np.clip(v, 0.0, v1)
        de = k * L + c * ve
        if deriv == 0:
            con = (k + vc) / dc
            ecc = (c * flen * ve + k * L) / de
            ext = fv1 + (v - v1) / s1
            low = 0.0
        else:
            con = k * (1.0 + 1.0 / af) / dc**2
            ecc = c * k * L * L / de**2
            ext = 1.0 / s1 + 0.0 * v
            low = 0.0
        return np.where(v <= -k, low,
                        np.where(v <= 0.0, con, np.where(v < v1, ecc, ext)))

    def min_norm_fiber_length(self):
        return np.zeros(self.af.shape)


# ---------------------------------------------------------------------------
# Millard 2012: OpenSim's SmoothSegmentedFunction (segmented quintic Bezier curves)
# ---------------------------------------------------------------------------

_ROOT_EPS = math.sqrt(np.finfo(float).eps)
_BINOM5 = np.array([1.0, 5.0, 10.0, 10.0, 5.0, 1.0])
_BINOM4 = np.array([1.0, 4.0, 6.0, 4.0, 1.0])


def _curviness_scale(c: float) -> float:
    # SmoothSegmentedFunctionFactory::scaleCurviness
    return 0.1 + 0.8 * c


def _corner(x0, y0, dydx0, x1, y1, dydx1, curv, where):
    """Control points of one C-shaped quintic Bezier corner.

    The corner joins (x0, y0) with slope dydx0 to (x1, y1) with slope dydx1;
    the inner control points lie a fraction ``curv`` of the way towards the
    intersection of the two tangent lines (construction of
    SegmentedQuinticBezierToolkit::calcQuinticBezierCornerControlPoints).
    Returns two length-6 arrays (x and y control points).
    """
    if abs(dydx0 - dydx1) > _ROOT_EPS:
        xc = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    else:
        xc = 0.5 * (x1 + x0)
    yc = (xc - x1) * dydx1 + y1
    a = (xc - x0) ** 2 + (yc - y0) ** 2
    b = (xc - x1) ** 2 + (yc - y1) ** 2
    c = (x1 - x0) ** 2 + (y1 - y0) ** 2
    if not (c > a and c > b):
        raise ModelError(
            f"{where}: the curve parameters do not give a C-shaped Bezier corner between "
            f"({x0:g}, {y0:g}) and ({x1:g}, {y1:g}); check the curve's slopes and strains"
        )
    x0m, y0m = x0 + curv * (xc - x0), y0 + curv * (yc - y0)
    x1m, y1m = x1 + curv * (xc - x1), y1 + curv * (yc - y1)
    return (np.array([x0, x0m, x0m, x1m, x1m, x1]), np.array([y0, y0m, y0m, y1m, y1m, y1]))


@dataclass
class _Segmented:
    """Segmented quintic Bezier curves of a group of muscles, stacked.

    X, Y: control points, shape (n_muscles, n_segments, 6); x0, x1, y0, y1,
    dydx0, dydx1: domain ends, end values and the slopes of the linear
    extrapolation outside the domain, shape (n_muscles,).
    """

    X: np.ndarray
    Y: np.ndarray
    x0: np.ndarray
    x1: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    dydx0: np.ndarray
    dydx1: np.ndarray

    @classmethod
    def stack(cls, curves):
        f = lambda k: np.array([c[k] for c in curves], dtype=float)
        return cls(
            X=np.stack([c["X"] for c in curves]),
            Y=np.stack([c["Y"] for c in curves]),
            x0=f("x0"), x1=f("x1"), y0=f("y0"), y1=f("y1"), dydx0=f("dydx0"), dydx1=f("dydx1"),
        )

    def swapped(self, dydx0, dydx1):
        """The inverse curve: x and y control points exchanged (as OpenSim builds
        ForceVelocityInverseCurve); its extrapolation slopes are given."""
        return _Segmented(self.Y, self.X, self.y0, self.y1, self.x0, self.x1, dydx0, dydx1)

    def __call__(self, x, deriv=0):
        x = np.asarray(x, dtype=float)
        shape = x.shape
        n_m, n_seg, _ = self.X.shape
        xf = x.reshape(-1, n_m)
        mi = np.broadcast_to(np.arange(n_m), xf.shape)
        # Segment index: the last segment whose first control point is <= x
        # (segments are contiguous, as SegmentedQuinticBezierToolkit::calcIndex assumes).
        starts = self.X[:, :, 0]  # (n_m, n_seg)
        idx = (xf[..., None] >= starts[None, :, :]).sum(-1) - 1
        idx = np.clip(idx, 0, n_seg - 1)
        px = self.X[mi, idx]  # (N, n_m, 6)
        py = self.Y[mi, idx]
        inside = (xf >= self.x0) & (xf <= self.x1)
        xin = np.where(inside, xf, px[..., 0])
        u = _solve_u(xin, px)
        if deriv == 0:
            yin = _bezier(u, py)
            yout = np.where(xf < self.x0, self.y0 + self.dydx0 * (xf - self.x0),
                            self.y1 + self.dydx1 * (xf - self.x1))
        else:
            yin = _bezier_du(u, py) / _bezier_du(u, px)
            yout = np.where(xf < self.x0, self.dydx0, self.dydx1) + 0.0 * xf
        return np.where(inside, yin, yout).reshape(shape)

    def _fd(self, x):
        """(value, derivative) as ``__call__`` gives them, with one solve for u."""
        x = np.asarray(x, dtype=float)
        shape = x.shape
        n_m, n_seg, _ = self.X.shape
        xf = x.reshape(-1, n_m)
        mi = np.broadcast_to(np.arange(n_m), xf.shape)
        starts = self.X[:, :, 0]
        idx = np.clip((xf[..., None] >= starts[None, :, :]).sum(-1) - 1, 0, n_seg - 1)
        px = self.X[mi, idx]
        py = self.Y[mi, idx]
        inside = (xf >= self.x0) & (xf <= self.x1)
        u = _solve_u(np.where(inside, xf, px[..., 0]), px)
        below = xf < self.x0
        y = np.where(inside, _bezier(u, py), np.where(below, self.y0 + self.dydx0 * (xf - self.x0),
                                                      self.y1 + self.dydx1 * (xf - self.x1)))
        dy = np.where(inside, _bezier_du(u, py) / _bezier_du(u, px),
                      np.where(below, self.dydx0, self.dydx1) + 0.0 * xf)
        return y.reshape(shape), dy.reshape(shape)


def _bezier(u, p):
    """Quintic Bezier value; u (...), p (..., 6)."""
    u = u[..., None]
    k = np.arange(6)
    basis = _BINOM5 * u**k * (1.0 - u) ** (5 - k)
    return (basis * p).sum(-1)


def _bezier_du(u, p):
    """d/du of a quintic Bezier; u (...), p (..., 6)."""
    u = u[..., None]
    k = np.arange(5)
    basis = _BINOM4 * u**k * (1.0 - u) ** (4 - k)
    return 5.0 * (basis * np.diff(p, axis=-1)).sum(-1)


def _solve_u(x, px, max_iter=100):
    """Bezier parameter u in [0, 1] with x(u) = x, elementwise.

    Corner segments have non-decreasing x control points, so x(u) is monotone;
    Newton's method safeguarded by bisection on the bracket [lo, hi] converges
    to the root that OpenSim's Newton iteration (SegmentedQuinticBezierToolkit::calcU,
    tolerance 100 machine epsilons) finds.
    """
    a, b = px[..., 0], px[..., 5]
    span = b - a
    u = np.clip(np.where(span > 0, (x - a) / np.where(span > 0, span, 1.0), 0.0), 0.0, 1.0)
    lo = np.zeros_like(u)
    hi = np.ones_like(u)
    tol = 1e-15 * np.maximum(1.0, np.abs(x))
    for _ in range(max_iter):
        f = _bezier(u, px) - x
        done = np.abs(f) <= tol
        if done.all():
            break
        lo = np.where(f < 0, u, lo)
        hi = np.where(f > 0, u, hi)
        df = _bezier_du(u, px)
        with np.errstate(divide="ignore", invalid="ignore"):
            un = u - f / df
        bad = ~np.isfinite(un) | (un <= lo) | (un >= hi)
        un = np.where(bad, 0.5 * (lo + hi), un)
        u = np.where(done, u, un)
    return u


def _millard_active_fl(p, where):
    """ActiveForceLengthCurve -> createFiberActiveForceLengthCurve (curviness 1)."""
    x0 = p.get("min_norm_active_fiber_length", 0.47 - 0.0259)
    x1 = p.get("transition_norm_fiber_length", 0.73)
    x2 = 1.0
    x3 = p.get("max_norm_active_fiber_length", 1.8123)
    ylow = p.get("minimum_value", 0.1)
    dydx = p.get("shallow_ascending_slope", 0.8616)
    where = f"{where} ActiveForceLengthCurve"
    if not (x0 >= 0 and x1 > x0 + _ROOT_EPS and x2 > x1 + _ROOT_EPS and x3 > x2 + _ROOT_EPS):
        raise ModelError(
            f"{where}: expected 0 <= min_norm_active_fiber_length < transition_norm_fiber_length "
            f"< 1 < max_norm_active_fiber_length, found {x0}, {x1}, {x3}; fix the curve"
        )
    if ylow < 0:
        raise ModelError(f"{where}: minimum_value must be >= 0, found {ylow}; fix the curve")
    if not (0 <= dydx < (1 - ylow) / (x2 - x1)):
        raise ModelError(
            f"{where}: shallow_ascending_slope must be in [0, {(1 - ylow) / (x2 - x1):g}), "
            f"found {dydx}; fix the curve"
        )
    c = _curviness_scale(1.0)
    dx = 0.05 * x2  # half-width of the shoulder, as OpenSim
    xs = x2 - dx
    y0, dydx0 = 0.0, 0.0
    y1 = 1.0 - dydx * (xs - x1)
    dydx01 = 1.25 * (y1 - y0) / (x1 - x0)
    x01, y01 = x0 + 0.5 * (x1 - x0), y0 + 0.5 * (y1 - y0)
    x1s, y1s, dydx1s = x1 + 0.5 * (xs - x1), y1 + 0.5 * (1.0 - y1), dydx
    y2, dydx2 = 1.0, 0.0
    y3, dydx3 = 0.0, 0.0
    x23 = (x2 + dx) + 0.5 * (x3 - (x2 + dx))
    y23 = y2 + 0.5 * (y3 - y2)
    dydx23 = (y3 - y2) / ((x3 - dx) - (x2 + dx))
    segs = [
        _corner(x0, ylow, dydx0, x01, y01, dydx01, c, where),
        _corner(x01, y01, dydx01, x1s, y1s, dydx1s, c, where),
        _corner(x1s, y1s, dydx1s, x2, y2, dydx2, c, where),
        _corner(x2, y2, dydx2, x23, y23, dydx23, c, where),
        _corner(x23, y23, dydx23, x3, ylow, dydx3, c, where),
    ]
    return dict(X=np.stack([s[0] for s in segs]), Y=np.stack([s[1] for s in segs]),
                x0=x0, x1=x3, y0=ylow, y1=ylow, dydx0=0.0, dydx1=0.0)


def _millard_fv(p, where):
    """ForceVelocityCurve -> createFiberForceVelocityCurve."""
    fmax = p.get("max_eccentric_velocity_force_multiplier", 1.4)
    dC = p.get("concentric_slope_at_vmax", 0.0)
    dNC = p.get("concentric_slope_near_vmax", 0.25)
    dIso = p.get("isometric_slope", 5.0)
    dE = p.get("eccentric_slope_at_vmax", 0.0)
    dNE = p.get("eccentric_slope_near_vmax", 0.15)
    cc = p.get("concentric_curviness", 0.6)
    ce = p.get("eccentric_curviness", 0.9)
    where = f"{where} ForceVelocityCurve"
    checks = (
        (fmax > 1.0, f"max_eccentric_velocity_force_multiplier must be > 1, found {fmax}"),
        (0.0 <= dC < 1.0, f"concentric_slope_at_vmax must be in [0, 1), found {dC}"),
        (dC < dNC <= 1.0, f"concentric_slope_near_vmax must be in (concentric_slope_at_vmax, 1], found {dNC}"),
        (dIso > 1.0, f"isometric_slope must be > 1, found {dIso}"),
        (0.0 <= dE < fmax - 1, f"eccentric_slope_at_vmax must be in [0, {fmax - 1:g}), found {dE}"),
        (dE <= dNE < fmax - 1, f"eccentric_slope_near_vmax must be in [eccentric_slope_at_vmax, {fmax - 1:g}), found {dNE}"),
        (0.0 <= cc <= 1.0, f"concentric_curviness must be in [0, 1], found {cc}"),
        (0.0 <= ce <= 1.0, f"eccentric_curviness must be in [0, 1], found {ce}"),
    )
    for ok, msg in checks:
        if not ok:
            raise ModelError(f"{where}: {msg}; fix the curve")
    cC, cE = _curviness_scale(cc), _curviness_scale(ce)
    xC, yC = -1.0, 0.0
    xNC = -0.9
    yNC = yC + 0.5 * dNC * (xNC - xC) + 0.5 * dC * (xNC - xC)
    xIso, yIso = 0.0, 1.0
    xE, yE = 1.0, fmax
    xNE = 0.9
    yNE = yE + 0.5 * dNE * (xNE - xE) + 0.5 * dE * (xNE - xE)
    segs = [
        _corner(xC, yC, dC, xNC, yNC, dNC, cC, where),
        _corner(xNC, yNC, dNC, xIso, yIso, dIso, cC, where),
        _corner(xIso, yIso, dIso, xNE, yNE, dNE, cE, where),
        _corner(xNE, yNE, dNE, xE, yE, dE, cE, where),
    ]
    return dict(X=np.stack([s[0] for s in segs]), Y=np.stack([s[1] for s in segs]),
                x0=xC, x1=xE, y0=yC, y1=yE, dydx0=dC, dydx1=dE)


def _optional_group(p, keys, where, curve):
    given = [k in p for k in keys]
    if any(given) and not all(given):
        raise ModelError(
            f"{where} {curve}: optional parameters {', '.join(keys)} must be all given or all "
            f"absent (OpenSim's rule), found only {', '.join(k for k in keys if k in p)}"
        )
    return all(given)


def _millard_fiber_fl(p, where):
    """FiberForceLengthCurve -> createFiberForceLengthCurve."""
    e0 = p.get("strain_at_zero_force", 0.0)
    e1 = p.get("strain_at_one_norm_force", 0.7)
    curve = "FiberForceLengthCurve"
    if _optional_group(p, ("stiffness_at_low_force", "stiffness_at_one_norm_force", "curviness"), where, curve):
        klow, kiso, curv = p["stiffness_at_low_force"], p["stiffness_at_one_norm_force"], p["curviness"]
    else:
        # Defaults of FiberForceLengthCurve::ensureCurveUpToDate.
        kiso, klow, curv = 2.0 / (e1 - e0) if e1 != e0 else np.inf, 0.2, 0.75
    where = f"{where} {curve}"
    checks = (
        (e1 > e0, f"strain_at_one_norm_force ({e1}) must exceed strain_at_zero_force ({e0})"),
        (kiso > 1.0 / (e1 - e0) if e1 > e0 else False,
         f"stiffness_at_one_norm_force must be > 1/(strain_at_one_norm_force - strain_at_zero_force), found {kiso}"),
        (0.0 < klow < 1.0 / (e1 - e0) if e1 > e0 else False,
         f"stiffness_at_low_force must be in (0, 1/(e1 - e0)), found {klow}"),
        (0.0 <= curv <= 1.0, f"curviness must be in [0, 1], found {curv}"),
    )
    for ok, msg in checks:
        if not ok:
            raise ModelError(f"{where}: {msg}; fix the curve")
    c = _curviness_scale(curv)
    xZ, yZ = 1.0 + e0, 0.0
    xI, yI = 1.0 + e1, 1.0
    dx = min(0.1 / kiso, 0.1 * (xI - xZ))
    xLow = xZ + dx
    xFoot = xZ + 0.5 * (xLow - xZ)
    yLow = klow * (xLow - xFoot)
    segs = [_corner(xZ, yZ, 0.0, xLow, yLow, klow, c, where),
            _corner(xLow, yLow, klow, xI, yI, kiso, c, where)]
    return dict(X=np.stack([s[0] for s in segs]), Y=np.stack([s[1] for s in segs]),
                x0=xZ, x1=xI, y0=yZ, y1=yI, dydx0=0.0, dydx1=kiso)


def _millard_tendon(p, where):
    """TendonForceLengthCurve -> createTendonForceLengthCurve."""
    eIso = p.get("strain_at_one_norm_force", 0.049)
    curve = "TendonForceLengthCurve"
    if _optional_group(p, ("stiffness_at_one_norm_force", "norm_force_at_toe_end", "curviness"), where, curve):
        kIso, fToe, curv = p["stiffness_at_one_norm_force"], p["norm_force_at_toe_end"], p["curviness"]
    else:
        # Defaults of TendonForceLengthCurve::ensureCurveUpToDate.
        kIso, fToe, curv = (1.375 / eIso if eIso > 0 else np.inf), 2.0 / 3.0, 0.5
    where = f"{where} {curve}"
    checks = (
        (eIso > 0, f"strain_at_one_norm_force must be > 0, found {eIso}"),
        (0.0 < fToe < 1.0, f"norm_force_at_toe_end must be in (0, 1), found {fToe}"),
        (kIso > 1.0 / eIso if eIso > 0 else False,
         f"stiffness_at_one_norm_force must be > 1/strain_at_one_norm_force, found {kIso}"),
        (0.0 <= curv <= 1.0, f"curviness must be in [0, 1], found {curv}"),
    )
    for ok, msg in checks:
        if not ok:
            raise ModelError(f"{where}: {msg}; fix the curve")
    c = _curviness_scale(curv)
    x0, y0 = 1.0, 0.0
    xIso, yIso = 1.0 + eIso, 1.0
    xToe = (fToe - 1.0) / kIso + xIso
    xFoot, yFoot = 1.0 + (xToe - 1.0) / 10.0, 0.0
    yToeMid = 0.5 * fToe
    xToeMid = (yToeMid - yIso) / kIso + xIso
    dToeMid = (yToeMid - yFoot) / (xToeMid - xFoot)
    xToeCtrl = xFoot + 0.5 * (xToeMid - xFoot)
    yToeCtrl = yFoot + dToeMid * (xToeCtrl - xFoot)
    segs = [_corner(x0, y0, 0.0, xToeCtrl, yToeCtrl, dToeMid, c, where),
            _corner(xToeCtrl, yToeCtrl, dToeMid, xToe, fToe, kIso, c, where)]
    return dict(X=np.stack([s[0] for s in segs]), Y=np.stack([s[1] for s in segs]),
                x0=x0, x1=xToe, y0=y0, y1=fToe, dydx0=0.0, dydx1=kIso)


def _inverse_slope(d):
    # Inverse-curve extrapolation slope; a flat end (slope 0) has no inverse
    # beyond it, so the inverse is held at the domain end (slope 0) there.
    return np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 0.0)


class _Millard(_FusedKernels):
    """Millard 2012 curves (OpenSim's SmoothSegmentedFunction) for a group of muscles."""

    name = "millard2012"

    def __init__(self, dicts, names):
        fl, fv, fp, ft = [], [], [], []
        for d, name in zip(dicts, names):
            where = f"muscle {name!r}"
            sub = lambda k: {kk: float(vv) for kk, vv in (d.get(k) or {}).items()}
            try:
                fl.append(_millard_active_fl(sub("ActiveForceLengthCurve"), where))
                fv.append(_millard_fv(sub("ForceVelocityCurve"), where))
                fp.append(_millard_fiber_fl(sub("FiberForceLengthCurve"), where))
                ft.append(_millard_tendon(sub("TendonForceLengthCurve"), where))
            except (TypeError, ValueError) as exc:
                raise ModelError(f"{where}: invalid Millard curve parameter ({exc}); fix curve_parameters") from None
        self.fl = _Segmented.stack(fl)
        self.fv = _Segmented.stack(fv)
        self.fp = _Segmented.stack(fp)
        self.ft = _Segmented.stack(ft)
        self.fv_inv = self.fv.swapped(_inverse_slope(self.fv.dydx0), _inverse_slope(self.fv.dydx1))
        self.ft_inv = self.ft.swapped(_inverse_slope(self.ft.dydx0), _inverse_slope(self.ft.dydx1))
        self.min_active = self.fl.x0.copy()

    def active_force_length(self, x, deriv):
        return self.fl(x, deriv)

    def passive_force_length(self, x, deriv):
        return self.fp(x, deriv)

    def force_velocity(self, v, deriv, activation):
        return self.fv(v, deriv)

    def force_velocity_inverse(self, fv, activation):
        return self.fv_inv(fv, 0)

    def tendon_force_length(self, lt, deriv):
        return self.ft(lt, deriv)

    def tendon_force_length_inverse(self, ft):
        return self.ft_inv(ft, 0)

    def _fl_fd(self, x):
        return self.fl._fd(x)

    def _fpe_fd(self, x):
        return self.fp._fd(x)

    def _ft_fd(self, lt):
        return self.ft._fd(lt)

    def _fv_fd(self, v, prep):
        return self.fv._fd(v)

    def min_norm_fiber_length(self):
        return self.min_active


# ---------------------------------------------------------------------------
# CurveSet
# ---------------------------------------------------------------------------


def default_family(model_class: str) -> str:
    """Curve family of an OpenSim muscle class (see :data:`FAMILIES`).

    Raises
    ------
    ModelError
        If the class has no curve family.
    """
    from bonemech.model.muscle_classes import muscle_class

    try:
        return muscle_class(model_class).family
    except ModelError as exc:
        raise ModelError(f"{exc}; or pass family= one of {', '.join(FAMILIES)}") from None


_FAMILY_CLASSES: dict = {"degroote2016": _DeGroote, "thelen2003": _Thelen, "millard2012": _Millard}


class CurveSet:
    """The normalised curves of every muscle of a :class:`MuscleParameters`.

    Muscles may mix families. Every method is elementwise and broadcasts over
    arrays whose last axis is muscles (shape ``(..., n_muscles)``; a scalar or a
    last axis of length 1 is broadcast to all muscles).

    Attributes
    ----------
    family : tuple of str
        Curve family of each muscle.
    names : tuple of str
        Muscle names.
    """

    def __init__(self, params, family: Sequence[str]):
        self.names = tuple(params.names)
        self.family = tuple(family)
        n = len(self.names)
        cps = params.curve_parameters if params.curve_parameters else ({},) * n
        if len(cps) != n:
            raise ModelError(
                f"curve_parameters has {len(cps)} entries but the model has {n} muscles; "
                f"give one dict per muscle"
            )
        self._groups = []
        for fam in FAMILIES:
            idx = np.array([i for i, f in enumerate(self.family) if f == fam], dtype=int)
            if idx.size == 0:
                continue
            impl = _FAMILY_CLASSES[fam](
                [dict(cps[i] or {}) for i in idx], [self.names[i] for i in idx]
            )
            self._groups.append((idx, impl))

    @property
    def n_muscles(self) -> int:
        return len(self.names)

    # -- plumbing -------------------------------------------------------------
    def _prep(self, x, argname):
        a = np.asarray(x, dtype=float)
        n = self.n_muscles
        if a.ndim == 0:
            a = np.broadcast_to(a, (n,))
        elif a.shape[-1] not in (1, n):
            raise DataError(
                f"argument {argname}: last axis must be muscles (length {n}), found shape {a.shape}"
            )
        return np.broadcast_to(a, a.shape[:-1] + (n,))

    def _apply(self, method, x, argname, *args, extra=None):
        a = self._prep(x, argname)
        act = None
        if extra is not None:
            act = np.broadcast_to(self._prep(extra, "activation"), a.shape) if np.ndim(extra) else extra
        out = np.empty(a.shape)
        for idx, impl in self._groups:
            xi = a[..., idx]
            if extra is not None:
                ai = act[..., idx] if np.ndim(act) else act
                res = getattr(impl, method)(xi, *args, ai)
            else:
                res = getattr(impl, method)(xi, *args)
            out[..., idx] = res
        return out

    # -- curves ---------------------------------------------------------------
    def active_force_length(self, lm_norm, deriv: int = 0) -> np.ndarray:
        """Active force-length multiplier f_L(lm_norm) or its derivative d f_L / d lm_norm."""
        return self._apply("active_force_length", lm_norm, "lm_norm", _check_deriv(deriv))

    def passive_force_length(self, lm_norm, deriv: int = 0) -> np.ndarray:
        """Passive fibre force / max isometric force, or its derivative in lm_norm."""
        return self._apply("passive_force_length", lm_norm, "lm_norm", _check_deriv(deriv))

    def force_velocity(self, v_norm, deriv: int = 0, activation=1.0) -> np.ndarray:
        """Force-velocity multiplier f_V(v_norm) or d f_V / d v_norm.

        ``activation`` (broadcast like ``v_norm``) matters only for
        ``"thelen2003"``, whose relation scales the maximum velocity by
        ``0.25 + 0.75 a``; 1.0 is what OpenSim's static optimization uses
        (``calcInextensibleTendonActiveFiberForce`` at activation 1).
        """
        return self._apply("force_velocity", v_norm, "v_norm", _check_deriv(deriv), extra=activation)

    def force_velocity_inverse(self, fv, activation=1.0) -> np.ndarray:
        """Normalised fibre velocity giving the force-velocity multiplier ``fv``."""
        return self._apply("force_velocity_inverse", fv, "fv", extra=activation)

    def tendon_force_length(self, lt_norm, deriv: int = 0) -> np.ndarray:
        """Tendon force / max isometric force at lt_norm, or its derivative in lt_norm."""
        return self._apply("tendon_force_length", lt_norm, "lt_norm", _check_deriv(deriv))

    def tendon_force_length_inverse(self, ft) -> np.ndarray:
        """Normalised tendon length carrying normalised force ``ft``."""
        return self._apply("tendon_force_length_inverse", ft, "ft")

    def min_norm_fiber_length(self) -> np.ndarray:
        """Family lower bound on normalised fibre length, shape (n_muscles,).

        Millard: ``min_norm_active_fiber_length`` (OpenSim clamps the fibre
        there); De Groote: 0.2; Thelen: 0 (only the pennation clamp applies).
        """
        out = np.zeros(self.n_muscles)
        for idx, impl in self._groups:
            out[idx] = impl.min_norm_fiber_length()
        return out

    def _kernels(self):
        """Internal fast path: [(idx, impl)] per family group, ``impl`` with the fused
        kernels of :class:`_FusedKernels` over the muscles ``idx``; ``idx`` is None when
        one family covers all muscles in order (no gathering needed)."""
        if len(self._groups) == 1 and np.array_equal(self._groups[0][0], np.arange(self.n_muscles)):
            return [(None, self._groups[0][1])]
        return list(self._groups)

    def __repr__(self) -> str:
        counts = {f: self.family.count(f) for f in FAMILIES if f in self.family}
        return f"CurveSet({self.n_muscles} muscles: {counts})"


def curves_for(params, family: str | Sequence[str] | None = None) -> CurveSet:
    """Build the :class:`CurveSet` of a model's muscles.

    Parameters
    ----------
    params : MuscleParameters
        Muscle parameters (``model_class`` and ``curve_parameters`` are used).
    family : str, sequence of str or None
        None: each muscle's family from its ``model_class`` through
        :data:`bonemech.model.muscle_classes.MUSCLE_CLASSES` (Thelen2003Muscle ->
        "thelen2003", Millard2012EquilibriumMuscle/Millard2012AccelerationMuscle
        -> "millard2012", DeGrooteFregly2016Muscle -> "degroote2016"; a deprecated
        class is a ModelError with the reason and the fix).
        A family name applies to all muscles; a sequence gives one per muscle.
        Parameters of another family that the dict does not hold take that
        family's OpenSim defaults.

    Raises
    ------
    ModelError
        Unknown family name or muscle class, wrong number of families,
        or invalid curve parameters.
    """
    n = params.n_muscles
    if family is None:
        fams = []
        for name, cls in zip(params.names, params.model_class):
            try:
                fams.append(default_family(cls))
            except ModelError as exc:
                raise ModelError(f"muscle {name!r}: {exc}") from None
    elif isinstance(family, str):
        fams = [family] * n
    else:
        fams = list(family)
        if len(fams) != n:
            raise ModelError(
                f"argument family: expected {n} family names (one per muscle), found {len(fams)}"
            )
    for name, f in zip(params.names, fams):
        if f not in FAMILIES:
            raise ModelError(
                f"muscle {name!r}: unknown curve family {f!r}; known families: {', '.join(FAMILIES)}"
            )
    return CurveSet(params, fams)
