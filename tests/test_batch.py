"""bonemech batch / bm.batch: many trials on the Dask layer.

The twenty trials are 5-frame windows spread over the bundled gait2392 walk (one with the
section loads of femur_r), each with joint reactions. Outputs must be byte-identical whether
the batch runs in-process, on a local cluster of one or two workers, or on a cluster started
as separate ``dask scheduler`` / ``dask worker`` processes.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import bonemech as bm
from bonemech.batches import SUMMARY, read_trials
from bonemech.errors import DataError, Interrupted
from bonemech.models import (GAIT2392_ACTUATORS, GAIT2392_COORDINATES, GAIT2392_EXTERNAL_LOADS, GAIT2392_MODEL,
                             bundled)

BIN = Path(sys.executable).parent
N_TRIALS = 20


def _walk_rows(n: int, *, bones_at=(5,), frames: int = 5) -> list[dict]:
    rows = []
    for k in range(n):
        t0 = 0.55 + 0.07 * k
        rows.append(dict(name=f"w{k:02d}", model=bundled(*GAIT2392_MODEL), coordinates=bundled(*GAIT2392_COORDINATES),
                         external_loads=bundled(*GAIT2392_EXTERNAL_LOADS), actuators=bundled(*GAIT2392_ACTUATORS),
                         t0=f"{t0:.3f}", t1=f"{t0 + 0.001 * (frames - 1):.3f}",
                         bones="femur_r" if k in bones_at else ""))
    return rows


def _write_table(path: Path, rows: list[dict]) -> Path:
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def _result_files(folder: Path) -> dict[str, bytes]:
    """Every file of the trial folders except the manifests (which hold times and paths)."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and not p.name.endswith("run.json") and p.name != SUMMARY}


def _manifest_facts(folder: Path) -> dict:
    """What a manifest says about the result (status, frames, files and their sha256)."""
    out = {}
    for p in sorted(folder.rglob("*run.json")):
        m = json.loads(p.read_text())
        out[p.relative_to(folder).as_posix()] = (m["status"], m["frames"], m["files"], m["options"])
    return out


def _assert_same(a: Path, b: Path) -> None:
    fa, fb = _result_files(a), _result_files(b)
    assert sorted(fa) == sorted(fb)
    different = [k for k in fa if fa[k] != fb[k]]
    assert not different, f"files differ between {a.name} and {b.name}: {different[:5]}"
    assert _manifest_facts(a) == _manifest_facts(b)


@pytest.fixture(scope="module")
def walk_table(tmp_path_factory) -> Path:
    return _write_table(tmp_path_factory.mktemp("table") / "trials.csv", _walk_rows(N_TRIALS))


@pytest.fixture(scope="module")
def serial_run(walk_table, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "out"
    res = bm.batch(walk_table, out=out, scheduler="none", joint_reactions=True, progress=False)
    return res


# ------------------------------------------------------------------------------ must hold
def test_serial_batch_writes_every_trial(serial_run):
    s = serial_run.summary
    assert list(s["trial"]) == [f"w{k:02d}" for k in range(N_TRIALS)]
    assert (s["status"] == "complete").all() and serial_run.exit_status == 0
    assert (s["frames"] == 5).all() and (s["frames_optimal"] == 5).all()
    # every trial folder is a complete run set of 'so' with the joint reactions beside it
    for name in s["trial"]:
        d = serial_run.out / name
        assert json.loads((d / "run.json").read_text())["status"] == "complete"
        assert json.loads((d / "joint_reactions.sto.run.json").read_text())["status"] == "complete"
        assert (d / "subject01_StaticOptimization_force.sto").is_file()
    assert (serial_run.out / "w05" / "bone_summary.csv").is_file()
    assert not (serial_run.out / "w04" / "bone_summary.csv").exists()
    # the summary's peaks are the files' numbers
    from bonemech.io.storage import read_storage

    f = read_storage(serial_run.out / "w07" / "subject01_StaticOptimization_force.sto")
    row = s.set_index("trial").loc["w07"]
    j = f.labels.index("soleus_r")
    assert row["soleus_r peak force [N]"] == pytest.approx(f.data[:, j].max(), rel=1e-8)
    bending = [c for c in s.columns if c.startswith("femur_r 50% bending")]
    assert bending and s.set_index("trial").loc["w05", bending].notna().all()
    assert s.set_index("trial").loc["w04", bending].isna().all()
    assert 0.5 < row["knee_r peak reaction [BW]"] < 10
    on_disk = pd.read_csv(serial_run.out / SUMMARY)
    assert list(on_disk["trial"]) == list(s["trial"])


@pytest.mark.parametrize("workers", [1, 2])
def test_local_cluster_gives_byte_identical_outputs(serial_run, walk_table, tmp_path, workers):
    res = bm.batch(walk_table, out=tmp_path / "out", scheduler="local", n_workers=workers, joint_reactions=True,
                   progress=False)
    assert res.exit_status == 0 and f"{workers} worker" in res.scheduler
    _assert_same(serial_run.out, res.out)


def test_separate_dask_scheduler_and_worker_processes(serial_run, walk_table, tmp_path):
    """`dask scheduler` and `dask worker` started as programs; `bonemech batch --scheduler tcp://...`."""
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env=env)]
    try:
        for _ in range(600):
            if sched_file.is_file() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      env=env, cwd=tmp_path))
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(1, timeout=120)
        out = tmp_path / "out"
        r = subprocess.run([str(BIN / "bonemech"), "batch", str(walk_table), "--scheduler", address, "--out", str(out),
                            "--joint-reactions"], capture_output=True, text=True, timeout=900, cwd=tmp_path)
        assert r.returncode == 0, r.stderr[-2000:]
        assert "the Dask scheduler at tcp://127.0.0.1" in r.stdout
        _assert_same(serial_run.out, out)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def _setup_xml(path: Path, *, t0: float, t1: float, model: str | None = None) -> Path:
    model = model or str(bundled(*GAIT2392_MODEL))
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="40000">
  <AnalyzeTool name="subject01">
    <model_file>{model}</model_file>
    <replace_force_set>false</replace_force_set>
    <force_set_files>{bundled(*GAIT2392_ACTUATORS)}</force_set_files>
    <results_directory>ResultsSO</results_directory>
    <initial_time>{t0}</initial_time>
    <final_time>{t1}</final_time>
    <AnalysisSet name="Analyses">
      <objects>
        <StaticOptimization name="StaticOptimization">
          <on>true</on>
          <start_time>{t0}</start_time>
          <end_time>{t1}</end_time>
          <step_interval>1</step_interval>
          <use_model_force_set>true</use_model_force_set>
          <activation_exponent>2</activation_exponent>
          <use_muscle_physiology>true</use_muscle_physiology>
        </StaticOptimization>
      </objects>
      <groups/>
    </AnalysisSet>
    <external_loads_file>{bundled(*GAIT2392_EXTERNAL_LOADS)}</external_loads_file>
    <coordinates_file>{bundled(*GAIT2392_COORDINATES)}</coordinates_file>
    <lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>
  </AnalyzeTool>
</OpenSimDocument>
""")
    return path


def test_broken_setups_are_listed_and_the_rest_goes_on(tmp_path, capsys):
    """A glob of setups on a local cluster of two workers: a setup that cannot be read (here), one whose
    model is missing, one whose time range has no frame (fails on the worker) among good ones; the good
    ones write what `bonemech so --setup` writes, the batch exits 3 and lists the broken ones."""
    from bonemech.cli import main
    from bonemech.workflows import static_optimization_from_setup

    d = tmp_path / "setups"
    d.mkdir()
    _setup_xml(d / "a_good.xml", t0=0.6, t1=0.604)
    _setup_xml(d / "b_no_frames.xml", t0=3.0, t1=3.1)
    (d / "c_cut.xml").write_text("<?xml version='1.0'?><OpenSimDocument><AnalyzeTool name='x'>")
    _setup_xml(d / "d_good.xml", t0=1.2, t1=1.204)
    _setup_xml(d / "e_no_model.xml", t0=0.6, t1=0.604, model=str(tmp_path / "missing.osim"))
    out = tmp_path / "out"
    rc = main(["batch", str(d / "*.xml"), "--scheduler", "local", "--workers", "2", "--out", str(out)])
    err = capsys.readouterr()
    assert rc == 3
    s = pd.read_csv(out / SUMMARY, keep_default_na=False).set_index("trial")
    assert list(s.index) == ["a_good", "b_no_frames", "c_cut", "d_good", "e_no_model"]
    assert list(s["status"]) == ["complete", "failed", "failed", "complete", "failed"]
    assert "no frame between 3.0 and 3.1 s" in s.loc["b_no_frames", "error"]
    assert str(bundled(*GAIT2392_COORDINATES)) in s.loc["b_no_frames", "error"]  # the user's file, not a worker copy
    assert "c_cut.xml" in s.loc["c_cut", "error"]
    assert "missing.osim" in s.loc["e_no_model", "error"]
    for e in s.loc[s["status"] == "failed", "error"]:
        assert "\n" not in e and len(e) < 1000
    assert "3 of 5 trials failed" in err.err
    for name in ("b_no_frames", "c_cut", "e_no_model"):
        assert f"{name}: failed:" in err.out
    # the good trials: byte for byte what `so --setup` writes
    for name in ("a_good", "d_good"):
        ref = tmp_path / f"ref_{name}"
        static_optimization_from_setup(d / f"{name}.xml", out=ref, progress=False)
        _assert_same(ref, out / name)


def test_resume_after_an_interrupt_redoes_only_the_unfinished(tmp_path):
    table = _write_table(tmp_path / "t.csv", _walk_rows(5, bones_at=()))
    out = tmp_path / "out"

    def stop_after_two(name, row):
        if name == "w01":
            raise KeyboardInterrupt

    with pytest.raises(Interrupted) as ei:
        bm.batch(table, out=out, scheduler="none", progress=False, on_trial=stop_after_two)
    assert "2 of 5 trials complete" in ei.value.bonemech_outputs[0]
    s = pd.read_csv(out / SUMMARY)
    assert list(s["status"]) == ["complete", "complete", "not_run", "not_run", "not_run"]
    before = {n: ((out / n / "run.json").read_text(), (out / n / "run.json").stat().st_mtime_ns)
              for n in ("w00", "w01")}
    # a folder whose manifest does not say complete is run again, whatever the summary says
    shutil.copytree(out / "w00", out / "w02")
    m = json.loads((out / "w02" / "run.json").read_text())
    (out / "w02" / "run.json").write_text(json.dumps(m | {"status": "interrupted"}))
    res = bm.batch(table, out=out, scheduler="none", progress=False, resume=True)
    assert res.skipped == ["w00", "w01"]
    assert sorted(res.ran) == ["w02", "w03", "w04"]
    assert res.exit_status == 0 and (res.summary["status"] == "complete").all()
    for n, (text, mtime) in before.items():
        assert (out / n / "run.json").read_text() == text and (out / n / "run.json").stat().st_mtime_ns == mtime
    # the reused rows are the first run's
    assert list(res.summary["trial"]) == ["w00", "w01", "w02", "w03", "w04"]
    assert json.loads((out / "w02" / "run.json").read_text())["status"] == "complete"
    # a trial whose settings changed is run again even though its folder is complete
    rows = _walk_rows(5, bones_at=())
    rows[0]["t1"] = "0.556"
    res2 = bm.batch(_write_table(tmp_path / "t2.csv", rows), out=out, scheduler="none", progress=False, resume=True)
    assert res2.ran == ["w00"] and res2.summary.set_index("trial").loc["w00", "frames"] == 7


def test_ctrl_c_on_the_command_line_keeps_finished_trials_and_resume_finishes(tmp_path):
    """SIGINT to `bonemech batch` (in-process scheduler): exit 130, the finished trials kept as complete
    runs; --resume runs the rest and leaves the finished ones untouched."""
    table = _write_table(tmp_path / "t.csv", _walk_rows(8, bones_at=(), frames=60))
    out = tmp_path / "out"
    cmd = [str(BIN / "bonemech"), "batch", str(table), "--scheduler", "none", "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        deadline = time.time() + 300
        while time.time() < deadline:
            time.sleep(0.2)
            if (out / SUMMARY).is_file():
                s = pd.read_csv(out / SUMMARY)
                if (s["status"] == "complete").sum() >= 2:
                    break
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err[-2000:]
    assert "trials complete" in err and "--resume" in err
    s = pd.read_csv(out / SUMMARY)
    done = list(s.loc[s["status"] == "complete", "trial"])
    assert 2 <= len(done) < 8
    stamps = {n: (out / n / "run.json").stat().st_mtime_ns for n in done}
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"({len(done)} already complete, skipped)" in r.stdout
    s2 = pd.read_csv(out / SUMMARY)
    assert (s2["status"] == "complete").all()
    for n, st in stamps.items():
        assert (out / n / "run.json").stat().st_mtime_ns == st


# ------------------------------------------------------------------------------ input
def test_toml_table_and_table_errors(tmp_path):
    rows = _walk_rows(2, bones_at=())
    toml = "\n".join(
        f'[[trial]]\nname = "{r["name"]}"\nmodel = "{r["model"]}"\ncoordinates = "{r["coordinates"]}"\n'
        f'external_loads = "{r["external_loads"]}"\nactuators = ["{r["actuators"]}"]\n'
        f'time_range = [{r["t0"]}, {r["t1"]}]\nbones = ["femur_r", "tibia_r"]\n' for r in rows)
    (tmp_path / "t.toml").write_text(toml)
    tr = read_trials(tmp_path / "t.toml")
    assert [t.name for t in tr] == ["w00", "w01"] and tr[0].time_range == (0.55, 0.554)
    assert tr[0].bones == ("femur_r", "tibia_r") and tr[0].actuators == (str(bundled(*GAIT2392_ACTUATORS)),)
    csv = _write_table(tmp_path / "t.csv", rows)
    assert read_trials(csv)[1].time_range == (0.62, 0.624)

    with pytest.raises(DataError, match=r"no file matches"):
        read_trials(str(tmp_path / "nothing" / "*.xml"))
    with pytest.raises(DataError, match=r"trial name 'w00' is used twice"):
        read_trials([csv, csv])
    bad = pd.DataFrame(rows).assign(speed=1)
    with pytest.raises(DataError, match=r"row 2: unknown column\(s\) 'speed'"):
        read_trials(_write_table(tmp_path / "bad.csv", bad.to_dict("records")))
    with pytest.raises(DataError, match=r"t2.csv, row 2: no model"):
        read_trials(_write_table(tmp_path / "t2.csv", [dict(name="x", coordinates="c.sto")]))
    with pytest.raises(DataError, match=r"a row with a setup takes its cost from the setup file"):
        read_trials(_write_table(tmp_path / "t3.csv", [dict(setup="s.xml", cost="activation")]))
    with pytest.raises(DataError, match=r"expected an AnalyzeTool setup"):
        read_trials(tmp_path / "t.json")


def test_bad_batch_arguments_are_usage_errors(tmp_path, capsys):
    from bonemech.cli import main

    table = _write_table(tmp_path / "t.csv", _walk_rows(1, bones_at=()))
    assert main(["batch", str(table), "--scheduler", "nowhere", "--out", str(tmp_path / "o")]) == 2
    assert "scheduler 'nowhere'" in capsys.readouterr().err
    assert main(["batch", str(tmp_path / "x" / "*.xml"), "--scheduler", "none"]) == 2
    assert "no file matches" in capsys.readouterr().err
    with pytest.raises(DataError, match=r"is a file"):
        bm.batch(table, out=table, scheduler="none", progress=False)
    assert not (tmp_path / "o").exists()


def test_unsolved_frames_give_exit_status_3(tmp_path, capsys):
    """A trial whose frames cannot be solved (no residual actuators) is complete, but the batch's
    status is 3 (as 'bonemech so'); the progress bar counts trials, failures and running ones."""
    rows = _walk_rows(1, bones_at=())
    rows[0]["actuators"] = ""  # no residuals: the pelvis cannot be balanced by the muscles
    res = bm.batch(_write_table(tmp_path / "t.csv", rows), out=tmp_path / "o", scheduler="none", progress=True)
    shown = capsys.readouterr().out
    assert "batch of 1 trials" in shown and "1/1" in shown and "failed 0" in shown and "running 0" in shown
    row = res.summary.iloc[0]
    assert row["status"] == "complete" and row["frames_optimal"] < row["frames"]
    assert res.unsolved == ["w00"] and res.exit_status == 3


def test_a_model_is_compiled_once_per_worker(tmp_path, monkeypatch):
    """Trials sharing a model file reuse the worker's compiled model (in-process: this process)."""
    import bonemech.workflows as wf
    from bonemech.distributed import clear_worker_cache
    from bonemech.model.model import Model

    calls = []
    real = wf.load_model

    def counting(model, **kw):
        if not isinstance(model, Model):
            calls.append(str(model))
        return real(model, **kw)

    monkeypatch.setattr(wf, "load_model", counting)
    clear_worker_cache()
    res = bm.batch(_write_table(tmp_path / "t.csv", _walk_rows(3, bones_at=(), frames=2)), out=tmp_path / "o",
                   scheduler="none", progress=False)
    assert res.exit_status == 0
    assert len(calls) == 1 and calls[0].endswith("subject01_simbody_adjusted.osim")


def test_summary_rewrites_are_spaced_and_lag_at_most_the_interval(tmp_path):
    """The summary is not rewritten after every trial (that is quadratic in the trials) but a row
    reaches the file within the interval, by a timer, and close() writes whatever is pending."""
    from bonemech.batches import _SummaryWriter

    order = ["a", "b", "c"]
    rows = {n: {"trial": n, "status": "not_run"} for n in order}
    path = tmp_path / SUMMARY
    w = _SummaryWriter(path, rows, order, interval=0.5)
    w.close()

    def status():
        return list(pd.read_csv(path)["status"])

    assert status() == ["not_run"] * 3
    time.sleep(0.6)
    w.update("a", {"trial": "a", "status": "complete"})  # the last rewrite is old: at once
    assert status() == ["complete", "not_run", "not_run"]
    w.update("b", {"trial": "b", "status": "failed"})  # too soon: the timer writes it
    assert status() == ["complete", "not_run", "not_run"]
    deadline = time.time() + 5
    while status()[1] != "failed" and time.time() < deadline:
        time.sleep(0.05)
    assert status() == ["complete", "failed", "not_run"]
    w.update("c", {"trial": "c", "status": "complete"})
    df = w.close()  # pending: written now, the timer cancelled
    assert status() == ["complete", "failed", "complete"] == list(df["status"])
    assert w._timer is None


def test_longest_trials_are_submitted_first_on_several_workers():
    from types import SimpleNamespace

    from bonemech.batches import _longest_first

    jobs = {"a": SimpleNamespace(options={"time_range": (0.5, 0.6)}),
            "b": SimpleNamespace(options={"time_range": (0.5, 1.5)}),
            "c": SimpleNamespace(options={"time_range": None}),  # the whole recording
            "d": SimpleNamespace(options={"time_range": (1.0, 1.1)})}
    assert _longest_first(["a", "b", "c", "d"], jobs) == ["c", "b", "a", "d"]  # ties keep the input order
