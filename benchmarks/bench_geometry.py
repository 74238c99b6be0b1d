"""Geometry of the gait2392 walk: bonemech vs OpenSim's MuscleAnalysis, same frames.

bonemech: musculotendon lengths, lengthening speeds and moment arms of all 92
muscles about all 23 coordinates, for the 1500 frames of the RRA kinematics.
OpenSim 4.6: AnalyzeTool with a MuscleAnalysis (lengths and moment arms about
all coordinates) on a subset of the frames, scaled to 1500 frames.

Run: python benchmarks/bench_geometry.py [--opensim-frames N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from _common import median_time, shared_data

SETUP = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
  <AnalyzeTool name="bench">
    <model_file>{model}</model_file>
    <replace_force_set>false</replace_force_set>
    <results_directory>{out}</results_directory>
    <output_precision>8</output_precision>
    <initial_time>{t0}</initial_time>
    <final_time>{t1}</final_time>
    <solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
    <AnalysisSet name="Analyses"><objects>
      <MuscleAnalysis name="MuscleAnalysis">
        <on>true</on><start_time>{t0}</start_time><end_time>{t1}</end_time><step_interval>1</step_interval>
        <in_degrees>true</in_degrees>
        <muscle_list>all</muscle_list>
        <moment_arm_coordinate_list>all</moment_arm_coordinate_list>
        <compute_moments>false</compute_moments>
      </MuscleAnalysis>
    </objects></AnalysisSet>
    <coordinates_file>{coords}</coordinates_file>
    <lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>
  </AnalyzeTool>
</OpenSimDocument>
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--opensim-frames", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    d = shared_data() / "opensim" / "gait2392"
    from bonemech.geometry.paths import muscle_geometry
    from bonemech.io.motion import read_motion
    from bonemech.io.osim import read_osim

    model = read_osim(d / "subject01_simbody_adjusted.osim")
    mo = read_motion(model, d / "subject01_walk1_RRA_Kinematics_q.sto")
    n = mo.time.size
    med, runs = median_time(lambda: muscle_geometry(model, mo.q, mo.qdot), repeat=args.repeat)
    print(f"bonemech geometry, {n} frames x {model.n_muscles} muscles x {model.n_coordinates} coordinates: "
          f"median {med:.3f} s (runs: {', '.join(f'{r:.3f}' for r in runs)})")

    import opensim as osim

    tmp = Path(tempfile.mkdtemp(prefix="bm_bench_"))
    for f in ("subject01_simbody_adjusted.osim", "subject01_walk1_RRA_Kinematics_q.sto"):
        shutil.copy(d / f, tmp / f)
    k = min(args.opensim_frames, n)
    t0, t1 = float(mo.time[0]), float(mo.time[k - 1])
    setup = tmp / "setup_ma.xml"
    setup.write_text(SETUP.format(model=tmp / "subject01_simbody_adjusted.osim", out=tmp / "out", t0=t0, t1=t1,
                                  coords=tmp / "subject01_walk1_RRA_Kinematics_q.sto"))
    cwd = os.getcwd()
    os.chdir(tmp)
    try:
        tool = osim.AnalyzeTool(str(setup))
        t = time.perf_counter()
        tool.run()
        os_time = time.perf_counter() - t
    finally:
        os.chdir(cwd)
    scaled = os_time * n / k
    print(f"OpenSim 4.6 MuscleAnalysis, {k} frames: {os_time:.2f} s -> {scaled:.1f} s scaled to {n} frames")
    print(f"ratio OpenSim / bonemech: {scaled / med:.0f}x")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
