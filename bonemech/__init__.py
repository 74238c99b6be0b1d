"""bonemech: static optimization and long-bone section loads from OpenSim models.

The public API is the few names in ``__all__``, used as ``import bonemech as bm``::

    trial = bm.Trial("model.osim", "walk.mot", external_loads="grf.xml")
    run = bm.static_optimization(trial, bones=["femur_r"])

Each entry point takes a path or the loaded object (see :mod:`bonemech.api`). The functions are
imported on first use (module ``__getattr__``), so ``import bonemech`` loads neither numpy's
heavier companions nor the computation modules.
"""

from bonemech.errors import ArgumentError, BonemechError, DataError, InfeasibleFrameError, ModelError, SolverError

from bonemech._version import __version__

#: the curated entry points, all in :mod:`bonemech.api`
_API = (
    "read_model",
    "read_motion",
    "read_external_loads",
    "Trial",
    "muscle_geometry",
    "inverse_dynamics",
    "force_bounds",
    "static_optimization",
    "section_loads",
    "joint_reactions",
    "standing_analysis",
    "collapse_search",
    "passive_diagnostics",
    "run_criteria_study",
    "run_montecarlo",
)

__all__ = [
    *_API,
    "ArgumentError",
    "BonemechError",
    "DataError",
    "InfeasibleFrameError",
    "ModelError",
    "SolverError",
    "batch",
]


def __getattr__(name: str):
    if name in _API:
        from bonemech import api

        value = getattr(api, name)
        globals()[name] = value  # later look-ups skip this function
        return value
    if name == "batch":  # many trials (bonemech.batches); Dask is imported only then
        from bonemech.batches import batch

        globals()[name] = batch
        return batch
    raise AttributeError(f"module 'bonemech' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
