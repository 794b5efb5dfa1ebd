"""The table scripts/bench.py writes into docs/benchmarks.md: how a row renders, and how the
generated section between the markers is replaced while the prose around it stays and rows not
measured in a run keep their lines. Timings are not tested (scripts/bench.py measures them)."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("bench_table", ROOT / "scripts" / "bench_table.py")
assert _spec is not None and _spec.loader is not None
bench_table = importlib.util.module_from_spec(_spec)
sys.modules["bench_table"] = bench_table  # dataclasses look their module up there
_spec.loader.exec_module(bench_table)

ROW = bench_table.Row(
    id="record-1w",
    what="recording, 200 episodes",
    figure=14.0,
    anchor=20.0,
    unit="episodes/s",
    anchor_is="measured in the same run: bare physics",
    when="2026-12-22, load 1.0 on 2 CPUs",
    command=".venv/bin/python scripts/bench.py --only record-1w --quick",
)
ORDER = ["record-1w", "writer", "rerun"]
PROSE_BEFORE = "# Benchmarks\n\nHand-written intro | with a pipe.\n\n"
PROSE_AFTER = "\n\n## Older figures\n\n| a | b |\n|---|---|\n| `writer` | kept as prose |\n"


def doc(middle: str = "\n") -> str:
    return PROSE_BEFORE + bench_table.BEGIN + middle + bench_table.END + PROSE_AFTER


def cells(line: str) -> list[str]:
    assert line.startswith("| ") and line.endswith(" |")
    return [c.strip() for c in line[2:-2].split(" | ")]


def test_a_row_shows_its_figure_anchor_ratio_and_command():
    c = cells(bench_table.render_row(ROW))
    assert len(c) == len(cells(bench_table.HEADER.splitlines()[0]))
    assert c == [
        "`record-1w`",
        "recording, 200 episodes",
        "**14.0 episodes/s**",
        "20.0 episodes/s",
        "**0.70**",
        "measured in the same run: bare physics",
        "2026-12-22, load 1.0 on 2 CPUs",
        "`.venv/bin/python scripts/bench.py --only record-1w --quick`",
    ]


def test_a_ratio_far_below_one_also_reads_as_one_over_n():
    row = dataclasses.replace(ROW, figure=3.5, anchor=325.0, unit="ms/episode")
    c = cells(bench_table.render_row(row))
    assert c[2:5] == ["**3.50 ms/episode**", "325 ms/episode", "**0.0108 (1/93)**"]
    assert bench_table.number(1711.4) == "1711" and bench_table.number(0.02345) == "0.0234"


def test_a_cell_that_would_break_the_table_is_refused():
    with pytest.raises(ValueError, match="record-1w"):
        bench_table.render_row(dataclasses.replace(ROW, what="a | b"))


def test_the_section_is_replaced_and_the_prose_around_it_stays():
    new = bench_table.replace_section(doc("\nold text\n"), [ROW], ORDER)
    assert new.startswith(PROSE_BEFORE + bench_table.BEGIN + "\n\n" + bench_table.HEADER + "\n")
    assert new.endswith(bench_table.END + PROSE_AFTER)
    assert "old text" not in new
    _, middle, _ = bench_table.split_section(new)
    assert bench_table.existing_rows(middle) == {"record-1w": bench_table.render_row(ROW)}
    # the prose's own table row that looks like a generated one is outside the section: untouched
    assert new.count("| `writer` | kept as prose |") == 1
    assert bench_table.replace_section(new, [ROW], ORDER) == new  # a second run of the same rows: same file


def test_rows_not_measured_keep_their_lines_and_the_order_is_the_benches():
    rerun = dataclasses.replace(ROW, id="rerun", figure=26.5, anchor=1711.0, unit="ms")
    first = bench_table.replace_section(doc(), [rerun], ORDER)
    faster = dataclasses.replace(rerun, figure=20.0)
    second = bench_table.replace_section(first, [ROW, faster], ORDER)
    rows = bench_table.existing_rows(bench_table.split_section(second)[1])
    assert list(rows) == ["record-1w", "rerun"]
    assert rows["rerun"] == bench_table.render_row(faster)
    unknown = "| `gone` | a row of an older bench.py | 1 | 1 | 1 | x | y | z |"
    third = bench_table.replace_section(second.replace(rows["rerun"], rows["rerun"] + "\n" + unknown), [rerun], ORDER)
    assert list(bench_table.existing_rows(bench_table.split_section(third)[1])) == ["record-1w", "rerun", "gone"]


@pytest.mark.parametrize(
    "text",
    [
        PROSE_BEFORE + PROSE_AFTER,
        PROSE_BEFORE + bench_table.BEGIN + "\n" + PROSE_AFTER,
        doc() + bench_table.BEGIN,
        PROSE_BEFORE + bench_table.END + "\n" + bench_table.BEGIN + PROSE_AFTER,
    ],
    ids=["no markers", "no end", "two begins", "end first"],
)
def test_a_file_without_one_well_ordered_pair_of_markers_is_refused(text):
    with pytest.raises(ValueError, match="marker"):
        bench_table.replace_section(text, [ROW], ORDER)


def test_the_committed_benchmarks_page_has_the_section_and_its_rows_parse():
    _, middle, _ = bench_table.split_section((ROOT / "docs" / "benchmarks.md").read_text())
    assert bench_table.HEADER in middle
    width = len(cells(bench_table.HEADER.splitlines()[0]))
    for line in bench_table.existing_rows(middle).values():
        assert len(cells(line)) == width
