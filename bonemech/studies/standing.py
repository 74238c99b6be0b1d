"""Standing and posture: muscle forces that unload femur and tibia (Munih & Kralj 1996).

One call, :func:`standing_analysis`, runs the study's pipeline on a standing
recording (sagittal markers and a force plate, :mod:`bonemech.studies.recording`)
with the bundled 2D sagittal model (:mod:`bonemech.studies.standing_model`),
in 50 ms frames:

1. filter and resample the recording; scale the model to the subject (mass from the
   force plate or the file, segment lengths from the markers);
2. 2D inverse kinematics (feet flat, symmetric legs); positions of the segment masses;
   the ground reaction split equally between the feet at the centre of pressure;
3. joint moments at hip, knee and ankle (statics by default, as the study: the postures
   change slowly; ``dynamics="full"`` adds inertia) and the ligament moments;
4. F_Tmin and F_Tmax of the 28 units of the right leg by forward integration of the
   Hill model with u = 0 and u = 1 (activation 20 ms, deactivation 200 ms, constant
   time constants);
5. the criterion: least squares of the net sagittal bending moment
   M_n = M~_mn F_T + M_g at the stations of femur and tibia (``bending``, eq. 2), or the
   sum of squared activations (``activation:p=2``), subject to F_Tmin <= F_T <= F_Tmax
   and sum_j r_ij F_Tj + M_Li = M_i at hip, knee and ankle (eq. 4; M_i is the
   generalized force that gravity and the ground reaction require);
6. neural excitation by inverse activation dynamics.

Sign conventions: net bending ``bending`` (F, 2, S) is the sagittal bending moment
(about the bone's medio-lateral y axis) of the internal wrench that the proximal part
of the bone applies to the distal part (see :mod:`bonemech.bones.section_loads`), N m,
at stations s (fraction of the bone from its proximal joint centre). Forces are tendon
forces along the path, N. Coordinates: hip flexion, knee angle (negative = flexion),
ankle angle (positive = dorsiflexion), rad.

The left leg is the mirror of the right (the model is symmetric and the subject stands
on both feet with half the ground reaction each), so the study reports the right leg.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bonemech.errors import BonemechError, DataError
from bonemech.io.outputs import write_text as _write_text

TAU_ACT = 0.020  # Munih & Kralj 1996
TAU_DEACT = 0.200
CRITERIA = {
    "bending": "bending activation:p=2,weight=1e-6",
    "activation:p=2": "activation:p=2",
}


def _cost_for(criterion: str) -> str:
    if criterion in CRITERIA:
        return CRITERIA[criterion]
    if criterion.startswith("activation") or criterion.startswith("bending"):
        return criterion
    raise DataError(f"criterion must be 'bending' or 'activation:p=2' (or a cost spec such as "
                    f"'bending activation:p=2,weight=1e-4'), found {criterion!r}")


@dataclass(frozen=True, eq=False)
class StandingResult:
    """Output of :func:`standing_analysis` (right leg). Arrays are time-first.

    ``force``, ``force_min``, ``force_max``, ``activation``, ``excitation`` (F, M) over the 28
    ``muscles``; ``bending`` and ``gravitational_bending`` (F, 2, S) N m, femur then tibia,
    over ``stations`` (S,); ``tau`` (joint moments the muscles and ligaments must produce),
    ``tau_ligament`` and ``residual`` (F, 3) N m over hip, knee, ankle; ``q`` (F, C) the
    model's coordinates; ``phase`` the protocol phase of each frame.
    """

    time: np.ndarray
    phase: np.ndarray
    criterion: str
    muscles: tuple
    coordinates: tuple
    force: np.ndarray
    force_min: np.ndarray
    force_max: np.ndarray
    activation: np.ndarray
    excitation: np.ndarray
    excitation_feasible: np.ndarray
    bones: tuple
    stations: np.ndarray
    bending: np.ndarray
    gravitational_bending: np.ndarray
    bending_per_newton: np.ndarray  # (F, 2, S, M): M~_mn
    q: np.ndarray
    moment_arms: np.ndarray  # (F, M, 3)
    tau: np.ndarray
    tau_ligament: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    grf: np.ndarray
    cop: np.ndarray
    centre_of_mass: np.ndarray
    segment_positions: dict
    markers: dict
    marker_rms: float
    body_mass: float
    subject: dict
    model_path: str
    seconds: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return self.time.size

    def frames(self, phase: str | None = None) -> np.ndarray:
        return np.ones(self.n_frames, bool) if phase is None else self.phase == phase

    def peak_bending(self, phase: str | None = None) -> dict:
        """Largest ``|net bending|`` (N m) of each bone over the frames of ``phase`` (default all)."""
        sel = self.frames(phase)
        return {b: float(np.abs(self.bending[sel, i]).max()) for i, b in enumerate(self.bones)}

    def muscle(self, name: str) -> int:
        names = list(self.muscles)
        for cand in (name, name + "_r"):
            if cand in names:
                return names.index(cand)
        raise DataError(f"no muscle {name!r}; the standing model has {', '.join(self.muscles)}")

    def to_files(self, out: str | Path) -> list[Path]:
        """Forces with bounds, excitations and bending profiles as .sto files, and a summary .csv."""
        from bonemech.io.storage import write_storage

        from bonemech.qp.results import omitted_frames_header

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        files = []
        m = list(self.muscles)

        def per_frame(path, labels, data, name):
            # frames without a solution (or without a finite value) are left out and listed
            data = np.asarray(data, float).reshape(self.time.size, -1)
            ok = np.isfinite(data).all(axis=1)
            if self.status is not None and len(self.status) == self.time.size:
                ok &= np.asarray(self.status).astype(str) == "optimal"
            status = np.where(ok, "optimal", "infeasible")
            return write_storage(path, self.time[ok], labels, data[ok], name=name,
                                 comments=omitted_frames_header(self.time, status))

        files.append(per_frame(out / "standing_forces.sto", m + [f"{n}_min" for n in m] + [f"{n}_max" for n in m],
                               np.hstack([self.force, self.force_min, self.force_max]), "standing_forces"))
        files.append(per_frame(out / "standing_excitations.sto", m, self.excitation, "standing_excitations"))
        files.append(per_frame(out / "standing_activations.sto", m, self.activation, "standing_activations"))
        for i, b in enumerate(self.bones):
            labels = [f"{b}_{s:.3f}" for s in self.stations]
            files.append(per_frame(out / f"standing_bending_{b}.sto", labels, self.bending[:, i],
                                   f"net sagittal bending moment of the {b} (N m) at stations"))
        files.append(write_storage(out / "standing_coordinates.sto", self.time, list(self.coordinates_all),
                                   self.q, name="standing_coordinates"))
        rows = ["phase,bone,peak_net_bending_Nm"]
        for ph in ("normal", "forward", "backward", None):
            for b, v in self.peak_bending(ph).items():
                rows.append(f"{ph or 'all'},{b},{v:.3f}")
        p = out / "standing_summary.csv"
        _write_text(p, "\n".join(rows) + "\n")
        files.append(p)
        return files

    coordinates_all: tuple = ()

    def write(self, out: str | Path) -> list[Path]:
        """Write what ``bonemech standing --out`` writes into the folder ``out`` (see
        :meth:`to_files`): ``standing_forces.sto``, ``standing_excitations.sto``,
        ``standing_activations.sto``, ``standing_bending_<bone>.sto``,
        ``standing_coordinates.sto`` and ``standing_summary.csv``. Returns the files."""
        return self.to_files(out)

    def to_dataframe(self):
        """One row per frame: ``time`` (s), ``phase``, ``status``, then ``force/<muscle>``,
        ``force_min/<muscle>``, ``force_max/<muscle>`` (N), ``activation/<muscle>``,
        ``excitation/<muscle>`` and ``bending/<bone>/<station>`` (net sagittal bending, N m,
        station as a fraction, 3 decimals as in the files)."""
        import pandas as pd

        cols = {"time": self.time, "phase": np.asarray(self.phase), "status": np.asarray(self.status)}
        for prefix, arr in (("force", self.force), ("force_min", self.force_min), ("force_max", self.force_max),
                            ("activation", self.activation), ("excitation", self.excitation)):
            cols.update({f"{prefix}/{n}": arr[:, j] for j, n in enumerate(self.muscles)})
        for i, b in enumerate(self.bones):
            cols.update({f"bending/{b}/{u:.3f}": self.bending[:, i, k] for k, u in enumerate(self.stations)})
        return pd.DataFrame(cols)


def ground_reaction_loads(sm, rec, q):
    """An in-memory ExternalLoads: half the ground reaction on each foot, at the centre of pressure."""
    from bonemech.geometry.kinematics import forward_kinematics
    from bonemech.io.external_loads import ExternalForce, ExternalLoads
    from bonemech.io.storage import Storage

    m = sm.model
    kin = forward_kinematics(m, q[:1], twists=False)
    labels, cols, forces = [], [], []
    for side in ("r", "l"):
        z = float(kin.p[0, m.body_index(f"calcn_{side}"), 2])
        F = rec.n_frames
        labels += [f"{side}_ground_force_v{c}" for c in "xyz"] + [f"{side}_ground_force_p{c}" for c in "xyz"]
        cols += [rec.grf[:, 0] / 2, rec.grf[:, 1] / 2, np.zeros(F), rec.cop, np.zeros(F), np.full(F, z)]
        forces.append(ExternalForce(name=f"grf_{side}", applied_to_body=f"calcn_{side}",
                                    force_identifier=f"{side}_ground_force_v", point_identifier=f"{side}_ground_force_p"))
    st = Storage(rec.time, labels, np.column_stack(cols), name="standing ground reaction")
    return ExternalLoads(tuple(forces), st, name="standing_grf")


def standing_analysis(
    recording=None,
    *,
    model=None,
    criterion: str = "bending",
    dt: float = 0.05,
    stations: int = 21,
    lowpass: float | None = 5.0,
    scale: bool = True,
    dynamics: str = "static",
    solver: str = "auto",
    out: str | Path | None = None,
) -> StandingResult:
    """Muscle forces with their bounds, excitations and femur/tibia bending of a standing recording.

    Parameters
    ----------
    recording : path, :class:`~bonemech.studies.recording.Recording` or None
        Default: the bundled synthetic recording (``models/standing2d/subject1_synthetic.csv``).
    model : path of a standing .osim (with sidecar) or a :class:`StandingModel`; default bundled.
    criterion : ``"bending"`` (minimum net bending, the study) or ``"activation:p=2"``; any
        cost spec that starts with ``bending``/``activation`` is passed to the QP.
    dt : frame interval, s (the study: 50 ms).
    stations : stations per bone.
    lowpass : cut-off of the zero-lag low-pass filter on markers and force plate, Hz (None: off).
    scale : scale the model to the subject (mass, segment lengths from the markers).
    dynamics : ``"static"`` (the study: gravity and ground reaction only) or ``"full"``.
    out : folder for the result files (optional).
    """
    from bonemech.bones.bending import bending_terms
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.mechanics.inverse_dynamics import inverse_dynamics
    from bonemech.muscle.bounds import force_bounds
    from bonemech.muscle.inverse import inverse_muscle_dynamics
    from bonemech.qp import solve_static_optimization
    from bonemech.qp.problem import static_optimization_problem
    from bonemech.studies import recording as recmod
    from bonemech.studies.standing_model import StandingModel, load_standing_model, scale_standing_model

    sec = {}
    t0 = _time.perf_counter()
    cost = _cost_for(criterion)
    if out is not None:
        from bonemech.io.outputs import check_target

        check_target(out)  # an unusable --out fails before any work
    if dynamics not in ("static", "full"):
        raise DataError(f"dynamics must be 'static' or 'full', found {dynamics!r}")
    if not (0.001 <= dt <= 1.0):
        raise DataError(f"dt must be between 0.001 and 1 s, found {dt!r}")
    rec = recording if isinstance(recording, recmod.Recording) else recmod.read_recording(recording)
    base = model if isinstance(model, StandingModel) else load_standing_model(model)
    frames = rec.resample(dt, lowpass=lowpass)
    mass = rec.body_mass(float(np.linalg.norm(base.model.gravity)))
    sm = scale_standing_model(mass, recmod.segment_lengths(rec), base=base) if scale else base
    m = sm.model
    sec["load_and_scale"] = _time.perf_counter() - t0

    t1 = _time.perf_counter()
    q = recmod.inverse_kinematics(sm, frames)
    mp = recmod.marker_positions(sm, q)
    rms = float(np.sqrt(np.mean([np.sum((mp[n] - frames.markers[n]) ** 2, axis=1) for n in recmod.MARKER_NAMES])))
    time = frames.time
    if dynamics == "full":
        qd = np.gradient(q, time, axis=0)
        qdd = np.gradient(qd, time, axis=0)
    else:
        qd = np.zeros_like(q)
        qdd = np.zeros_like(q)
    el = ground_reaction_loads(sm, frames, q)
    sec["inverse_kinematics"] = _time.perf_counter() - t1

    t2 = _time.perf_counter()
    mus = sm.muscles("r")
    crd = sm.coordinates("r")
    geo = muscle_geometry(m, q, np.gradient(q, time, axis=0))
    R = geo.moment_arms[:, mus][:, :, crd]
    l_mtu = geo.length[:, mus]
    tau_all = inverse_dynamics(m, q, qd, qdd, time=time, external_loads=el)
    tau = tau_all[:, crd]
    lig = sm.ligament_moments(q)[:, crd]
    sec["geometry_and_moments"] = _time.perf_counter() - t2

    t3 = _time.perf_counter()
    par = m.muscle_parameters.subset(mus)
    fb = force_bounds(par, l_mtu, None, time, "hill_integrated", tau_act=TAU_ACT, tau_deact=TAU_DEACT,
                      activation_form="constant")
    fmin = fb.force_min
    fmax = np.maximum(fb.force_max, fmin)
    sec["force_bounds"] = _time.perf_counter() - t3

    t4 = _time.perf_counter()
    bones = sm.bones("r")
    bt = bending_terms(m, q, qd, qdd, time, bones, stations=stations, plane="sagittal", external_loads=el)
    A = bt.A[:, :, mus]
    b = bt.b
    sec["bending_terms"] = _time.perf_counter() - t4

    t5 = _time.perf_counter()
    problem = static_optimization_problem(
        time, R, tau, (fmin, fmax - fmin), tau_passive=lig, max_isometric_force=par.max_isometric_force,
        muscle_names=tuple(m.muscle_names[j] for j in mus), coordinate_names=tuple(m.coordinate_names[k] for k in crd))
    res = solve_static_optimization(problem, cost, solver, arrays={"bending_A": A, "bending_b": b}, progress=False)
    F = res.forces
    sec["optimization"] = _time.perf_counter() - t5

    t6 = _time.perf_counter()
    inv = inverse_muscle_dynamics(par, l_mtu, time, F, tau_act=TAU_ACT, tau_deact=TAU_DEACT, activation_form="constant")
    sec["inverse_activation"] = _time.perf_counter() - t6

    S = stations if not isinstance(stations, int) else np.linspace(0, 1, stations)
    S = np.asarray(S, float)
    nb = len(bones)
    Mn = (np.einsum("ftm,fm->ft", A, F) + b).reshape(len(time), nb, S.size)
    Mg = b.reshape(len(time), nb, S.size)
    residual = np.einsum("fmc,fm->fc", R, F) + lig - tau
    sec["total"] = _time.perf_counter() - t0
    result = StandingResult(
        time=time, phase=recmod.protocol_phases(time), criterion=criterion, muscles=problem.muscle_names,
        coordinates=problem.coordinate_names, force=F, force_min=fmin, force_max=fmax, activation=inv.activation,
        excitation=inv.excitation, excitation_feasible=inv.feasible, bones=("femur", "tibia"), stations=S,
        bending=Mn, gravitational_bending=Mg, bending_per_newton=A.reshape(len(time), nb, S.size, len(mus)),
        q=q, moment_arms=R, tau=tau, tau_ligament=lig, residual=residual, status=res.status, grf=frames.grf,
        cop=frames.cop, centre_of_mass=recmod.centre_of_mass(sm, q), segment_positions=recmod.segment_mass_positions(sm, q),
        markers=frames.markers, marker_rms=rms, body_mass=mass, subject=dict(rec.meta), model_path=str(sm.path),
        seconds=sec, coordinates_all=m.coordinate_names)
    if out is not None:
        from bonemech.io.outputs import run_outputs

        with run_outputs(out, "standing", inputs={"recording": recording if isinstance(recording, (str, Path)) else None,
                                                   "model": model if isinstance(model, (str, Path)) else None},
                         options=dict(criterion=criterion, dt=dt, stations=stations, lowpass=lowpass, scale=scale,
                                      dynamics=dynamics, solver=solver)) as run:
            result.write(out)
            run.set_frames(**{s_: int((np.asarray(res.status) == s_).sum()) for s_ in set(np.asarray(res.status).tolist())})
    return result
