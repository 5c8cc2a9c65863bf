"""Leak tracing's collusion test (meshmark.trace.collusion) on readings built in code."""

from __future__ import annotations

import numpy as np
import pytest

from meshmark.detection import Extraction, RegionBits
from meshmark.payload import to_hex
from meshmark.registry import Issued
from meshmark.trace import collusion, trace


def _issued(i, bits):
    return Issued(id=i, asset="a", recipient=f"r{i}", payload=to_hex(bits), n_bits=64,
                  key_fingerprint="", method="joint", params={}, input_sha256="",
                  output_name=None, output_sha256=None, status="issued", created="")


def _extraction(readings):
    regions = tuple(RegionBits(id=i, seed_vertex=-1, n_vertices=500, bits=b.astype(np.int8),
                               erased=np.zeros(64, bool), margin=np.where(b == 1, 1.0, -1.0))
                    for i, b in enumerate(readings))
    return Extraction(method="joint", n_bits=64, regions=regions,
                      consensus=readings[0].astype(np.int8), consensus_erased=np.zeros(64, bool))


def test_the_mean_of_two_copies_names_the_two_and_nobody_alone():
    rng = np.random.default_rng(5)
    pays = [rng.integers(0, 2, 64) for _ in range(10)]
    issued = [_issued(i + 1, p) for i, p in enumerate(pays)]
    # what an average of copies 3 and 7 reads: their common bits as marked, the rest fair coins
    readings = [np.where(pays[2] == pays[6], pays[2], rng.integers(0, 2, 64)) for _ in range(6)]
    readings += [rng.integers(0, 2, 64) for _ in range(20)]     # unmarked carriers beside them
    t = trace(_extraction(readings), issued)
    assert not t.identified
    assert t.collusion.detected
    assert {t.collusion.first.id, t.collusion.second.id} == {3, 7}
    assert t.collusion.agreement == t.collusion.n_common
    assert t.to_dict()["colluders"]["recipients"] == ["r3", "r7"]


def test_fair_random_readings_accuse_no_pair():
    rng = np.random.default_rng(6)
    issued = [_issued(i + 1, rng.integers(0, 2, 64)) for i in range(10)]
    false = 0
    for _ in range(200):
        c = collusion(_extraction([rng.integers(0, 2, 64) for _ in range(30)]), issued)
        false += c.detected
        assert c.false_positive_probability > 1e-6
    assert false == 0


def test_a_single_copy_is_identified_alone_not_as_a_pair():
    rng = np.random.default_rng(7)
    pays = [rng.integers(0, 2, 64) for _ in range(5)]
    t = trace(_extraction([pays[1]] + [rng.integers(0, 2, 64) for _ in range(10)]),
              [_issued(i + 1, p) for i, p in enumerate(pays)])
    assert t.identified and t.best.issued.id == 2 and t.collusion is None


def test_the_pair_test_corrects_as_the_detector_does():
    # one global reading among 30 local ones: its pair tail is corrected for its group's share
    # (× 2 groups), not over all 31 readings
    from dataclasses import replace

    from meshmark.statistics import corrected, familywise

    rng = np.random.default_rng(8)
    pays = [rng.integers(0, 2, 64) for _ in range(4)]
    issued = [_issued(i + 1, p) for i, p in enumerate(pays)]
    common = pays[0] == pays[1]
    glob = np.where(common, pays[0], rng.integers(0, 2, 64))
    readings = [glob] + [rng.integers(0, 2, 64) for _ in range(30)]
    ext = _extraction(readings)
    ext = replace(ext, regions=(replace(ext.regions[0], kind="global"),
                                *(replace(r, kind="local", reach=1.0) for r in ext.regions[1:])))
    c = collusion(ext, issued)
    n = int(common.sum())
    tail = 0.5 ** n                                   # every common bit agrees
    assert {c.first.id, c.second.id} == {1, 2} and c.agreement == c.n_common == n
    assert c.false_positive_probability == pytest.approx(familywise(corrected(tail, 1, 2), 6),
                                                         rel=1e-9)
