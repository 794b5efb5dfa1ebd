"""A grid sponge's name belongs to the grid's values only (issue 22 item 1): a custom sponge under a
grid name would be trained, merged and replayed as that grid sponge. Refused on the command line,
in a bag's metadata and in an edited meta/sponges.jsonl; real recordings and a real MCAP bag."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.errors import HapticlogError
from hapticlog.sponges import GRID, parse_sponges

runner = CliRunner()


def _refused(args: list[str], *needles: str) -> str:
    result = runner.invoke(app, [str(a) for a in args])
    assert isinstance(result.exception, HapticlogError), (result.output, result.exception)
    message = str(result.exception)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message
    return message


def test_a_custom_sponge_cannot_take_a_grid_name(tmp_path):
    root = tmp_path / "d"
    _refused(
        ["record", "demo", "--root", root, "--sponges", "k=300:mu=1:name=k1-f1"],
        "sponge name 'k1-f1' belongs to the grid sponge k=100:mu=0.4:spin=0.1",
        "k=300:mu=1:spin=0.25",
    )
    assert not root.exists(), "nothing recorded"
    with pytest.raises(HapticlogError, match="'k4-f3' belongs to the grid sponge"):
        parse_sponges("k1-f1,k=800:mu=3.6:spin=0.5:name=k4-f3")  # one value off is another sponge
    # the grid's own values under its name are that grid sponge; any other name is free
    assert parse_sponges("k=100:mu=0.4:name=k1-f1") == [GRID["k1-f1"]]
    assert parse_sponges("k=200:mu=3.6:spin=0.9:name=k2-f3") == [GRID["k2-f3"]]
    assert parse_sponges("k=300:mu=1:name=mine")[0].name == "mine"


@pytest.fixture(scope="module")
def exploration(tmp_path_factory):
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.recorder import record_exploration

    root = tmp_path_factory.mktemp("explore") / "ex"
    record_exploration(root, 1, seed=0)
    return HapticDataset.open(root).episode(0)


def test_a_bag_naming_a_grid_sponge_with_other_values_is_not_imported(exploration, tmp_path):
    from hapticlog.mcap.write import episode_to_bag

    bag = tmp_path / "impostor.mcap"
    impostor = {"stiffness": 999.0, "lateral_friction": 0.4, "spinning_friction": 0.1, "name": "k1-f1"}
    episode_to_bag(exploration, bag, metadata={"kind": "exploration", "sponge": impostor})
    root = tmp_path / "imported"
    _refused(["import", "mcap", bag, "--root", root], str(bag), "'k1-f1' belongs to the grid sponge", "k=999")
    assert not root.exists()
    # the same bag with its label overridden on the command line imports
    result = runner.invoke(app, ["import", "mcap", str(bag), "--root", str(root), "--sponge", "k=999:mu=0.4"])
    assert result.exit_code == 0, result.output


def test_an_edited_sponges_file_cannot_rename_a_custom_sponge_to_a_grid_one(tmp_path):
    root = tmp_path / "d"
    result = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", "k=300:mu=1"])
    assert result.exit_code == 0, result.output
    path = root / "meta/sponges.jsonl"
    record = json.loads(path.read_text())
    record["name"] = "k1-f1"  # the values stay 300 N/m, as in the frames' observation.sponge
    path.write_text(json.dumps(record) + "\n")
    _refused(["dataset", "info", root], "sponges.jsonl line 1", "'k1-f1' belongs to the grid sponge")
    _refused(
        ["train", "lfd", "--demos", root, "--train-sponges", "k1-f1", "--no-pretrain", "--out", tmp_path / "m"],
        "'k1-f1' belongs to the grid sponge",
    )
    assert not (tmp_path / "m").exists()
