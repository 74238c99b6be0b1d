"""Passive-force diagnostics: why are antagonists co-activated? (seed 002)

Lai, Arnold & Wakeling (2017, seed 002) traced the spurious co-activation of
antagonists in simulations with the Rajagopal model to excessive passive fibre
forces of the hip and knee extensors in deep flexion: in the pedalling upstroke the
net passive knee moment fell from 36.9 N m (their intermediate model) to 6.3 N m
(their refined one). This module measures, for one or more models on the same motion:

- every muscle's passive force along the tendon (N): the passive fibre force with a
  rigid tendon (``tendon="rigid"``, default, the convention of the toolkit's static
  optimization) or the fibre-tendon equilibrium at zero activation (``"equilibrium"``);
- the net passive moment at every coordinate, ``tau_i = sum_j r_ji F_passive_j``
  (N m), and each muscle's share of it (the top contributors);
- a co-activation index of antagonists at a coordinate from a static-optimization
  solution: with the muscle moments ``m_j = r_j F_j`` split into the positive
  (flexing, for hip_flexion and knee_angle) and negative sums M+ and M-,
  ``CI(t) = 2 min(M+, M-) / (M+ + M-)`` and over the motion
  ``CI = 2 sum_t min(M+, M-) / sum_t (M+ + M-)`` (after Falconer & Winter 1985), 0 for
  no co-activation, 1 for equal and opposite moments; on the whole muscle forces
  (``index``) and on their activation-driven part only (``index_active``);
- a synthetic pedalling motion from crank geometry, labelled SYNTHETIC in the file,
  the results and the figures.

Shapes: time (F,), passive forces (F, M), moments (F, C), contributions (F, M, C).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from bonemech.errors import DataError, ModelError
from bonemech.model.model import Model

__all__ = [
    "PassiveResult", "PassiveComparison", "passive_diagnostics", "compare_passive", "coactivation_index",
    "leg_static_optimization", "synthetic_pedalling", "PEDALLING_DEFAULTS", "ANTAGONIST_PAIRS",
]

#: coordinate (side suffix added) whose positive moments flex -> the pair's name
ANTAGONIST_PAIRS: dict[str, str] = {"knee_angle": "knee flexors vs extensors", "hip_flexion": "hip flexors vs extensors"}

SYNTHETIC_LABEL = "SYNTHETIC"


# ------------------------------------------------------------------------------ diagnostics
@dataclass(frozen=True)
class PassiveResult:
    """Passive forces and moments of one model over one motion.

    ``percent`` (F,) is the cycle percentage when the motion is cyclic (the synthetic
    pedalling, 0 % = top dead centre), else None.
    """

    model: str
    motion: str
    synthetic: bool
    time: np.ndarray
    percent: np.ndarray | None
    coordinates: tuple[str, ...]
    muscles: tuple[str, ...]
    q: np.ndarray  # (F, C) rad/m, the reported coordinates
    passive_force: np.ndarray  # (F, M) N
    contributions: np.ndarray  # (F, M, C) N m
    tendon: str = "rigid"

    @property
    def passive_moment(self) -> np.ndarray:
        """(F, C) N m: net passive moment at each reported coordinate."""
        return self.contributions.sum(axis=1)

    def moment(self, coordinate: str) -> np.ndarray:
        return self.passive_moment[:, self._c(coordinate)]

    def _c(self, coordinate: str) -> int:
        try:
            return self.coordinates.index(coordinate)
        except ValueError:
            raise DataError(f"{self.model}: coordinate {coordinate!r} is not reported; reported: "
                            f"{', '.join(self.coordinates)}") from None

    def top_contributors(self, coordinate: str, n: int = 5, frame: int | None = None):
        """The ``n`` muscles with the largest passive moment at ``coordinate`` (N m), at one
        frame or, by default, at the frame of the largest net passive moment magnitude."""
        import pandas as pd

        k = self._c(coordinate)
        if frame is None:
            frame = int(np.nanargmax(np.abs(self.passive_moment[:, k])))
        c = self.contributions[frame, :, k]
        order = np.argsort(-np.abs(c))[:n]
        return pd.DataFrame({"model": self.model, "coordinate": coordinate, "time": float(self.time[frame]),
                             "muscle": [self.muscles[j] for j in order], "moment": c[order],
                             "passive_force": self.passive_force[frame, order],
                             "share": c[order] / self.passive_moment[frame, k]})

    def to_dataframe(self):
        """Tidy: one row per frame and coordinate (model, motion, synthetic, time,
        percent, coordinate, value (deg or m), passive_moment (N m))."""
        import pandas as pd

        F, C = self.passive_moment.shape
        rows = {
            "model": self.model, "motion": self.motion, "synthetic": self.synthetic,
            "time": np.repeat(self.time, C),
            "percent": np.repeat(self.percent, C) if self.percent is not None else np.nan,
            "coordinate": np.tile(self.coordinates, F),
            "value": np.rad2deg(self.q).ravel(),
            "passive_moment": self.passive_moment.ravel(),
        }
        return pd.DataFrame(rows)

    def write(self, out: str | Path, *, coordinates: Sequence[str] | None = None, top: int = 5) -> list[Path]:
        """Write into the folder ``out`` the tables ``bonemech passive`` writes for one model:
        ``passive_moments.csv`` (:meth:`to_dataframe`) and ``top_<model>_<coordinate>.csv``
        (the ``top`` largest contributors, :meth:`top_contributors`) for each of
        ``coordinates`` (default: every reported coordinate). Returns the files."""
        from bonemech.io.outputs import write_table

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        files = [write_table(out / "passive_moments.csv", self.to_dataframe(), float_format="%.6g")]
        for c in (self.coordinates if coordinates is None else coordinates):
            files.append(write_table(out / f"top_{self.model}_{c}.csv", self.top_contributors(c, n=top),
                                     float_format="%.6g"))
        return files


def _load(model) -> Model:
    if isinstance(model, Model):
        return model
    from bonemech.io.osim import read_osim

    return read_osim(model)


def _motion(model: Model, motion, lowpass, time_range):
    from bonemech.io.motion import Motion, read_motion
    from bonemech.io.storage import Storage, read_storage

    if isinstance(motion, Motion):
        return motion, motion.source, False, {}
    st = motion if isinstance(motion, Storage) else read_storage(motion)
    synthetic = st.name.upper().startswith(SYNTHETIC_LABEL) or any(SYNTHETIC_LABEL in c for c in st.comments)
    mo = read_motion(model, st, lowpass=lowpass, time_range=time_range, method="analyze")
    return mo, st.path or st.name, synthetic, st.header


def passive_diagnostics(model, motion, *, coordinates: Sequence[str] | None = None, tendon: str = "rigid",
                        lowpass: float | None = None, time_range: tuple[float, float] | None = None,
                        name: str | None = None, percent: np.ndarray | None = None) -> PassiveResult:
    """Passive muscle forces and the net passive moment at every coordinate over a motion.

    Parameters
    ----------
    model : Model or path
    motion : path, Storage or Motion
        Coordinates of the motion (a file from :func:`synthetic_pedalling` is recognised
        as synthetic).
    coordinates : sequence of str, optional
        Coordinates to report (default: every unlocked, independent one).
    tendon : {"rigid", "equilibrium"}
    lowpass, time_range : as in :func:`bonemech.io.motion.read_motion`
    name : str, optional
        Label of the model (default its name).
    percent : (F,), optional
        Cycle percentage of each frame.
    """
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.muscle.bounds import force_bounds
    from bonemech.muscle.diagnostics import fiber_diagnostics

    m = _load(model)
    if tendon not in ("rigid", "equilibrium"):
        raise DataError(f"tendon must be 'rigid' or 'equilibrium', found {tendon!r}")
    mo, src, synthetic, header = _motion(m, motion, lowpass, time_range)
    ks = ([m.coordinate_index(c) for c in coordinates] if coordinates else list(m.unlocked_coordinates))
    geo = muscle_geometry(m, mo.q, mo.qdot)
    p = m.muscle_parameters
    if tendon == "rigid":
        Fp = fiber_diagnostics(p, geo.length).passive_force
    else:
        Fp = force_bounds(p, geo.length, None, None, "equilibrium", velocity=False).force_min
    R = geo.moment_arms[:, :, ks]
    contrib = R * Fp[:, :, None]
    if percent is None and synthetic and "cadence_rpm" in header:
        # crank angle from top dead centre: the synthetic file starts there
        percent = (mo.time * float(header["cadence_rpm"]) / 60.0 * 100.0) % 100.0
    return PassiveResult(name or m.name, str(src), synthetic, mo.time, percent,
                         tuple(m.coordinate_names[k] for k in ks), m.muscle_names, mo.q[:, ks], Fp, contrib, tendon)


@dataclass
class PassiveComparison:
    """Several models on one motion, side by side."""

    motion: str
    synthetic: bool
    results: dict
    so: dict = field(default_factory=dict)  # name -> (StaticOptimizationResult, problem)
    coactivation: object = None  # DataFrame

    def to_dataframe(self):
        import pandas as pd

        return pd.concat([r.to_dataframe() for r in self.results.values()], ignore_index=True)

    def at(self, frame_of: Mapping[str, int] | int, coordinates: Sequence[str]):
        """Net passive moments of every model at one frame (a frame index, or per model)."""
        import pandas as pd

        rows = []
        for name, r in self.results.items():
            f = frame_of if isinstance(frame_of, (int, np.integer)) else frame_of[name]
            for c in coordinates:
                rows.append(dict(model=name, synthetic=self.synthetic, time=float(r.time[f]),
                                 percent=float(r.percent[f]) if r.percent is not None else np.nan, coordinate=c,
                                 angle_deg=float(np.rad2deg(r.q[f, r._c(c)])), passive_moment=float(r.moment(c)[f])))
        return pd.DataFrame(rows)

    def peak(self, coordinates: Sequence[str], *, percent_range: tuple[float, float] | None = None,
             direction: str = "abs"):
        """Peak net passive moment per model and coordinate (within a cycle-percent range):
        the largest in magnitude (``direction="abs"``), the most negative (``"min"``: the
        largest extension moment for hip_flexion and knee_angle) or the most positive (``"max"``)."""
        import pandas as pd

        if direction not in ("abs", "min", "max"):
            raise DataError(f"direction must be 'abs', 'min' or 'max', found {direction!r}")

        rows = []
        for name, r in self.results.items():
            sel = np.ones(r.time.size, dtype=bool)
            if percent_range is not None:
                if r.percent is None:
                    raise DataError(f"{self.motion}: not a cyclic motion; no percent range")
                sel = (r.percent >= percent_range[0]) & (r.percent <= percent_range[1])
            for c in coordinates:
                v = r.moment(c)[sel]
                i = int(np.argmax(np.abs(v)) if direction == "abs" else np.argmin(v) if direction == "min"
                        else np.argmax(v))
                f = np.flatnonzero(sel)[i]
                rows.append(dict(model=name, synthetic=self.synthetic, coordinate=c, peak_passive_moment=float(v[i]),
                                 time=float(r.time[f]), percent=float(r.percent[f]) if r.percent is not None else np.nan,
                                 angle_deg=float(np.rad2deg(r.q[f, r._c(c)]))))
        return pd.DataFrame(rows)

    def figure(self, coordinates: Sequence[str]):
        from bonemech.studies import plots as sp

        return sp.passive_moments(self, coordinates)

    def default_coordinates(self, side: str = "r") -> list[str]:
        """The hip, knee and ankle coordinates of ``side`` that the models report."""
        first = next(iter(self.results.values()))
        return [c for c in (f"hip_flexion_{side}", f"knee_angle_{side}", f"ankle_angle_{side}")
                if c in first.coordinates]

    def write(self, out: str | Path, *, coordinates: Sequence[str] | None = None, side: str = "r", top: int = 5,
              percent_range: tuple[float, float] | None = None, figures: bool = True) -> list[Path]:
        """Write what ``bonemech passive`` writes into the folder ``out``: ``passive_moments.csv``
        (every model, :meth:`to_dataframe`), ``passive_peaks.csv`` (:meth:`peak` within
        ``percent_range``), ``top_<model>_<coordinate>.csv`` (the ``top`` largest contributors),
        with ``figures`` ``passive_moments.png``, and ``coactivation.csv`` when the comparison
        has one. ``coordinates`` default to :meth:`default_coordinates` of ``side``. Returns
        the files."""
        from bonemech.io.outputs import write_table

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        coords = self.default_coordinates(side) if coordinates is None else list(coordinates)
        files = [write_table(out / "passive_moments.csv", self.to_dataframe(), float_format="%.6g"),
                 write_table(out / "passive_peaks.csv", self.peak(coords, percent_range=percent_range),
                             float_format="%.6g")]
        for c in coords:
            for name, r in self.results.items():
                files.append(write_table(out / f"top_{name}_{c}.csv", r.top_contributors(c, n=top),
                                         float_format="%.6g"))
        if figures:
            from bonemech import plots

            files.append(plots.save(self.figure(coords), out / "passive_moments.png"))
        if self.coactivation is not None:
            files.append(write_table(out / "coactivation.csv", self.coactivation, float_format="%.6g"))
        return files


def compare_passive(models, motion, *, coordinates: Sequence[str] | None = None, tendon: str = "rigid",
                    lowpass: float | None = None, time_range=None, percent=None,
                    static_optimization: bool = False, external_loads=None, side: str = "r",
                    actuators=None) -> PassiveComparison:
    """:func:`passive_diagnostics` of several models on the same motion, and (with
    ``static_optimization``) each model's one-leg SO solution and the co-activation
    index of :data:`ANTAGONIST_PAIRS`.

    ``models`` maps names to models/paths (or is a sequence of them, named by model).
    """
    import pandas as pd

    if not isinstance(models, Mapping):
        loaded = [_load(m) for m in models]
        models = {m.name: m for m in loaded}
    if len(models) < 1:
        raise DataError("compare_passive: give at least one model")
    results, so, ci_rows = {}, {}, []
    synthetic, src = False, ""
    for name, m in models.items():
        m = _load(m)
        r = passive_diagnostics(m, motion, coordinates=coordinates, tendon=tendon, lowpass=lowpass,
                                time_range=time_range, name=name, percent=percent)
        results[name] = r
        synthetic, src = r.synthetic, r.motion
        if static_optimization:
            res, prob = leg_static_optimization(m, motion, external_loads=external_loads, side=side, lowpass=lowpass,
                                                time_range=time_range, actuators=actuators)
            so[name] = (res, prob)
            df = coactivation_index(res, prob, side=side)
            df.insert(0, "model", name)
            df.insert(1, "synthetic", synthetic)
            ci_rows.append(df)
    ci = pd.concat(ci_rows, ignore_index=True) if ci_rows else None
    return PassiveComparison(src, synthetic, results, so, ci)


# ------------------------------------------------------------------------------ SO and co-activation
def leg_static_optimization(model, motion, *, external_loads=None, side: str = "r", lowpass: float | None = None,
                            time_range=None, actuators=None, reserve_weight: float = 1000.0, p: float = 2.0,
                            include_passive: bool = True):
    """Static optimization of one leg (hip, knee, ankle of ``side``): the muscles crossing
    them, F = passive + a capacity (rigid_flv with the passive fibre force, so that passive
    forces enter the equilibrium), cost ``sum a^p + reserve_weight sum e^2`` with one unit
    reserve per coordinate (or the CoordinateActuators of ``actuators`` on them).
    Returns ``(StaticOptimizationResult, StaticOptimizationProblem)``."""
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.io.actuators import ActuatorSet, CoordinateActuator, read_actuators
    from bonemech.io.external_loads import read_external_loads
    from bonemech.mechanics.actuators import actuator_map, enabled_arrays
    from bonemech.mechanics.inverse_dynamics import inverse_dynamics
    from bonemech.muscle.bounds import force_bounds
    from bonemech.muscle.scaling import muscle_coordinates
    from bonemech.qp import StaticOptimizationProblem, solve_static_optimization

    m = _load(model)
    mo, _, _, _ = _motion(m, motion, lowpass, time_range)
    leg = [f"{c}_{side}" for c in ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle")]
    ci = [m.coordinate_index(c) for c in leg if c in m.coordinate_names]
    ci = [k for k in ci if k in m.unlocked_coordinates]
    if not ci:
        raise ModelError(f"model {m.name!r} has no unlocked {side} leg coordinates ({', '.join(leg)})")
    cn = [m.coordinate_names[k] for k in ci]
    mus = [j for j, ks in enumerate(muscle_coordinates(m)) if set(ks) & set(ci)]
    el = read_external_loads(external_loads) if external_loads is not None and not hasattr(external_loads, "forces") else external_loads
    geo = muscle_geometry(m, mo.q, mo.qdot)
    tau = inverse_dynamics(m, mo.q, mo.qdot, mo.qddot, time=mo.time, external_loads=el)
    if actuators is not None:
        from bonemech.io.actuators import actuator_defaults

        acts = [a for a in read_actuators(actuators, actuator_defaults(m)).actuators if getattr(a, "coordinate", None) in cn and a.enabled]
    else:
        acts = [CoordinateActuator(f"{c}_reserve", c, 1.0) for c in cn]
    aset = ActuatorSet(tuple(acts), name="reserves")
    names, fopt, cmin, cmax = enabled_arrays(aset)
    S = actuator_map(m, aset, geo.kinematics)[:, :, ci] if names else None
    par = m.muscle_parameters.subset(mus)
    fb = force_bounds(par, geo.length[:, mus], geo.speed[:, mus], mo.time, "rigid_flv", include_passive=include_passive)
    prob = StaticOptimizationProblem(
        time=mo.time, moment_arms=geo.moment_arms[:, mus][:, :, ci], passive=fb.passive, capacity=fb.active_capacity,
        tau=tau[:, ci], actuator_map=S, optimal_force=None if not names else fopt / reserve_weight ** 0.5,
        min_control=cmin if names else None, max_control=cmax if names else None,
        min_activation=np.asarray(par.minimum_activation, float), max_activation=np.ones(len(mus)),
        max_isometric_force=np.asarray(par.max_isometric_force, float), muscle_names=par.names,
        coordinate_names=tuple(cn), actuator_names=names)
    cost = f"activation:p={p:g}" + (" reserves:p=2" if names else "")
    return solve_static_optimization(prob, cost, progress=False), prob


def coactivation_index(result, problem, *, side: str = "r", pairs: Mapping[str, str] = ANTAGONIST_PAIRS):
    """Co-activation of antagonists at each pair's coordinate (see the module docstring).

    Two bases: ``total`` counts each muscle's whole force (passive + a capacity), so an
    active flexor working against a passively stretched extensor counts as co-activation
    (the seed's "compensatory" moments); ``active`` counts only the activation-driven part.

    Parameters
    ----------
    result : StaticOptimizationResult
    problem : StaticOptimizationProblem
        The problem solved (moment arms, passive forces and active capacities).

    Returns
    -------
    DataFrame, one row per pair: ``coordinate``, ``pair``, ``index`` and ``index_active``
    (whole motion), ``mean_index`` (mean of CI(t), total basis), ``cocontraction_moment``
    (mean of min(M+, M-), N m: how much flexor and extensor moments cancel), ``peak_flexor_moment``,
    ``peak_extensor_moment`` (N m, total), ``peak_passive_moment`` (N m, signed),
    ``frames`` (frames with a solution).
    """
    import pandas as pd

    rows = []
    a = result.activations
    ok = np.isfinite(a).all(axis=1)

    def split(m):
        return np.where(m > 0, m, 0.0).sum(axis=1)[ok], np.where(m < 0, -m, 0.0).sum(axis=1)[ok]

    def index(Mp, Mn):
        tot = Mp + Mn
        return float(2 * np.minimum(Mp, Mn).sum() / tot.sum()) if tot.sum() > 0 else 0.0

    for root, label in pairs.items():
        c = f"{root}_{side}"
        if c not in problem.coordinate_names:
            continue
        k = problem.coordinate_names.index(c)
        R = problem.moment_arms[:, :, k]
        active = R * np.where(np.isfinite(a), a, 0.0) * problem.capacity
        passive = R * problem.passive
        Mp, Mn = split(active + passive)
        Ap, An = split(active)
        with np.errstate(invalid="ignore", divide="ignore"):
            ci_t = np.where(Mp + Mn > 0, 2 * np.minimum(Mp, Mn) / (Mp + Mn), 0.0)
        pas = passive.sum(axis=1)[ok]
        rows.append(dict(coordinate=c, pair=label, index=index(Mp, Mn), index_active=index(Ap, An),
                         mean_index=float(ci_t.mean()) if ci_t.size else np.nan,
                         cocontraction_moment=float(np.minimum(Mp, Mn).mean()) if Mp.size else np.nan,
                         peak_flexor_moment=float(Mp.max()) if Mp.size else np.nan,
                         peak_extensor_moment=float(Mn.max()) if Mn.size else np.nan,
                         peak_passive_moment=float(pas[np.argmax(np.abs(pas))]) if pas.size else np.nan,
                         frames=int(ok.sum())))
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------ synthetic pedalling
#: crank geometry defaults (m, deg, rpm); seed 002's cyclist pedalled at 80 rpm
PEDALLING_DEFAULTS = dict(crank_length=0.170, pedal_angle=15.0, seat_tube_angle=73.0, trunk_lean=30.0,
                          cadence=80.0, cleat_height=0.03, knee_flexion_bdc=30.0)


def _joint_centre(kin, model: Model, body: str) -> np.ndarray:
    """Ground position (F, 3) of the joint centre of ``body`` (its parent joint's frame M)."""
    b = model.body_index(body)
    j = model.joints[int(model.joint_of_body[b])]
    return kin.p[:, b] + np.einsum("fij,j->fi", kin.R[:, b], j.child_p)


def synthetic_pedalling(model, *, saddle_height: float | None = None, crank_length: float = 0.170,
                        pedal_angle: float = 15.0, seat_tube_angle: float = 73.0, trunk_lean: float = 30.0,
                        cadence: float = 80.0, cleat_height: float = 0.03, knee_flexion_bdc: float = 30.0,
                        n_cycles: int = 3, rate: float = 100.0, side: str = "r", out: str | Path | None = None):
    """A pedalling motion made from crank geometry, labelled SYNTHETIC.

    The pelvis is fixed, leaning forward by ``trunk_lean`` (deg, anterior pelvic tilt);
    the bottom bracket lies ``saddle_height`` (m, hip joint centre to bottom bracket
    along the seat tube, ``seat_tube_angle`` deg from horizontal) forward and below the
    hip centre; the pedal spindle turns on a circle of radius ``crank_length`` (m) at
    ``cadence`` rpm from top dead centre (0 %); the foot keeps ``pedal_angle`` (deg, toes
    down, relative to standing flat) with the MTP joint ``cleat_height`` above the spindle.
    Hip flexion, knee and ankle angles follow by inverse kinematics of the model
    (Gauss-Newton on the model's own joints, coupled knee included). Without
    ``saddle_height`` it is chosen so that the knee is flexed ``knee_flexion_bdc`` deg at
    bottom dead centre. Other coordinates stay at their defaults.

    Returns
    -------
    Storage
        All coordinates in degrees, named ``SYNTHETIC pedalling``, with the crank
        geometry in the header (written to ``out`` if given).
    """
    from bonemech.geometry.kinematics import forward_kinematics
    from bonemech.io.storage import Storage, write_storage

    m = _load(model)
    for nm, v in (("crank_length", crank_length), ("cadence", cadence), ("rate", rate)):
        if not (np.isfinite(v) and v > 0):
            raise DataError(f"synthetic_pedalling: {nm} must be positive, found {v!r}")
    names = [f"hip_flexion_{side}", f"knee_angle_{side}", f"ankle_angle_{side}"]
    ks = [m.coordinate_index(n) for n in names]
    pelvis_tilt = m.coordinate_index("pelvis_tilt")
    q0 = np.array([c.default_value for c in m.coordinates], dtype=float)
    q0[pelvis_tilt] = -np.deg2rad(trunk_lean)  # anterior tilt: the pelvis's x axis turns down
    femur, talus, toes = f"femur_{side}", f"talus_{side}", f"toes_{side}"

    def centres(Q):
        kin = forward_kinematics(m, Q, twists=False)
        return _joint_centre(kin, m, femur), _joint_centre(kin, m, talus), _joint_centre(kin, m, toes)

    H = centres(q0[None])[0][0]  # hip centre with the pelvis tilted
    # the foot in the world at the pedal angle: rotate the standing foot (ankle -> MTP) about z
    qs = q0.copy()
    qs[pelvis_tilt] = 0.0
    _, As, Ts = (x[0] for x in centres(qs[None]))
    foot = (As - Ts)[:2]  # MTP -> ankle, standing flat
    ang = -np.deg2rad(pedal_angle)  # toes down: the MTP -> ankle vector turns up
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    foot_w = rot @ foot
    sole_up = rot @ np.array([0.0, 1.0])
    sta = np.deg2rad(seat_tube_angle)
    direction = np.array([np.cos(sta), -np.sin(sta)])
    # thigh and shank lengths from the model at the default pose (for the BDC rule)
    kin0 = forward_kinematics(m, qs[None], twists=False)
    K0 = _joint_centre(kin0, m, f"tibia_{side}")[0]
    L1 = np.linalg.norm((K0 - _joint_centre(kin0, m, femur)[0])[:2])
    L2 = np.linalg.norm((As - K0)[:2])
    if saddle_height is None:
        d_bdc = np.sqrt(L1 ** 2 + L2 ** 2 - 2 * L1 * L2 * np.cos(np.pi - np.deg2rad(knee_flexion_bdc)))
        # hip -> ankle at BDC: d*dir + (0, -crank) + cleat*sole_up + foot_w ; solve |.| = d_bdc for d
        off = np.array([0.0, -crank_length]) + cleat_height * sole_up + foot_w
        b = 2 * direction @ off
        c = off @ off - d_bdc ** 2
        saddle_height = float((-b + np.sqrt(b * b - 4 * c)) / 2)
    BB = H[:2] + saddle_height * direction
    n = int(round(n_cycles * 60.0 / cadence * rate))
    t = np.arange(n) / rate
    theta = 2 * np.pi * cadence / 60.0 * t  # crank angle from top dead centre
    P = BB + crank_length * np.stack([np.sin(theta), np.cos(theta)], axis=1)
    mtp = P + cleat_height * sole_up
    ankle_target = mtp + foot_w
    foot_target = np.arctan2(foot_w[1], foot_w[0])
    # Gauss-Newton on (hip flexion, knee, ankle) for all frames at once
    Q = np.tile(q0, (n, 1))
    x = np.zeros((n, 3))
    x[:, 0], x[:, 1], x[:, 2] = np.deg2rad(60.0), np.deg2rad(70.0), 0.0

    def residual(x):
        Qx = Q.copy()
        Qx[:, ks] = x
        _, A, Tt = centres(Qx)
        fa = np.arctan2((A - Tt)[:, 1], (A - Tt)[:, 0])
        return np.column_stack([A[:, 0] - ankle_target[:, 0], A[:, 1] - ankle_target[:, 1],
                                0.1 * np.angle(np.exp(1j * (fa - foot_target)))])

    for _ in range(40):
        r = residual(x)
        if np.abs(r).max() < 1e-10:
            break
        J = np.empty((n, 3, 3))
        h = 1e-6
        for i in range(3):
            dx = np.zeros(3)
            dx[i] = h
            J[:, :, i] = (residual(x + dx) - r) / h
        x = x - np.linalg.solve(J, r[..., None])[..., 0]
    if np.abs(residual(x)).max() > 1e-6:
        raise DataError(f"synthetic_pedalling: the leg of model {m.name!r} cannot reach the pedal with this crank "
                        f"geometry (saddle height {saddle_height:.3f} m, crank {crank_length:.3f} m); lower the saddle")
    Q[:, ks] = x
    for k in ks:
        lo, hi = m.coordinates[k].range
        if (Q[:, k] < lo - 1e-9).any() or (Q[:, k] > hi + 1e-9).any():
            import warnings

            warnings.warn(f"synthetic pedalling: {m.coordinates[k].name} leaves its range "
                          f"[{np.rad2deg(lo):.0f}, {np.rad2deg(hi):.0f}] deg (reaches {np.rad2deg(Q[:, k].min()):.0f} to "
                          f"{np.rad2deg(Q[:, k].max()):.0f})", UserWarning, stacklevel=2)
    data = Q.copy()
    rot_cols = [c.is_rotational for c in m.coordinates]
    data[:, rot_cols] = np.rad2deg(data[:, rot_cols])
    header = {"cadence_rpm": f"{cadence:g}", "crank_length_m": f"{crank_length:g}",
              "saddle_height_m": f"{saddle_height:.6g}", "pedal_angle_deg": f"{pedal_angle:g}",
              "seat_tube_angle_deg": f"{seat_tube_angle:g}", "trunk_lean_deg": f"{trunk_lean:g}",
              "cleat_height_m": f"{cleat_height:g}", "model": m.name}
    comments = [f"{SYNTHETIC_LABEL}: pedalling motion made from crank geometry by bonemech (not measured)"]
    comments += [f"{k}={v}" for k, v in header.items()]
    st = Storage(t, m.coordinate_names, data, in_degrees=True, name=f"{SYNTHETIC_LABEL} pedalling",
                 header={**header, "inDegrees": "yes"}, comments=(comments[0],))
    if out is not None:
        write_storage(out, t, m.coordinate_names, data, in_degrees=True, name=f"{SYNTHETIC_LABEL} pedalling",
                      comments=comments)
        from bonemech.io.storage import read_storage

        st = read_storage(out)
    return st
