"""A trial: a model, its motion and the loads applied to it, with the kinematics computed once.

:class:`Trial` holds the read-only :class:`~bonemech.model.model.Model`, the frames of a
:class:`~bonemech.io.motion.Motion` (coordinates and their derivatives, as OpenSim's AnalyzeTool
derives them), and the checked :class:`~bonemech.io.external_loads.ExternalLoads`. What depends on
them is computed on first use and kept (cached properties):

- ``geometry``: musculotendon lengths, speeds and moment arms
  (:func:`bonemech.geometry.paths.muscle_geometry`), whose forward kinematics are the trial's poses;
- ``kinematics``: body poses and per-coordinate twists (:class:`~bonemech.geometry.kinematics.Kinematics`);
- ``body_motion``: body velocities and accelerations (:class:`~bonemech.mechanics.inverse_dynamics.BodyMotion`);
- ``inverse_dynamics``: generalized forces (F, C).

Static optimization, section loads, bending terms, joint reactions and the studies take a Trial
instead of (model, motion, loads), so that one run does the forward kinematics of its frames once
for the poses and once for the body accelerations, however many computations use them.

Shapes: F frames, C coordinates, M muscles, B bodies; SI units.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from bonemech.errors import DataError, expect_type
from bonemech.model.model import Model

MODEL_TYPES = "a path (str or pathlib.Path) of an .osim file, or a Model (bonemech.read_model)"
MOTION_TYPES = ("a path (str or pathlib.Path) of a .mot/.sto coordinates file, a Storage "
                "(bonemech.io.storage.read_storage) or a Motion (bonemech.read_motion)")
LOADS_TYPES = ("a path (str or pathlib.Path) of an ExternalLoads .xml file, or ExternalLoads "
               "(bonemech.read_external_loads)")


def analyze_frames(time: np.ndarray, time_range=None, step_interval: int = 1, padded: int = 0,
                   source: str = "coordinates") -> np.ndarray:
    """Indices of the frames OpenSim's AnalyzeTool hands to an analysis.

    Parameters
    ----------
    time : ndarray (F,)
        The file's time stamps, s.
    time_range : (t0, t1) or None
        None: every frame. Otherwise from the last frame at or before t0 to the last
        at or before t1 (Storage::findIndex: exact comparison, the first frame if
        none is).
    step_interval : int
        Between the first and the last frame (always kept: Analysis::begin/end),
        only frames whose index in OpenSim's states storage is a multiple of it
        (Analysis::proceed).
    padded : int
        Rows OpenSim put before the file's first row (``Storage::pad(n/2)`` when the
        coordinates are low-passed): the storage index of file row i is i + padded.
    """
    time = np.asarray(time, dtype=float)
    if int(step_interval) != step_interval or step_interval < 1:
        raise DataError(f"step_interval: expected a positive integer, found {step_interval!r}")
    if time_range is None:
        i0, i1 = 0, time.size - 1
    else:
        t0, t1 = (float(v) for v in time_range)
        if t1 < t0:
            raise DataError(f"time range: final time {t1} is before initial time {t0}; swap them")
        if t0 > time[-1] or t1 < time[0]:
            raise DataError(f"{source}: no frame between {t0} and {t1} s (the file spans {time[0]} to {time[-1]} s)")
        i0 = max(int(np.searchsorted(time, t0, side="right")) - 1, 0)
        i1 = max(int(np.searchsorted(time, t1, side="right")) - 1, 0)
    rows = np.arange(i0, i1 + 1)
    keep = (rows == i0) | (rows == i1) | ((rows + int(padded)) % int(step_interval) == 0)
    return rows[keep]


def check_external_loads(model: Model, external_loads, time: np.ndarray | None = None):
    """Read (if a path) and check external loads against the model and the frames' times,
    before any computation: the bodies they name exist, their data cover the frames.

    Returns the :class:`~bonemech.io.external_loads.ExternalLoads`, or None for None.
    """
    if external_loads is None:
        return None
    from bonemech.io.external_loads import ExternalLoads, read_external_loads

    expect_type("external_loads", external_loads, (str, Path, ExternalLoads),
                "a path (str or Path) of an ExternalLoads .xml file, or ExternalLoads")
    el = external_loads if isinstance(external_loads, ExternalLoads) else read_external_loads(external_loads)
    src = el.path or "external loads"
    bodies = set(model.body_names) | {"ground", ""}
    for f in el.forces:
        if not f.enabled:
            continue
        for what, b in (("applied_to_body", f.applied_to_body), ("force_expressed_in_body", f.force_expressed_in_body),
                        ("point_expressed_in_body", f.point_expressed_in_body)):
            if b not in bodies:
                raise DataError(
                    f"{src}, line {f.line}: ExternalForce {f.name!r} names {b!r} in <{what}>, which is not a body of "
                    f"model {model.name!r}; bodies: {', '.join(model.body_names)}")
    if time is not None and time.size and el.data.n_frames:
        t0, t1 = el.time_range
        tol = 1e-9 * max(1.0, abs(t0), abs(t1))
        if time[0] < t0 - tol or time[-1] > t1 + tol:
            raise DataError(
                f"{src}: its data ({el.datafile or el.data.path}) cover {t0:.6g} to {t1:.6g} s, but the frames run "
                f"from {time[0]:.6g} to {time[-1]:.6g} s; use loads that cover the motion, or a time range inside "
                f"them")
    return el


class Trial:
    """A model, the frames of a motion and their external loads; kinematics, muscle geometry and
    inverse dynamics computed on first use and kept.

    Parameters
    ----------
    model : str, Path or Model
        An .osim file or the compiled model (read-only; the trial never changes it).
    motion : str, Path, Storage or Motion
        A coordinates file (.mot/.sto) or Storage is low-passed (``lowpass``) and differentiated
        on the whole file as OpenSim's AnalyzeTool does; a :class:`~bonemech.io.motion.Motion` of
        ``model`` is used as it is (then ``lowpass`` must be None).
    external_loads : str, Path or ExternalLoads, optional
        Checked against the model's bodies and the frames' times.
    time_range : (float, float), optional
        s. The frames OpenSim's AnalyzeTool analyses (:func:`analyze_frames`): from the last
        frame at or before t0 to the last at or before t1.
    lowpass : float, optional
        Low-pass cut-off of the coordinates, Hz, before differentiation.
    step_interval : int
        Analyse every k-th frame (Analysis::proceed; the first and last are kept).
    dedupe_time : bool
        Merge near-duplicate time stamps (:func:`bonemech.io.storage.read_storage`).
    lenient : bool
        Read the model leniently (:func:`bonemech.io.osim.read_osim`).

    Attributes
    ----------
    model : Model
    motion : Motion
        ``time`` (F,) s, ``q``, ``qdot``, ``qddot`` (F, C) of the analysed frames.
    external_loads : ExternalLoads or None
    span : (float, float)
        First and last time of the whole recording, s (its ends are the edge frames).
    """

    def __init__(self, model, motion, external_loads=None, *, time_range: tuple[float, float] | None = None,
                 lowpass: float | None = None, step_interval: int = 1, dedupe_time: bool = False,
                 lenient: bool = False):
        from bonemech.io.motion import Motion, read_motion
        from bonemech.io.storage import Storage

        expect_type("model", model, (str, Path, Model), MODEL_TYPES)
        if not isinstance(model, Model):
            from bonemech.io.osim import read_osim

            model = read_osim(model, lenient=lenient)
        expect_type("motion", motion, (str, Path, Storage, Motion), MOTION_TYPES)
        expect_type("external_loads", external_loads, (str, Path) + _loads_type(), LOADS_TYPES, allow_none=True)
        if isinstance(motion, Motion):
            check_loaded_motion(model, motion, lowpass)
            pad = 0
        else:
            # the AnalyzeTool splines the whole file (after the low-pass) and hands the analysis its frames
            motion = read_motion(model, motion, lowpass=lowpass, method="analyze", dedupe_time=dedupe_time)
            pad = motion.n_frames // 2 if lowpass is not None and lowpass >= 0 else 0
        if motion.n_frames == 0:
            raise DataError(f"motion: {motion.source or 'the motion'} has no frames")
        self.span = (float(motion.time[0]), float(motion.time[-1]))
        self.motion = motion.select(analyze_frames(motion.time, time_range, step_interval, pad, motion.source))
        self.model = model
        self.external_loads = check_external_loads(model, external_loads, self.motion.time)
        self.time_range = time_range
        self.lowpass = lowpass

    def __repr__(self) -> str:
        t = self.time
        return (f"Trial(model={self.model.name!r}, motion={self.motion.source!r}, {self.n_frames} frames "
                f"{t[0]:.6g} to {t[-1]:.6g} s, external loads: {'yes' if self.external_loads else 'no'})")

    @property
    def time(self) -> np.ndarray:
        """Frame times (F,), s."""
        return self.motion.time

    @property
    def n_frames(self) -> int:
        return self.motion.n_frames

    @cached_property
    def geometry(self):
        """Musculotendon lengths (F, M) m, speeds (F, M) m/s and moment arms (F, M, C) m
        (:class:`~bonemech.geometry.paths.MuscleGeometry`); warns of paths of (near) zero length."""
        from bonemech.geometry.paths import muscle_geometry
        from bonemech.geometry.sanity import check_path_lengths

        mo = self.motion
        geo = muscle_geometry(self.model, mo.q, mo.qdot)
        check_path_lengths(self.model, geo.length, mo.time)
        return geo

    @cached_property
    def kinematics(self):
        """Body poses ``R`` (F, B, 3, 3), ``p`` (F, B, 3) and per-coordinate twists ``omega``,
        ``vel`` (F, C, 3) (:class:`~bonemech.geometry.kinematics.Kinematics`): the muscle
        geometry's when it is computed already, else computed here."""
        if "geometry" in self.__dict__:
            return self.geometry.kinematics
        from bonemech.geometry.kinematics import forward_kinematics

        return forward_kinematics(self.model, self.motion.q)

    @cached_property
    def body_motion(self):
        """Angular velocities and accelerations, centre-of-mass positions and accelerations of
        every body (:class:`~bonemech.mechanics.inverse_dynamics.BodyMotion`), as OpenSim 4.6
        computes them."""
        from bonemech.mechanics.inverse_dynamics import body_motion

        mo = self.motion
        return body_motion(self.model, mo.q, mo.qdot, mo.qddot, kinematics=self.kinematics)[0]

    @cached_property
    def inverse_dynamics(self) -> np.ndarray:
        """Generalized forces (F, C) that reproduce the motion with the external loads, N m or N
        (:func:`bonemech.mechanics.inverse_dynamics.inverse_dynamics`)."""
        from bonemech.mechanics.inverse_dynamics import inverse_dynamics

        mo = self.motion
        return inverse_dynamics(self.model, mo.q, mo.qdot, mo.qddot, time=mo.time,
                                external_loads=self.external_loads, kinematics=self.kinematics,
                                body_motion=self.body_motion)


def check_loaded_motion(model: Model, motion, lowpass: float | None = None) -> None:
    """Refuse a loaded :class:`~bonemech.io.motion.Motion` of another model, or one given with a
    low-pass cut-off (it is differentiated already), with a :class:`~bonemech.errors.DataError`."""
    if tuple(motion.coordinate_names) != tuple(model.coordinate_names):
        raise DataError(f"motion: its coordinates ({motion.source}) are not those of model {model.name!r}; "
                        f"read the coordinates file for this model (bonemech.read_motion(model, path))")
    if lowpass is not None:
        raise DataError("lowpass: a Motion is already differentiated; give the coordinates file to filter it")


def _loads_type() -> tuple:
    from bonemech.io.external_loads import ExternalLoads

    return (ExternalLoads,)
