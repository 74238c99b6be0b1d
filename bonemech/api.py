"""The curated public API: ``import bonemech as bm``, then ``bm.<name>`` (see ``bonemech.__all__``).

Every function here takes either a path or the loaded object for each input (a model: an .osim
path or a :class:`~bonemech.model.model.Model`; a motion: a .mot/.sto path, a
:class:`~bonemech.io.storage.Storage` or a :class:`~bonemech.io.motion.Motion`; external loads:
an ExternalLoads .xml path or :class:`~bonemech.io.external_loads.ExternalLoads`). Anything else
gets an :class:`~bonemech.errors.ArgumentError` (a :class:`~bonemech.errors.BonemechError`) naming
the argument and the types it accepts, before any work.

The functions are thin: each checks and loads its inputs and makes one library call
(:mod:`bonemech.io`, :mod:`bonemech.geometry.paths`, :mod:`bonemech.mechanics`,
:mod:`bonemech.muscle.bounds`, :mod:`bonemech.workflows`, :mod:`bonemech.studies`), whose numbers
they return unchanged. This module sits at the top layer with the workflows and the command line.
"""

from __future__ import annotations

from pathlib import Path

from bonemech import _API
from bonemech.errors import DataError, expect_type

__all__ = list(_API)  # the curated names are listed once, in the package (bonemech._API)

from bonemech.mechanics.trial import LOADS_TYPES, MODEL_TYPES, MOTION_TYPES  # noqa: F401 (one wording)


def read_model(model, *, lenient: bool = False):
    """The compiled, read-only model of an .osim file.

    Parameters
    ----------
    model : str, Path or Model
        An OpenSim 4.x (or 3.x) ``.osim`` file; a :class:`~bonemech.model.model.Model` is returned
        as it is.
    lenient : bool
        See :func:`bonemech.io.osim.read_osim`.

    Returns
    -------
    Model
    """
    from bonemech.workflows import load_model

    return load_model(model, lenient=lenient)


def read_motion(model, motion, *, lowpass: float | None = None, time_range: tuple[float, float] | None = None):
    """A trial's coordinates (F, C) with their speeds and accelerations, as OpenSim's
    InverseDynamicsTool derives them (:func:`bonemech.io.motion.read_motion`).

    Parameters
    ----------
    model : str, Path or Model
    motion : str, Path, Storage or Motion
        A coordinates file (.mot/.sto); a :class:`~bonemech.io.motion.Motion` of ``model`` is
        returned as it is (then ``lowpass`` must be None, and ``time_range`` selects its frames).
    lowpass : float, optional
        Low-pass cut-off, Hz, before differentiation.
    time_range : (float, float), optional
        Keep the frames with ``t0 <= t <= t1``, s.

    Returns
    -------
    Motion
        ``time`` (F,) s, ``q``, ``qdot``, ``qddot`` (F, C) in model coordinate order, SI units.
    """
    from bonemech.io.motion import Motion
    from bonemech.io.motion import read_motion as _read_motion
    from bonemech.io.storage import Storage

    m = read_model(model)
    expect_type("motion", motion, (str, Path, Storage, Motion), MOTION_TYPES)
    if not isinstance(motion, Motion):
        return _read_motion(m, motion, lowpass=lowpass, time_range=time_range)
    from bonemech.mechanics.trial import check_loaded_motion

    check_loaded_motion(m, motion, lowpass)
    if time_range is not None:
        import numpy as np

        t0, t1 = time_range
        rows = np.flatnonzero((motion.time >= t0 - 1e-9) & (motion.time <= t1 + 1e-9))
        if rows.size == 0:
            raise DataError(f"{motion.source}: no frame between {t0} and {t1} s")
        motion = motion.select(rows)
    return motion


def read_external_loads(external_loads):
    """Ground reactions and other applied loads (an OpenSim ExternalLoads .xml and its data file).

    Parameters
    ----------
    external_loads : str, Path or ExternalLoads
        :class:`~bonemech.io.external_loads.ExternalLoads` is returned as it is.

    Returns
    -------
    ExternalLoads
    """
    from bonemech.io.external_loads import ExternalLoads
    from bonemech.io.external_loads import read_external_loads as _read

    expect_type("external_loads", external_loads, (str, Path, ExternalLoads), LOADS_TYPES)
    return external_loads if isinstance(external_loads, ExternalLoads) else _read(external_loads)


def __getattr__(name: str):
    if name == "Trial":  # the class lives with the mechanics (bonemech.mechanics.trial)
        from bonemech.mechanics.trial import Trial

        return Trial
    raise AttributeError(f"module 'bonemech.api' has no attribute {name!r}")


def _trial_or_none(model, motion, what: str):
    """The Trial given as ``model`` (then ``motion`` must be None), else None."""
    from bonemech.mechanics.trial import Trial

    if not isinstance(model, Trial):
        return None
    if motion is not None:
        raise DataError(f"motion: a Trial carries its motion; give {what}(trial) alone")
    return model


def _model_and_motion(model, motion):
    m = read_model(model)
    return m, read_motion(m, motion)


def muscle_geometry(model, motion=None, *, moment_arms: bool = True):
    """Musculotendon lengths, lengthening speeds and moment arms over a motion
    (:func:`bonemech.geometry.paths.muscle_geometry`).

    Parameters
    ----------
    model : str, Path, Model or Trial
        A :class:`~bonemech.mechanics.trial.Trial` returns its (kept) geometry.
    motion : str, Path, Storage or Motion
    moment_arms : bool
        Compute the moment arms (F, M, C) too.

    Returns
    -------
    MuscleGeometry
        ``length`` (F, M) m, ``speed`` (F, M) m/s, ``moment_arms`` (F, M, C) m.
    """
    from bonemech.geometry.paths import muscle_geometry as _geometry

    trial = _trial_or_none(model, motion, "muscle_geometry")
    if trial is not None and moment_arms:
        return trial.geometry
    m, mo = (trial.model, trial.motion) if trial is not None else _model_and_motion(model, motion)
    return _geometry(m, mo.q, mo.qdot, moment_arms=moment_arms)


def inverse_dynamics(model, motion=None, *, external_loads=None):
    """Generalized forces that reproduce a motion (:func:`bonemech.mechanics.inverse_dynamics.inverse_dynamics`).

    Parameters
    ----------
    model : str, Path, Model or Trial
        A :class:`~bonemech.mechanics.trial.Trial` returns its (kept) inverse dynamics, with its
        external loads.
    motion : str, Path, Storage or Motion
    external_loads : str, Path or ExternalLoads, optional

    Returns
    -------
    ndarray (F, C)
        N m for rotational, N for translational coordinates, in model coordinate order.
    """
    from bonemech.mechanics.inverse_dynamics import inverse_dynamics as _id
    from bonemech.workflows import _external_loads_for

    trial = _trial_or_none(model, motion, "inverse_dynamics")
    if trial is not None:
        if external_loads is not None:
            raise DataError("external_loads: a Trial carries its external loads; give them to bonemech.Trial(...)")
        return trial.inverse_dynamics
    m, mo = _model_and_motion(model, motion)
    el = None if external_loads is None else _external_loads_for(m, read_external_loads(external_loads), mo.time)
    return _id(m, mo.q, mo.qdot, mo.qddot, time=mo.time, external_loads=el)


def force_bounds(model, motion=None, mode: str = "rigid_flv", *, include_passive: bool = False):
    """Each muscle's force bounds at each frame of a motion (:func:`bonemech.muscle.bounds.force_bounds`).

    Parameters
    ----------
    model : str, Path, Model or Trial
        A :class:`~bonemech.mechanics.trial.Trial` gives its frames and its (kept) geometry.
    motion : str, Path, Storage or Motion
    mode : str
        A bounds mode (``bonemech.muscle.bounds.MODES``), default OpenSim's rigid-tendon
        force-length-velocity capacity.
    include_passive : bool
        ``"rigid_flv"`` only: the passive fibre force as ``passive``.

    Returns
    -------
    ForceBounds
        ``passive``, ``active_capacity``, ``force_min``, ``force_max`` (F, M), N.
    """
    from bonemech.muscle.bounds import force_bounds as _bounds
    from bonemech.workflows import _check_bounds_mode

    _check_bounds_mode(mode)
    trial = _trial_or_none(model, motion, "force_bounds")
    if trial is not None:
        m, mo, geo = trial.model, trial.motion, trial.geometry
    else:
        m, mo = _model_and_motion(model, motion)
        geo = muscle_geometry(m, mo, moment_arms=False)
    return _bounds(m.muscle_parameters, geo.length, geo.speed, mo.time, mode, include_passive=include_passive)


def static_optimization(model, coordinates=None, **options):
    """Static optimization of a trial as OpenSim's StaticOptimization poses it, optionally with
    section loads along bones (:func:`bonemech.workflows.static_optimization`; every option is
    that function's).

    Parameters
    ----------
    model : str, Path, Model or Trial
        A :class:`~bonemech.mechanics.trial.Trial` brings its motion, external loads, time range
        and filter (then ``coordinates`` and those options are not given).
    coordinates : str, Path or Storage
        The coordinates file; it is differentiated as OpenSim's AnalyzeTool does.
    **options
        ``external_loads`` (path or ExternalLoads), ``actuators`` (path(s) or ActuatorSet),
        ``cost``, ``bounds``, ``bones``, ``time_range``, ``out``, ...

    Returns
    -------
    StaticOptimizationRun
        ``result`` (activations, forces, status per frame), ``sections`` (with ``bones``).
    """
    from bonemech.workflows import static_optimization as _so

    return _so(model, coordinates, **options)


def section_loads(model, coordinates=None, forces=None, **options):
    """Section loads along bones from a trial and its muscle forces
    (:func:`bonemech.workflows.bone_loads_report`; every option is that function's).

    Parameters
    ----------
    model : str, Path, Model or Trial
        With a :class:`~bonemech.mechanics.trial.Trial`: ``section_loads(trial, forces, ...)``.
    coordinates : str, Path or Storage
    forces : str, Path or Storage
        Muscle (and actuator) forces, e.g. OpenSim's ``*_StaticOptimization_force.sto``.
    **options
        ``bones``, ``stations``, ``external_loads``, ``actuators``, ``out``, ...

    Returns
    -------
    BoneLoadsReport
    """
    from bonemech.workflows import bone_loads_report

    return bone_loads_report(model, coordinates, forces, **options)


def joint_reactions(model, coordinates=None, forces=None, **options):
    """Joint reaction loads as OpenSim's JointReaction reports them
    (:func:`bonemech.workflows.joint_reaction_files`; every option is that function's).

    Parameters
    ----------
    model : str, Path, Model or Trial
        With a :class:`~bonemech.mechanics.trial.Trial`: ``joint_reactions(trial, forces, ...)``.
    coordinates : str, Path or Storage
    forces : str, Path or Storage
    **options
        ``joints``, ``on``, ``frame``, ``external_loads``, ``actuators``, ``out``, ...

    Returns
    -------
    JointReactions
        ``time`` (F,) and one reaction per joint (force, moment, point (F, 3)); it unpacks as
        ``time, reactions``.
    """
    from bonemech.workflows import joint_reaction_files

    return joint_reaction_files(model, coordinates, forces, **options)


def standing_analysis(recording=None, **options):
    """The standing study: muscle forces and femur/tibia bending of a standing recording
    (:func:`bonemech.studies.standing.standing_analysis`).

    Parameters
    ----------
    recording : str, Path, Recording or None
        Default: the bundled synthetic recording.
    **options
        ``model`` (path or StandingModel), ``criterion``, ``dt``, ``out``, ...
    """
    from bonemech.studies.recording import Recording
    from bonemech.studies.standing import standing_analysis as _standing
    from bonemech.studies.standing_model import StandingModel

    expect_type("recording", recording, (str, Path, Recording),
                "a path (str or pathlib.Path) of a recording .csv, or a Recording", allow_none=True)
    expect_type("model", options.get("model"), (str, Path, StandingModel),
                "a path (str or pathlib.Path) of a standing .osim, or a StandingModel", allow_none=True)
    return _standing(recording, **options)


def collapse_search(model, pose, **options):
    """The limb-collapse study: the smallest muscle-strength factor that holds a pose
    (:func:`bonemech.studies.collapse.collapse_search`).

    Parameters
    ----------
    model : str, Path or Model
    pose : str, Path, Storage, dict or array
        See :func:`bonemech.studies.collapse.load_pose`.
    """
    from bonemech.studies.collapse import collapse_search as _collapse

    return _collapse(read_model(model), pose, **options)


def passive_diagnostics(model, motion=None, **options):
    """Passive muscle forces and net passive moments over a motion
    (:func:`bonemech.studies.passive.passive_diagnostics`).

    Parameters
    ----------
    model : str, Path, Model or Trial
        A :class:`~bonemech.mechanics.trial.Trial` gives its model and frames (then ``motion``
        is not given).
    motion : str, Path, Storage or Motion
        A file or Storage is differentiated as OpenSim's AnalyzeTool does.
    """
    from bonemech.io.motion import Motion
    from bonemech.io.storage import Storage
    from bonemech.mechanics.trial import Trial
    from bonemech.studies.passive import passive_diagnostics as _passive

    if isinstance(model, Trial):
        if motion is not None:
            raise DataError("motion: a Trial carries its motion; give passive_diagnostics(trial) alone")
        model, motion = model.model, model.motion
    m = read_model(model)
    expect_type("motion", motion, (str, Path, Storage, Motion), MOTION_TYPES)
    return _passive(m, motion, **options)


def run_criteria_study(study, **options):
    """Every combination of a criteria study file: simulated activations against EMG
    (:func:`bonemech.studies.criteria.run_criteria_study`).

    Parameters
    ----------
    study : str, Path or CriteriaStudy
    """
    from bonemech.studies.criteria import CriteriaStudy
    from bonemech.studies.criteria import run_criteria_study as _criteria

    expect_type("study", study, (str, Path, CriteriaStudy),
                "a path (str or pathlib.Path) of a criteria study file, or a CriteriaStudy")
    return _criteria(study, **options)


def run_montecarlo(model=None, study=None, **options):
    """Monte Carlo of Hill-model parameters, on Dask (:func:`bonemech.studies.montecarlo.run_montecarlo`).

    Parameters
    ----------
    model : str or Path, optional
        The .osim model (else the study file's ``model``).
    study : str, Path, dict or StudySpec, optional
    """
    from collections.abc import Mapping

    from bonemech.studies.montecarlo import run_montecarlo as _mc
    from bonemech.studies.montecarlo_sampling import StudySpec

    expect_type("model", model, (str, Path), "a path (str or pathlib.Path) of an .osim file", allow_none=True)
    expect_type("study", study, (str, Path, Mapping, StudySpec),
                "a path (str or pathlib.Path) of a study file, a dict of settings or a StudySpec", allow_none=True)
    return _mc(model, study, **options)
