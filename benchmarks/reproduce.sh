#!/usr/bin/env bash
# Re-run every benchmark whose figures the README quotes; each one's output goes to docs/bench/NAME.txt
# (the command, the commit and the date on top). Run from the project root, with the bench extra installed:
#
#     bash benchmarks/reproduce.sh            # every benchmark (about two hours on 2 cores)
#     bash benchmarks/reproduce.sh crop scale # only those named
#
# `meshmark bench --quick --out docs` (docs/RESULTS.md, docs/results.json) is the step named `bench`.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p docs/bench

run() {
    local name=$1; shift
    if [[ ${#SELECTED[@]} -gt 0 && ! " ${SELECTED[*]} " =~ " ${name} " ]]; then return; fi
    local out="docs/bench/${name}.txt" tmp
    tmp=$(mktemp "docs/bench/.${name}.XXXXXX")
    {
        echo "\$ $*"
        echo "# commit $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- src || echo ' +uncommitted src'), $(date -u +%Y-%m-%dT%H:%MZ), $(nproc) cores"
        "$@"
    } >"$tmp"
    mv "$tmp" "$out"
    echo "wrote $out" >&2
}

SELECTED=("$@")
# the rate–distortion report first: RESULTS.md takes its equal-distortion tables
run rd python benchmarks/bench_rd.py --strengths 0.03,0.06,0.1,0.15,0.2 --methods joint,salient,global
run bench meshmark bench --quick --out docs
run strength-0.1 meshmark bench --quick --strength 0.1 --out docs/strength-0.1
run guard python benchmarks/bench_guard.py
run shaping python benchmarks/bench_shaping.py --variants cho,mask:1,mask:2,aware:0.05:20,aware:0.1:20,aware:0.3:10
run shaping-laplace python benchmarks/bench_shaping.py --variants cho,laplace:0.05,laplace:0.2
run watermark python benchmarks/bench_watermark.py --no-igea
run roundtrip python benchmarks/bench_roundtrip.py --payloads 10
run false-positives python benchmarks/bench_false_positives.py --keys 1000
run budget python benchmarks/bench_budget.py
run security python benchmarks/bench_security.py --keys 2000 --out docs/SECURITY.md
run distortion python benchmarks/bench_distortion.py
run carriers python benchmarks/bench_carriers.py --cuts 5
run search python benchmarks/bench_search.py bunny_12942v spot_9511v elephant_12471v bimba casting fandisk dragon
run saliency python benchmarks/bench_saliency.py
run geodesic python benchmarks/bench_geodesic.py
run geodesic-accuracy python -m pytest -q -s -n 0 -p no:cacheprovider tests/test_geodesic.py
run metrics python benchmarks/bench_metrics.py
run smoothing python benchmarks/bench_smoothing.py
run scale python benchmarks/bench_scale.py --sizes bunny_12942v,dragon,igea
run far python benchmarks/bench_far.py
run pipeline python benchmarks/bench_pipeline.py
run meshlab python benchmarks/bench_meshlab.py
run shapes python benchmarks/bench_shapes.py --remesh
run scale-1m python benchmarks/bench_scale.py --sizes igea4x --repeat 1 --timeout 600
run tangent python benchmarks/bench_tangent.py --costs 1,0.1,0.05
run crop python benchmarks/bench_crop.py --cuts 20 --method joint
run crop-radial python benchmarks/bench_crop.py --cuts 20 --method joint --set tangent_cost=1
run crop-mixed-guard python benchmarks/bench_crop.py --cuts 20 --method joint --set local_reach=2,1
run crop-reach2 python benchmarks/bench_crop.py --cuts 10 --method joint --set local_reach=2
run crop-mixed python benchmarks/bench_crop.py --cuts 10 --method joint --set local_reach=2,1
run orientation python benchmarks/bench_orientation.py --cuts 5
run scan python benchmarks/bench_scan.py
run affine python benchmarks/bench_affine.py
run crop-then-noise-0.1 python benchmarks/bench_crop.py --cuts 5 --method joint --then noise:0.1
run crop-then-simplify-30 python benchmarks/bench_crop.py --cuts 5 --method joint --then simplify:30
run crop-then-smooth-10 python benchmarks/bench_crop.py --cuts 5 --method joint --then smooth:10
run batch python benchmarks/bench_batch.py --copies 40
