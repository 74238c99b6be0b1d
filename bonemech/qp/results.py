"""Results of static optimization and their OpenSim-compatible storage files.

Shapes: ``F`` frames, ``M`` muscles, ``A`` actuators, ``C`` coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bonemech.errors import DataError, InfeasibleFrameError

__all__ = ["FrameSolution", "StaticOptimizationResult", "STATUSES", "omitted_frames_header", "omitted_times", "OMITTED_KEY"]

#: ``"interrupted"``: the run was stopped before the frame was solved (a partial result)
STATUSES = ("optimal", "infeasible", "solver_failed", "interrupted")


@dataclass(frozen=True)
class FrameSolution:
    """What a registered solver (:mod:`bonemech.qp.solvers`) returns for one frame.

    Attributes
    ----------
    status : {"optimal", "failed"}
        ``"failed"``: the solver found no solution (the caller tells an infeasible frame from a
        failure with phase one).
    reason : str
        Empty when optimal; else the solver's own message, prefixed with its name.
    x : ndarray, shape (N,), or None
        The unknowns ``[a; e]`` (None when failed).
    duals : ndarray, shape (C,), or None
        Multipliers of the equilibrium ``B x = c`` with ``grad f(x) = B^T duals`` on the unknowns
        off their bounds; None when failed or when the solver does not report them.
    """

    status: str
    reason: str = ""
    x: np.ndarray | None = None
    duals: np.ndarray | None = None

    @classmethod
    def optimal(cls, x, duals=None) -> "FrameSolution":
        return cls("optimal", "", x, duals)

    @classmethod
    def failed(cls, reason: str) -> "FrameSolution":
        return cls("failed", reason, None, None)


#: header key listing, in full precision, the times of the frames a result file leaves out
#: (no solution, or not reached): readers of force files use it to keep those frames missing
OMITTED_KEY = "bonemech_omitted_times"


def omitted_frames_header(time, status) -> list[str]:
    """Header lines (without '=' in the human ones, which readers take for key=value) of a result file that leaves out the frames whose ``status`` is not
    ``"optimal"``: one human line per kind and machine-readable ``OMITTED_KEY.<n>=t1 t2 ...``
    line per 500 frames (times written with %.17g, so that a reader finds them exactly)."""
    time = np.asarray(time, float)
    status = np.asarray(status).astype(str)
    bad = status != "optimal"
    if not bad.any():
        return []
    lines = []
    nosol = np.flatnonzero(bad & (status != "interrupted"))
    if nosol.size:
        shown = ", ".join(f"{t:g}" for t in time[nosol[:20]])
        lines.append(f"Omitted {nosol.size} frame(s) without a solution (infeasible or solver failure), "
                     f"at t {shown}{' ...' if nosol.size > 20 else ''} s")
    stop = np.flatnonzero(status == "interrupted")
    if stop.size:
        lines.append(f"INCOMPLETE: the run was interrupted; {stop.size} frame(s) from {time[stop[0]]:g} s "
                     f"on were not solved")
    # several short lines: OpenSim's readers crash on header lines of more than ~30000 characters
    tb = time[bad]
    for i in range(0, tb.size, 500):
        lines.append(f"{OMITTED_KEY}.{i // 500 + 1}=" + " ".join("%.17g" % t for t in tb[i:i + 500]))
    return lines


def omitted_times(header) -> np.ndarray:
    """The times an :func:`omitted_frames_header` lists, from a storage header dict (sorted)."""
    vals = []
    for key, value in header.items():
        if key == OMITTED_KEY or key.startswith(OMITTED_KEY + "."):
            try:
                vals += [float(v) for v in str(value).split()]
            except ValueError:
                continue
    return np.sort(np.array(vals, dtype=float))


@dataclass(frozen=True, eq=False)
class StaticOptimizationResult:
    """Per-frame solution of static optimization.

    Attributes
    ----------
    time : ndarray (F,)
        s.
    activations : ndarray (F, M)
        NaN on frames that are not ``optimal``.
    forces : ndarray (F, M)
        Muscle forces ``passive + a * capacity``, N (NaN where not optimal).
    reserve_controls : ndarray (F, A)
        Actuator controls (force / optimal force).
    reserve_forces : ndarray (F, A)
        Actuator forces, N or N m.
    status : ndarray of str (F,)
        ``"optimal"``, ``"infeasible"``, ``"solver_failed"`` or ``"interrupted"`` (not reached
        because the run was stopped).
    status_reason : ndarray of str (F,)
        Empty for optimal frames; why otherwise (the extra generalized forces needed and the
        muscles at their bounds, or the solver's message).
    residual : ndarray (F, C)
        Equilibrium residual ``sum R F + S f e + tau_passive - tau``, N m or N.
    cost : ndarray (F,)
        Value of the cost at the solution.
    phase_one : ndarray (F, C)
        L1-minimal extra generalized force each coordinate would need (NaN where it was not
        computed, i.e. on frames solved directly).
    solver : ndarray of str (F,)
        Which solver produced each frame.
    muscle_names, actuator_names, coordinate_names : tuple of str
    """

    time: np.ndarray
    activations: np.ndarray
    forces: np.ndarray
    reserve_controls: np.ndarray
    reserve_forces: np.ndarray
    status: np.ndarray
    status_reason: np.ndarray
    residual: np.ndarray
    cost: np.ndarray
    phase_one: np.ndarray
    solver: np.ndarray
    muscle_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    coordinate_names: tuple[str, ...]

    @property
    def n_frames(self) -> int:
        return self.time.shape[0]

    @property
    def optimal(self) -> np.ndarray:
        """Boolean mask (F,) of optimal frames."""
        return self.status == "optimal"

    def summary(self) -> str:
        """One line: counts per status and the largest residual on optimal frames."""
        counts = ", ".join(f"{s}: {int((self.status == s).sum())}" for s in STATUSES)
        res = np.abs(self.residual[self.optimal]).max() if self.optimal.any() else np.nan
        return f"{self.n_frames} frames ({counts}); max |residual| on optimal frames {res:.3g}"

    def to_dataframe(self):
        """A pandas DataFrame, one row per frame.

        Columns: ``time``, ``status``, ``status_reason``, ``cost``, ``solver``, then
        ``activation/<muscle>``, ``force/<muscle>``, ``control/<actuator>``,
        ``actuator_force/<actuator>``, ``residual/<coordinate>``, ``phase_one/<coordinate>``.
        """
        import pandas as pd

        cols = {"time": self.time, "status": self.status, "status_reason": self.status_reason,
                "cost": self.cost, "solver": self.solver}
        for prefix, arr, names in (("activation", self.activations, self.muscle_names),
                                   ("force", self.forces, self.muscle_names),
                                   ("control", self.reserve_controls, self.actuator_names),
                                   ("actuator_force", self.reserve_forces, self.actuator_names),
                                   ("residual", self.residual, self.coordinate_names),
                                   ("phase_one", self.phase_one, self.coordinate_names)):
            for j, n in enumerate(names):
                cols[f"{prefix}/{n}"] = arr[:, j]
        return pd.DataFrame(cols)

    def write_sto(self, directory, name: str, *, on_infeasible: str = "omit") -> tuple[Path, Path]:
        """Write ``<name>_StaticOptimization_activation.sto`` and ``..._force.sto`` as OpenSim does.

        Layout of OpenSim's StaticOptimization analysis (``StaticOptimization::printResults``):
        the activation file holds the muscle activations followed by the other actuators'
        controls; the force file holds the muscle forces followed by the actuator forces
        (control x optimal force), columns in the same order, both with ``inDegrees=no``. The
        force file is what OpenSim's JointReaction reads as ``forces_file``.

        Parameters
        ----------
        directory : str or Path
            Existing folder.
        name : str
            File-name prefix (OpenSim uses the tool's name).
        on_infeasible : {"omit", "raise"}
            Frames that are not optimal have no result: ``"omit"`` leaves their rows out and
            lists them in a header comment; ``"raise"`` raises :class:`InfeasibleFrameError`.

        Returns
        -------
        (Path, Path)
            The activation and force files.
        """
        from bonemech.io.storage import write_storage

        d = Path(directory)
        if not d.is_dir():
            raise DataError(f"directory: expected an existing folder, found {str(d)!r}")
        if on_infeasible not in ("omit", "raise"):
            raise DataError(f"on_infeasible: expected 'omit' or 'raise', found {on_infeasible!r}")
        keep = self.optimal
        comments: list[str] = []
        if not keep.all():
            bad = np.flatnonzero(~keep)
            if on_infeasible == "raise":
                raise InfeasibleFrameError(
                    f"write_sto: {bad.size} frame(s) are not optimal (first at t={self.time[bad[0]]!r} s: "
                    f"{self.status[bad[0]]}, {self.status_reason[bad[0]]}); pass on_infeasible='omit' to "
                    f"write the optimal frames only")
            comments += omitted_frames_header(self.time, self.status)
        labels = [*self.muscle_names, *self.actuator_names]
        act = np.hstack([self.activations, self.reserve_controls])[keep]
        frc = np.hstack([self.forces, self.reserve_forces])[keep]
        pa = write_storage(d / f"{name}_StaticOptimization_activation.sto", self.time[keep], labels, act,
                           in_degrees=False, name="Static Optimization",
                           comments=["This file contains static optimization results.", *comments, ""])
        pf = write_storage(d / f"{name}_StaticOptimization_force.sto", self.time[keep], labels, frc,
                           in_degrees=False, name="Static Optimization",
                           comments=["This file contains the forces exerted on a model during a "
                                     "static optimization.",
                                     "Units are S.I. units (second, meters, Newtons, ...)", *comments, ""])
        return pa, pf

    def write(self, out, name: str = "bonemech", *, on_infeasible: str = "omit") -> list[Path]:
        """Write ``<name>_StaticOptimization_activation.sto`` and ``<name>_StaticOptimization_force.sto``
        into the folder ``out`` (made if missing), as :meth:`write_sto` does (``bonemech so`` names
        them after the model or the setup's tool name).

        Returns
        -------
        list of Path
            The activation and force files.
        """
        d = Path(out)
        if d.exists() and not d.is_dir():
            raise DataError(f"out {str(d)!r}: a file; give the folder to write the .sto files into")
        d.mkdir(parents=True, exist_ok=True)
        return [Path(f) for f in self.write_sto(d, name, on_infeasible=on_infeasible)]
