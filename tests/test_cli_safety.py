"""The command line under bad input, interrupts and unsolvable frames (issue 14's findings):
one line on stderr naming the argument or file, exit status 0 / 3 / 2 / 130, outputs that are
complete or absent, and no work before the input is known to be good."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bonemech.cli import main
from bonemech.io.outputs import MANIFEST, sha256
from bonemech.io.storage import read_storage, write_storage

BONEMECH = [sys.executable, "-m", "bonemech.cli"]


@pytest.fixture(scope="module")
def g10(gait10dof_dir):
    d = gait10dof_dir
    return dict(model=str(d / "subject01.osim"), coords=str(d / "subject01_walk_IK.mot"),
                grf=str(d / "subject01_walk_grf.xml"), reserves=str(d / "gait10dof_Reserve_Actuators.xml"))


def _so(g, out, *extra):
    return ["so", g["model"], g["coords"], "--external-loads", g["grf"], "--actuators", g["reserves"],
            "--out", str(out), *extra]


def _one_line_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1, err
    return errors[0]


def _clean_env():
    env = dict(os.environ)
    env["PYTHONWARNINGS"] = ""
    return env


# ------------------------------------------------------------------ finding 1: interrupts
def _manifest_holds(out: Path) -> dict:
    """The run.json of ``out`` and every file it lists, whole (its sha256)."""
    man = json.loads((out / MANIFEST).read_text())
    for f in man["files"]:
        assert sha256(out / f["path"]) == f["sha256"], f["path"]
    for p in out.rglob("*.sto"):
        read_storage(p)  # complete: the strict reader accepts it
    assert not list(out.rglob("*.part")) and not (out / ".bonemech.lock").exists()
    return man


def _wait_started(p, timeout=60.0):
    """Wait until the child runs bonemech's own code (numpy mapped in: bonemech.cli is imported and
    its handlers are in place). A signal during the interpreter's start-up (its site import) is
    Python's, before any program can install a handler; it is not what these tests are about."""
    maps = Path(f"/proc/{p.pid}/maps")
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and p.poll() is None:
        try:
            if "numpy" in maps.read_text():
                return
        except OSError:
            if not maps.parent.exists():
                break
        time.sleep(0.005)
    if not maps.parent.exists():  # no /proc: a fixed allowance for the start-up
        time.sleep(0.5)


def _spawn(cmd):
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_clean_env())


def _interrupt(cmd, delay, sig):
    p = _spawn(cmd)
    _wait_started(p)
    time.sleep(delay)
    p.send_signal(sig)
    _, err = p.communicate(timeout=300)
    return p.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupting_a_rerun_keeps_the_previous_result_or_completes_the_new_one(g10, tmp_path, sig):
    """Finding 1: Ctrl-C during a re-run left a 0-byte activation file beside the old force file."""
    out = tmp_path / "so"
    assert subprocess.run(BONEMECH + _so(g10, out), capture_output=True, env=_clean_env()).returncode == 0
    first = _manifest_holds(out)
    outcomes = []
    for delay in (0.0, 0.3, 0.8, 1.5, 2.5, 4.0):  # imports, model, geometry, solve, writing, after
        rc, err = _interrupt(BONEMECH + _so(g10, out), delay, sig)
        assert "Traceback" not in err and "Error" not in err.replace("error:", ""), err
        man = _manifest_holds(out)
        if man == first:  # interrupted: the previous result is whole and unchanged
            assert rc == 130, (delay, rc, err)
            assert re.search(r"^interrupted \(SIG(INT|TERM)\)", err, re.M), err
        else:  # the new run completed first (a signal after the end kills the idle interpreter)
            assert rc in (0, -sig) and man["status"] == "complete", (delay, rc, err)
            first = man
        outcomes.append(rc)
    assert 130 in outcomes


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupting_a_fresh_run_leaves_no_incomplete_file(g10, tmp_path, sig):
    """Finding 1: on a fresh run the same interrupt left a header-only or truncated .sto."""
    runs = []
    for i, delay in enumerate((0.0, 0.8, 1.6, 2.6)):
        out = tmp_path / f"so{i}"
        runs.append((_spawn(BONEMECH + _so(g10, out)), out, delay))
    for p, _, _ in runs:
        _wait_started(p)
    t0 = time.monotonic()
    for p, out, delay in runs:
        time.sleep(max(0.0, t0 + delay - time.monotonic()))
        p.send_signal(sig)
    for p, out, delay in runs:
        _, err = p.communicate(timeout=300)
        assert "Traceback" not in err, err
        if not out.exists():
            continue
        if (out / MANIFEST).exists():
            man = _manifest_holds(out)
            assert man["status"] in ("complete", "interrupted")
        else:
            assert not [q for q in out.rglob("*") if q.is_file()], "files without a manifest"


def test_interrupt_during_the_solve_keeps_the_frames_solved_so_far(g10, tmp_path, monkeypatch, capsys):
    """Interrupted runs keep what is complete, and say so."""
    import bonemech.qp.solvers as solvers  # the registry's qpsolvers entries solve each frame through it

    real = solvers.solve_standard_frame
    calls = {"n": 0}

    def stop_at_40(*a, **k):
        calls["n"] += 1
        if calls["n"] == 40:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(solvers, "solve_standard_frame", stop_at_40)
    out = tmp_path / "so"
    rc = main(_so(g10, out, "--solver", "daqp"))
    err = capsys.readouterr().err
    assert rc == 130 and "Traceback" not in err
    assert re.search(r"interrupted \(SIGINT\): kept 2 complete file\(s\) in .*frames: optimal 39, interrupted 112",
                     " ".join(err.split())), err
    man = _manifest_holds(out)
    assert man["status"] == "interrupted" and man["frames"] == {"optimal": 39, "interrupted": 112}
    for p in out.glob("*.sto"):
        st = read_storage(p)
        assert st.n_frames == 39 and any("INCOMPLETE" in c for c in st.comments)


def test_ctrl_c_in_the_first_moments_gives_no_traceback(g10, tmp_path):
    """Finding 9: Ctrl-C in the first 0.6 s gave a traceback."""
    exe = Path(sys.executable).with_name("bonemech")
    cmd = [str(exe)] if exe.exists() else BONEMECH
    for delay in (0.0, 0.1, 0.3, 0.6):
        rc, err = _interrupt(cmd + _so(g10, tmp_path / "early"), delay, signal.SIGINT)
        assert "Traceback" not in err and rc in (130, -2), (delay, rc, err)


# ---------------------------------------------------------- finding 3: near-duplicate times
@pytest.fixture(scope="module")
def dup(g10, tmp_path_factory):
    st = read_storage(g10["coords"])
    t = st.time.copy()
    t = np.insert(t, 50, t[49] + 1e-12)
    data = np.insert(st.data, 50, st.data[49] + 0.01, axis=0)
    return write_storage(tmp_path_factory.mktemp("dup") / "dup.mot", t, st.labels, data, in_degrees=True)


@pytest.mark.parametrize("cmd", ["id", "analyze", "so"])
def test_near_duplicate_time_stamps_are_refused_or_merged(g10, dup, tmp_path, capsys, cmd):
    """Finding 3: 1e-12 s apart gave pelvis_ty 6.4e18 N (id), 6.6e7 m/s (analyze), 15 distorted frames (so)."""
    out = tmp_path / ("x.sto" if cmd == "id" else "x")
    args = [cmd, g10["model"], str(dup), "--out", str(out)]
    if cmd in ("id", "so"):
        args[3:3] = ["--external-loads", g10["grf"]]
    if cmd == "so":
        args[3:3] = ["--actuators", g10["reserves"]]
    assert main(args) == 2
    line = _one_line_error(capsys.readouterr().err)
    assert "dup.mot" in line and "is only 1e-12 s after" in line and "--dedupe-time" in line
    assert not out.exists()
    rc = main(args + ["--dedupe-time"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert re.search(r"^warning: .*dup\.mot: merged 1 near-duplicate time stamp", cap.err, re.M)
    if cmd == "id":
        tau = read_storage(out)
        assert np.abs(tau.column("pelvis_ty_force")).max() < 5e3


# ------------------------------------------------------------ finding 4: model elements
def test_misspelled_mass_is_refused_on_the_command_line(g10, tmp_path, capsys):
    bad = tmp_path / "bad.osim"
    bad.write_text(Path(g10["model"]).read_text().replace("<mass>", "<mas>", 1).replace("</mass>", "</mas>", 1))
    assert main(["analyze", str(bad), g10["coords"], "--out", str(tmp_path / "a")]) == 2
    line = _one_line_error(capsys.readouterr().err)
    assert "<mas>" in line and "bad.osim" in line and re.search(r"line \d+", line) and "--lenient" in line


def test_lenient_ignores_an_unknown_element_with_one_warning(g10, tmp_path, capsys):
    odd = tmp_path / "odd.osim"
    odd.write_text(Path(g10["model"]).read_text().replace("<default_value>", "<colour>red</colour><default_value>", 1))
    assert main(["analyze", str(odd), g10["coords"], "--out", str(tmp_path / "a")]) == 2
    assert "<colour>" in _one_line_error(capsys.readouterr().err)
    assert main(["analyze", str(odd), g10["coords"], "--lenient", "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert len(re.findall(r"^warning: .*<colour>.*ignored \(lenient\)", err, re.M)) == 1


# -------------------------------------------------------- finding 5: no silent drop
def test_setup_with_bones_writes_the_bone_tables(gait2392_dir, tmp_path, capsys):
    """``so --setup ... --bones femur_r`` wrote no bone tables."""
    out = tmp_path / "so"
    rc = main(["so", "--setup", str(gait2392_dir / "setup_static_optimization.xml"), "--bones", "femur_r",
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    import pandas as pd

    df = pd.read_csv(out / "femur_r.csv")
    assert set(df["bone"]) == {"femur_r"} and df["bending"].notna().all()
    assert "femur_r: peak bending" in capsys.readouterr().out


@pytest.mark.parametrize("args, needle", [
    (["run", "--bones", "nope"], "'nope' is not a body"),
    (["run", "--bones", "femur_r", "femur_r"], "--bones: 'femur_r' is given twice"),
    (["so", "M", "C", "--cost", "activation", "activation"], "--cost: 'activation' is given twice"),
    (["analyze", "M", "C", "--coords", "knee_angle_r", "knee_angle_r"], "--coords: 'knee_angle_r' is given twice"),
])
def test_unknown_and_duplicate_names_are_errors(g10, tmp_path, capsys, monkeypatch, args, needle):
    import bonemech.geometry.paths as paths

    monkeypatch.setattr(paths, "muscle_geometry", lambda *a, **k: pytest.fail("work was done on bad input"))
    args = [g10["model"] if a == "M" else g10["coords"] if a == "C" else a for a in args]
    assert main(args + ["--out", str(tmp_path / "o")]) == 2
    assert needle in _one_line_error(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def test_forces_covering_part_of_the_motion_need_a_time_range(g10, tmp_path, capsys):
    out = tmp_path / "so"
    assert main(_so(g10, out)) == 0
    forces = next(out.glob("*_force.sto"))
    st = read_storage(forces)
    part = write_storage(tmp_path / "part.sto", st.time[:30], st.labels, st.data[:30])
    capsys.readouterr()
    base = ["bones", g10["model"], g10["coords"], "--forces", str(part), "--actuators", g10["reserves"],
            "--external-loads", g10["grf"], "--bones", "femur_r", "--stations", "5", "--out", str(tmp_path / "b")]
    assert main(base) == 2
    line = _one_line_error(capsys.readouterr().err)
    assert "the forces cover" in line and "--time-range" in line
    assert main(base + ["--time-range", str(st.time[0]), str(st.time[29])]) == 0


# ---------------------------------------------------------- finding 6: units and ranges
def test_a_knee_at_minus_1000_degrees_is_reported_once(g10, tmp_path, capsys):
    st = read_storage(g10["coords"])
    data = st.data.copy()
    data[60, st.index("knee_angle_r")] = -1000.0
    p = write_storage(tmp_path / "knee.mot", st.time, st.labels, data, in_degrees=True)
    for cmd, out in (("id", tmp_path / "id.sto"), ("analyze", tmp_path / "an")):
        assert main([cmd, g10["model"], str(p), "--out", str(out)]) == 0
        err = capsys.readouterr().err
        warns = [ln for ln in err.splitlines() if ln.startswith("warning:")]
        assert len(warns) == 1 and "knee_angle_r" in warns[0] and f"t = {st.time[60]:.6g} s" in warns[0], err
        assert "UserWarning" not in err and ".py:" not in err  # one formatter, no source paths


def test_radians_in_a_degrees_file_give_a_units_hint(g10, tmp_path, capsys):
    st = read_storage(g10["coords"])
    from bonemech.io.osim import read_osim

    m = read_osim(g10["model"])
    data = st.data.copy()
    for c in m.coordinates:
        if c.is_rotational and st.has(c.name):
            data[:, st.index(c.name)] = np.deg2rad(data[:, st.index(c.name)])
    p = write_storage(tmp_path / "rad.mot", st.time, st.labels, data, in_degrees=True)
    main(_so(g10, tmp_path / "so")[:2] + [str(p)] + _so(g10, tmp_path / "so")[3:])
    err = capsys.readouterr().err
    assert re.search(r"^warning: .*rad\.mot: the header says inDegrees=yes.*set 'inDegrees=no'", err, re.M)


def test_zero_length_path_is_reported(gait10dof_dir, g10, tmp_path, capsys):
    from tests.geometry.test_sanity import zero_length_model

    p = zero_length_model(gait10dof_dir, tmp_path)
    assert main(["analyze", str(p), g10["coords"], "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert re.search(r"^warning: muscle 'hamstrings_r': path length 0 m", err, re.M)


# ----------------------------------------------------------------- finding 7: stale outputs
def test_a_rerun_removes_the_previous_runs_bone_tables(g10, tmp_path, capsys):
    out = tmp_path / "so"
    assert main(_so(g10, out, "--bones", "femur_r", "--stations", "5")) == 0
    assert (out / "femur_r.csv").exists() and (out / "femur_r_profile.png").exists()
    assert main(_so(g10, out)) == 0
    assert not list(out.glob("femur_r*"))
    man = _manifest_holds(out)
    assert man["replaced_previous_run"] and sorted(f["path"] for f in man["files"]) == sorted(
        p.name for p in out.glob("*.sto"))


# ------------------------------------------------------------- finding 9: one-line errors
FOLDER_COMMANDS = {
    "run": lambda g: ["run"],
    "analyze": lambda g: ["analyze", g["model"], g["coords"]],
    "muscles": lambda g: ["muscles", g["model"], g["coords"]],
    "so": lambda g: _so(g, "x")[:-2],
    "bones": lambda g: ["bones", g["model"], g["coords"], "--forces", g["coords"]],
    "collapse": lambda g: ["collapse", g["model"], "--pose", g["coords"] + "@0.5"],
    "standing": lambda g: ["standing"],
}


@pytest.mark.parametrize("cmd", sorted(FOLDER_COMMANDS))
def test_out_pointing_to_a_file_or_an_unwritable_folder_is_one_line(g10, tmp_path, capsys, monkeypatch, cmd):
    import bonemech.geometry.paths as paths

    monkeypatch.setattr(paths, "muscle_geometry", lambda *a, **k: pytest.fail("work was done on bad input"))
    f = tmp_path / "a_file"
    f.write_text("x")
    assert main(FOLDER_COMMANDS[cmd](g10) + ["--out", str(f)]) == 2
    line = _one_line_error(capsys.readouterr().err)
    assert "a_file" in line and "not a folder" in line
    bad = "/proc/bonemech_out" if os.geteuid() == 0 else "/bonemech_no_permission/out"
    assert main(FOLDER_COMMANDS[cmd](g10) + ["--out", bad]) == 2
    assert bad in _one_line_error(capsys.readouterr().err)


def test_setup_with_only_a_states_file_is_one_line(gait2392_dir, tmp_path, capsys):
    text = (gait2392_dir / "setup_static_optimization.xml").read_text()
    text = re.sub(r"<coordinates_file>[^<]*</coordinates_file>", "<coordinates_file />", text)
    text = re.sub(r"<states_file>[^<]*</states_file>|<states_file\s*/>",
                  f"<states_file>{gait2392_dir / 'subject01_walk1_RRA_Kinematics_q.sto'}</states_file>", text)
    setup = tmp_path / "setup.xml"
    for name in ("subject01_simbody_adjusted.osim", "gait2392_SO_weak_Residual_Actuators.xml", "subject01_walk1_grf.xml",
                 "subject01_walk1_grf.mot", "subject01_walk1_RRA_Kinematics_q.sto"):
        (tmp_path / name).write_bytes((gait2392_dir / name).read_bytes())
    setup.write_text(text)
    assert main(["so", "--setup", str(setup), "--out", str(tmp_path / "o")]) == 2
    line = _one_line_error(capsys.readouterr().err)
    assert "states_file" in line and "coordinates_file" in line


@pytest.mark.parametrize("extra, needle", [
    (["--cost", "activation:p=1e6"], "p = 1e+06 is too large"),
    (["--bones", "femur_r", "--stations", "100000"], "--stations"),
])
def test_absurd_option_values_are_one_line(g10, tmp_path, capsys, extra, needle):
    args = _so(g10, tmp_path / "o", *extra)
    if "--stations" in extra:
        args = [a if a != "--stations" else "--stations" for a in args]
    assert main(args) == 2
    assert needle.replace("--stations", "stations") in _one_line_error(capsys.readouterr().err)


def test_absurd_station_count_for_bones_is_one_line(g10, tmp_path, capsys):
    assert main(["bones", g10["model"], g10["coords"], "--forces", g10["coords"], "--stations", "100000",
                 "--out", str(tmp_path / "b")]) == 2
    assert "stations" in _one_line_error(capsys.readouterr().err)


# --------------------------------------------------------------- finding 10: exit status
@pytest.fixture(scope="module")
def weak_files(gait10dof_dir, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("weak_cli")
    text = (gait10dof_dir / "subject01.osim").read_text()
    text = re.sub(r"<max_isometric_force>\s*([0-9.eE+-]+)\s*</max_isometric_force>",
                  lambda mm: f"<max_isometric_force>{0.5 * float(mm.group(1))}</max_isometric_force>", text)
    (tmp / "weak.osim").write_text(text)
    from bonemech.io.actuators import ActuatorSet, read_actuators, write_actuators

    acts = read_actuators(gait10dof_dir / "gait10dof_Reserve_Actuators.xml")
    keep = tuple(a for a in acts.actuators if a.name in ("FX", "FY", "MZ", "lumbar_extension_reserve"))
    return tmp / "weak.osim", write_actuators(tmp / "residuals.xml", ActuatorSet(keep, name="residuals"))


def test_exit_status_3_with_the_count_when_frames_have_no_solution(g10, weak_files, tmp_path, capsys):
    model, residuals = weak_files
    rc = main(["so", str(model), g10["coords"], "--external-loads", g10["grf"], "--actuators", str(residuals),
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 3
    m = re.search(r"bonemech: (\d+) of 151 frames have no solution", err)
    assert m and 0 < int(m.group(1)) < 151
    man = json.loads((tmp_path / "o" / MANIFEST).read_text())
    assert man["frames"]["optimal"] == 151 - int(m.group(1))


def test_exit_status_3_when_no_frame_is_solved(g10, tmp_path, capsys):
    """Finding 10: exit status 0 when no frame was solved."""
    rc = main(["so", g10["model"], g10["coords"], "--out", str(tmp_path / "o")])  # no residuals: nothing balances
    assert rc == 3
    assert "151 of 151 frames have no solution (none solved)" in capsys.readouterr().err


def test_all_frames_solved_is_exit_status_0(g10, tmp_path, capsys):
    assert main(_so(g10, tmp_path / "o")) == 0
    assert "have no solution" not in capsys.readouterr().err


# ------------------------------------------------------------ bad input costs no work
@pytest.mark.parametrize("what", ["external-loads", "actuators"])
def test_bad_loads_or_actuators_fail_before_any_geometry_or_dynamics(tmp_path, capsys, monkeypatch, what):
    """``bonemech run`` with a bad --external-loads or --actuators failed after 6-9 s of work."""
    import bonemech.geometry.paths as paths
    import bonemech.mechanics.inverse_dynamics as idyn
    from bonemech.models import GAIT2392_ACTUATORS, GAIT2392_EXTERNAL_LOADS, bundled

    for mod, name in ((paths, "muscle_geometry"), (idyn, "inverse_dynamics"), (idyn, "body_motion")):
        monkeypatch.setattr(mod, name, lambda *a, **k: pytest.fail("work was done on bad input"))
    if what == "external-loads":
        bad = tmp_path / "grf.xml"
        bad.write_text(bundled(*GAIT2392_EXTERNAL_LOADS).read_text().replace("calcn_r", "calcn_x", 1)
                       .replace("subject01_walk1_grf.mot", str(bundled(*GAIT2392_EXTERNAL_LOADS).with_suffix(".mot"))))
        needle = "'calcn_x'"
    else:
        bad = tmp_path / "acts.xml"
        bad.write_text(bundled(*GAIT2392_ACTUATORS).read_text().replace("</ForceSet>", "", 1))
        needle = "malformed XML"
    from bonemech.models import GAIT2392_COORDINATES, GAIT2392_MODEL

    args = ["run", str(bundled(*GAIT2392_MODEL)), str(bundled(*GAIT2392_COORDINATES)), f"--{what}", str(bad),
            "--out", str(tmp_path / "o")]
    if what == "actuators":
        args += ["--external-loads", str(bundled(*GAIT2392_EXTERNAL_LOADS))]
    assert main(args) == 2
    line = _one_line_error(capsys.readouterr().err)
    assert needle in line and bad.name in line
    assert not (tmp_path / "o").exists()
