"""Batch static optimization on Dask: scaling from one to two workers, and a worker's memory over 200 trials.

Scaling (issue 16): twenty trials made from time windows of the bundled gait2392 walk (``--frames``
frames each, default 75, so the twenty cover the whole 1.5 s recording; joint reactions on; ``--bones``
adds femur_r/tibia_r section loads), the whole batch (``bm.batch``: reading the trials, starting the
LocalCluster, every trial, the summary, closing the cluster) timed with 1 and with 2 worker processes,
``--repeat`` times each (default 3, alternating). Every run is a fresh Python process (as a user's
``bonemech batch`` is), so nothing a batch leaves behind (imported modules, Dask's fork server) makes
the next one faster. Prints the median wall times of ``bm.batch`` and their ratio (the requirement:
2 workers >= 1.6x faster than 1 worker on the 2-core machine), and the same for the whole process
(interpreter start, ``import bonemech``, the batch, exit), which adds a cost common to both.

Memory (issue 16): one worker process (a LocalCluster of 1 worker) runs ``--memory`` trials in
sequence (default 200; 5-frame windows cycling over the walk, joint reactions on); after every trial
the worker's resident set size (VmRSS of the worker process, read on the worker) is recorded; prints
the RSS after the first trial, the largest and the last, and the ratio largest / first. Requirement:
<= 1.5.

No OpenSim run is timed here: OpenSim has no batch runner (the issue's examples loop over
AnalyzeTool in a process pool); the per-trial comparison with OpenSim is bench_static_optimization.py.
Timings on a shared machine are noisy: run it on a quiet one.

Usage: python benchmarks/bench_batch.py [--scaling] [--memory N] [--frames F] [--repeat R] [--bones]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path


def _table(folder: Path, n: int, frames: int, bones: bool, cycle: int = 20) -> Path:
    import pandas as pd

    from bonemech.models import (GAIT2392_ACTUATORS, GAIT2392_COORDINATES, GAIT2392_EXTERNAL_LOADS,
                                 GAIT2392_MODEL, bundled)

    rows = []
    for k in range(n):
        t0 = 0.5 + 0.075 * (k % cycle)
        rows.append(dict(name=f"t{k:03d}", model=bundled(*GAIT2392_MODEL), coordinates=bundled(*GAIT2392_COORDINATES),
                         external_loads=bundled(*GAIT2392_EXTERNAL_LOADS), actuators=bundled(*GAIT2392_ACTUATORS),
                         t0=f"{t0:.3f}", t1=f"{t0 + 0.001 * (frames - 1):.3f}",
                         bones="femur_r tibia_r" if bones else ""))
    p = folder / f"trials_{n}.csv"
    pd.DataFrame(rows).to_csv(p, index=False)
    return p


def _one_batch(table: str, out: str, workers: int) -> None:
    """A child process of :func:`scaling`: one timed batch; prints a JSON line."""
    import json

    import bonemech as bm

    t = time.perf_counter()
    res = bm.batch(table, out=out, scheduler="local", n_workers=workers, joint_reactions=True, progress=False)
    seconds = time.perf_counter() - t
    assert res.exit_status == 0, res.summary[["trial", "status", "error"]]
    print(json.dumps({"batch": seconds, "trials": float(res.summary["seconds"].sum())}), flush=True)


def scaling(args, tmp: Path) -> None:
    import json
    import subprocess
    import sys

    table = _table(tmp, 20, args.frames, args.bones)
    times = {1: [], 2: []}
    whole = {1: [], 2: []}
    for r in range(args.repeat):
        for w in (1, 2):
            out = tmp / f"scaling_{w}_{r}"
            t = time.perf_counter()
            p = subprocess.run([sys.executable, __file__, "--one-batch", str(w), str(table), str(out)],
                               capture_output=True, text=True)
            whole[w].append(time.perf_counter() - t)
            if p.returncode != 0:
                raise SystemExit(f"the batch with {w} worker(s) failed:\n{p.stderr[-3000:]}")
            got = json.loads(p.stdout.strip().splitlines()[-1])
            times[w].append(got["batch"])
            print(f"  run {r + 1}, {w} worker(s): batch {got['batch']:.1f} s, whole process {whole[w][-1]:.1f} s "
                  f"(sum of trial times {got['trials']:.1f} s)", flush=True)
    m1, m2 = statistics.median(times[1]), statistics.median(times[2])
    p1, p2 = statistics.median(whole[1]), statistics.median(whole[2])
    print(f"twenty trials of {args.frames} frames{' with bone loads' if args.bones else ''}, joint reactions, "
          f"median of {args.repeat}:")
    print(f"  whole batch (bm.batch): 1 worker {m1:.1f} s, 2 workers {m2:.1f} s -> {m1 / m2:.2f}x")
    print(f"  whole process (python start, import bonemech, batch, exit): 1 worker {p1:.1f} s, 2 workers "
          f"{p2:.1f} s -> {p1 / p2:.2f}x")
    verdict = "holds" if m1 / m2 >= 1.6 else "does not hold"
    print(f"requirement: 2 workers >= 1.6x faster than 1 (whole batch) -> {verdict}")


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def memory(args, tmp: Path) -> None:
    import bonemech as bm
    from bonemech.batches import WORKER_PRELOAD
    from bonemech.distributed import open_executor

    n = args.memory
    table = _table(tmp, n, 5, False)
    rss: list[float] = []
    with open_executor("local", n_workers=1, preload=WORKER_PRELOAD) as ex:  # the worker bm.batch starts
        client = ex.client

        def on_trial(name, row):
            rss.append(next(iter(client.run(_rss_mb).values())))
            if len(rss) % 25 == 0:
                print(f"  {len(rss)} trials: worker RSS {rss[-1]:.0f} MB", flush=True)

        res = bm.batch(table, out=tmp / "memory", scheduler=client, joint_reactions=True, progress=False,
                       on_trial=on_trial)
    assert res.exit_status == 0
    first, peak = rss[0], max(rss)
    print(f"{n} trials in sequence on one worker: RSS after the first {first:.0f} MB, largest {peak:.0f} MB "
          f"(after trial {rss.index(peak) + 1}), last {rss[-1]:.0f} MB -> largest / first {peak / first:.2f}")
    verdict = "holds" if peak / first <= 1.5 else "does not hold"
    print(f"requirement: <= 1.5x the memory after the first trial -> {verdict}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scaling", action="store_true", help="only the scaling part")
    ap.add_argument("--memory", type=int, default=None, help="only the memory part, with N trials (200)")
    ap.add_argument("--frames", type=int, default=75)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--bones", action="store_true")
    ap.add_argument("--one-batch", nargs=3, metavar=("WORKERS", "TABLE", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    if args.one_batch:
        w, table, out = args.one_batch
        _one_batch(table, out, int(w))
        return
    both = not args.scaling and args.memory is None
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as d:
        if args.scaling or both:
            scaling(args, Path(d))
        if args.memory is not None or both:
            args.memory = args.memory or 200
            memory(args, Path(d))


if __name__ == "__main__":
    main()
