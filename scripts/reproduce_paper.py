"""Reproduce the earlier one-simulator study and refresh docs/results/previous/.

    .venv/bin/python scripts/reproduce_paper.py [--out runs/experiment] [any `hapticlog experiment` option]

Equivalent to `hapticlog experiment --config previous --out runs/experiment --docs docs/results/previous`
(the pre-registered study is `hapticlog experiment --docs docs/results`): 1000 explorations
and the 12 grid demonstrations (reused if already recorded under --out), the four splits of the
paper's Table I, baseline and pre-trained with M = 10, 200, 1000, five seeds, every generated
motion played back in simulation; results.json, results.md and PNG figures.
"""

from __future__ import annotations

import sys

from hapticlog.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--out" not in args:
        args += ["--out", "runs/experiment"]
    if "--docs" not in args:
        args += ["--docs", "docs/results/previous"]
    sys.argv = ["hapticlog", "experiment", "--config", "previous", *args]
    main()
