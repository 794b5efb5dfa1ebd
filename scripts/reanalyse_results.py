"""Re-analyse a committed study results.json by both registrations' rules, from the per-replicate
cases it holds, and rewrite its tables.md (and the figures that need no replicate files) in place.

    .venv/bin/python scripts/reanalyse_results.py docs/results/template/results.json [more ...]

For cells whose replicate files are not at hand (a results folder copied into docs/ by
`hapticlog experiment --docs`): the records are rebuilt from results.json's `per_replicate_cases`
and `probe_r2_per_replicate`, which is everything the analysis reads. The force-profile and t-SNE
figures need replicates/r00_profiles.npz and are left as they are.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hapticlog.study.registered import failure_rule
from hapticlog.study.registered import report as lab_report
from hapticlog.study.registered.cells import Cell
from hapticlog.study.registered.statistics import analyse


def reanalyse(path: Path) -> dict:
    results = json.loads(path.read_text())
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in results["cell"].items()}
    cell = Cell(**fields)
    records = [
        {"replicate": r, "cases": cases, "probe_r2": r2}
        for r, (cases, r2) in enumerate(
            zip(results["per_replicate_cases"], results["probe_r2_per_replicate"], strict=True)
        )
    ]
    again = analyse(records, cell)
    for key, value in again.items():  # registration 1's analysis must come out as committed
        if json.loads(json.dumps(value)) != json.loads(json.dumps(results[key])):
            raise SystemExit(f"{path}: {key} does not reproduce from its own cases; not rewriting it")
    results["rule2"] = failure_rule.analyse(records, cell)
    path.write_text(json.dumps(results, indent=1) + "\n")
    out = path.parent
    import matplotlib

    matplotlib.use("Agg")
    (out / "tables.md").write_text(lab_report.tables_md(results))
    return results


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        res = reanalyse(Path(arg))
        r2 = res["rule2"]
        print(
            f"{arg}: registration 2's rule: positive control {'passes' if r2['positive_control']['gate']['passed'] else 'fails'}"
            f"; H1 {r2['h1_force']['verdict']}; H2 {r2['h2_z_motion']['verdict']}"
        )
