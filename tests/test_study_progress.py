"""What `hapticlog experiment` tells its user while it runs: the time left counts the workers running
replicates side by side, and Ctrl-C says what was kept and how to continue."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hapticlog.study.registered.runner import _collect

HL = str(Path(sys.executable).with_name("hapticlog"))


def _sigint_default() -> None:
    """In the child, before exec: Ctrl-C back to its default, so Python installs its handler even when
    this test runs under a harness that started it with SIGINT ignored (a background job of a
    non-interactive shell), which a child would otherwise inherit."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _record(r: int, seconds: float) -> dict:
    return {"replicate": r, "cases": [{"failed": 0}], "timing_s": {"total": seconds}}


def test_time_left_counts_the_parallel_workers(tmp_path):
    said: list[str] = []
    todo = list(range(8, 20))  # 12 to run, 2 at a time, each taking 1000 s of its worker
    _collect(iter([_record(8, 1000.0), _record(9, 1000.0)]), tmp_path, {}, todo, said.append, time.perf_counter(), 2)
    assert "about 1 h 31 min to go" in said[0], said  # 11 left x 1000 s / 2 workers
    assert "about 1 h 23 min to go" in said[1], said
    assert (tmp_path / "replicates" / "r09.json").is_file()  # each replicate saved as it arrives


def test_a_resumed_plan_estimates_from_the_finished_replicates_own_times(tmp_path):
    import json

    out = tmp_path / "run"
    fresh = subprocess.run([HL, "experiment", "--plan", "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert fresh.returncode == 0, fresh.stderr
    assert "from unit costs of a 2-core machine" in fresh.stdout, fresh.stdout
    (out / "replicates").mkdir(parents=True)
    for r, seconds in ((0, 500.0), (1, 700.0)):  # 600 s each on average
        (out / "replicates" / f"r{r:02d}.json").write_text(json.dumps(_record(r, seconds)))
    res = subprocess.run([HL, "experiment", "--plan", "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    # 18 left x 600 s / 2 workers = 1 h 30 min, the sim pool (5000 episodes, none recorded) on top
    assert "2 already done, 18 to run" in res.stdout, res.stdout
    assert "10 min 00 s per replicate per worker, from 2 finished replicates' own times" in res.stdout, res.stdout
    assert "estimated time: 1 h 3" in res.stdout, res.stdout


def test_ctrl_c_says_what_was_kept_and_how_to_continue(tmp_path):
    out = tmp_path / "smoke"
    proc = subprocess.Popen(
        [HL, "experiment", "--config", "smoke", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_sigint_default,
    )
    assert proc.stdout is not None
    for line in proc.stdout:  # interrupt once the replicates are running
        if "sim pool of" in line:
            break
    time.sleep(2)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert f"[experiment] interrupted: 0 finished replicates are kept in {out}; run the same command" in stderr
    assert stderr.strip().endswith("hapticlog: interrupted")


DAMAGED = {
    "a list, not a record": ([1, 2], "it holds a list"),
    "timing is a string": ({"replicate": 0, "cases": [], "timing_s": "fast"}, "timing_s.total is None"),
    "total is a string": ({"replicate": 0, "cases": [], "timing_s": {"total": "36 s"}}, "timing_s.total is '36 s'"),
    "total is negative": ({"replicate": 0, "cases": [], "timing_s": {"total": -500.0}}, "timing_s.total is -500.0"),
    "no timing": ({"replicate": 0, "cases": []}, "timing_s.total is None"),
    "another replicate's number": (_record(3, 10.0), "its replicate number is 3, not 0"),
}


@pytest.mark.parametrize("case", DAMAGED)
def test_a_damaged_replicate_file_is_one_line_and_nothing_is_touched(tmp_path, case):
    import json

    from hapticlog.errors import HapticlogError
    from hapticlog.study.registered.cells import get_cell
    from hapticlog.study.registered.runner import run_cell

    record, says = DAMAGED[case]
    path = tmp_path / "replicates" / "r00.json"
    path.parent.mkdir()
    path.write_text(json.dumps(record))
    before = path.read_bytes()
    with pytest.raises(HapticlogError, match=rf"r00.json is damaged; delete it and run again .*\({re.escape(says)}"):
        run_cell(get_cell("smoke"), tmp_path, workers=2, say=lambda _: None, plan_only=True)
    assert path.read_bytes() == before


def test_a_damaged_cell_file_is_one_line(tmp_path):
    from hapticlog.errors import HapticlogError
    from hapticlog.study.registered.cells import get_cell
    from hapticlog.study.registered.runner import run_cell

    (tmp_path / "cell.json").write_text('{"name": "smo')
    with pytest.raises(HapticlogError, match=r"cell.json is damaged; restore it or choose another --out"):
        run_cell(get_cell("smoke"), tmp_path, workers=2, say=lambda _: None, plan_only=True)


def test_the_estimate_uses_replicates_measured_side_by_side_as_this_run_will_be():
    from hapticlog.study.registered.runner import measured_seconds

    def rec(seconds, side_by_side=None):
        timing = {"total": seconds} | ({} if side_by_side is None else {"side_by_side": side_by_side})
        return {"timing_s": timing}

    done = {0: rec(36.0, 2), 1: rec(35.0, 2), 2: rec(17.0, 1), 3: rec(40.0)}  # 3: kept before the count
    assert measured_seconds(done, workers=2, todo=5) == [36.0, 35.0, 40.0]
    assert measured_seconds(done, workers=1, todo=5) == [17.0]
    assert measured_seconds(done, workers=2, todo=1) == [17.0]  # one left: it runs alone


def test_the_grid_estimate_counts_only_what_is_left(tmp_path):
    import json

    def grid_total() -> str:
        res = subprocess.run(
            [HL, "experiment", "--config", "grid", "--plan", "--out", str(tmp_path)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert res.returncode == 0, res.stderr
        return res.stdout.splitlines()[0]

    before = grid_total()
    rep = tmp_path / "template" / "replicates"  # the grid's lab-grade, variability-on cell is the template cell
    rep.mkdir(parents=True)
    for r in range(20):
        (rep / f"r{r:02d}.json").write_text(json.dumps(_record(r, 600.0)))
    after = grid_total()
    assert before != after and "for what is left" in after, (before, after)
    hours = [int(line.split("estimated ")[1].split(" h")[0]) for line in (before, after)]
    assert hours[1] < hours[0], (before, after)
