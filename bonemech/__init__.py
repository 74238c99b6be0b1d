"""bonemech: static optimization and long-bone section loads from OpenSim models."""

from bonemech.errors import BonemechError, DataError, InfeasibleFrameError, ModelError, SolverError

__version__ = "0.1.0"

__all__ = [
    "BonemechError",
    "DataError",
    "InfeasibleFrameError",
    "ModelError",
    "SolverError",
]
