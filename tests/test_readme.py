"""The README's robustness figures are the ones `meshmark bench --quick --out docs` wrote (issue 13).

docs/results.json is that command's output, committed beside docs/RESULTS.md; every figure the README
quotes from it — Table II, the attack grid of the default against Cho's method, the Hausdorff distance
of each method — is parsed out of the README and compared with the JSON, rounded as printed. A README
edited by hand, or a bench re-run without updating the README, fails here.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
RESULTS = json.loads((ROOT / "docs" / "results.json").read_text(encoding="utf-8"))
MESHES = {"Bunny": "bunny_12942v", "Cow (spot)": "spot_9511v", "Elephant": "elephant_12471v"}
BY_NAME = {Path(m["name"]).stem: m for m in RESULTS["meshes"]}
TABLE_COLUMNS = ["none", "rst", "smoothing", "noise", "simplification", "cropping"]


def _table(first_header_cell: str) -> list[list[str]]:
    """Rows (cells stripped) of the README table whose header starts with ``first_header_cell``."""
    lines = README.splitlines()
    start = next(i for i, line in enumerate(lines)
                 if line.startswith("|") and line.split("|")[1].strip() == first_header_cell)
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def _method(cell: str) -> str:
    return re.sub(r"\*|\(default\)", "", cell).strip()


def _ours(cell: str) -> float:
    """The first number of a cell ("1.00 (0.94)", "0.40, 2/5 cuts (0.94)", "−0.09, 0/5 (no)")."""
    return float(re.match(r"[−-]?\d+\.\d+", cell).group(0).replace("−", "-"))


def test_the_readme_quotes_the_committed_bench_run():
    assert RESULTS["command"] == "meshmark bench --out docs --quick"
    assert set(MESHES.values()) <= set(BY_NAME)


def test_table_ii_matches_results_json():
    rows = _table("mesh")
    assert len(rows) == 12  # three meshes × four methods
    for row in rows:
        mesh, method, cells = row[0], _method(row[1]), row[2:]
        table = BY_NAME[MESHES[mesh]]["methods"][method]["table"]
        for column, cell in zip(TABLE_COLUMNS, cells, strict=True):
            assert _ours(cell) == pytest.approx(round(table[column]["max_correlation"], 2), abs=1e-9), (
                mesh, method, column)
        crop = table["cropping"]
        detected, cuts = map(int, re.search(r"(\d+)/(\d+)", cells[-1]).groups())
        assert (detected, cuts) == (crop["detected_cuts"], crop["cuts"]), (mesh, method)


def test_attack_grid_table_matches_results_json():
    rows = _table("attack")
    assert len(rows) == 11
    for row in rows:
        family, strength = row[0].split(" ", 1)
        strength = strength.replace(" %", "").replace(" steps", "").replace(" bits", "")
        for mesh, cell in zip(MESHES.values(), row[1:], strict=True):
            joint, glob = (float(x.replace("−", "-")) for x in cell.split(" / "))
            methods = BY_NAME[mesh]["methods"]
            for name, quoted in (("joint", joint), ("global", glob)):
                entry = next(g for g in methods[name]["grid"]
                             if g["family"] == family and str(g["strength"]) == strength)
                assert quoted == pytest.approx(round(entry["max_correlation"], 2), abs=1e-9), (
                    row[0], mesh, name)


def test_distortion_ranges_match_results_json():
    sentence = re.search(r"Distortion \(Table I\): (.*?)\(the paper", README, re.S).group(1)
    sentence = " ".join(sentence.split())
    quoted = re.findall(r"(\d\.\d+)–(\d\.\d+) % of the bounding-box diagonal for the (\w+)|"
                        r"(\d\.\d+)–(\d\.\d+) % for the (?:default )?`?(\w+)`?", sentence)
    seen = {}
    for a, b, m, c, d, n in quoted:
        lo, hi, method = (a, b, m) if m else (c, d, n)
        seen[method] = (lo, hi)
    assert set(seen) == {"salient", "global", "local", "joint"}
    for method, (lo, hi) in seen.items():
        hd = [100 * BY_NAME[m]["methods"][method]["hausdorff_relative"] for m in MESHES.values()]
        digits = len(lo.split(".")[1])  # compared as printed
        assert (float(lo), float(hi)) == (round(min(hd), digits), round(max(hd), digits)), method
