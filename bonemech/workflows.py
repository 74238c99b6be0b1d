"""File-to-file workflows behind the CLI: each one reads OpenSim files, runs a
library computation and writes OpenSim-compatible results.

Every function takes paths (or loaded objects), returns the arrays it computed
and writes nothing outside ``out``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from bonemech.errors import BonemechWarning, DataError, ModelError, expect_type
from bonemech.mechanics.trial import analyze_frames  # noqa: F401 (its home; importable from here as before)
from bonemech.model.model import Model

_MODEL_TYPES = "a path (str or pathlib.Path) of an .osim file, or a Model"
_COORD_TYPES = "a path (str or pathlib.Path) of a .mot/.sto file, or a Storage"


def load_model(model: str | Path | Model, *, lenient: bool = False) -> Model:
    """``model`` itself if it is a :class:`Model`, else the .osim file read (``lenient``: see
    :func:`bonemech.io.osim.read_osim`)."""
    expect_type("model", model, (str, Path, Model), _MODEL_TYPES)
    if isinstance(model, Model):
        return model
    from bonemech.io.osim import read_osim

    return read_osim(model, lenient=lenient)


def unique_names(argument: str, names, what: str = "name") -> list[str]:
    """``names`` as a list of str; DataError naming ``argument`` if one is given twice."""
    if names is None:
        return None
    if isinstance(names, (str, Path)):
        names = [names]
    try:
        out = [str(n) if isinstance(n, Path) else n for n in names]
    except TypeError:
        raise DataError(f"{argument}: expected a list of {what}s, found {type(names).__name__}") from None
    for n in out:
        if not isinstance(n, str):
            raise DataError(f"{argument}: expected {what}s (str), found {type(n).__name__} {n!r}")
    seen = set()
    for n in out:
        if n in seen:
            raise DataError(f"{argument}: {n!r} is given twice; name each {what} once")
        seen.add(n)
    return out


def check_bones(model: Model, bones, argument: str = "bones") -> list[str]:
    """The bone (body) names, checked: each a body of the model (not ground), none twice."""
    names = unique_names(argument, bones, "bone")
    if names is None:
        return None
    bad = [b for b in names if b not in model.body_names or model.body_index(b) == 0]
    if bad:
        raise ModelError(
            f"{argument}: {', '.join(repr(b) for b in bad)} is not a body of model {model.name!r} (a bone is a "
            f"body with a joint below it); bodies: {', '.join(model.body_names[1:])}")
    return names


def _paths_of(value):
    """File paths inside an input argument, for the manifest (objects read from files give their path)."""
    if value is None:
        return None
    if isinstance(value, (str, Path)):
        return str(value)
    if isinstance(value, (list, tuple)):
        return [p for p in (_paths_of(v) for v in value) if p is not None]
    for attr in ("source", "path", "datafile"):
        v = getattr(value, attr, None)
        if isinstance(v, (str, Path)) and str(v) and Path(str(v).split(", ")[0]).is_file():
            return str(v)
    return None


def _inputs(*, loaded_external_loads=None, **kw) -> dict:
    """The input files of a run for its manifest; ``loaded_external_loads``: the external loads
    already read from ``kw["external_loads"]`` (their data file is then not read again)."""
    out = {}
    for k, v in kw.items():
        p = _paths_of(v)
        if p:
            out[k] = p
    el = kw.get("external_loads")
    if el is not None and not isinstance(el, (str, Path)) and getattr(el, "datafile", None):
        out["external_loads_data"] = el.datafile
    elif isinstance(el, (str, Path)) and loaded_external_loads is not None:
        out["external_loads_data"] = loaded_external_loads.datafile
    elif isinstance(el, (str, Path)) and Path(el).is_file():
        try:
            from bonemech.io.external_loads import read_external_loads

            out["external_loads_data"] = read_external_loads(el).datafile
        except Exception:  # the run reports bad input itself
            pass
    return out


def _status_counts(status) -> dict:
    from bonemech.qp.results import STATUSES

    st = np.asarray(status).astype(str)
    return {s: int((st == s).sum()) for s in STATUSES if (st == s).any() or s == "optimal"}


def _external_loads_for(model: Model, external_loads, time: np.ndarray | None = None):
    """Read (if a path) and check external loads against the model and the motion's times
    (:func:`bonemech.mechanics.trial.check_external_loads`)."""
    from bonemech.mechanics.trial import check_external_loads

    return check_external_loads(model, external_loads, time)


def _actuators_for(model: Model, actuators):
    """Read (if paths) and check actuator files against the model before any computation."""
    from bonemech.io.actuators import ActuatorSet, CoordinateActuator, actuator_defaults, read_actuator_files

    if actuators is None:
        return None
    if not isinstance(actuators, (str, Path, ActuatorSet)):
        if not isinstance(actuators, (list, tuple)) or not all(isinstance(a, (str, Path)) for a in actuators):
            expect_type("actuators", actuators, (str, Path, ActuatorSet),
                              "a path (str or Path) of a ForceSet .xml file, a list of them, or an ActuatorSet")
        unique_names("actuators", [str(a) for a in actuators], "actuator file")
    # force_set_files take the model's <defaults> templates (OpenSim's process-global registry)
    aset = read_actuator_files(actuators, defaults=actuator_defaults(model))
    if aset is None:
        return None
    src = aset.path or "actuators"
    bodies = set(model.body_names) | {"ground", ""}
    for a in aset.actuators:
        if isinstance(a, CoordinateActuator):
            if a.coordinate not in model.coordinate_names:
                raise DataError(
                    f"{src}: CoordinateActuator {a.name!r} acts on coordinate {a.coordinate!r}, which model "
                    f"{model.name!r} does not have; coordinates: {', '.join(model.coordinate_names)}")
            continue
        for attr in ("body", "bodyA", "bodyB"):
            b = getattr(a, attr, None)
            if b is not None and b not in bodies:
                raise DataError(
                    f"{src}: {type(a).__name__} {a.name!r} refers to body {b!r}, which model {model.name!r} does not "
                    f"have; bodies: {', '.join(model.body_names)}")
    return aset


def _early_out(out, kind: str = "folder") -> None:
    """Refuse an unusable output target before anything else (see :func:`bonemech.io.outputs.check_target`)."""
    if out is None:
        return
    from bonemech.io.outputs import active_run, check_target

    expect_type("out", out, (str, Path), f"a {kind} path (str or pathlib.Path)")
    run = active_run()
    if run is None or not run.covers(Path(out)):
        check_target(out, kind=kind)


def _geometry(m: Model, mo):
    """Muscle geometry of a motion, with a warning for paths of (near) zero length."""
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.geometry.sanity import check_path_lengths

    geo = muscle_geometry(m, mo.q, mo.qdot)
    check_path_lengths(m, geo.length, mo.time)
    return geo


@dataclass(frozen=True)
class MuscleAnalysis:
    """Musculotendon lengths (F, M) m, speeds (F, M) m/s and moment arms (F, M, K)
    about the coordinates ``coordinates`` (K names)."""

    time: np.ndarray
    muscles: tuple[str, ...]
    coordinates: tuple[str, ...]
    length: np.ndarray
    speed: np.ndarray
    moment_arms: np.ndarray

    def write(self, out: str | Path) -> list[Path]:
        """Write ``lengths.sto``, ``speeds.sto`` and ``moment_arms_<coordinate>.sto``
        (time, then one column per muscle, as OpenSim's MuscleAnalysis)."""
        from bonemech.io.storage import write_storage

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        files = [
            write_storage(out / "lengths.sto", self.time, self.muscles, self.length, name="MuscleAnalysis_Length"),
            write_storage(out / "speeds.sto", self.time, self.muscles, self.speed, name="MuscleAnalysis_FiberVelocity"),
        ]
        for k, c in enumerate(self.coordinates):
            files.append(
                write_storage(
                    out / f"moment_arms_{c}.sto", self.time, self.muscles, self.moment_arms[:, :, k],
                    name=f"MuscleAnalysis_MomentArm_{c}",
                )
            )
        return [Path(f) for f in files]

    def to_dataframe(self):
        """Tidy table, one row per time and muscle: ``time``, ``muscle``, ``length`` (m),
        ``speed`` (m/s), then ``moment_arm/<coordinate>`` (m, or dimensionless for a
        translational coordinate)."""
        import pandas as pd

        F, M = self.length.shape
        cols = {"time": np.repeat(self.time, M), "muscle": np.tile(np.array(self.muscles, dtype=object), F),
                "length": self.length.reshape(-1), "speed": self.speed.reshape(-1)}
        for k, c in enumerate(self.coordinates):
            cols[f"moment_arm/{c}"] = self.moment_arms[:, :, k].reshape(-1)
        return pd.DataFrame(cols)


def muscle_analysis(
    model: str | Path | Model,
    coordinates,
    *,
    coords: Sequence[str] | None = None,
    lowpass: float | None = None,
    out: str | Path | None = None,
    dedupe_time: bool = False,
    lenient: bool = False,
) -> MuscleAnalysis:
    """Lengths, lengthening speeds and moment arms of every muscle over a trial.

    Parameters
    ----------
    model : path or Model
    coordinates : path or Storage
        The trial's coordinates (.mot/.sto).
    coords : sequence of str, optional
        Coordinates to report moment arms about (default: every unlocked,
        independent coordinate).
    lowpass : float, optional
        Low-pass cut-off (Hz) before differentiation.
    out : path, optional
        Folder to write the .sto files into (one run: see :mod:`bonemech.io.outputs`).
    dedupe_time : bool
        Merge near-duplicate time stamps of the coordinates file instead of refusing them.
    """
    from bonemech.io.motion import read_motion
    from bonemech.io.outputs import run_outputs

    _early_out(out)
    m = load_model(model, lenient=lenient)
    coords = unique_names("coords", coords, "coordinate")
    if coords:
        bad = [c for c in coords if c not in m.coordinate_names]
        if bad:
            raise DataError(f"coords: {', '.join(map(repr, bad))} not a coordinate of model {m.name!r}; "
                            f"coordinates: {', '.join(m.coordinate_names)}")
        idx = [m.coordinate_index(c) for c in coords]
    else:
        idx = list(m.unlocked_coordinates)
    with run_outputs(out, "analyze", inputs=_inputs(model=m, coordinates=coordinates),
                     options=dict(coords=coords, lowpass=lowpass, dedupe_time=dedupe_time)) as run:
        mo = read_motion(m, coordinates, lowpass=lowpass, dedupe_time=dedupe_time)
        geo = _geometry(m, mo)
        res = MuscleAnalysis(
            time=mo.time,
            muscles=m.muscle_names,
            coordinates=tuple(m.coordinate_names[i] for i in idx),
            length=geo.length,
            speed=geo.speed,
            moment_arms=geo.moment_arms[:, :, idx],
        )
        if run is not None:
            res.write(out)
            if not run.joined:
                run.set_frames(computed=mo.time.size)
    return res


@dataclass(frozen=True)
class InverseDynamicsResult:
    time: np.ndarray
    labels: tuple[str, ...]
    generalized_forces: np.ndarray

    def write(self, out: str | Path) -> list[Path]:
        """Write the generalized forces as OpenSim's InverseDynamicsTool does (time, then one
        column per coordinate, ``<coordinate>_moment`` / ``_force``): into ``out`` itself when
        it names a file (a name with a suffix, e.g. ``id.sto``, as ``bonemech id --out``), else
        into the folder ``out`` (an existing folder or a name without a suffix) as
        ``inverse_dynamics.sto`` (as ``bonemech run`` does). Returns ``[file]``."""
        from bonemech.io.storage import write_storage

        path = Path(out)
        if not path.suffix or path.is_dir():
            path = path / "inverse_dynamics.sto"
        path.parent.mkdir(parents=True, exist_ok=True)
        return [Path(write_storage(path, self.time, self.labels, self.generalized_forces,
                                   name="Inverse Dynamics Generalized Forces"))]

    def to_dataframe(self):
        """One row per frame: ``time`` (s), then one column per generalized force (N m or N)."""
        import pandas as pd

        cols = {"time": self.time}
        cols.update({lab: self.generalized_forces[:, k] for k, lab in enumerate(self.labels)})
        return pd.DataFrame(cols)


def inverse_dynamics_files(
    model: str | Path | Model,
    coordinates,
    *,
    external_loads: str | Path | None = None,
    lowpass: float | None = None,
    out: str | Path | None = None,
    dedupe_time: bool = False,
    lenient: bool = False,
) -> InverseDynamicsResult:
    """Inverse dynamics of a trial (as OpenSim's InverseDynamicsTool, muscles excluded);
    ``out`` is the .sto file to write (one run with its manifest ``<out>.run.json``)."""
    from bonemech.io.motion import read_motion
    from bonemech.io.outputs import run_outputs
    from bonemech.mechanics.inverse_dynamics import generalized_force_labels, inverse_dynamics

    _early_out(out, "file")
    m = load_model(model, lenient=lenient)
    with run_outputs(out, "id", kind="file", inputs=_inputs(model=m, coordinates=coordinates,
                                                              external_loads=external_loads),
                     options=dict(lowpass=lowpass, dedupe_time=dedupe_time)) as run:
        mo = read_motion(m, coordinates, lowpass=lowpass, dedupe_time=dedupe_time)
        el = _external_loads_for(m, external_loads, mo.time)
        tau = inverse_dynamics(m, mo.q, mo.qdot, mo.qddot, time=mo.time, external_loads=el)
        res = InverseDynamicsResult(mo.time, tuple(generalized_force_labels(m)), tau)
        if run is not None:
            res.write(out)
            if not run.joined:
                run.set_frames(computed=mo.time.size)
    return res


@dataclass(frozen=True)
class WalkSummary:
    model: str
    n_frames: int
    duration: float
    n_optimal: int
    peak_forces: dict
    peak_bending: dict
    peak_moments: dict
    files: list
    seconds: dict
    bending_peaks: dict = None  # bone -> where and when (see bonemech.bones.summary.bending_peaks)
    diaphysis_peaks: dict = None  # the same over the diaphysis stations only
    bone_summary: object = None  # DataFrame: peaks at 20-80% of the diaphysis (bonemech.bones.summary)
    status_counts: dict = None  # static-optimization frames by status
    out: str = ""


def walk_analysis(
    model: str | Path | Model | None = None,
    coordinates=None,
    *,
    external_loads: str | Path | None = None,
    actuators=None,
    bones: Sequence[str] = ("femur_r", "tibia_r"),
    cost: str | None = None,
    bounds: str = "rigid_flv",
    out: str | Path = "bonemech_results",
    progress: bool = False,
    dedupe_time: bool = False,
    lenient: bool = False,
) -> WalkSummary:
    """The main job on a walking trial (the bundled gait2392 walk by default):
    muscle geometry, inverse dynamics, static optimization (OpenSim's cost) and
    the section loads along femur and tibia, with tables and figures in ``out``.

    Every input is read and checked against the model (bones, external loads, actuators,
    the output folder) before any geometry or dynamics is computed. The files in ``out``
    form one run (:mod:`bonemech.io.outputs`: written atomically, ``run.json`` last, the
    previous run's files replaced as a set).
    """
    import time as _time

    from bonemech.io.motion import read_motion
    from bonemech.io.outputs import check_target, run_outputs
    from bonemech.io.storage import Storage, read_storage
    from bonemech.models import GAIT2392_ACTUATORS, GAIT2392_COORDINATES, GAIT2392_EXTERNAL_LOADS, GAIT2392_MODEL, bundled

    if model is None:
        model = bundled(*GAIT2392_MODEL)
        coordinates = coordinates or bundled(*GAIT2392_COORDINATES)
        external_loads = external_loads or bundled(*GAIT2392_EXTERNAL_LOADS)
        actuators = actuators or bundled(*GAIT2392_ACTUATORS)
    if coordinates is None:
        raise DataError("walk_analysis: give the coordinates file of the trial")
    expect_type("coordinates", coordinates, (str, Path, Storage), _COORD_TYPES)
    expect_type("out", out, (str, Path), "a folder path (str or pathlib.Path)")
    out = Path(out)
    check_target(out)
    t0 = _time.perf_counter()
    # --- every input first: bad input costs no work
    m = load_model(model, lenient=lenient)
    bones = check_bones(m, bones) or []
    st = coordinates if isinstance(coordinates, Storage) else read_storage(coordinates, dedupe_time=dedupe_time)
    mo = read_motion(m, st, method="analyze")
    el = _external_loads_for(m, external_loads, mo.time)
    aset = _actuators_for(m, actuators)
    _check_cost_syntax(cost)
    _check_bounds_mode(bounds)
    with run_outputs(out, "run", inputs=_inputs(model=m, coordinates=coordinates, external_loads=external_loads,
                                                  actuators=actuators),
                     options=dict(bones=bones, cost=cost, bounds=bounds, dedupe_time=dedupe_time,
                                  lenient=lenient)) as run:
        ma = muscle_analysis(m, st, out=out / "muscle_analysis")
        t1 = _time.perf_counter()
        idr = inverse_dynamics_files(m, st, external_loads=el, out=out / "inverse_dynamics.sto")
        t2 = _time.perf_counter()
        so = static_optimization(m, st, external_loads=el, actuators=aset, cost=cost, bounds=bounds,
                                 bones=bones or None, out=out / "static_optimization", progress=progress)
        t3 = _time.perf_counter()
        counts = _status_counts(so.result.status)
        run.set_frames(**counts)
    res = so.result
    peaks = {mu: (float(np.nanmax(res.forces[:, j])) if np.isfinite(res.forces[:, j]).any() else float("nan"))
             for j, mu in enumerate(m.muscle_names)}
    bend, where, shaft = {}, {}, {}
    if so.sections is not None:
        from bonemech.bones.definition import DEFAULT_SPANS
        from bonemech.bones.summary import bending_peaks

        bend = {b: (float(np.nanmax(so.sections.bending[:, i])) if np.isfinite(so.sections.bending[:, i]).any()
                    else float("nan")) for i, b in enumerate(so.sections.bones)}
        where = bending_peaks(so.sections)
        shaft = bending_peaks(so.sections, within=DEFAULT_SPANS["diaphysis"])
    files = sorted(str(p) for p in run.files) + [str(run.manifest_path)]
    return WalkSummary(
        model=m.name,
        n_frames=int(ma.time.size),
        duration=float(ma.time[-1] - ma.time[0]),
        n_optimal=int((res.status == "optimal").sum()),
        peak_forces=peaks,
        peak_bending=bend,
        peak_moments={lab: float(np.abs(idr.generalized_forces[:, k]).max()) for k, lab in enumerate(idr.labels)},
        files=files,
        seconds={"geometry": t1 - t0, "inverse_dynamics": t2 - t1, "static_optimization_and_bones": t3 - t2},
        bending_peaks=where,
        diaphysis_peaks=shaft,
        bone_summary=so.summary,
        status_counts=counts,
        out=str(out),
    )


def _check_cost_syntax(cost) -> None:
    """Parse a cost specification early (its terms and values; ``bending`` needs its arrays
    later and is checked then)."""
    if cost is None:
        return
    expect_type("cost", cost, str, "a cost specification string, e.g. 'activation:p=2 reserves'")
    from bonemech.qp.costs import parse_cost

    terms = [t for t in cost.replace("+", " ").split() if t.split(":")[0] != "bending"]
    unique_names("cost", [t.split(":")[0] for t in terms], "cost term")
    if terms:
        parse_cost(" ".join(terms))


def _check_bounds_mode(bounds) -> None:
    from bonemech.muscle.bounds import MODES

    expect_type("bounds", bounds, str, f"a bounds mode name ({', '.join(MODES)})")
    if bounds not in MODES:
        raise DataError(f"bounds: unknown mode {bounds!r}; expected one of {', '.join(MODES)}")


#: largest number of values (frames x bones x stations x components) a section-load table may have
MAX_SECTION_VALUES = 2e8


def _check_stations(argument: str, stations, n_frames: int, n_bones: int, n_muscles: int = 0) -> None:
    """Refuse a station count (or list) that is not usable or would not fit in memory."""
    from bonemech.bones.section_loads import stations_array

    if isinstance(stations, (int, np.integer)) and not isinstance(stations, bool):
        if stations < 2:
            raise DataError(f"{argument}: expected at least 2 stations (0 and 1 along the bone), found {stations}")
        n = int(stations)
    else:
        n = stations_array(stations).size
    values = float(n_frames) * max(n_bones, 1) * n * (6 + max(n_muscles, 0))
    if values > MAX_SECTION_VALUES:
        raise DataError(
            f"{argument}: {n} stations on {max(n_bones, 1)} bone(s) over {n_frames} frames need about "
            f"{values * 8 / 1e9:.1f} GB; use fewer stations (51 resolve a bending profile well) or fewer frames")


@dataclass(frozen=True)
class StaticOptimizationRun:
    """A static-optimization run and what went into it."""

    result: object  # bonemech.qp.results.StaticOptimizationResult
    problem: object  # bonemech.qp.problem.StaticOptimizationProblem
    bounds: object  # bonemech.muscle.bounds.ForceBounds
    coordinates: tuple[str, ...]
    files: tuple[Path, ...] = ()
    sections: object = None  # SectionLoads when bones were asked for
    spec: str = ""  # the cost solved: the specification as given (or OpenSim's), with the bending criterion's companions
    summary: object = None  # per-bone peaks at the diaphysis levels (bonemech.bones.summary), body weights
    name: str = ""  # prefix of the .sto files (the model's name, or the setup's tool name)
    cost: object = None  # the Cost solved (bonemech.qp.costs), the specification's terms and their companions
    trial: object = None  # the Trial (bonemech.mechanics.trial): motion, kinematics, geometry, dynamics

    def write(self, out: str | Path, *, figures: bool = True) -> list[Path]:
        """Write what ``bonemech so`` writes into the folder ``out``:
        ``<name>_StaticOptimization_activation.sto`` and ``..._force.sto`` (frames without a
        solution left out and listed in the header), and with bones the section tables
        ``<bone>.csv``, with ``figures`` their ``<bone>_profile.png`` and
        ``<bone>_time_course.png``, and ``bone_summary.csv``. Returns the files."""
        return _write_so_files(out, self.result, self.name or "bonemech", self.sections, self.summary,
                               figures=figures)

    def to_dataframe(self):
        """The solution, one row per frame (:meth:`bonemech.qp.results.StaticOptimizationResult.to_dataframe`);
        the section loads are ``sections.to_dataframe()``."""
        return self.result.to_dataframe()


def _write_so_files(out, result, prefix: str, sections=None, summary=None, *, figures: bool = True) -> list[Path]:
    """The files of a static-optimization run (see :meth:`StaticOptimizationRun.write`)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = result.write(out, prefix)
    if sections is not None:
        files += write_section_tables(sections, out, figures=figures)
        if summary is not None:
            files.append(_write_summary(summary, out / "bone_summary.csv"))
    return files


def write_section_tables(sections, out: str | Path, *, figures: bool = True, units: str = "N") -> list[Path]:
    """``<bone>.csv`` per bone (:meth:`bonemech.bones.section_loads.SectionLoads.write`: one row
    per time and station; the values of frames without a solution are empty) and, with
    ``figures``, ``<bone>_profile.png`` and ``<bone>_time_course.png`` (none for a bone without
    any result). Each file is written atomically (:func:`bonemech.io.outputs.atomic_file`).

    ``units`` "N" keeps the plain column names (N and N m); in body weights
    ("BW", "BW.cm", "BW.mm") every load column names its unit, e.g.
    ``axial [BW]``, ``bending_y [BW cm]``."""
    files = sections.write(out, units=units)
    if figures:
        from bonemech import plots

        out = Path(out)
        for i, bone in enumerate(sections.bones):
            if not np.isfinite(sections.loads[:, i]).any():
                continue  # no frame has a result: nothing to draw
            files.append(plots.save(plots.bending_profile(sections, bone, units=units), out / f"{bone}_profile.png"))
            files.append(plots.save(plots.section_time_course(sections, bone, units=units),
                                    out / f"{bone}_time_course.png"))
    return files


def _write_summary(summary, path: Path) -> Path:
    """The per-bone summary table (bonemech.bones.summary) as CSV, written atomically; the
    cells of values without any frame are empty."""
    from bonemech.io.outputs import write_table

    return write_table(path, summary, float_format="%.6g", na_rep="")


def _nan_frames(sections, bad: np.ndarray):
    """Section loads with the frames ``bad`` (F,) set to NaN: no solution, no section load."""
    if sections is None or not bad.any():
        return sections
    import dataclasses

    return dataclasses.replace(
        sections,
        loads=np.where(bad[:, None, None, None], np.nan, sections.loads),
        proximal=np.where(bad[:, None, None, None], np.nan, sections.proximal),
    )


def static_optimization(
    model,
    coordinates=None,
    *,
    external_loads: str | Path | None = None,
    actuators: str | Path | Sequence[str | Path] | None = None,
    cost: str | None = None,
    activation_exponent: float = 2.0,
    bounds: str = "rigid_flv",
    include_passive: bool = False,
    solver: str = "auto",
    lowpass: float | None = None,
    time_range: tuple[float, float] | None = None,
    out: str | Path | None = None,
    name: str | None = None,
    progress: bool = True,
    bones: Sequence[str] | None = None,
    stations: int = 21,
    plane: str = "3d",
    bone_stations: int = 51,
    use_model_force_set: bool = True,
    step_interval: int = 1,
    replace_force_set: bool = False,
    dedupe_time: bool = False,
    lenient: bool = False,
    reachable_tendon: str = "rigid",
) -> StaticOptimizationRun:
    """Static optimization of a trial, as OpenSim's StaticOptimization poses it.

    The unknowns are muscle activations (F = passive + a * capacity from the
    muscle layer's ``bounds`` mode) and the controls of the actuators: the
    model's own (CoordinateActuator, PointActuator, TorqueActuator in its
    ForceSet, with ``use_model_force_set``, OpenSim's default) followed by those
    in ``actuators`` (ForceSet files, appended as the AnalyzeTool appends
    ``force_set_files``); every actuator's control enters the cost as
    ``|control|^p`` within its ``min_control``/``max_control``, its force is
    control x optimal_force (StaticOptimizationTarget.cpp). As in OpenSim,
    ``replace_force_set`` removes every force of the model (its muscles and
    actuators) before the files' actuators are added (AbstractTool::updateModelForces),
    and ``use_model_force_set=False`` replaces the muscles by one CoordinateActuator
    (``<coordinate>_actuator``, optimal force 1, unbounded) per unlocked independent
    coordinate, placed before the other actuators (StaticOptimization::begin): both
    leave a problem without muscles. Equilibrium holds at every unlocked,
    independent coordinate against the inverse-dynamics generalized forces of
    the (optionally low-passed) kinematics with the external loads. The default
    cost, sum a^p + sum e^p with p = ``activation_exponent``, is OpenSim's.
    Muscle activations are bounded below by each muscle's minimum activation.

    ``time_range`` (t0, t1) picks frames as OpenSim's AnalyzeTool does: from the
    last frame at or before t0 to the last frame at or before t1
    (Storage::findIndex), after filtering and differentiating the whole file.
    ``step_interval`` k keeps the first and last of those and, between them,
    the frames whose index in OpenSim's states storage (the file's rows, after
    the half-length padding when low-passed) is a multiple of k
    (Analysis::proceed).

    ``bones`` (body names, e.g. femur_r tibia_r) adds section loads of the
    solution along those bones (``bone_stations`` stations) and makes the
    ``bending`` cost available: the least squares of their net bending moments
    at ``stations`` stations (``plane`` "3d": both bending components;
    "sagittal" or "frontal": one). A cost of ``bending`` alone gets the reserves
    term (so reserves are not free) and a 1e-6 activation term (so muscles that
    load no chosen bone are determined).

    ``bounds="reachable"`` solves the frames in sequence, each frame's range reachable by
    activation dynamics from the previous frame's solution (``reachable_tendon``: "rigid",
    rigid_flv plus activation dynamics, or "elastic", contraction dynamics; see
    :func:`bonemech.qp.reachable.reachable_static_optimization`), with a progress bar when ``progress``.

    Frames without a solution (infeasible, solver failure, non-finite data) have NaN
    activations, forces, cost and section loads, and are left out of the files (listed in
    their headers); their reasons name the time and the coordinates outside their range. The
    inputs (model, coordinates, external loads, actuators, bones, cost, ``out``) are all
    checked before any geometry or dynamics is computed. With ``out`` the files form one run
    (:mod:`bonemech.io.outputs`). Ctrl-C / SIGTERM during the solve keeps the frames solved so
    far (written with an ``INCOMPLETE`` header line, ``run.json`` status ``interrupted``) and
    re-raises :class:`~bonemech.errors.Interrupted` carrying the partial result.

    ``model`` may be a :class:`~bonemech.mechanics.trial.Trial` (``static_optimization(trial,
    bones=...)``): its frames, external loads, geometry and dynamics are used, computed once,
    and ``coordinates``, ``external_loads``, ``lowpass``, ``time_range``, ``step_interval`` and
    ``dedupe_time`` are not given. The run's ``trial`` is the Trial either way; its ``cost`` the
    :class:`~bonemech.qp.costs.Cost` solved.
    """
    from bonemech.errors import Interrupted
    from bonemech.io.actuators import ActuatorSet, CoordinateActuator, combine_actuator_sets, model_actuators
    from bonemech.io.outputs import run_outputs
    from bonemech.mechanics.trial import Trial
    from bonemech.muscle.bounds import force_bounds
    from bonemech.qp import solve_static_optimization
    from bonemech.qp.costs import ActivationCost, CompositeCost, ReserveCost, parse_cost
    from bonemech.qp.problem import actuator_controls, static_optimization_problem
    from bonemech.qp.solvers import check_solver

    # --- arguments and inputs first: bad input costs no work
    _early_out(out)
    trial = model if isinstance(model, Trial) else None
    if trial is not None:
        _trial_only(coordinates=coordinates, external_loads=external_loads, lowpass=lowpass, time_range=time_range,
                    step_interval=step_interval if step_interval != 1 else None, dedupe_time=dedupe_time)
        m = trial.model
    else:
        m = load_model(model, lenient=lenient)
        from bonemech.io.storage import Storage

        expect_type("coordinates", coordinates, (str, Path, Storage), _COORD_TYPES)
    _check_bounds_mode(bounds)
    _check_cost_syntax(cost)
    check_solver(solver)
    if plane not in ("3d", "sagittal", "frontal"):
        raise DataError(f"plane: expected '3d', 'sagittal' or 'frontal', found {plane!r}")
    if isinstance(activation_exponent, bool) or not isinstance(activation_exponent, (int, float, np.number)):
        expect_type("activation_exponent", activation_exponent, float, "a number >= 1")
    bones = check_bones(m, bones)
    given_trial = trial is not None
    options = dict(cost=cost, activation_exponent=activation_exponent, bounds=bounds, include_passive=include_passive,
                   solver=solver, lowpass=lowpass if trial is None else trial.lowpass,
                   time_range=time_range if trial is None else trial.time_range, bones=bones, stations=stations,
                   plane=plane, bone_stations=bone_stations, dedupe_time=dedupe_time,
                   use_model_force_set=use_model_force_set, replace_force_set=replace_force_set,
                   step_interval=step_interval,
                   reachable_tendon=reachable_tendon if bounds == "reachable" else None)
    if trial is None:
        # the AnalyzeTool makes accelerations by splining the splined speeds again (the whole file),
        # then hands the analysis the frames of its time range and step interval
        trial = Trial(m, coordinates, external_loads, time_range=time_range, lowpass=lowpass,
                      step_interval=step_interval, dedupe_time=dedupe_time)
    if given_trial:
        inputs = _inputs(model=m, coordinates=trial.motion, external_loads=trial.external_loads, actuators=actuators)
    else:  # the loads are read once: the manifest takes their data file from the Trial's
        inputs = _inputs(model=m, coordinates=coordinates, external_loads=external_loads, actuators=actuators,
                         loaded_external_loads=trial.external_loads)
    mo = trial.motion
    span = trial.span  # the recording: its ends are the edge frames
    reachable = bounds == "reachable"
    cols = list(m.unlocked_coordinates)
    muscles = use_model_force_set and not replace_force_set
    own = model_actuators(m) if not replace_force_set else None
    if not use_model_force_set:  # StaticOptimization::begin: coordinate actuators, then the non-muscle forces
        ca = ActuatorSet(tuple(CoordinateActuator(f"{m.coordinate_names[k]}_actuator", m.coordinate_names[k])
                               for k in cols), name="coordinate_actuators")
        own = combine_actuator_sets(ca, own)
    aset = combine_actuator_sets(own, _actuators_for(m, actuators))
    if not muscles and (reachable or (cost and "bending" in cost) or not len(aset)):
        raise DataError("static optimization without muscles (replace_force_set=true or use_model_force_set=false) "
                        "needs actuators and a cost of activations/reserves, not the reachable bounds or bending")
    if bones:
        _check_stations("stations", stations, mo.time.size, len(bones), m.n_muscles)
        _check_stations("bone_stations", bone_stations, mo.time.size, len(bones))
    p = float(activation_exponent)
    has_actuators = any(a.enabled for a in aset.actuators) if aset is not None else False
    spec = cost or (f"activation:p={p:g} reserves:p={p:g}" if has_actuators else f"activation:p={p:g}")
    _check_cost_syntax(spec)
    kinds = {t.split(":")[0] for t in spec.replace("+", " ").split()}
    if "bending" in kinds and not bones:
        raise DataError("cost 'bending' needs the bones whose bending to minimise (bones=[...], CLI --bones)")
    bone_defs = None
    if bones:
        from bonemech.bones.definition import default_bones

        bone_defs = default_bones(m, list(bones))

    with run_outputs(out, "so", inputs=inputs, options=options) as run:
        geo = trial.geometry
        tau = trial.inverse_dynamics
        if reachable:  # the bounds of frame k depend on the solution of frame k-1: filled in below
            F0 = np.zeros_like(geo.length)
            from bonemech.muscle.bounds import ForceBounds

            fb = ForceBounds("reachable", F0, F0.copy(), F0.copy(), F0.copy(), {})
        else:
            fb = force_bounds(m.muscle_parameters, geo.length, geo.speed, mo.time, bounds,
                              include_passive=include_passive)
        acts = actuator_controls(m, aset, trial.kinematics) if has_actuators else None
        mp = m.muscle_parameters
        keep = slice(None) if muscles else slice(0, 0)  # the muscles taking part
        problem = static_optimization_problem(
            mo.time, geo.moment_arms, tau, fb, muscles=keep, coordinates=cols, actuators=acts,
            min_activation=np.asarray(mp.minimum_activation, dtype=float)[keep],
            max_activation=np.ones(m.n_muscles)[keep],
            max_isometric_force=np.asarray(mp.max_isometric_force, dtype=float)[keep],
            muscle_names=m.muscle_names[keep], coordinate_names=tuple(m.coordinate_names[i] for i in cols),
            invalid_frames="mark",  # a frame with non-finite data is reported, the others are solved
        )
        volume = (mp.max_isometric_force * mp.optimal_fiber_length)[keep]
        arrays = {"volume": volume}
        if "bending" in kinds:
            from bonemech.bones.bending import bending_terms

            bt = bending_terms(trial, bone_defs, stations=stations, plane=plane)
            arrays["bending_A"], arrays["bending_b"] = bt.A, bt.b
        # the one parse of the specification; the bending criterion's companions are added as terms
        objective = parse_cost(spec, arrays)
        if "bending" in kinds:
            extra = []
            if "reserves" not in kinds and has_actuators:
                extra.append(ReserveCost(p=2))  # reserves are not free
            if kinds == {"bending"}:
                extra.append(ActivationCost(p=2, weight=1e-6))  # muscles loading no chosen bone are determined
            if extra:
                objective = CompositeCost([objective, *extra])
                spec = " ".join([spec, *(c.to_spec() for c in extra)])  # the record names what was solved
        prefix = name or m.name
        try:
            if reachable:
                from bonemech.qp.reachable import reachable_static_optimization

                problem, fb, res = reachable_static_optimization(
                    m.muscle_parameters, geo.length, geo.speed, mo.time, problem, objective, solver,
                    progress=progress, tendon=reachable_tendon, include_passive=include_passive)
            else:
                res = solve_static_optimization(problem, objective, solver, progress=progress)
        except Interrupted as exc:
            # keep what is complete: the frames solved so far, in complete files
            if exc.partial is not None:
                exc.partial = _with_range_notes(m, mo, exc.partial)
            if run is not None and exc.partial is not None:
                Path(out).mkdir(parents=True, exist_ok=True)
                exc.partial.write_sto(out, prefix)
                run.set_frames(**_status_counts(exc.partial.status))
            raise
        res = _with_range_notes(m, mo, res)
        sections = summary = None
        if bone_defs:
            import dataclasses

            from bonemech.bones.section_loads import build_context, section_loads_from_context
            from bonemech.bones.summary import bone_summary

            ok = res.status == "optimal"
            T = np.where(ok[:, None], res.forces, 0.0) if muscles else np.zeros((res.n_frames, m.n_muscles))
            AF = np.where(ok[:, None], res.reserve_forces, 0.0) if has_actuators else None
            ctx = build_context(trial, actuators=aset if has_actuators else None, actuator_forces=AF)
            sections = dataclasses.replace(section_loads_from_context(ctx, bone_defs, bone_stations, T, mo.time),
                                           trial_span=span)
            if all("diaphysis" in b.spans for b in bone_defs):
                summary, _ = bone_summary(ctx, bone_defs, T, mo.time, missing=~ok, trial_span=span)
            sections = _nan_frames(sections, ~ok)  # a frame without a solution has no section loads either
        written: tuple[Path, ...] = ()
        if run is not None:
            written = tuple(_write_so_files(out, res, prefix, sections, summary))
            run.set_frames(**_status_counts(res.status))
    return StaticOptimizationRun(result=res, problem=problem, bounds=fb, coordinates=problem.coordinate_names,
                                 files=written, sections=sections, spec=spec, summary=summary, name=prefix,
                                 cost=objective, trial=trial)


def _with_range_notes(m: Model, mo, res):
    """Append to the reason of every frame without a solution the coordinates that are
    outside their range there (the usual cause of absurd muscle data)."""
    import dataclasses

    bad = np.flatnonzero((res.status != "optimal") & (res.status != "interrupted"))
    if not bad.size:
        return res
    lo = np.array([c.range[0] for c in m.coordinates])
    hi = np.array([c.range[1] for c in m.coordinates])
    reasons = res.status_reason.astype(object)
    for k in bad:
        q = mo.q[k]
        out = np.flatnonzero((q < lo - 1e-9) | (q > hi + 1e-9))
        if out.size:
            items = [f"{m.coordinate_names[i]} = {q[i]:.4g} (range {lo[i]:.4g} to {hi[i]:.4g})" for i in out[:6]]
            reasons[k] = f"{reasons[k]}; coordinates outside their range: {', '.join(items)}" + (
                " ..." if out.size > 6 else "")
    return dataclasses.replace(res, status_reason=reasons.astype(str))


def setup_arguments(setup: str | Path) -> dict:
    """The :func:`static_optimization` arguments an OpenSim AnalyzeTool setup file describes.

    Returns a dict with ``model`` (the model file's path), ``coordinates`` (path), and the
    keyword arguments ``external_loads``, ``actuators``, ``activation_exponent``, ``bounds``,
    ``lowpass``, ``time_range``, ``out`` (the setup's results directory), ``name``,
    ``use_model_force_set``, ``replace_force_set`` and ``step_interval``; paths are absolute.
    Every field of the setup is used or has no effect in OpenSim either, or is refused
    (:data:`bonemech.io.setup.SO_TOOL_FIELDS`, :data:`~bonemech.io.setup.SO_ANALYSIS_FIELDS`).
    Used by :func:`static_optimization_from_setup` and the batch runner, so that both run a
    setup the same way.

    Raises
    ------
    BonemechError
        For a setup bonemech cannot run as OpenSim would (named in the message).
    """
    import math

    from bonemech.io.setup import check_static_optimization_setup, read_static_optimization_setup

    expect_type("setup", setup, (str, Path), "a path (str or pathlib.Path) of an AnalyzeTool setup .xml file")
    s = read_static_optimization_setup(setup)
    if s.coordinates_file is None:
        raise DataError(
            f"{setup}: the setup names only a <states_file> ({s.states_file}); bonemech takes the motion from "
            f"<coordinates_file>: name the coordinates (.mot/.sto) there")
    check_static_optimization_setup(s)
    # AbstractTool's defaults when the file leaves the times out
    t0 = 0.0 if s.initial_time is None else s.initial_time
    t1 = 1.0 if s.final_time is None else s.final_time
    if (math.isfinite(s.start_time) and s.start_time != t0) or (math.isfinite(s.end_time) and s.end_time != t1):
        warnings.warn(
            f"{s.setup_file}: StaticOptimization start_time/end_time ({s.start_time:g}, {s.end_time:g}) differ "
            f"from the tool's initial_time/final_time ({t0:g}, {t1:g}); OpenSim's AnalyzeTool runs the analysis "
            f"from initial_time to final_time, and so does bonemech", BonemechWarning, stacklevel=3)
    lowpass = s.lowpass_cutoff_frequency_for_coordinates
    if lowpass == 0:
        raise DataError(f"{s.setup_file}: lowpass_cutoff_frequency_for_coordinates is 0 Hz, which filters "
                        f"everything away; give a positive frequency, or -1 for no filtering")
    lowpass = lowpass if lowpass is not None and lowpass > 0 else None
    return dict(
        model=s.model_file,
        coordinates=s.coordinates_file,
        external_loads=s.external_loads_file,
        actuators=list(s.force_set_files),
        activation_exponent=s.activation_exponent,
        bounds="rigid_flv" if s.use_muscle_physiology else "constant",
        lowpass=lowpass,
        time_range=(t0, t1),
        out=s.results_directory,
        name=s.name or None,
        use_model_force_set=s.use_model_force_set,
        replace_force_set=s.replace_force_set,
        step_interval=s.step_interval,
    )


def static_optimization_from_setup(setup: str | Path, *, out: str | Path | None = None, solver: str = "auto",
                                   progress: bool = True, bones: Sequence[str] | None = None, stations: int = 21,
                                   plane: str = "3d", bone_stations: int = 51, lenient: bool = False,
                                   dedupe_time: bool = False) -> StaticOptimizationRun:
    """Run the static optimization that an OpenSim AnalyzeTool setup file describes
    (model and its own actuators, force set files, coordinates, external loads,
    time range, step interval, activation exponent, use_muscle_physiology,
    low-pass; see :func:`setup_arguments`), writing into ``out`` (default: the setup's
    results directory). ``bones`` (and ``stations``, ``plane``, ``bone_stations``) add the
    section loads of the solution, as in :func:`static_optimization`."""
    kw = setup_arguments(setup)
    model = load_model(kw.pop("model"), lenient=lenient)
    coordinates = kw.pop("coordinates")
    results = kw.pop("out")
    return static_optimization(
        model,
        coordinates,
        out=out if out is not None else results,
        solver=solver,
        progress=progress,
        bones=bones,
        stations=stations,
        plane=plane,
        bone_stations=bone_stations,
        dedupe_time=dedupe_time,
        **kw,
    )


@dataclass(frozen=True)
class MuscleReport:
    """Force bounds and fibre diagnostics of every muscle over a trial."""

    time: np.ndarray
    muscles: tuple[str, ...]
    coordinates: tuple[str, ...]
    bounds: object  # ForceBounds
    diagnostics: object  # FiberDiagnostics
    files: tuple[Path, ...] = ()
    moment_labels: tuple[str, ...] = ()  # passive_moments.sto's columns: <coordinate>_moment or _force

    #: the per-muscle files: name -> (source, attribute)
    _MUSCLE_FILES = (("active_capacity.sto", "bounds", "active_capacity"),
                     ("passive_force.sto", "diagnostics", "passive_force"),
                     ("normalized_fiber_length.sto", "diagnostics", "norm_fiber_length"),
                     ("force_min.sto", "bounds", "force_min"),
                     ("force_max.sto", "bounds", "force_max"))

    def write(self, out: str | Path) -> list[Path]:
        """Write what ``bonemech muscles`` writes into the folder ``out``: ``active_capacity.sto``
        (force along the tendon at a = 1), ``passive_force.sto``, ``normalized_fiber_length.sto``,
        ``force_min.sto``, ``force_max.sto`` (time, one column per muscle) and
        ``passive_moments.sto`` (one column per coordinate). Returns the files."""
        from bonemech.io.storage import write_storage

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        files = [Path(write_storage(out / fname, self.time, self.muscles, getattr(getattr(self, src), attr),
                                    name=fname[:-4])) for fname, src, attr in self._MUSCLE_FILES]
        labels = list(self.moment_labels) or [f"{c}_moment" for c in self.coordinates]
        files.append(Path(write_storage(out / "passive_moments.sto", self.time, labels,
                                        self.diagnostics.passive_moment, name="passive_moments")))
        return files

    def to_dataframe(self):
        """Tidy table, one row per time and muscle: ``time``, ``muscle``, ``active_capacity``,
        ``passive_force``, ``normalized_fiber_length``, ``force_min``, ``force_max`` (N, the length
        dimensionless); the passive moments per coordinate are ``diagnostics.passive_moment``."""
        import pandas as pd

        F, M = self.bounds.force_max.shape
        cols = {"time": np.repeat(self.time, M), "muscle": np.tile(np.array(self.muscles, dtype=object), F)}
        for fname, src, attr in self._MUSCLE_FILES:
            cols[fname[:-4]] = np.asarray(getattr(getattr(self, src), attr)).reshape(-1)
        return pd.DataFrame(cols)


def muscle_report(
    model: str | Path | Model,
    coordinates,
    *,
    bounds: str = "rigid_flv",
    include_passive: bool = False,
    lowpass: float | None = None,
    out: str | Path | None = None,
    dedupe_time: bool = False,
    lenient: bool = False,
) -> MuscleReport:
    """Force bounds (a named mode of :mod:`bonemech.muscle.bounds`) and fibre
    diagnostics over a trial; with ``out``, writes ``active_capacity.sto`` (force
    along the tendon at a = 1), ``passive_force.sto``, ``normalized_fiber_length.sto``,
    ``force_min.sto``, ``force_max.sto`` and ``passive_moments.sto`` (one run)."""
    import dataclasses

    from bonemech.io.motion import read_motion
    from bonemech.io.outputs import run_outputs
    from bonemech.muscle.bounds import force_bounds
    from bonemech.muscle.diagnostics import fiber_diagnostics

    _early_out(out)
    m = load_model(model, lenient=lenient)
    _check_bounds_mode(bounds)
    if bounds == "reachable":
        raise DataError("bounds: 'reachable' depends on a solved force trajectory; use it with 'so' "
                        "(static_optimization(..., bounds='reachable'))")
    with run_outputs(out, "muscles", inputs=_inputs(model=m, coordinates=coordinates),
                     options=dict(bounds=bounds, include_passive=include_passive, lowpass=lowpass,
                                  dedupe_time=dedupe_time)) as run:
        mo = read_motion(m, coordinates, lowpass=lowpass, dedupe_time=dedupe_time)
        geo = _geometry(m, mo)
        fb = force_bounds(m.muscle_parameters, geo.length, geo.speed, mo.time, bounds, include_passive=include_passive)
        fl = fb.extras.get("fiber_length") if isinstance(fb.extras, dict) else None
        diag = fiber_diagnostics(m.muscle_parameters, geo.length, fiber_length=fl, R=geo.moment_arms)
        labels = tuple(f"{c}_moment" if m.coordinates[k].is_rotational else f"{c}_force"
                       for k, c in enumerate(m.coordinate_names))
        report = MuscleReport(mo.time, m.muscle_names, m.coordinate_names, fb, diag, moment_labels=labels)
        files: list[Path] = []
        if run is not None:
            files = report.write(out)
            run.set_frames(computed=mo.time.size)
    return dataclasses.replace(report, files=tuple(files))


@dataclass(frozen=True)
class ForcesSampling:
    """How the frames of a motion were matched with a forces file's rows (all (F,) bool):
    ``exact`` rows at the frame's time, ``interpolated`` across a gap no wider than
    ``max_gap``, ``missing`` no force (the file omits the frame as without a solution, or
    does not hold it). ``missing`` frames get NaN forces and results."""

    exact: np.ndarray
    interpolated: np.ndarray
    missing: np.ndarray
    max_gap: float | None = None

    @property
    def n_missing(self) -> int:
        return int(self.missing.sum())


def _forces_from_file(m: Model, forces, aset, time: np.ndarray, *, max_gap: float | None = None):
    """Muscle tensions (F, M) and actuator forces (F, A) from an OpenSim force file
    (e.g. ``*_StaticOptimization_force.sto``) at the frames ``time``, and how each frame was
    matched (:class:`ForcesSampling`).

    A frame takes the row at its time. A frame the file does not hold gets NaN: never a
    number interpolated across a frame without a solution. With ``max_gap`` (s), a frame
    between two rows no more than ``max_gap`` apart, with no omitted frame between them
    (bonemech's result files list the frames they leave out in their header), is
    interpolated linearly.
    """
    from bonemech.io.storage import Storage, read_storage
    from bonemech.qp.results import omitted_times

    st = forces if isinstance(forces, Storage) else read_storage(forces)
    src = st.path or "forces"
    missing = [n for n in m.muscle_names if not st.has(n)]
    if missing:
        raise DataError(
            f"{src}: no column for muscle(s) {', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}; "
            "the forces file must have one column per muscle of the model (as OpenSim's StaticOptimization writes)"
        )
    names = [a.name for a in aset.actuators if a.enabled] if aset is not None else []
    miss_a = [n for n in names if not st.has(n)]
    if miss_a:
        raise DataError(f"{src}: no column for actuator(s) {', '.join(miss_a)} of the actuator set")
    if max_gap is not None and not (np.isfinite(max_gap) and max_gap >= 0):
        raise DataError(f"max_gap: expected a time step >= 0 in s, found {max_gap!r}")
    held = st.time
    gone = omitted_times(st.header)
    F = time.size
    if held.size == 0:
        z = np.zeros(F, bool)
        smp = ForcesSampling(z, z.copy(), ~z, max_gap)
        nanm = np.full((F, m.n_muscles), np.nan)
        return nanm, (np.full((F, len(names)), np.nan) if names else None), smp
    step = float(np.median(np.diff(np.union1d(held, gone)))) if held.size + gone.size > 1 else 1.0
    tol = max(1e-9, 1e-4 * step)
    j = np.clip(np.searchsorted(held, time), 1, max(held.size - 1, 1))
    jl = j - 1 if held.size > 1 else np.zeros_like(j)
    jr = j if held.size > 1 else np.zeros_like(j)
    near = np.where(np.abs(held[jl] - time) <= np.abs(held[jr] - time), jl, jr)
    exact = np.abs(held[near] - time) <= tol
    interp = np.zeros(F, bool)
    if max_gap is not None and held.size > 1:
        inside = (time > held[jl] + tol) & (time < held[jr] - tol)
        narrow = held[jr] - held[jl] <= max_gap + tol
        if gone.size:
            # no frame without a solution between the two rows
            a = np.searchsorted(gone, held[jl] + tol)
            b = np.searchsorted(gone, held[jr] - tol)
            clean = a == b
        else:
            clean = np.ones(F, bool)
        interp = ~exact & inside & narrow & clean
    miss = ~(exact | interp)

    def at(cols):
        if not cols:
            return None
        v = st.columns(cols)
        outv = np.full((F, v.shape[1]), np.nan)
        outv[exact] = v[near[exact]]
        if interp.any():
            w = (time[interp] - held[jl[interp]]) / (held[jr[interp]] - held[jl[interp]])
            outv[interp] = v[jl[interp]] * (1 - w)[:, None] + v[jr[interp]] * w[:, None]
        return outv

    smp = ForcesSampling(exact, interp, miss, max_gap)
    if interp.any():
        warnings.warn(f"{src}: {int(interp.sum())} frame(s) between the file's rows were interpolated (gaps of at "
                      f"most max_gap = {max_gap:g} s)", BonemechWarning, stacklevel=3)
    if miss.any():
        k = np.flatnonzero(miss)
        warnings.warn(
            f"{src}: {k.size} of {F} frame(s) have no forces in the file (frames without a solution, or not held; "
            f"first at t = {time[k[0]]:.6g} s): their results are left empty (NaN){'' if max_gap is not None else '; to interpolate between rows of a coarser file give --max-gap'}",
            BonemechWarning, stacklevel=3)
    return at(list(m.muscle_names)), at(names), smp


def _trial_inputs(model, coordinates, forces, actuators, external_loads, lowpass, time_range, max_gap=None,
                  dedupe_time=False, lenient=False):
    """Every input of a forces-driven analysis, read and checked before any computation: the
    forces file must cover the motion (or ``time_range``). Returns ``(model, motion, external
    loads, actuators (the model's own, then the files'; None if none), forces storage, (t0, t1)
    of the whole recording)``."""
    from bonemech.io.motion import read_motion
    from bonemech.io.storage import Storage, read_storage
    from bonemech.mechanics.trial import Trial
    from bonemech.qp.results import omitted_times

    trial = model if isinstance(model, Trial) else None
    if trial is not None:
        _trial_only(coordinates=coordinates, external_loads=external_loads, lowpass=lowpass, time_range=time_range,
                    dedupe_time=dedupe_time)
        m = trial.model
    else:
        m = load_model(model, lenient=lenient)
        expect_type("coordinates", coordinates, (str, Path, Storage), _COORD_TYPES)
    expect_type("forces", forces, (str, Path, Storage), "a path (str or Path) of a forces .sto file, or a Storage")
    fst = forces if isinstance(forces, Storage) else read_storage(forces)
    if trial is not None:
        mo, span = trial.motion, trial.span
    else:
        if time_range is not None:
            time_range = _time_range_arg(time_range)
        st = coordinates if isinstance(coordinates, Storage) else read_storage(coordinates, dedupe_time=dedupe_time)
        span = (float(st.time[0]), float(st.time[-1])) if st.time.size else (np.nan, np.nan)  # the recording
        mo = read_motion(m, st, lowpass=lowpass, time_range=time_range, method="analyze", dedupe_time=dedupe_time)
    # what the forces file covers: its rows and the frames it lists as omitted
    cover = np.union1d(fst.time, omitted_times(fst.header))
    if cover.size == 0:
        raise DataError(f"{fst.path or 'forces'}: the forces file has no rows")
    step = float(np.median(np.diff(cover))) if cover.size > 1 else 1.0
    tol = max(1e-9, 1e-4 * step)
    if mo.time[0] < cover[0] - tol or mo.time[-1] > cover[-1] + tol:
        src = fst.path or "forces"
        what = "the time range" if time_range is not None else "the coordinates"
        raise DataError(
            f"{src}: the forces cover {cover[0]:.6g} to {cover[-1]:.6g} s, but {what} run from {mo.time[0]:.6g} to "
            f"{mo.time[-1]:.6g} s; give --time-range {cover[0]:.6g} {cover[-1]:.6g} (time_range=...) to analyse the "
            f"part the forces cover, or use forces for the whole motion")
    el = trial.external_loads if trial is not None else _external_loads_for(m, external_loads, mo.time)
    from bonemech.io.actuators import combine_actuator_sets, model_actuators

    # the model's own actuators act too (OpenSim applies every force of the model's ForceSet)
    aset = combine_actuator_sets(model_actuators(m), _actuators_for(m, actuators))
    aset = aset if len(aset) else None
    return m, mo, el, aset, fst, span, trial


def _trial_only(**given) -> None:
    """Refuse the inputs a Trial carries when they are given beside it."""
    bad = [k for k, v in given.items() if v is not None and v is not False]
    if bad:
        raise DataError(f"{', '.join(bad)}: a Trial carries its motion, external loads, time range and filter; "
                        f"give them to bonemech.Trial(...), not beside the Trial")


def _forces_after_trial(model, coordinates, forces):
    """``(coordinates, forces)``: with a Trial the second positional argument is the forces."""
    from bonemech.mechanics.trial import Trial

    if isinstance(model, Trial) and forces is None:
        return None, coordinates
    return coordinates, forces


def _time_range_arg(time_range):
    try:
        t0, t1 = (float(x) for x in time_range)
    except (TypeError, ValueError):
        raise DataError(f"time_range: expected two times (start, end) in s, found {time_range!r}") from None
    if not (np.isfinite(t0) and np.isfinite(t1)) or t1 < t0:
        raise DataError(f"time_range: expected finite start <= end in s, found {time_range!r}")
    return t0, t1


@dataclass(frozen=True)
class BoneLoadsReport:
    """Section loads of a trial (``sections``), the per-bone summary at the
    diaphysis levels (``summary``, a DataFrame in body weights, see
    :func:`bonemech.bones.summary.section_summary`), the bone definitions and the
    files written."""

    sections: object  # SectionLoads
    summary: object  # pandas.DataFrame or None
    bones: tuple
    files: tuple[Path, ...] = ()
    sampling: object = None  # ForcesSampling: which frames had forces (exact, interpolated, missing)
    units: str = "N"  # units of the tables and figures ("N", "BW", "BW.cm", "BW.mm")

    def write(self, out: str | Path, *, figures: bool = True, units: str | None = None) -> list[Path]:
        """Write what ``bonemech bones`` writes into the folder ``out``: ``<bone>.csv`` per bone,
        with ``figures`` ``<bone>_profile.png`` and ``<bone>_time_course.png``, and
        ``bone_summary.csv`` (when there is a summary). ``units`` (default: the report's) as in
        :func:`bone_loads_report`. Returns the files."""
        files = write_section_tables(self.sections, out, figures=figures, units=units or self.units)
        if self.summary is not None:
            files.append(_write_summary(self.summary, Path(out) / "bone_summary.csv"))
        return files

    def to_dataframe(self, *, units: str | None = None):
        """The section loads, one row per time, bone and station
        (:meth:`bonemech.bones.section_loads.SectionLoads.to_dataframe`, in ``units``, default
        the report's); the summary is ``summary``."""
        return self.sections.to_dataframe(units=units or self.units)


def bone_loads_report(
    model,
    coordinates=None,
    forces=None,
    *,
    actuators=None,
    external_loads=None,
    bones: Sequence[str] | None = None,
    stations: int | Sequence[float] = 51,
    region: str = "bone",
    axes: dict | None = None,
    spans: dict | None = None,
    units: str = "N",
    summary: bool = True,
    lowpass: float | None = None,
    time_range: tuple[float, float] | None = None,
    max_gap: float | None = None,
    out: str | Path | None = None,
    figures: bool = True,
    dedupe_time: bool = False,
    lenient: bool = False,
) -> BoneLoadsReport:
    """Section loads along bones from a trial and a forces file (muscle tensions
    and actuator forces, e.g. OpenSim's or bonemech's static-optimization
    ``_force.sto``), and the per-bone summary at 20, 35, 50, 65 and 80% of the
    diaphysis with and without the edge frames.

    ``stations`` (a count or fractions) of ``region`` ("bone", "attachments" or a
    named region such as "diaphysis"); ``axes`` maps bone names to anatomical
    axes (:func:`bonemech.bones.definition.parse_axis`); ``spans`` maps bone names
    (or "*") to named regions {name: (start, end)} (fractions of the length).
    ``units`` ("N", "BW", "BW.cm", "BW.mm") for the tables and figures; the summary
    is in body weights (BW and BW cm, or the moment unit of ``units`` when it is a
    body-weight unit). Writes ``<bone>.csv``, figures and ``bone_summary.csv`` into
    ``out`` (one run, :mod:`bonemech.io.outputs`).

    The forces must cover the motion, or ``time_range`` (s). Frames the forces file does not
    hold (e.g. infeasible frames it leaves out) have NaN section loads (empty cells in the
    tables) and count as missing in the summary; see :func:`_forces_from_file` for
    ``max_gap``. Every input is checked before any kinematics is computed.

    ``model`` may be a :class:`~bonemech.mechanics.trial.Trial`: ``bone_loads_report(trial,
    forces, ...)`` takes its frames, external loads and kinematics (``coordinates``,
    ``external_loads``, ``lowpass``, ``time_range`` are then not given).
    """
    import dataclasses

    from bonemech.bones.definition import default_bones
    from bonemech.bones.section_loads import build_context, section_loads_from_context, stations_array
    from bonemech.bones.summary import bone_summary
    from bonemech.bones.units import canonical_units
    from bonemech.io.outputs import run_outputs

    _early_out(out)
    expect_type("region", region, str, "a region name (bone, attachments, diaphysis or a named region)")
    stations_array(stations, region)  # refuse bad stations before the (slower) kinematics
    units = canonical_units(units)
    coordinates, forces = _forces_after_trial(model, coordinates, forces)
    m, mo, el, aset, fst, span, trial = _trial_inputs(model, coordinates, forces, actuators, external_loads, lowpass,
                                                      time_range, max_gap, dedupe_time, lenient)
    names = check_bones(m, bones)
    bone_defs = default_bones(m, names, axes=axes, spans=spans)
    if region not in ("bone", "attachments"):
        for b in bone_defs:
            b.span(region)  # an unknown region fails here, before the work
    _check_stations("stations", stations, mo.time.size, len(bone_defs))
    T, AF, smp = _forces_from_file(m, fst, aset, mo.time, max_gap=max_gap)
    options = dict(bones=[b.name for b in bone_defs], stations=stations, region=region, axes=axes, spans=spans,
                   units=units, summary=summary, lowpass=lowpass, time_range=time_range, max_gap=max_gap,
                   dedupe_time=dedupe_time)
    with run_outputs(out, "bones", inputs=_inputs(model=m, coordinates=coordinates if trial is None else trial.motion, forces=forces,
                                                    external_loads=external_loads, actuators=actuators),
                     options=options) as run:
        ok = ~smp.missing
        T0 = np.where(ok[:, None], T, 0.0)
        ctx = build_context(trial or m, mo.q, mo.qdot, mo.qddot, mo.time, external_loads=el, actuators=aset,
                            actuator_forces=None if AF is None else np.where(ok[:, None], AF, 0.0))
        # edge frames: the ends of the recording, not of the forces' time range
        sl = dataclasses.replace(section_loads_from_context(ctx, bone_defs, stations, T0, mo.time, region=region),
                                 trial_span=span)
        sl = _nan_frames(sl, smp.missing)  # no forces, no section loads
        summ = None
        if summary and all("diaphysis" in b.spans for b in bone_defs):
            summ, _ = bone_summary(ctx, bone_defs, T0, mo.time, units=units if units != "N" else "BW.cm",
                                   missing=smp.missing, trial_span=span)
        files: list[Path] = []
        report = BoneLoadsReport(sl, summ, tuple(bone_defs), sampling=smp, units=units)
        if run is not None:
            files = report.write(out, figures=figures)
            run.set_frames(computed=int(ok.sum()), interpolated=int(smp.interpolated.sum()),
                           no_forces=smp.n_missing)
    return dataclasses.replace(report, files=tuple(files))


def bone_loads_files(model, coordinates, forces, **kw):
    """:func:`bone_loads_report` returning ``(sections, files)``."""
    rep = bone_loads_report(model, coordinates, forces, **kw)
    return rep.sections, list(rep.files)


def explain_bone_files(model: str | Path | Model, bone: str, coordinates=None, *, axes: dict | None = None,
                       spans: dict | None = None, stations: Sequence[float] | None = None, region: str = "bone",
                       lowpass: float | None = None, out: str | Path | None = None, dedupe_time: bool = False,
                       lenient: bool = False):
    """What loads each side of a bone's stations (:func:`bonemech.bones.explain.explain_bone`),
    at the trial's poses (or the default pose without ``coordinates``); with ``out``,
    writes ``<bone>_conventions.txt`` and the diagram ``<bone>_conventions.png``.
    Returns ``(explanation, files)``.

    Each file is written atomically (complete or absent), but not as a run of its own: the
    explanation describes the model's conventions and sits beside the bone-load results of
    the folder, which a run (:mod:`bonemech.io.outputs`) would replace as a set."""
    from bonemech.bones.definition import default_bones
    from bonemech.bones.explain import explain_bone
    from bonemech.io.outputs import write_text
    from bonemech.io.storage import Storage

    _early_out(out)
    m = load_model(model, lenient=lenient)
    expect_type("bone", bone, str, "a bone (body) name, e.g. 'femur_r'")
    (name,) = check_bones(m, [bone], "bone")
    if coordinates is not None:
        expect_type("coordinates", coordinates, (str, Path, Storage), _COORD_TYPES)
    (b,) = default_bones(m, [name], axes=axes, spans=spans)
    q = None
    if coordinates is not None:
        from bonemech.io.motion import read_motion

        q = read_motion(m, coordinates, lowpass=lowpass, dedupe_time=dedupe_time).q
    ex = explain_bone(m, b, q, stations=stations, region=region)
    files: list[Path] = []
    if out is not None:
        from bonemech import plots

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        files += [write_text(out / f"{b.name}_conventions.txt", ex.text() + "\n"),
                  plots.save(plots.bone_diagram(ex), out / f"{b.name}_conventions.png")]
    return ex, files


CRITERIA = {"activation^2": None, "bending": "bending", "min/max": "minmax reserves:p=2"}


@dataclass(frozen=True)
class CriteriaComparison:
    """Bone loads of one trial under several static-optimization criteria, beside
    the literature (:mod:`bonemech.bones.literature`).

    ``table``: one row per criterion and quantity (hip contact force; femoral
    axial force and bending at the distal diaphysis level; tibial axial force and
    sagittal bending, the largest over the diaphysis levels), the peak magnitude
    without edge frames in body-weight units, the reference and its range;
    ``summaries``: criterion -> the full per-level summary; ``hip_contact``:
    criterion -> (F,) hip contact force magnitude, BW; ``time`` (F,); ``forces``:
    criterion -> the solution's muscle and actuator forces (zero where not optimal)."""

    trial: str
    table: object
    summaries: dict
    hip_contact: dict
    time: np.ndarray
    seconds: dict
    forces: dict = None  # criterion -> (muscle tensions (F, M) N, actuator forces (F, A) or None)

    def spread(self):
        """Per quantity: min, max and the spread (max - min) / mean in % across criteria."""
        g = self.table.groupby("quantity", sort=False)["value"]
        out = g.agg(["min", "max", "mean"])
        out["spread_percent"] = 100.0 * (out["max"] - out["min"]) / out["mean"]
        return out


def bone_loads_by_criterion(
    model: str | Path | Model,
    coordinates,
    *,
    external_loads=None,
    actuators=None,
    criteria: dict | None = None,
    bones: Sequence[str] = ("femur_r", "tibia_r"),
    hip_joint: str = "hip_r",
    femur_level: float = 0.80,
    edge_fraction: float = 0.02,
    lowpass: float | None = None,
    time_range: tuple[float, float] | None = None,
    trial: str = "",
    solver: str = "auto",
    bending_stations: int = 11,
    step: int = 1,
    dedupe_time: bool = False,
    lenient: bool = False,
) -> CriteriaComparison:
    """Static optimization of a trial with each criterion of ``criteria`` (name -> cost
    spec; None is OpenSim's sum of squared activations), then the hip contact force
    and the femur's and tibia's section loads at the diaphysis levels, each in body
    weights beside the in-vivo and model values of the literature.

    The femur is compared at ``femur_level`` of its diaphysis (Taylor & Walker's
    instrumented distal femoral shaft; the exact level of their implant's gauges is
    not modelled), the tibia by its largest value over the diaphysis levels (Wehner
    et al. report the largest along the tibia). Peaks leave the edge frames (the
    recording's first and last ``edge_fraction``) out; ``time_range`` limits the
    frames (e.g. one stance phase), the derivatives still come from the whole file.
    The bending criterion minimises the bending at ``bending_stations`` stations of
    each bone. ``step`` > 1 keeps every step-th frame."""
    import time as _time

    import pandas as pd

    from bonemech.bones.definition import default_bones
    from bonemech.bones.literature import REFERENCES
    from bonemech.bones.section_loads import build_context, edge_frames
    from bonemech.bones.summary import bone_summary
    from bonemech.io.actuators import combine_actuator_sets, model_actuators
    from bonemech.io.motion import read_motion
    from bonemech.mechanics.body_wrenches import BodyWrenches, muscle_body_wrenches
    from bonemech.mechanics.joint_reactions import joint_reactions
    from bonemech.io.storage import Storage, read_storage

    # --- every input first: bad input costs no work
    m = load_model(model, lenient=lenient)
    expect_type("coordinates", coordinates, (str, Path, Storage), _COORD_TYPES)
    criteria = dict(CRITERIA if criteria is None else criteria)
    expect_type("criteria", criteria, dict, "a dict of criterion name -> cost specification (or None)")
    for crit, spec in criteria.items():
        expect_type(f"criteria[{crit!r}]", spec, str, "a cost specification string (None: OpenSim's)",
                    allow_none=True)
        _check_cost_syntax(spec)
    bones = check_bones(m, bones)
    if bones is None or len(bones) != 2:
        raise DataError(f"bones: expected two bones (a femur and a tibia), found {bones!r}")
    femur, tibia = bones
    if hip_joint not in m.joint_names:
        raise ModelError(f"hip_joint: {hip_joint!r} is not a joint of model {m.name!r}; joints: "
                         f"{', '.join(m.joint_names)}")
    bone_defs = default_bones(m, list(bones))
    # the same frames and actuators as static_optimization picks them
    st = coordinates if isinstance(coordinates, Storage) else read_storage(coordinates, dedupe_time=dedupe_time)
    mo = read_motion(m, st, lowpass=lowpass, method="analyze")
    span = (float(mo.time[0]), float(mo.time[-1]))
    pad = mo.n_frames // 2 if lowpass is not None and lowpass >= 0 else 0
    mo = mo.select(analyze_frames(mo.time, time_range, step, pad, mo.source))
    el = _external_loads_for(m, external_loads, mo.time)
    files_aset = _actuators_for(m, actuators)
    aset = combine_actuator_sets(model_actuators(m), files_aset)
    names = [a.name for a in aset.actuators if a.enabled]
    bw = m.total_mass * float(np.linalg.norm(m.gravity))
    edge = edge_frames(mo.time, edge_fraction, span)
    rows, summaries, hips, seconds, forces = [], {}, {}, {}, {}
    for crit, spec in criteria.items():
        t0 = _time.perf_counter()
        run = static_optimization(m, st, external_loads=el, actuators=files_aset, cost=spec,
                                  bones=list(bones) if spec and "bending" in spec else None, lowpass=lowpass,
                                  time_range=time_range, solver=solver, progress=False, bone_stations=2,
                                  stations=bending_stations, step_interval=step)
        res = run.result
        ok = res.status == "optimal"
        T = np.where(ok[:, None], res.forces, 0.0)
        AF = np.where(ok[:, None], res.reserve_forces, 0.0) if names else None
        ctx = build_context(m, mo.q, mo.qdot, mo.qddot, mo.time, external_loads=el,
                            actuators=aset if names else None, actuator_forces=AF)
        summ, _ = bone_summary(ctx, bone_defs, T, mo.time, units="BW.cm", edge_fraction=edge_fraction, missing=~ok,
                               trial_span=span)
        w = ctx.wrenches
        W = BodyWrenches(w.inertial, w.gravity, w.external, muscle_body_wrenches(m, ctx.lines, T), w.actuators)
        (hr,) = joint_reactions(m, ctx.kin, W, [hip_joint], on="child", frame="child")
        hip = np.where(ok, np.linalg.norm(hr.force, axis=1) / bw, np.nan)
        summaries[crit], hips[crit] = summ, hip
        forces[crit] = (T, AF)
        seconds[crit] = _time.perf_counter() - t0

        def level(bone, quantity, lev=None, unit_scale=1.0):
            sub = summ[(summ["bone"] == bone) & (summ["quantity"] == quantity)]
            if lev is not None:
                sub = sub[np.isclose(sub["level"], lev)]
            v = sub["peak_interior"].abs()
            if not v.notna().any():  # no frame solved: missing stays missing
                return np.nan, (float(lev) if lev is not None else np.nan)
            k = v.idxmax()
            return abs(float(sub.loc[k, "peak_interior"])) * unit_scale, float(sub.loc[k, "level"])

        inner = ~edge & np.isfinite(hip)
        vals = {
            "hip_contact": (float(np.max(hip[inner])) if inner.any() else np.nan, np.nan),
            "femur_axial": level(femur, "axial", femur_level),
            "femur_bending_frontal": level(femur, "bending_frontal", femur_level),
            "femur_bending_sagittal": level(femur, "bending_sagittal", femur_level),
            "tibia_axial": level(tibia, "axial"),
            "tibia_bending_sagittal": level(tibia, "bending_sagittal", None, 10.0),  # BW cm -> BW mm
        }
        for key, (v, lev) in vals.items():
            ref = REFERENCES[key]
            rows.append(dict(trial=trial or m.name, criterion=crit, quantity=key, level=lev, value=v, unit=ref.unit,
                             reference=ref.value, reference_high=ref.high if ref.high is not None else np.nan,
                             ratio=v / ref.value, source=ref.label, kind=ref.kind,
                             optimal=int(ok.sum()), frames=int(ok.size)))
    return CriteriaComparison(trial or m.name, pd.DataFrame(rows), summaries, hips, mo.time, seconds, forces)


@dataclass(frozen=True)
class JointReactions:
    """Joint reaction loads of a trial, as OpenSim's JointReaction analysis reports them.

    ``time`` (F,) s; ``reactions`` one :class:`~bonemech.mechanics.joint_reactions.JointReaction`
    per joint (force (F, 3) N, moment (F, 3) N m, point (F, 3) m, NaN on the frames without
    forces); ``missing`` (F,) bool, the frames without forces; ``sampling`` how the forces
    file's rows met the frames (:class:`ForcesSampling`). Unpacks as ``time, reactions = ...``
    (what :func:`joint_reaction_files` returned before).
    """

    time: np.ndarray
    reactions: tuple
    missing: np.ndarray
    sampling: object = None

    def __iter__(self):
        return iter((self.time, list(self.reactions)))

    def reaction(self, joint: str):
        """The reaction of ``joint`` (DataError naming the joints there are)."""
        for r in self.reactions:
            if r.joint == joint:
                return r
        raise DataError(f"joint reactions: no joint {joint!r}; joints: {', '.join(r.joint for r in self.reactions)}")

    @property
    def labels(self) -> list[str]:
        """OpenSim's column labels, ``<joint>_on_<body>_in_<frame>_fx`` ... ``_pz``, joint by joint."""
        return [lab for r in self.reactions for lab in r.labels()]

    def table(self) -> np.ndarray:
        """(F, 9 x joints): each joint's force, moment and point, in :attr:`labels` order."""
        if not self.reactions:
            return np.zeros((self.time.size, 0))
        return np.concatenate([r.table() for r in self.reactions], axis=1)

    def write(self, out: str | Path) -> list[Path]:
        """Write the .sto of ``bonemech jr``: into ``out`` itself when it names a file (a name
        with a suffix, e.g. ``jr.sto``), else into the folder ``out`` (an existing folder or a
        name without a suffix) as ``joint_reactions.sto``; the frames without forces are left
        out and listed in the header. Returns ``[file]``."""
        from bonemech.io.storage import write_storage
        from bonemech.qp.results import omitted_frames_header

        path = Path(out)
        if not path.suffix or path.is_dir():
            path = path / "joint_reactions.sto"
        path.parent.mkdir(parents=True, exist_ok=True)
        ok = ~np.asarray(self.missing, bool)
        status = np.where(ok, "optimal", "infeasible")
        return [Path(write_storage(path, self.time[ok], self.labels, self.table()[ok], name="Joint Reaction Loads",
                                   comments=omitted_frames_header(self.time, status)))]

    def to_dataframe(self):
        """One row per frame: ``time`` (s), then OpenSim's columns (:attr:`labels`; N, N m, m),
        NaN on the frames without forces."""
        import pandas as pd

        cols = {"time": self.time}
        cols.update(zip(self.labels, self.table().T))
        return pd.DataFrame(cols)


def joint_reaction_files(
    model,
    coordinates=None,
    forces=None,
    *,
    actuators=None,
    external_loads=None,
    joints: Sequence[str] | None = None,
    on: str | Sequence[str] = "child",
    frame: str | Sequence[str] = "child",
    lowpass: float | None = None,
    time_range: tuple[float, float] | None = None,
    max_gap: float | None = None,
    out: str | Path | None = None,
    dedupe_time: bool = False,
    lenient: bool = False,
):
    """Joint reaction loads (OpenSim JointReaction's columns) from a trial and a forces file.

    Returns :class:`JointReactions` (which unpacks as ``time, reactions``). Frames without
    forces (see :func:`bone_loads_files`) have NaN reactions and are left out of the written
    .sto (listed in its header).

    ``model`` may be a :class:`~bonemech.mechanics.trial.Trial`: ``joint_reaction_files(trial,
    forces, ...)`` takes its frames, external loads and kinematics.
    """
    from bonemech.bones.section_loads import build_context
    from bonemech.io.outputs import run_outputs
    from bonemech.mechanics.body_wrenches import BodyWrenches, muscle_body_wrenches
    from bonemech.mechanics.joint_reactions import joint_reactions

    _early_out(out, "file")
    coordinates, forces = _forces_after_trial(model, coordinates, forces)
    m, mo, el, aset, fst, _, trial = _trial_inputs(model, coordinates, forces, actuators, external_loads, lowpass,
                                                   time_range, max_gap, dedupe_time, lenient)
    joints = unique_names("joints", joints, "joint")
    if joints:
        bad = [j for j in joints if j not in m.joint_names]
        if bad:
            raise ModelError(f"joints: {', '.join(map(repr, bad))} not a joint of model {m.name!r}; joints: "
                             f"{', '.join(m.joint_names)}")
    T, AF, smp = _forces_from_file(m, fst, aset, mo.time, max_gap=max_gap)
    with run_outputs(out, "jr", kind="file", inputs=_inputs(model=m, coordinates=coordinates if trial is None else trial.motion, forces=forces,
                                                              external_loads=external_loads, actuators=actuators),
                     options=dict(joints=joints, on=on, frame=frame, lowpass=lowpass, time_range=time_range,
                                  max_gap=max_gap, dedupe_time=dedupe_time)) as run:
        ok = ~smp.missing
        ctx = build_context(trial or m, mo.q, mo.qdot, mo.qddot, mo.time, external_loads=el, actuators=aset,
                            actuator_forces=None if AF is None else np.where(ok[:, None], AF, 0.0))
        w = ctx.wrenches
        W = BodyWrenches(w.inertial, w.gravity, w.external,
                         muscle_body_wrenches(m, ctx.lines, np.where(ok[:, None], T, 0.0)), w.actuators)
        names = joints or ([n for n in ("hip_r", "knee_r", "ankle_r") if n in m.joint_names] or list(m.joint_names))
        jr = joint_reactions(m, ctx.kin, W, names, on=on, frame=frame)
        if smp.missing.any():  # no forces, no reaction
            import dataclasses

            bad = smp.missing[:, None]
            jr = [dataclasses.replace(r, force=np.where(bad, np.nan, r.force), moment=np.where(bad, np.nan, r.moment),
                                      point=np.where(bad, np.nan, r.point)) for r in jr]
        result = JointReactions(mo.time, tuple(jr), smp.missing.copy(), sampling=smp)
        if run is not None:
            result.write(out)
            run.set_frames(computed=int(ok.sum()), interpolated=int(smp.interpolated.sum()),
                           no_forces=smp.n_missing)
    return result
