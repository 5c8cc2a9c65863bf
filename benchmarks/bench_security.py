"""Attacks on the mark by someone who wants it gone: docs/SECURITY.md (issue 11).

    python benchmarks/bench_security.py [MESH ...] [--keys 10000] [--out docs/SECURITY.md]

For each mesh (default: the three paper meshes and bimba, fandisk, casting in ../shared/meshes),
the default method marks a random 64-bit payload with the owner's key, then:

* **over-marking** — the marked mesh marked again (default method) with another key and payload:
  is the owner's mark still detected, and at what distortion from the original;
* **averaging** — three recipients' copies (one key, three payloads, as the registry issues them)
  averaged two and three at a time: which payloads are detected, and whom tracing names among the
  three and seven never-issued decoys;
* **removal by flattening** — someone who knows the method but not the key finds every carrier
  blind and moves every bin to the decision level (:func:`meshmark.security.flatten`): the global
  carrier alone, then the local ones too; beside it, Gaussian noise of the same RMS displacement;
* **key search** — ``--keys`` random keys tried on the marked mesh with the right payload, by the
  detector's own decision over one key-independent reading of every carrier
  (:func:`meshmark.watermark.read_carriers`, as benchmarks/bench_false_positives.py); the rate at
  which a random key detects.

Distortions are Metro's (:func:`meshmark.metrics.surface_distances`, 100k samples a side) relative to
the original's diagonal. Prints each line and writes the Markdown tables to ``--out``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import provenance  # benchmarks/provenance.py (the script's directory is on the path)

from meshmark.mesh import atomic_write, load_mesh
from meshmark.metrics import surface_distances
from meshmark.params import Params
from meshmark.payload import to_hex
from meshmark.registry import Issued
from meshmark.security import average, flatten
from meshmark.trace import trace
from meshmark.watermark import decide_readings as decide
from meshmark.watermark import detect_arrays, embed_arrays, extract_arrays
from meshmark.watermark import read_carriers as readings

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
DEFAULT = ("bunny_12942v", "spot_9511v", "elephant_12471v", "bimba", "fandisk", "casting")
OWNER, PIRATE = "owner key", "pirate key"


def _dist(V0, F, V1) -> tuple[float, float]:
    d = surface_distances(V0, F, V1, F, n_samples=100_000)
    return 100 * d.hausdorff_relative, 100 * d.rms_relative


def _verdict(V, F, bits, key=OWNER):
    d = detect_arrays(V, F, bits, key=key)
    return d.detected, d.max_correlation, d.n_detected_regions, d.false_positive_probability


def _issued(i, payload):
    return Issued(id=i, asset="asset", recipient=f"recipient {i}", payload=to_hex(payload), n_bits=64,
                  key_fingerprint="", method="joint", params={}, input_sha256="", output_name=None,
                  output_sha256=None, status="issued", created="")


def run_mesh(name: str, n_keys: int, seed: int) -> dict:
    mesh = load_mesh(SHARED / f"{name}.ply" if not name.endswith(".ply") else name)
    V, F = mesh.vertices, mesh.faces
    rng = np.random.default_rng(seed)
    pays = [rng.integers(0, 2, 64) for _ in range(3)]
    out = {"mesh": Path(name).stem, "n_vertices": len(V)}
    t = time.perf_counter()
    copies = [embed_arrays(V, F, p, key=OWNER)[0] for p in pays]
    out["embed_s"] = (time.perf_counter() - t) / 3
    W = copies[0]
    out["mark"] = _dist(V, F, W)

    # over-marking
    other = rng.integers(0, 2, 64)
    try:
        W2, _ = embed_arrays(W, F, other, key=PIRATE)
        out["over"] = (*_verdict(W2, F, pays[0]), *_dist(V, F, W2),
                       _verdict(W2, F, other, PIRATE)[0])
    except Exception as e:  # the pirate's embedding may itself fail: that is a result too
        out["over"] = f"second embedding failed: {e}"

    # averaging: which of the three payloads each mean carries, whom the trace names
    decoys = [rng.integers(0, 2, 64) for _ in range(7)]
    issued = [_issued(i + 1, p) for i, p in enumerate(pays + decoys)]
    out["average"] = []
    for group in ((0, 1), (0, 1, 2)):
        A = average([copies[i] for i in group])
        ext = extract_arrays(A, F, key=OWNER)
        tr = trace(ext, issued)
        found = [i + 1 for i in range(3) if detect_arrays(A, F, pays[i], key=OWNER).detected]
        if tr.identified:
            named = (tr.best.issued.id,)
        elif tr.collusion is not None and tr.collusion.detected:
            named = (tr.collusion.first.id, tr.collusion.second.id)   # the pair test
        else:
            named = ()
        pair_p = tr.collusion.false_positive_probability if tr.collusion else 1.0
        out["average"].append((group, found, named, tr.best.correlation, *_dist(V, F, A), pair_p))

    # removal by flattening, and noise of the same size
    G = flatten(W, F, params=Params(method="global"))
    B = flatten(G, F, params=Params(method="local"))
    out["flatten_global"] = (*_verdict(G, F, pays[0]), *_dist(W, F, G), *_dist(V, F, G))
    out["flatten_all"] = (*_verdict(B, F, pays[0]), *_dist(W, F, B), *_dist(V, F, B))
    move = np.linalg.norm(G - W, axis=1)
    sigma = np.sqrt(np.mean(move**2) / 3)  # per coordinate, the flattening's RMS displacement
    N = W + np.random.default_rng(seed + 1).normal(0, sigma, W.shape)
    out["noise_same"] = (*_verdict(N, F, pays[0]), *_dist(W, F, N))

    # key search
    params = Params()
    found = readings(W, F, params)
    t = time.perf_counter()
    hits, pmin = 0, 1.0
    for k in range(n_keys):
        d = decide(found, f"random key {k}", pays[0], params)
        hits += d.detected
        pmin = min(pmin, d.false_positive_probability)
    out["keys"] = (n_keys, hits, pmin, len(found), time.perf_counter() - t)
    return out


def _yes(x) -> str:
    return "**yes**" if x else "no"


def summary(results) -> list[str]:
    """The findings in words, counted from the results (nothing here is written in advance)."""
    n = len(results)
    over = [r["over"] for r in results if not isinstance(r["over"], str)]
    avg2 = [r["average"][0] for r in results]
    avg3 = [r["average"][1] for r in results]
    named_ok = sum(bool(a[2]) and all(i - 1 in a[0] for i in a[2]) for a in avg2 + avg3)
    named_bad = sum(any(i - 1 not in a[0] for i in a[2]) for a in avg2 + avg3)
    fg = [r["flatten_global"] for r in results]
    fa = [r["flatten_all"] for r in results]
    ns = [r["noise_same"] for r in results]
    mark_hd = [r["mark"][0] for r in results]
    keys = sum(r["keys"][0] for r in results)
    hits = sum(r["keys"][1] for r in results)

    def rng(xs):
        return f"{min(xs):.3f}–{max(xs):.3f} %" if xs else "n/a"

    return [
        f"* **Over-marking**: the owner's mark is still detected on {sum(o[0] for o in over)} of"
        f" {len(over)} meshes after a second default mark with another key"
        f" ({n - len(over)} second embeddings failed); the pirate's own mark reads on"
        f" {sum(o[6] for o in over)}. Both marks use the same key-independent carriers and bins,"
        " so the second one overwrites the first wherever their bits differ.",
        f"* **Averaging** (collusion): some issued payload is detected in {sum(bool(a[1]) for a in avg2)}"
        f" of {n} means of two copies and {sum(bool(a[1]) for a in avg3)} of {n} means of three:"
        " where two payloads differ, the mean bin sits near the decision level, so each"
        " colluder's correlation falls towards the half of the bits they share. Tracing's pair"
        " test (the bits two payloads share, read alone; :func:`meshmark.trace.collusion`) names"
        f" only colluders {named_ok} times and anyone innocent {named_bad} times (of {2 * n}).",
        f"* **Flattening** (knows the method, not the key): flattening Cho's global carrier alone"
        f" leaves the mark detected on {sum(a[0] for a in fg)} of {n} meshes, at a distortion from"
        f" the marked mesh of HD {rng([a[4] for a in fg])} (the mark itself: {rng(mark_hd)});"
        f" flattening the local carriers as well, {sum(a[0] for a in fa)} of {n}. Gaussian noise of"
        f" the same RMS displacement leaves it detected on {sum(a[0] for a in ns)} of {n}: the"
        " attack works because the carriers and their bins do not depend on the key (it masks and"
        " permutes the payload's bits only), not because of its size.",
        f"* **Key search**: {hits} of {keys} random keys detected the mark with the right payload"
        " (the decision's false-positive rate is 1e-6 per test).",
        "",
        "The key protects *which* payload is read, not the mark's *existence*: someone with this"
        " code can find the carriers and erase or overwrite the bits without the key. A secret"
        " continuous offset (of the bin grid, or of the norm origin) would not be enough: the"
        " detector's own payload-blind energy search would find it for the attacker. A"
        " key-dependent, spatially coherent split of each bin's vertices read as a differential"
        " statistic is the direction to measure; it is not built (see the issue notes). Until then"
        " the mark proves ownership against pipelines and casual copying, and the registry's"
        " records (dates, hashes) order competing claims.",
        "",
    ]


def markdown(results, args, header) -> str:
    L = ["# Security: attacks on the mark by someone who wants it gone", "",
         "Generated by `python benchmarks/bench_security.py"
         + (" " + " ".join(args.meshes) if args.meshes else "") + f" --keys {args.keys}`"
         f" ({header}). Default method (`joint`: Cho's global carrier and the crop-resilient local"
         " carriers), 64-bit payloads, the default distortion bound. Distortion: Metro's Hausdorff"
         " distance (HD) and RMS surface distance, % of the original's bounding-box diagonal.", "",
         "## What the figures say", ""]
    L += summary(results)
    L += ["## Over-marking", "",
          "| mesh | mark HD / RMS | owner's mark after | best corr. | carriers | HD / RMS of both"
          " | pirate's mark |", "|---|---|---|---|---|---|---|"]
    for r in results:
        o = r["over"]
        m = f"{r['mark'][0]:.3f} / {r['mark'][1]:.4f}"
        if isinstance(o, str):
            L.append(f"| {r['mesh']} | {m} | {o} | | | | |")
        else:
            L.append(f"| {r['mesh']} | {m} | {_yes(o[0])} | {o[1]:.2f} | {o[2]} | {o[4]:.3f} /"
                     f" {o[5]:.4f} | {_yes(o[6])} |")
    L += ["", "## Averaging differently marked copies (collusion)", "",
          "| mesh | copies averaged | payloads detected | tracing names | best single corr. |"
          " best pair's false-positive p | HD / RMS |",
          "|---|---|---|---|---|---|---|"]
    for r in results:
        for group, found, named, corr, hd, rms, pair_p in r["average"]:
            who = ("nobody" if not named else "recipient " + str(named[0]) if len(named) == 1
                   else f"colluders {named[0]} and {named[1]}")
            L.append(f"| {r['mesh']} | {', '.join(str(i + 1) for i in group)} |"
                     f" {', '.join(map(str, found)) or 'none'} | {who} | {corr:.2f} |"
                     f" {pair_p:.2g} | {hd:.3f} / {rms:.4f} |")
    L += ["", "## Removal by someone who knows the method but not the key", "",
          "| mesh | attack | mark detected | best corr. | HD / RMS from the marked | HD from the"
          " original |", "|---|---|---|---|---|---|"]
    for r in results:
        for label, key in (("flatten the global carrier", "flatten_global"),
                           ("then the local carriers", "flatten_all")):
            a = r[key]
            L.append(f"| {r['mesh']} | {label} | {_yes(a[0])} | {a[1]:.2f} | {a[4]:.3f} /"
                     f" {a[5]:.4f} | {a[6]:.3f} |")
        a = r["noise_same"]
        L.append(f"| {r['mesh']} | Gaussian noise, the flattening's RMS displacement |"
                 f" {_yes(a[0])} | {a[1]:.2f} | {a[4]:.3f} / {a[5]:.4f} | |")
    L += ["", "## Key search", "",
          "| mesh | random keys | detected | smallest false-positive probability | readings |",
          "|---|---|---|---|---|"]
    for r in results:
        n, hits, pmin, nread, _ = r["keys"]
        L.append(f"| {r['mesh']} | {n} | {hits} | {pmin:.3g} | {nread} |")
    return "\n".join(L) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--keys", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="docs/SECURITY.md")
    args = ap.parse_args()
    header = provenance.header()
    results = []
    for name in args.meshes or DEFAULT:
        r = run_mesh(name, args.keys, args.seed)
        results.append(r)
        print(r, flush=True)
    text = markdown(results, args, header)
    atomic_write(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
