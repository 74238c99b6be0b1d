"""Forward-kinematics passes of one static-optimization run with bones (by hand:
``python benchmarks/fk_passes.py``; on an older checkout, ``PYTHONPATH=<its root>`` runs it there).

Counts the calls of :func:`bonemech.geometry.kinematics.forward_kinematics` (and the frames each
covers) during ``bm.static_optimization`` on the bundled gait2392 walk, 0.6-0.7 s, with the
femur and tibia, for OpenSim's cost and for the bending cost, given paths and given a Trial.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import bonemech as bm
import bonemech.bones.section_loads  # noqa: F401 (every module that imports forward_kinematics, loaded first)
import bonemech.geometry.kinematics as kinematics
import bonemech.geometry.paths  # noqa: F401
import bonemech.mechanics.inverse_dynamics  # noqa: F401
import bonemech.workflows  # noqa: F401

GAIT = Path(__file__).resolve().parents[1] / "models" / "gait2392"
CALLS: list[int] = []
_ORIGINAL = kinematics.forward_kinematics


def _counting(model, q, **kw):
    CALLS.append(np.asarray(q).shape[0])
    return _ORIGINAL(model, q, **kw)


def main() -> None:
    for name, mod in list(sys.modules.items()):
        if name.startswith("bonemech") and getattr(mod, "forward_kinematics", None) is _ORIGINAL:
            mod.forward_kinematics = _counting
    model = GAIT / "subject01_simbody_adjusted.osim"
    walk = GAIT / "subject01_walk1_RRA_Kinematics_q.sto"
    grf = GAIT / "subject01_walk1_grf.xml"
    kw = dict(actuators=GAIT / "gait2392_SO_weak_Residual_Actuators.xml", bones=["femur_r", "tibia_r"],
              progress=False)
    for cost in (None, "activation:p=2 bending"):
        CALLS.clear()
        run = bm.static_optimization(model, walk, external_loads=grf, time_range=(0.6, 0.7), cost=cost, **kw)
        print(f"paths, cost {run.spec!r}: {len(CALLS)} forward-kinematics calls, frames per call {CALLS}")
        if "Trial" not in bm.__all__:  # a version before the Trial
            continue
        CALLS.clear()
        trial = bm.Trial(model, walk, grf, time_range=(0.6, 0.7))
        run = bm.static_optimization(trial, cost=cost, **kw)
        print(f"Trial, cost {run.spec!r}: {len(CALLS)} forward-kinematics calls, frames per call {CALLS}")


if __name__ == "__main__":
    main()
