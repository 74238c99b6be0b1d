"""File-to-file workflows behind the CLI: each one reads OpenSim files, runs a
library computation and writes OpenSim-compatible results.

Every function takes paths (or loaded objects), returns the arrays it computed
and writes nothing outside ``out``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from bonemech.errors import DataError
from bonemech.model.model import Model


def load_model(model: str | Path | Model) -> Model:
    if isinstance(model, Model):
        return model
    from bonemech.io.osim import read_osim

    return read_osim(model)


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


def muscle_analysis(
    model: str | Path | Model,
    coordinates,
    *,
    coords: Sequence[str] | None = None,
    lowpass: float | None = None,
    out: str | Path | None = None,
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
        Folder to write the .sto files into.
    """
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.io.motion import read_motion

    m = load_model(model)
    mo = read_motion(m, coordinates, lowpass=lowpass)
    if coords:
        idx = [m.coordinate_index(c) for c in coords]
    else:
        idx = list(m.unlocked_coordinates)
    geo = muscle_geometry(m, mo.q, mo.qdot)
    res = MuscleAnalysis(
        time=mo.time,
        muscles=m.muscle_names,
        coordinates=tuple(m.coordinate_names[i] for i in idx),
        length=geo.length,
        speed=geo.speed,
        moment_arms=geo.moment_arms[:, :, idx],
    )
    if out is not None:
        res.write(out)
    return res


@dataclass(frozen=True)
class InverseDynamicsResult:
    time: np.ndarray
    labels: tuple[str, ...]
    generalized_forces: np.ndarray

    def write(self, path: str | Path) -> Path:
        from bonemech.io.storage import write_storage

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return Path(
            write_storage(path, self.time, self.labels, self.generalized_forces, name="Inverse Dynamics Generalized Forces")
        )


def inverse_dynamics_files(
    model: str | Path | Model,
    coordinates,
    *,
    external_loads: str | Path | None = None,
    lowpass: float | None = None,
    out: str | Path | None = None,
) -> InverseDynamicsResult:
    """Inverse dynamics of a trial (as OpenSim's InverseDynamicsTool, muscles excluded)."""
    from bonemech.mechanics.inverse_dynamics import run_inverse_dynamics

    m = load_model(model)
    t, tau, labels = run_inverse_dynamics(m, coordinates, external_loads=external_loads, lowpass=lowpass)
    res = InverseDynamicsResult(t, tuple(labels), tau)
    if out is not None:
        res.write(out)
    return res


@dataclass(frozen=True)
class WalkSummary:
    model: str
    n_frames: int
    duration: float
    peak_moments: dict
    length_ranges: dict
    files: list
    seconds: dict


def walk_analysis(
    model: str | Path | Model | None = None,
    coordinates=None,
    *,
    external_loads: str | Path | None = None,
    out: str | Path = "bonemech_results",
) -> WalkSummary:
    """The main job on a walking trial (the bundled gait2392 walk by default):
    geometry of every muscle and inverse dynamics, written to ``out``."""
    import time as _time

    from bonemech.models import GAIT2392_COORDINATES, GAIT2392_EXTERNAL_LOADS, GAIT2392_MODEL, bundled

    if model is None:
        model = bundled(*GAIT2392_MODEL)
        coordinates = coordinates or bundled(*GAIT2392_COORDINATES)
        external_loads = external_loads or bundled(*GAIT2392_EXTERNAL_LOADS)
    if coordinates is None:
        raise DataError("walk_analysis: give the coordinates file of the trial")
    t0 = _time.perf_counter()
    m = load_model(model)
    t1 = _time.perf_counter()
    out = Path(out)
    ma = muscle_analysis(m, coordinates, out=out / "muscle_analysis")
    t2 = _time.perf_counter()
    idr = inverse_dynamics_files(m, coordinates, external_loads=external_loads, out=out / "inverse_dynamics.sto")
    t3 = _time.perf_counter()
    peaks = {lab: float(np.abs(idr.generalized_forces[:, k]).max()) for k, lab in enumerate(idr.labels)}
    ranges = {mu: (float(ma.length[:, j].min()), float(ma.length[:, j].max())) for j, mu in enumerate(ma.muscles)}
    files = sorted(str(p) for p in out.rglob("*.sto"))
    return WalkSummary(
        model=m.name,
        n_frames=int(ma.time.size),
        duration=float(ma.time[-1] - ma.time[0]),
        peak_moments=peaks,
        length_ranges=ranges,
        files=files,
        seconds={"load": t1 - t0, "geometry": t2 - t1, "inverse_dynamics": t3 - t2},
    )
