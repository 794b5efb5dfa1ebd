"""Appends verify the dataset first, one writer at a time, and damaged labels or frames are one
clear error (issue 15 items 4, 5, 9 and 10). Every dataset here is recorded by the real simulator
and appended to through the real commands; every refusal must leave every file byte-identical."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.dataset.reader import HapticDataset
from hapticlog.dataset.repair import repair
from hapticlog.dataset.writer import HapticDatasetWriter
from hapticlog.errors import HapticlogError
from hapticlog.mcap.write import episode_to_bag
from hapticlog.record.demos import record_demos
from hapticlog.record.recorder import record_exploration
from hapticlog.sponges import GRID

runner = CliRunner()
HAPTICLOG = Path(sys.executable).with_name("hapticlog")


@pytest.fixture(scope="module")
def explore3(tmp_path_factory):
    """Three exploration episodes, one commit (one data file) each."""
    root = tmp_path_factory.mktemp("integrity") / "ex"
    record_exploration(root, 3, seed=0, commit_every=1)
    return root


@pytest.fixture(scope="module")
def demo2(tmp_path_factory):
    root = tmp_path_factory.mktemp("integrity") / "demo"
    record_demos(root, [GRID["k1-f1"], GRID["k2-f2"]])
    return root


def _copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    return dst


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _edit_info(root: Path, **changes) -> None:
    path = root / "meta/info.json"
    info = json.loads(path.read_text())
    info.update(changes)
    path.write_text(json.dumps(info, indent=4))


def _resume(root: Path, episodes: int):
    return runner.invoke(
        app, ["record", "explore", "--root", str(root), "-n", str(episodes), "--seed", "0", "--resume"]
    )


def _refused(result, *fragments: str) -> str:
    """The command raised one HapticlogError, one line, containing every fragment."""
    assert isinstance(result.exception, HapticlogError), result.output
    message = str(result.exception)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    return message


# -- item 4: appends verify info.json, the episodes metadata and the data files --------------------


def test_append_with_missing_episodes_metadata_is_refused_and_deletes_nothing(tmp_path, demo2):
    """The issue's case: meta/episodes file-000 removed, `record demo` appended and deleted the
    k1-f1 data file. Now it refuses, naming the episode without metadata."""
    root = _copy(demo2, tmp_path)
    (root / "meta/episodes/chunk-000/file-000.parquet").unlink()
    before = _snapshot(root)
    r = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", "k3-f3"])
    _refused(r, "no row for episode 0", "meta/episodes")
    assert _snapshot(root) == before  # the k1-f1 frames are still there


def test_resume_with_last_episodes_file_missing_is_refused_not_renumbered(tmp_path, explore3):
    """Without the last episodes-metadata file, `--resume` used to delete the data file it describes
    and write its new episodes under the same number."""
    root = _copy(explore3, tmp_path)
    (root / "meta/episodes/chunk-000/file-002.parquet").unlink()
    before = _snapshot(root)
    _refused(_resume(root, 4), "no row for episode 2")
    assert _snapshot(root) == before


@pytest.mark.parametrize(
    "changes, fragment",
    [
        ({"total_episodes": -1}, "total_episodes is -1, not a count"),
        ({"total_episodes": 1}, "total_episodes is 1 but splits.train is '0:3'"),
        ({"total_episodes": 1, "splits": {"train": "0:1"}}, "counts 1200 frames, but its 1 episodes hold 400"),
    ],
)
def test_edited_episode_count_is_refused(tmp_path, explore3, changes, fragment):
    """total_episodes set to 1 or -1 made the next append overwrite or delete episodes."""
    root = _copy(explore3, tmp_path)
    _edit_info(root, **changes)
    before = _snapshot(root)
    _refused(_resume(root, 5), fragment)
    assert _snapshot(root) == before


def test_consistently_rolled_back_commit_point_is_rolled_forward(tmp_path, explore3):
    """info.json wholly back at one episode is what a crash just before the commit point leaves;
    the later episodes' files are all there and agree, so the commit is finished, nothing removed."""
    root = _copy(explore3, tmp_path)
    before = _snapshot(root)
    _edit_info(root, total_episodes=1, total_frames=400, splits={"train": "0:1"})
    done = repair(root)
    assert done.recovered == range(1, 3) and done.removed == []
    after = _snapshot(root)
    assert {k for k in before if before[k] != after[k]} <= {"meta/info.json", "meta/stats.json"}
    assert json.loads(after["meta/info.json"]) == json.loads(before["meta/info.json"])
    ds = HapticDataset.open(root)
    assert ds.num_episodes == 3 and len(ds.sponges) == 3


def test_numbering_continues_past_every_file_and_never_overwrites(tmp_path, explore3):
    """A new commit goes past every data and episodes file there is, and refuses to replace a
    file it did not write itself."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = _copy(explore3, tmp_path)
    source = HapticDataset.open(root)
    w = HapticDatasetWriter.open(root, "exploration", commit_every=10)
    w.add_episode(source.episode(0), source.sponges[0])
    intruder = root / "data/chunk-000/file-003.parquet"
    shutil.copy(root / "data/chunk-000/file-001.parquet", intruder)
    with pytest.raises(HapticlogError, match=r"file-003\.parquet already exists; refusing to overwrite"):
        w.commit()
    assert intruder.read_bytes() == (root / "data/chunk-000/file-001.parquet").read_bytes()
    intruder.unlink()
    w.close()
    assert sorted(p.name for p in (root / "data/chunk-000").iterdir()) == [f"file-00{i}.parquet" for i in range(4)]
    assert LeRobotDataset("hapticlog/ex", root=root).num_episodes == 4


def test_repair_never_removes_an_unreferenced_file_among_committed_ones(tmp_path, explore3):
    """Only files numbered past every committed one can be a crashed commit's; a file in between
    is someone's, and is refused rather than deleted."""
    root = _copy(explore3, tmp_path)
    # move episode 2's files to number 3, leaving 2 free, and drop a foreign parquet file there
    for sub in ("data", "meta/episodes"):
        (root / sub / "chunk-000/file-002.parquet").rename(root / sub / "chunk-000/file-003.parquet")
    meta = root / "meta/episodes/chunk-000/file-003.parquet"
    table = pq.read_table(meta)
    for col in ("data/file_index", "meta/episodes/file_index"):
        table = table.set_column(table.schema.get_field_index(col), col, pa.array([3], pa.int64()))
    pq.write_table(table, meta)
    stray = root / "data/chunk-000/file-002.parquet"
    pq.write_table(pa.table({"notes": ["mine"]}), stray)
    assert HapticDataset.open(root).num_episodes == 3  # readable: the stray is not referenced
    before = _snapshot(root)
    with pytest.raises(HapticlogError, match=r"file-002\.parquet is not referenced .* move it out"):
        repair(root)
    assert _snapshot(root) == before


# -- item 9: appending into a dataset hapticlog cannot read ---------------------------------------


def _zero_bytes(path: Path) -> None:
    path.write_bytes(b"")


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _drop_action(path: Path) -> None:
    pq.write_table(pq.read_table(path).drop(["action"]), path)


@pytest.mark.parametrize(
    "damage, fragment",
    [
        (_zero_bytes, "damaged or truncated"),
        (_truncate, "damaged or truncated"),
        (_drop_action, "has no 'action' column"),
    ],
)
def test_append_into_unreadable_data_is_refused(tmp_path, explore3, damage, fragment):
    root = _copy(explore3, tmp_path)
    damage(root / "data/chunk-000/file-001.parquet")
    before = _snapshot(root)
    _refused(_resume(root, 4), "data/chunk-000/file-001.parquet", fragment)
    assert _snapshot(root) == before
    with pytest.raises(HapticlogError, match=fragment):
        HapticDataset.open(root)


def test_fps_other_than_100_is_refused_for_appending_and_reading(tmp_path, explore3):
    root = _copy(explore3, tmp_path)
    _edit_info(root, fps=30)
    before = _snapshot(root)
    _refused(_resume(root, 4), "fps is 30", "100 Hz")
    assert _snapshot(root) == before
    with pytest.raises(HapticlogError, match="fps is 30"):
        HapticDataset.open(root)


# -- item 5: one writer at a time ------------------------------------------------------------------

HOLDER = textwrap.dedent(
    """
    import sys
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.dataset.writer import HapticDatasetWriter

    root = sys.argv[1]
    source = HapticDataset.open(root)
    with HapticDatasetWriter.open(root, "demo", commit_every=10) as w:
        w.add_episode(source.episode(1), source.sponges[1])
        print("holding", flush=True)
        sys.stdin.readline()
    print("committed", flush=True)
    """
)


def test_concurrent_writers_never_lose_an_episode(tmp_path, demo2):
    """A real process holds a writer open (an episode pending) while `hapticlog import mcap` runs
    into the same dataset: the import used to commit episode 2, then the holder committed its
    own episode 2 over it. Now the import is refused, naming the holder, and both episodes land
    when it is run again after the holder has finished."""
    root = _copy(demo2, tmp_path)
    source = HapticDataset.open(root)
    bag = episode_to_bag(source.episode(0), tmp_path / "ep0.mcap")
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(root)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "holding"
        importing = [str(HAPTICLOG), "import", "mcap", str(bag), "--root", str(root), "--sponge", "k3-f3"]
        first = subprocess.run(importing, capture_output=True, text=True)
        assert first.returncode == 2, first.stderr
        lines = [line for line in first.stderr.splitlines() if line.startswith("hapticlog: error:")]
        assert lines == [
            f"hapticlog: error: {root} is being written by another process (pid {holder.pid}); "
            "run this again when it has finished (nothing was changed)"
        ], first.stderr
        with pytest.raises(HapticlogError, match=f"being written by another process \\(pid {holder.pid}\\)"):
            repair(root)  # repair removes files: it waits for the writer too
        holder.stdin.write("\n")
        holder.stdin.flush()
        assert holder.stdout.readline().strip() == "committed"
        assert holder.wait(timeout=60) == 0
    finally:
        holder.kill()
        holder.wait()
    second = subprocess.run(importing, capture_output=True, text=True)
    assert second.returncode == 0, second.stderr
    assert "episode 3" in second.stdout
    ds = HapticDataset.open(root)
    assert ds.num_episodes == 4
    assert [s.name for s in ds.sponges] == ["k1-f1", "k2-f2", "k2-f2", "k3-f3"]
    np.testing.assert_array_equal(ds.episode(2).force, source.episode(1).force)
    np.testing.assert_allclose(ds.episode(3).force, source.episode(0).force, atol=1e-6)


# -- item 10: damaged labels and frames are one error naming file and field -----------------------


def _set_sponge_field(field: str, value):
    def edit(root: Path) -> None:
        path = root / "meta/sponges.jsonl"
        lines = path.read_text().splitlines()
        record = json.loads(lines[1])
        record[field] = value
        lines[1] = json.dumps(record)
        path.write_text("\n".join(lines) + "\n")

    return edit


def _shape_is_a_number(root: Path) -> None:
    info = json.loads((root / "meta/info.json").read_text())
    info["features"]["observation.force"]["shape"] = 6
    (root / "meta/info.json").write_text(json.dumps(info))


def _nan_in_a_frame(root: Path) -> None:
    path = root / "data/chunk-000/file-001.parquet"
    table = pq.read_table(path)
    force = table.column("observation.force").combine_chunks().flatten().to_numpy().copy()
    force[6 * 17 + 2] = np.nan
    column = pa.FixedSizeListArray.from_arrays(pa.array(force, pa.float32()), 6)
    i = table.schema.get_field_index("observation.force")
    pq.write_table(table.set_column(i, table.schema.field(i), column), path)


@pytest.mark.parametrize(
    "damage, pattern",
    [
        (
            _set_sponge_field("stiffness", float("nan")),
            r"sponges.jsonl line 2 \(episode 1\): sponge stiffness=nan is not a finite",
        ),
        (
            _set_sponge_field("stiffness", -300.0),
            r"sponges.jsonl line 2 \(episode 1\): sponge stiffness=-300.0 is outside",
        ),
        (
            _set_sponge_field("stiffness", "soft"),
            r"sponges.jsonl line 2 \(episode 1\): sponge stiffness is 'soft', not a number",
        ),
        (_set_sponge_field("lateral_friction", None), r"line 2 \(episode 1\): sponge lateral_friction is None"),
        (lambda root: (root / "meta/tasks.parquet").unlink(), r"meta/tasks.parquet is missing"),
        (_shape_is_a_number, r"feature 'observation.force' has shape 6, expected \[6\]"),
        (_nan_in_a_frame, r"file-001.parquet: observation.force is not finite .* episode 1 frame 17"),
    ],
    ids=[
        "stiffness-nan",
        "stiffness-negative",
        "stiffness-string",
        "friction-null",
        "no-tasks",
        "shape-number",
        "nan-frame",
    ],
)
def test_damaged_labels_and_frames_are_one_clear_error(tmp_path, explore3, damage, pattern):
    root = _copy(explore3, tmp_path)
    damage(root)
    with pytest.raises(HapticlogError, match=pattern) as err:
        HapticDataset.open(root)
    assert "\n" not in str(err.value)
