"""Every public result type shares one convention (docs/conventions.md, "Results"):

- ``result.write(out)`` writes into the folder ``out`` the files the command line / workflow
  writes for that result, with the same names and bytes, and returns them as a list of Paths;
- ``result.to_dataframe()`` is a pandas DataFrame, time first, whose numbers are the result's arrays.

Each result comes from a small real run on the bundled gait2392 walk (or the bundled standing
recording, the mid-stance pose, the tiny knee model of the Monte Carlo tests). The files the run
itself wrote are the reference for ``write``: a second writer, or a changed byte, fails here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import bonemech as bm
from bonemech.models import (GAIT2392_ACTUATORS, GAIT2392_COORDINATES, GAIT2392_EXTERNAL_LOADS, GAIT2392_MODEL,
                             bundled)

MODEL = bundled(*GAIT2392_MODEL)
WALK = bundled(*GAIT2392_COORDINATES)
GRF = bundled(*GAIT2392_EXTERNAL_LOADS)
ACTS = bundled(*GAIT2392_ACTUATORS)
TR = (0.6, 0.66)  # a few frames of stance


def _contents(files) -> dict[str, bytes]:
    return {Path(f).name: Path(f).read_bytes() for f in files}


def check_write(result, out: Path, reference=None, **kw) -> list[Path]:
    """``result.write(out, **kw)`` returns existing Paths under ``out``; with ``reference`` (the
    files the run wrote), the same names with the same bytes."""
    files = result.write(out, **kw)
    assert isinstance(files, list) and files
    for f in files:
        assert isinstance(f, Path), f
        assert f.is_file(), f
        assert out in f.parents or f == out, f
    if reference is not None:
        got, want = _contents(files), _contents(reference)
        assert sorted(got) == sorted(want)
        assert [k for k in want if got[k] != want[k]] == []
    return files


def frame_of(df: pd.DataFrame) -> None:
    assert isinstance(df, pd.DataFrame)
    assert df.columns[0] == "time"


# ------------------------------------------------------------------ static optimization and bones
@pytest.fixture(scope="module")
def so(tmp_path_factory):
    d = tmp_path_factory.mktemp("so")
    run = bm.static_optimization(MODEL, WALK, external_loads=GRF, actuators=ACTS, time_range=TR, bones=["femur_r"],
                                 out=d, progress=False)
    return run, d


def test_static_optimization_run(so, tmp_path):
    run, d = so
    assert run.files and run.name
    files = check_write(run, tmp_path / "again", run.files)
    assert {f.suffix for f in files} == {".sto", ".csv", ".png"}
    res = run.result
    df = run.to_dataframe()
    frame_of(df)
    np.testing.assert_array_equal(df["time"].to_numpy(), res.time)
    for j, m in enumerate(res.muscle_names):
        np.testing.assert_array_equal(df[f"activation/{m}"].to_numpy(), res.activations[:, j])
        np.testing.assert_array_equal(df[f"force/{m}"].to_numpy(), res.forces[:, j])
    for j, a in enumerate(res.actuator_names):
        np.testing.assert_array_equal(df[f"actuator_force/{a}"].to_numpy(), res.reserve_forces[:, j])
    assert list(df["status"]) == list(res.status)


def test_static_optimization_result(so, tmp_path):
    run, d = so
    sto = [f for f in run.files if f.suffix == ".sto"]
    check_write(run.result, tmp_path / "res", sto, name=run.name)
    (a, f) = run.result.write(tmp_path / "plain")
    assert a.name == "bonemech_StaticOptimization_activation.sto" and f.name.endswith("_force.sto")
    with pytest.raises(bm.DataError, match="a file; give the folder"):
        run.result.write(a)


def test_section_loads(so, tmp_path):
    run, d = so
    sl = run.sections
    check_write(sl, tmp_path / "tables", [d / "femur_r.csv"])
    df = sl.to_dataframe()
    frame_of(df)
    F, nb, S, _ = sl.loads.shape
    assert len(df) == F * nb * S
    np.testing.assert_array_equal(df["time"].to_numpy(), np.repeat(sl.time, nb * S))
    for k, c in enumerate(("shear_x", "shear_y", "axial", "bending_x", "bending_y", "torsion")):
        np.testing.assert_array_equal(df[c].to_numpy(), sl.loads[..., k].reshape(-1))


@pytest.fixture(scope="module")
def bones(so, tmp_path_factory):
    run, d = so
    forces = next(f for f in run.files if f.name.endswith("_StaticOptimization_force.sto"))
    out = tmp_path_factory.mktemp("bones")
    rep = bm.section_loads(MODEL, WALK, forces, external_loads=GRF, actuators=ACTS, bones=["femur_r", "tibia_r"],
                           time_range=TR, units="BW", out=out)
    return rep, forces


def test_bone_loads_report(bones, tmp_path):
    rep, _ = bones
    assert rep.units == "BW" and rep.files
    files = check_write(rep, tmp_path / "again", rep.files)
    assert "bone_summary.csv" in {f.name for f in files}
    assert "axial [BW]" in (tmp_path / "again" / "femur_r.csv").read_text().splitlines()[0]
    df = rep.to_dataframe()
    frame_of(df)
    assert df.attrs["units"]["force"] == "BW"
    sl = rep.sections
    np.testing.assert_allclose(df["axial"].to_numpy(), sl.loads[..., 2].reshape(-1) / sl.body_weight, rtol=1e-13)
    np.testing.assert_array_equal(rep.to_dataframe(units="N")["axial"].to_numpy(), sl.loads[..., 2].reshape(-1))


def test_joint_reactions(bones, tmp_path):
    from bonemech.workflows import JointReactions

    _, forces = bones
    target = tmp_path / "joint_reactions.sto"
    jr = bm.joint_reactions(MODEL, WALK, forces, external_loads=GRF, actuators=ACTS, time_range=TR, out=target)
    assert isinstance(jr, JointReactions)
    t, reactions = jr  # unpacks as before
    assert t is jr.time and [r.joint for r in reactions] == ["hip_r", "knee_r", "ankle_r"]
    check_write(jr, tmp_path / "folder", [target])
    (f,) = jr.write(tmp_path / "named.sto")
    assert f.name == "named.sto" and f.read_bytes() == target.read_bytes()
    df = jr.to_dataframe()
    frame_of(df)
    np.testing.assert_array_equal(df["time"].to_numpy(), t)
    for r in reactions:
        stem = f"{r.joint}_on_{r.on_body}_in_{r.in_frame}"
        for k, c in enumerate("xyz"):
            np.testing.assert_array_equal(df[f"{stem}_f{c}"].to_numpy(), r.force[:, k])
            np.testing.assert_array_equal(df[f"{stem}_m{c}"].to_numpy(), r.moment[:, k])
            np.testing.assert_array_equal(df[f"{stem}_p{c}"].to_numpy(), r.point[:, k])
    assert jr.reaction("knee_r") is reactions[1]
    with pytest.raises(bm.DataError, match="no joint 'elbow'"):
        jr.reaction("elbow")


# ------------------------------------------------------------------ per-trial workflows
def test_inverse_dynamics_result(tmp_path):
    from bonemech.workflows import inverse_dynamics_files

    target = tmp_path / "id.sto"
    res = inverse_dynamics_files(MODEL, WALK, external_loads=GRF, out=target)
    files = check_write(res, tmp_path / "folder", None)
    assert [f.name for f in files] == ["inverse_dynamics.sto"] and files[0].read_bytes() == target.read_bytes()
    df = res.to_dataframe()
    frame_of(df)
    np.testing.assert_array_equal(df[list(res.labels)].to_numpy(), res.generalized_forces)


def test_muscle_analysis(tmp_path):
    from bonemech.workflows import muscle_analysis

    res = muscle_analysis(MODEL, WALK, coords=["hip_flexion_r", "knee_angle_r"], out=tmp_path / "ma")
    ref = sorted((tmp_path / "ma").glob("*.sto"))
    check_write(res, tmp_path / "again", ref)
    df = res.to_dataframe()
    frame_of(df)
    F, M = res.length.shape
    assert len(df) == F * M and list(df["muscle"][:M]) == list(res.muscles)
    np.testing.assert_array_equal(df["length"].to_numpy(), res.length.reshape(-1))
    np.testing.assert_array_equal(df["speed"].to_numpy(), res.speed.reshape(-1))
    np.testing.assert_array_equal(df["moment_arm/knee_angle_r"].to_numpy(), res.moment_arms[:, :, 1].reshape(-1))


def test_muscle_report(tmp_path):
    from bonemech.workflows import muscle_report

    rep = muscle_report(MODEL, WALK, out=tmp_path / "muscles")
    assert len(rep.files) == 6
    check_write(rep, tmp_path / "again", list(rep.files))
    df = rep.to_dataframe()
    frame_of(df)
    np.testing.assert_array_equal(df["force_max"].to_numpy(), rep.bounds.force_max.reshape(-1))
    np.testing.assert_array_equal(df["active_capacity"].to_numpy(), rep.bounds.active_capacity.reshape(-1))
    np.testing.assert_array_equal(df["passive_force"].to_numpy(), rep.diagnostics.passive_force.reshape(-1))


# ------------------------------------------------------------------ studies
def test_passive(tmp_path, capsys):
    from bonemech.cli import main
    from bonemech.studies.passive import compare_passive

    coords = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    r = bm.passive_diagnostics(MODEL, WALK, coordinates=coords, time_range=TR)
    files = check_write(r, tmp_path / "one", None, top=3)
    assert sorted(f.name for f in files) == sorted(["passive_moments.csv"] + [f"top_{r.model}_{c}.csv" for c in coords])
    df = r.to_dataframe()
    np.testing.assert_array_equal(df["passive_moment"].to_numpy(), r.passive_moment.reshape(-1))
    np.testing.assert_array_equal(df["value"].to_numpy(), np.rad2deg(r.q).reshape(-1))
    np.testing.assert_array_equal(df["time"].to_numpy(), np.repeat(r.time, len(coords)))
    # the comparison writes what the CLI writes
    cli = tmp_path / "cli"
    assert main(["passive", str(MODEL), "--motion", str(WALK), "--out", str(cli)]) == 0
    cmp = compare_passive({Path(MODEL).stem: MODEL}, WALK)
    check_write(cmp, tmp_path / "cmp", sorted(cli.iterdir()))
    assert "passive_moments.png" not in {f.name for f in cmp.write(tmp_path / "no_figures", figures=False)}
    pd.testing.assert_frame_equal(cmp.to_dataframe(), next(iter(cmp.results.values())).to_dataframe())


def test_standing(tmp_path):
    d = tmp_path / "run"
    r = bm.standing_analysis(out=d)
    ref = sorted(p for p in d.iterdir() if p.name != "run.json")
    check_write(r, tmp_path / "again", ref)
    df = r.to_dataframe()
    frame_of(df)
    for j, m in enumerate(r.muscles):
        np.testing.assert_array_equal(df[f"force/{m}"].to_numpy(), r.force[:, j])
        np.testing.assert_array_equal(df[f"excitation/{m}"].to_numpy(), r.excitation[:, j])
    for i, b in enumerate(r.bones):
        np.testing.assert_array_equal(df[f"bending/{b}/{r.stations[-1]:.3f}"].to_numpy(), r.bending[:, i, -1])


def test_collapse(tmp_path):
    from bonemech.studies.collapse import collapse_search

    d = tmp_path / "run"
    r = collapse_search(MODEL, "midstance", actuators=ACTS, out=d, progress=False)
    check_write(r, tmp_path / "again", [f for f in r.files if f.name != "run.json"])
    df = r.to_dataframe(activations=True)
    np.testing.assert_array_equal(df["factor"].to_numpy(), r.factors)
    j = r.setup.muscle_names[0]
    np.testing.assert_array_equal(df[f"activation/{j}"].to_numpy(), r.activations[:, 0])


def test_montecarlo(tmp_path):
    from bonemech.io.storage import write_storage
    from bonemech.studies.montecarlo import SAMPLE_COLUMNS
    from tests.studies._knee_model import write_knee_model

    p = write_knee_model(tmp_path)
    write_storage(tmp_path / "ref.sto", np.array([0.0, 3.0]), ["knee_extension_moment"], np.array([[40.0], [30.0]]))
    study = dict(knee="knee", hip="", pelvis="", coordinates=["knee"], frames=11, max_samples=120, min_samples=120,
                 batch_size=60, seed=5, reference=str(tmp_path / "ref.sto"),
                 perturbations={"knee_flexors": {"max_isometric_force": [40, 100]}})
    d = tmp_path / "run"
    r = bm.run_montecarlo(p, study, out=d, scheduler="none", progress=False, figures=False)
    files = check_write(r, tmp_path / "again", [f for f in r.files if f.parent == d], figures=False)
    assert {"samples.csv", "study.json"} <= {f.name for f in files}
    df = r.to_dataframe()
    assert isinstance(df, pd.DataFrame) and list(df.columns[-len(SAMPLE_COLUMNS):]) == list(SAMPLE_COLUMNS)
    cols = list(r.spec.space.columns)
    np.testing.assert_array_equal(df[cols].to_numpy(float), r.samples[cols].to_numpy(float))
    back = pd.read_csv(tmp_path / "again" / "samples.csv")
    np.testing.assert_allclose(back[cols].to_numpy(float), df[cols].to_numpy(float), rtol=1e-9)


def test_batch(tmp_path):
    from bonemech.batches import SUMMARY

    table = tmp_path / "trials.csv"
    pd.DataFrame([dict(name="w0", model=MODEL, coordinates=WALK, external_loads=GRF, actuators=ACTS, t0="0.600",
                       t1="0.604", bones="")]).to_csv(table, index=False)
    d = tmp_path / "run"
    r = bm.batch(table, out=d, scheduler="none", progress=False)
    check_write(r, tmp_path / "again", [d / SUMMARY])
    df = r.to_dataframe()
    assert list(df["trial"]) == ["w0"] and int(df["frames"].iloc[0]) == 5
    pd.testing.assert_frame_equal(df, r.summary)


def test_criteria_result_table():
    from bonemech.studies.criteria import CriteriaResult

    table = pd.DataFrame({"model": ["a", "a"], "criterion": ["J2", "J10"], "on_off": [81.0, 77.5], "r": [0.7, 0.6]})
    r = CriteriaResult(None, table, None, None, None, None, {}, {}, (), {})
    df = r.to_dataframe()
    pd.testing.assert_frame_equal(df, table)
    df.loc[0, "r"] = 0.0  # a copy: the result's table stays as it is
    assert r.table.loc[0, "r"] == 0.7
