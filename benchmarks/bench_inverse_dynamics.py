"""Inverse dynamics of the gait2392 walk (1500 frames): bonemech vs OpenSim's InverseDynamicsTool.

Run: python benchmarks/bench_inverse_dynamics.py
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

from _common import median_time, shared_data


def main():
    d = shared_data() / "opensim" / "gait2392"
    from bonemech.io.external_loads import read_external_loads
    from bonemech.io.motion import read_motion
    from bonemech.io.osim import read_osim
    from bonemech.mechanics.inverse_dynamics import inverse_dynamics

    model = read_osim(d / "subject01_simbody_adjusted.osim")
    loads = read_external_loads(d / "subject01_walk1_grf.xml")

    def run():
        mo = read_motion(model, d / "subject01_walk1_RRA_Kinematics_q.sto")
        inverse_dynamics(model, mo.q, mo.qdot, mo.qddot, time=mo.time, external_loads=loads)

    med, runs = median_time(run, repeat=7)
    print(f"bonemech inverse dynamics, 1500 frames (splines + ID): median {med:.3f} s")

    import opensim as osim

    tmp = Path(tempfile.mkdtemp(prefix="bm_bench_id_"))
    for f in d.iterdir():
        if f.is_file():
            shutil.copy(f, tmp / f.name)
    cwd = os.getcwd()
    os.chdir(tmp)
    try:
        times = []
        for _ in range(3):
            tool = osim.InverseDynamicsTool(str(tmp / "setup_inverse_dynamics.xml"))
            t = time.perf_counter()
            tool.run()
            times.append(time.perf_counter() - t)
    finally:
        os.chdir(cwd)
    times.sort()
    os_med = times[1]
    print(f"OpenSim 4.6 InverseDynamicsTool, 1500 frames: median {os_med:.3f} s")
    print(f"ratio OpenSim / bonemech: {os_med / med:.1f}x")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
