"""meshmark.batch: a catalogue marked on a Dask LocalCluster, bad files reported, re-runs resumed."""

from __future__ import annotations

import json

import distributed
import numpy as np
import pytest

from meshmark.batch import Options, read_tasks, run_batch
from meshmark.cli import main
from meshmark.demo import demo_mesh
from meshmark.mesh import load_mesh, mesh_from_arrays, save_mesh
from meshmark.registry import Registry

FAST = {"method": "global"}      # Cho's method: the batch machinery, not the method, is tested here


@pytest.fixture()
def catalogue(tmp_path):
    """12 mesh files, 2 of them corrupt."""
    src = tmp_path / "in"
    src.mkdir()
    V, F = demo_mesh(subdivisions=4)
    rng = np.random.default_rng(0)
    for i in range(10):
        save_mesh(mesh_from_arrays(V * rng.uniform(0.5, 2.0) + rng.normal(size=3), F),
                  src / f"asset{i:02d}.ply")
    (src / "broken.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 99\n")
    (src / "garbage.obj").write_bytes(b"\x00\xff" * 50)
    return src


def test_a_batch_on_a_local_cluster_records_ten_reports_two_and_resumes(catalogue, tmp_path):
    out, db = tmp_path / "out", tmp_path / "marks.db"
    tasks = read_tasks(catalogue, "embed", out)
    assert len(tasks) == 12
    options = Options(key="k", recipient="shop", registry=str(db), params=FAST)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        first = run_batch(tasks, options, out, scheduler=client)
        assert first.ran == 12 and len(first.done) == 10 and len(first.failed) == 2
        assert {r["input"].rsplit("/", 1)[1] for r in first.failed} == {"broken.ply", "garbage.obj"}
        assert all(r["error"] and "\n" not in r["error"] for r in first.failed)
        with Registry(db) as reg:
            issued = reg.issued(key="k")
        assert len(issued) == 10 and len({r.payload for r in issued}) == 10
        again = run_batch(tasks, options, out, scheduler=client)
    assert again.ran == 2                          # only the two bad files are tried again
    with Registry(db) as reg:
        assert len(reg.issued(key="k", include_pending=True)) == 10
    summary = json.loads((out / "summary.json").read_text())["records"]
    assert [r["index"] for r in summary] == list(range(12))
    assert (out / "summary.csv").read_text().startswith("index,action,input,output,recipient,status")
    # every output is the input with only its vertex positions changed
    for r in first.done:
        a, b = load_mesh(r["input"]), load_mesh(r["output"])
        assert np.array_equal(a.faces, b.faces) and not np.array_equal(a.vertices, b.vertices)


def test_local_processes_detect_and_trace_through_the_cli(catalogue, tmp_path, capsys):
    out, db = tmp_path / "marked", tmp_path / "marks.db"
    manifest = tmp_path / "copies.csv"
    manifest.write_text("input,recipient\n" + "".join(
        f"{catalogue / f'asset0{i}.ply'},{who}\n" for i, who in ((1, "ann"), (2, "bob"), (3, "cy"))))
    assert main(["batch", "embed", str(manifest), "--out", str(out), "--registry", str(db),
                 "--key", "k", "--method", "global", "--workers", "2", "--quiet"]) == 0
    assert "3 done (3 run now, 0 done before), 0 failed" in capsys.readouterr().out
    assert main(["batch", "embed", str(manifest), "--out", str(out), "--registry", str(db),
                 "--key", "k", "--method", "global", "--quiet"]) == 0
    assert "(0 run now, 3 done before)" in capsys.readouterr().out
    assert main(["batch", "trace", str(out), "--out", str(tmp_path / "traced"), "--registry",
                 str(db), "--key", "k", "--json", "--quiet"]) == 0
    records = json.loads(capsys.readouterr().out)["records"]
    found = {r["input"].rsplit("/", 1)[1]: r["recipient_found"] for r in records}
    assert found == {"asset01-ann.ply": "ann", "asset02-bob.ply": "bob", "asset03-cy.ply": "cy"}
    # batch detect with one payload: the marks are the registry's, not this one
    assert main(["batch", "detect", str(out), "--out", str(tmp_path / "det"), "--key", "k",
                 "--payload", "0123456789abcdef", "--method", "global", "--json", "--quiet"]) == 0
    assert not any(r["detected"] for r in json.loads(capsys.readouterr().out)["records"])


def test_bad_batch_arguments_exit_2(tmp_path, capsys):
    assert main(["batch", "embed", str(tmp_path / "nothing"), "--out", str(tmp_path / "o"),
                 "--quiet"]) == 2
    assert main(["batch", "embed", str(tmp_path), "--out", str(tmp_path / "o"), "--workers", "0",
                 "--quiet"]) == 2
    (tmp_path / "m.csv").write_text("file\nx.ply\n")
    assert main(["batch", "detect", str(tmp_path / "m.csv"), "--out", str(tmp_path / "o"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("meshmark: error: ") == 3 and "Traceback" not in err


def test_tasks_can_share_the_cores_instead_of_fighting_for_them():
    import numba
    from threadpoolctl import threadpool_info

    from meshmark.batch import _thread_limit

    before = numba.get_num_threads()
    with _thread_limit(1):
        assert numba.get_num_threads() == 1
        assert all(p["num_threads"] == 1 for p in threadpool_info())
    assert numba.get_num_threads() == before
    with _thread_limit(None):                      # no limit: nothing touched
        assert numba.get_num_threads() == before


def test_batch_embed_passes_the_distortion_bound_to_every_task(tmp_path, capsys):
    """``batch embed --max-distortion`` marks every file within the bound (as ``embed`` does)."""
    src = tmp_path / "in"
    src.mkdir()
    V, F = demo_mesh(subdivisions=4)
    for i in range(2):
        save_mesh(mesh_from_arrays(V * (1 + i), F), src / f"a{i}.ply")
    out = tmp_path / "out"
    assert main(["batch", "embed", str(src), "--out", str(out), "--payload", "0123456789abcdef",
                 "--method", "global", "--max-distortion", "0.05", "--quiet"]) == 0
    for i in range(2):
        W = load_mesh(out / f"a{i}.ply").vertices
        original = V * (1 + i)
        diag = np.linalg.norm(original.max(0) - original.min(0))
        # unbounded, this payload moves a vertex by 0.09 % of the diagonal
        assert 0 < np.linalg.norm(W - original, axis=1).max() <= 0.0005 * diag * (1 + 1e-6)


def test_task_threads_share_the_cores_locally_and_take_one_on_a_cluster():
    from meshmark.cli.catalogue import task_threads

    assert task_threads(None, 1, None, 8) is None          # one process: the whole machine
    assert task_threads(None, 2, None, 8) == 4             # local workers share the cores
    assert task_threads(None, 16, None, 8) == 1
    assert task_threads(None, 1, "tcp://h:8786", 8) == 1   # a Dask worker runs a task per thread
    assert task_threads(3, 2, "tcp://h:8786", 8) == 3      # as given
