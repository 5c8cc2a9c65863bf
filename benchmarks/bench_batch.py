"""Throughput of ``meshmark batch embed``: meshes per minute, in process, with local workers, on Dask.

    python benchmarks/bench_batch.py [--copies 40] [--method joint]

The catalogue is ``--copies`` files cycled from the shared meshes (bunny, spot, elephant, fandisk,
casting, bimba: 6k–13k vertices), each marked for its own recipient with a registry. Printed per
configuration: wall time, meshes per minute, failures. The configurations run one after another on
the same files: one process (``--workers 1``), two local processes (``--workers 2``), and a
two-worker ``distributed.LocalCluster``, the two-worker runs with their threads limited to the
cores per worker (``Options.threads``, as ``meshmark batch --workers 2`` does). On this 2-core
machine two workers can at best double the rate; startup (imports, numba's cache) is paid once per
worker.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from meshmark.batch import Options, read_tasks, run_batch

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
MESHES = ["bunny_12942v", "spot_9511v", "elephant_12471v", "fandisk", "casting", "bimba"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=40)
    ap.add_argument("--method", default="joint")
    ap.add_argument("--no-thread-limit", action="store_true",
                    help="let every worker use every core (what batches did before --threads)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    try:
        manifest = work / "catalogue.csv"
        lines = ["input,recipient,asset"]
        for i in range(args.copies):
            name = MESHES[i % len(MESHES)]
            lines.append(f"{SHARED / name}.ply,recipient-{i:03d},{name}")
        manifest.write_text("\n".join(lines) + "\n")
        print(f"{args.copies} copies of {len(MESHES)} shared meshes, method {args.method}")
        print(f"{'configuration':28} {'wall s':>8} {'meshes/min':>10} {'failed':>6}")
        configs = [("1 process", {"workers": 1}), ("2 local processes", {"workers": 2}),
                   ("Dask LocalCluster, 2 workers", {"cluster": 2})]
        for label, how in configs:
            out = work / label.replace(" ", "_").replace(",", "")
            import os

            threads = max(1, (os.cpu_count() or 1) // how.get("workers", how.get("cluster", 1)))
            options = Options(key="bench", registry=str(out) + ".db",
                              params={"method": args.method},
                              threads=(threads if how.get("workers", 2) > 1
                                       and not args.no_thread_limit else None))
            tasks = read_tasks(manifest, "embed", out)
            t0 = time.perf_counter()
            if "cluster" in how:
                import distributed

                with distributed.LocalCluster(n_workers=how["cluster"], threads_per_worker=1,
                                              processes=True, dashboard_address=None) as cluster, \
                        distributed.Client(cluster) as client:
                    summary = run_batch(tasks, options, out, scheduler=client)
            else:
                summary = run_batch(tasks, options, out, workers=how["workers"])
            wall = time.perf_counter() - t0
            print(f"{label:28} {wall:8.1f} {60 * len(summary.done) / wall:10.2f} "
                  f"{len(summary.failed):6d}", flush=True)
            for r in summary.failed:
                print(f"  failed: {r['input']}: {r['error']}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
