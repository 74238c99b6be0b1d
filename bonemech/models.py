"""Bundled models and trials (see models/ in the repository and its credits)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from bonemech.errors import DataError


def bundled_dir() -> Path:
    """Folder of the bundled models (installed as the package ``bonemech.bundled``)."""
    try:
        root = resources.files("bonemech.bundled")
    except ModuleNotFoundError:  # running from a source tree without installing
        root = Path(__file__).resolve().parents[1] / "models"
    return Path(str(root))


def bundled(*parts: str) -> Path:
    """Path of a bundled file, e.g. ``bundled("gait2392", "subject01_simbody_adjusted.osim")``."""
    p = bundled_dir().joinpath(*parts)
    if not p.exists():
        raise DataError(f"bundled file {'/'.join(parts)} not found in {bundled_dir()}; reinstall bonemech")
    return p


GAIT2392_MODEL = ("gait2392", "subject01_simbody_adjusted.osim")
GAIT2392_COORDINATES = ("gait2392", "subject01_walk1_RRA_Kinematics_q.sto")
GAIT2392_EXTERNAL_LOADS = ("gait2392", "subject01_walk1_grf.xml")
GAIT2392_ACTUATORS = ("gait2392", "gait2392_SO_weak_Residual_Actuators.xml")
