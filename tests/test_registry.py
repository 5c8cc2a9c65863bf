"""meshmark.registry and meshmark.trace: issued payloads, and naming the recipient of a leaked copy."""

from __future__ import annotations

import json
import multiprocessing as mp
import sqlite3

import numpy as np
import pytest

from meshmark import attacks
from meshmark.cli import main
from meshmark.demo import demo_mesh
from meshmark.errors import MeshmarkError
from meshmark.mesh import mesh_from_arrays, save_mesh
from meshmark.params import Params
from meshmark.payload import key_fingerprint, parse_hex
from meshmark.registry import Registry, hamming
from meshmark.trace import trace
from meshmark.watermark import embed_arrays, extract_arrays

P = Params()


def test_reserved_payloads_keep_their_distance_and_confirmed_ones_are_issued(tmp_path):
    with Registry(tmp_path / "m.db") as reg:
        rows = [reg.reserve(asset="duck", recipient=f"r{i}", key="k", params=P, input_sha256="00",
                            rng=np.random.default_rng(i)) for i in range(40)]
        assert all(hamming(a.payload, b.payload) >= 16 for i, a in enumerate(rows) for b in rows[:i])
        assert reg.issued(key="k") == []                      # all pending so far
        reg.confirm(rows[0].id, output_name="a.glb", output_sha256="ff")
        reg.cancel(rows[1].id)
        issued = reg.issued(key="k")
        assert [r.recipient for r in issued] == ["r0"] and issued[0].output_sha256 == "ff"
        assert len(reg.issued(key="k", include_pending=True)) == 39
        assert reg.issued(key="other") == [] and reg.issued(key="k", asset="truck") == []
        assert rows[0].key_fingerprint == key_fingerprint("k") and rows[0].params["method"] == "joint"
        # another asset may reuse payloads: distance is per asset and key
        again = reg.reserve(asset="truck", recipient="x", key="k", params=P, input_sha256="00",
                            rng=np.random.default_rng(0))
        assert again.payload == rows[0].payload
    with sqlite3.connect(tmp_path / "m.db") as db:            # the key itself is not stored
        dump = "\n".join(db.iterdump())
    assert "'k'" not in dump


def test_an_impossible_distance_is_a_clear_error(tmp_path):
    small = P.replace(n_bits=4)
    with Registry(tmp_path / "m.db") as reg:
        for i in range(2):
            reg.reserve(asset="a", recipient=f"r{i}", key=None, params=small, input_sha256="0",
                        min_distance=3, rng=np.random.default_rng(i), tries=2000)
        with pytest.raises(MeshmarkError, match="no payload at least 3 bits"):
            for i in range(2, 20):
                reg.reserve(asset="a", recipient=f"r{i}", key=None, params=small, input_sha256="0",
                            min_distance=3, rng=np.random.default_rng(i), tries=2000)


def test_not_a_registry(tmp_path):
    bad = tmp_path / "bad.db"
    bad.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(MeshmarkError, match="not a meshmark registry"):
        Registry(bad)
    with pytest.raises(MeshmarkError, match="no such registry"):
        Registry(tmp_path / "missing.db", create=False)
    with pytest.raises(MeshmarkError, match="is a directory"):
        Registry(tmp_path)


def _reserve_many(path, worker, n, queue):
    with Registry(path) as reg:
        queue.put([reg.reserve(asset="a", recipient=f"w{worker}-{i}", key="k", params=P,
                               input_sha256="0").payload for i in range(n)])


def test_parallel_workers_never_issue_conflicting_payloads(tmp_path):
    path = tmp_path / "m.db"
    Registry(path).close()
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_reserve_many, args=(path, w, 25, queue)) for w in range(3)]
    for p in procs:
        p.start()
    payloads = [x for _ in procs for x in queue.get(timeout=120)]
    for p in procs:
        p.join(timeout=60)
    assert len(payloads) == 75 and len(set(payloads)) == 75
    assert min(hamming(a, b) for i, a in enumerate(payloads) for b in payloads[:i]) >= 16


# --- tracing -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def catalogue(tmp_path_factory):
    """Ten recipients' copies of one asset (Cho's global method: fast; tracing does not depend on
    the method), recorded in a registry."""
    params = Params(method="global")
    V, F = demo_mesh(subdivisions=4)
    path = tmp_path_factory.mktemp("reg") / "marks.db"
    copies = {}
    with Registry(path) as reg:
        for i in range(10):
            row = reg.reserve(asset="blob", recipient=f"customer-{i}", key="studio", params=params,
                              input_sha256="0", rng=np.random.default_rng(100 + i))
            W, _ = embed_arrays(V, F, parse_hex(row.payload), key="studio", params=params)
            reg.confirm(row.id, output_name=f"{i}.ply", output_sha256="0")
            copies[row.recipient] = W
        issued = reg.issued(key="studio")
    return V, F, params, copies, issued, path


def _who(V, F, params, issued, key="studio"):
    return trace(extract_arrays(V, F, key=key, params=params), issued, params)


def test_trace_names_the_recipient_of_each_copy(catalogue):
    V, F, params, copies, issued, _ = catalogue
    for recipient, W in copies.items():
        t = _who(W, F, params, issued)
        assert t.identified and t.best.issued.recipient == recipient
        assert t.best.false_positive_probability <= params.false_positive_rate
        assert not any(c.detected for c in t.candidates[1:])   # nobody else


def test_trace_names_nobody_on_an_unmarked_copy_or_one_marked_with_another_key(catalogue):
    V, F, params, _, issued, _ = catalogue
    assert not _who(V, F, params, issued).identified
    other, _ = embed_arrays(V, F, parse_hex(issued[3].payload), key="someone else", params=params)
    assert not _who(other, F, params, issued).identified


def test_trace_points_at_the_recipients_whose_copies_were_averaged(catalogue, tmp_path, capsys):
    """Averaged copies. Two: where the two payloads differ the mean bin sits at the decision level,
    so eq. 15 finds neither, but the margin test (bits weighted by their bins' margins) names one
    of the two colluders — never anyone else (its null is exact for every payload not in the
    mean); so does it for three, through the CLI. The pair test (tests/test_trace.py), tried when
    no single recipient is named, names no pair on an unmarked copy."""
    from meshmark.cli import main
    from meshmark.mesh import mesh_from_arrays, save_mesh

    V, F, params, copies, issued, path = catalogue
    two = _who((copies["customer-2"] + copies["customer-5"]) / 2, F, params, issued)
    assert two.identified and two.best.issued.recipient in {"customer-2", "customer-5"}
    assert two.best.correlation < 0.66    # below eq. 15's threshold: the margin test named it
    group = ("customer-0", "customer-3", "customer-9")
    mean = np.mean([copies[g] for g in group], axis=0)
    three = _who(mean, F, params, issued)
    assert three.identified and three.best.issued.recipient in group
    assert {c.issued.recipient for c in three.candidates if c.detected} <= set(group)
    assert not _who(V, F, params, issued).collusion.detected
    save_mesh(mesh_from_arrays(mean, F), tmp_path / "mean.ply")
    assert main(["trace", str(tmp_path / "mean.ply"), "--registry", str(path), "--key", "studio",
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("IDENTIFIED: ") and out.split("'")[1] in group


def test_trace_survives_noise(catalogue):
    _, F, params, copies, issued, _ = catalogue
    Vn, Fn = attacks.noise(copies["customer-7"], F, 0.1, seed=3)
    t = _who(Vn, Fn, params, issued)
    assert t.identified and t.best.issued.recipient == "customer-7"
    d = t.to_dict()
    assert d["recipient"] == "customer-7" and len(d["candidates"]) == 5
    assert set(d) >= {"identified", "recipient", "asset", "payload", "correlation",
                      "false_positive_probability", "candidates"}


def test_the_cli_issues_traces_and_lists(tmp_path, capsys):
    V, F = demo_mesh(subdivisions=4)
    src = tmp_path / "asset.ply"
    save_mesh(mesh_from_arrays(V, F), src)
    db = tmp_path / "marks.db"
    for who in ("ann", "ben"):
        assert main(["embed", str(src), str(tmp_path / f"{who}.ply"), "--recipient", who,
                     "--registry", str(db), "--key", "K", "--method", "global", "--quiet",
                     "--report", str(tmp_path / f"{who}.json")]) == 0
    assert json.loads((tmp_path / "ben.json").read_text())["registry"]["recipient"] == "ben"
    capsys.readouterr()
    assert main(["trace", str(tmp_path / "ben.ply"), "--registry", str(db), "--key", "K",
                 "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["identified"] and out["recipient"] == "ben" and out["n_registered"] == 2
    page = tmp_path / "trace.html"
    assert main(["trace", str(tmp_path / "ben.ply"), "--registry", str(db), "--key", "K",
                 "--quiet", "--report", str(page)]) == 0
    capsys.readouterr()
    text = page.read_text(encoding="utf-8")
    assert "Mark found." in text and "It was issued to <strong>ben</strong>" in text
    assert "recipient (traced)</dt><dd>ben<" in text and '"K"' not in text
    assert main(["trace", str(src), "--registry", str(db), "--key", "K", "--quiet"]) == 1
    assert "no recipient identified among 2" in capsys.readouterr().out
    assert main(["registry", str(db), "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["recipient"] for r in rows] == ["ann", "ben"] and rows[0]["status"] == "issued"
    assert main(["registry", str(db), "export", "--out", str(tmp_path / "marks.csv")]) == 0
    assert (tmp_path / "marks.csv").read_text().splitlines()[0].startswith("id,asset,recipient")
    # errors: recipient without registry, a payload with a recipient, an unknown registry
    assert main(["embed", str(src), str(tmp_path / "x.ply"), "--recipient", "z", "--quiet"]) == 2
    assert main(["trace", str(src), "--registry", str(tmp_path / "none.db"), "--quiet"]) == 2
    assert main(["trace", str(src), "--registry", str(db), "--key", "unknown", "--quiet"]) == 2
    assert not (tmp_path / "x.ply").exists()


def test_a_failed_embedding_leaves_no_reservation(tmp_path, capsys):
    V, F = demo_mesh(subdivisions=1)                 # 42 vertices: too small for 64 bits
    src = tmp_path / "tiny.ply"
    save_mesh(mesh_from_arrays(V, F), src)
    db = tmp_path / "marks.db"
    assert main(["embed", str(src), str(tmp_path / "o.ply"), "--recipient", "z", "--registry",
                 str(db), "--quiet"]) == 2
    with Registry(db) as reg:
        assert reg.issued(include_pending=True) == []
    assert not (tmp_path / "o.ply").exists()
