"""Damage to a dataset's values or metadata is refused by every command that reads it, with one
line naming the file and what is wrong, and nothing is changed (issue 22 item 4). Each case here
was accepted before: `dataset info`, `export mcap`, `view` and `record explore --resume` read a
byte flipped inside a data page, shuffled rows, a timestamp of 99 s, a sponge changing within an
episode, fz = 1e30 N, positions in millimetres and swapped task indices as if they were data, and
`dataset info` accepted metadata that an append refused. The dataset is recorded by the real
simulator; the damage is written with pyarrow, as another tool or a bad disk would."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from cli_refusals import refused

from hapticlog.dataset.reader import HapticDataset
from hapticlog.record.recorder import record_exploration


@pytest.fixture(scope="module")
def explore2(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("values") / "ex"
    record_exploration(root, 2, seed=0)
    return root


def _data_file(root: Path) -> Path:
    return next((root / "data").glob("chunk-*/file-*.parquet"))


def _rewrite(path: Path, change) -> None:
    """Rewrite one parquet file with `change(table) -> table`, keeping its schema (and so the
    metadata LeRobot reads): a valid file whose values are wrong, as another tool would write it."""
    table = pq.read_table(path)
    pq.write_table(change(table).cast(table.schema), path)


def _set_cell(column: str, row: int, value) -> object:
    def change(table: pa.Table) -> pa.Table:
        values = table.column(column).to_pylist()
        values[row] = value
        i = table.schema.get_field_index(column)
        return table.set_column(i, table.schema.field(i), pa.array(values, type=table.schema.field(i).type))

    return change


def _flip_byte(root: Path) -> None:
    path = _data_file(root)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10  # inside the column chunks, far from the footer
    path.write_bytes(bytes(data))


def _shuffle_rows(root: Path) -> None:
    order = np.random.default_rng(0).permutation(800)
    _rewrite(_data_file(root), lambda t: t.take(pa.array(order)))


def _timestamp_99(root: Path) -> None:
    _rewrite(_data_file(root), _set_cell("timestamp", 250, 99.0))


def _sponge_changes(root: Path) -> None:
    _rewrite(_data_file(root), _set_cell("label.sponge", 300, [500.0, 1.0, 1.0]))


def _fz_1e30(root: Path) -> None:
    _rewrite(_data_file(root), _set_cell("observation.force", 120, [0.0, 0.0, 1e30, 0.0, 0.0, 0.0]))


def _millimetres(root: Path) -> None:
    def change(table: pa.Table) -> pa.Table:
        i = table.schema.get_field_index("observation.state")
        field = table.schema.field(i)
        flat = pc.multiply(table.column(i).combine_chunks().flatten(), pa.scalar(1000.0, pa.float32()))
        return table.set_column(i, field, pa.FixedSizeListArray.from_arrays(flat, type=field.type))

    _rewrite(_data_file(root), change)


def _swap_tasks(root: Path) -> None:
    def change(table: pa.Table) -> pa.Table:
        index = table.column("task_index").to_pylist()
        i = table.schema.get_field_index("task_index")
        return table.set_column(i, table.schema.field(i), pa.array(index[::-1], type=table.schema.field(i).type))

    _rewrite(root / "meta/tasks.parquet", change)


def _edit_json(name: str, **changes):
    def edit(root: Path) -> None:
        path = root / name
        doc = json.loads(path.read_text())
        for key, value in changes.items():
            *parents, last = key.split(".")
            at = doc
            for p in parents:
                at = at[p]
            at[last] = {**at[last], **value} if isinstance(value, dict) else value  # a dict adds keys
        path.write_text(json.dumps(doc, indent=4))

    return edit


DAMAGE = {
    "byte flipped in a data page": (_flip_byte, ["file-000.parquet", "damaged"]),
    "shuffled rows": (_shuffle_rows, ["file-000.parquet", "out of order"]),
    "timestamp of 99 s": (_timestamp_99, ["timestamp 99 s", "episode 0 frame 250"]),
    "sponge changes mid-episode": (
        _sponge_changes,
        ["label.sponge", "episode 0 frame 300", "one sponge per episode"],
    ),
    "fz = 1e30 N": (_fz_1e30, ["observation.force", "1e+30 N", "episode 0 frame 120"]),
    "positions in millimetres": (_millimetres, ["observation.state", "millimetres"]),
    "task indices swapped": (_swap_tasks, ["episode 0 frame 0", "labelled 'lateral'", "meta/tasks.parquet"]),
    "codebase_version v2.1": (_edit_json("meta/info.json", codebase_version="v2.1"), ["codebase_version", "v2.1"]),
    "data_path outside": (
        _edit_json("meta/info.json", data_path="../elsewhere/file-{file_index:03d}.parquet"),
        ["data_path", "elsewhere"],
    ),
    "unknown image feature": (
        _edit_json("meta/info.json", features={"observation.images.top": {"dtype": "image", "shape": [64, 64, 3]}}),
        ["observation.images.top", "not in hapticlog's schema"],
    ),
    "seed 'zero'": (_edit_json("meta/hapticlog.json", **{"recording.seed": "zero"}), ["recording.seed", "'zero'"]),
    "recording null": (_edit_json("meta/hapticlog.json", recording=None), ["recording is None"]),
}


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_every_command_that_reads_a_damaged_dataset_refuses_it_and_changes_nothing(damage, explore2, tmp_path):
    root = tmp_path / "ex"
    shutil.copytree(explore2, root)
    HapticDataset.open(root)  # the undamaged copy reads
    damage_it, needles = DAMAGE[damage]
    damage_it(root)
    before = _snapshot(root)
    commands = [
        ["dataset", "info", root],
        ["export", "mcap", root, "--episode", "0", "--out", tmp_path / "ep.mcap"],
        ["view", root, "--episode", "0", "--rrd", tmp_path / "ep.rrd"],
        ["record", "explore", "--root", root, "--episodes", "3", "--seed", "0", "--resume"],
    ]
    for args in commands:
        refused(args, *needles)
        assert _snapshot(root) == before, args
    assert not (tmp_path / "ep.mcap").exists() and not (tmp_path / "ep.rrd").exists()


def test_the_writer_writes_page_checksums_that_catch_what_decoding_alone_does_not(explore2, tmp_path):
    """Without checksums a flipped byte inside a page can decode as another value: find such a flip
    in a copy of a data file, then show that the checksum the writer wrote refuses it."""
    original = _data_file(explore2).read_bytes()
    clean = pq.read_table(_data_file(explore2))
    copy = tmp_path / "file.parquet"
    for offset in range(len(original) // 4, len(original) // 2, 7):
        damaged = bytearray(original)
        damaged[offset] ^= 0x01
        copy.write_bytes(bytes(damaged))
        try:
            decoded = pq.read_table(copy)
        except Exception:  # this flip broke the encoding itself: look for a silent one
            continue
        if not decoded.equals(clean):
            break
    else:
        pytest.fail("no byte flip decoded silently: the case this test needs was not found")
    with pytest.raises(OSError, match="CRC checksum verification failed"):
        pq.read_table(copy, page_checksum_verification=True)


def test_the_protocols_layouts_read_and_a_frame_out_of_its_place_is_refused(tmp_path):
    """Exploration (press, lateral), demo (then wipe) and a replay of a recorded wipe (all wipe)
    read; a wipe that stops wiping, or a press after frame 199, is refused."""
    from hapticlog.dataset.writer import write_dataset
    from hapticlog.episode import PHASES, Episode
    from hapticlog.errors import HapticlogError
    from hapticlog.sponges import GRID

    def episode(phases: list[str]) -> Episode:
        n = len(phases)
        state = np.full((n, 3), 0.5)
        return Episode(np.zeros((n, 6)), state, state, np.array([PHASES.index(p) for p in phases]))

    layouts = {
        "exploration": ["press"] * 200 + ["lateral"] * 200,
        "demo": ["press"] * 200 + ["lateral"] * 200 + ["wipe"] * 100,
        "wipe only": ["wipe"] * 300,
    }
    for name, phases in layouts.items():
        root = write_dataset(tmp_path / name.replace(" ", "_"), "replay", [episode(phases)], [GRID["k1-f1"]])
        assert HapticDataset.open(root).episode(0).tasks == phases, name
    bad = {
        "wipe then press": (["wipe"] * 100 + ["press"] * 100, "episode 0 frame 100 is labelled 'press'"),
        "press past 199": (["press"] * 250 + ["lateral"] * 150, "episode 0 frame 200 is labelled 'press'"),
    }
    for name, (phases, needle) in bad.items():
        root = write_dataset(tmp_path / name.replace(" ", "_"), "replay", [episode(phases)], [GRID["k1-f1"]])
        with pytest.raises(HapticlogError, match=needle):
            HapticDataset.open(root)
