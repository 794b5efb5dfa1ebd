"""No output lands among another dataset's files, and a study's --out is empty or its own (issue 22
item 2). Every output option of every command, on a real recorded dataset: each refusal is one
line naming the dataset, and the dataset's files are byte for byte what they were."""

from __future__ import annotations

import pytest
from cli_refusals import refused as _refused
from typer.testing import CliRunner

from hapticlog.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """An exploration dataset (the one outputs are aimed into), a demo dataset and a bag of it."""
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.mcap.write import episode_to_bag
    from hapticlog.record.demos import record_demos
    from hapticlog.record.recorder import record_exploration
    from hapticlog.sponges import GRID

    t = tmp_path_factory.mktemp("outputs")
    record_exploration(t / "ex", 2, seed=0)
    record_demos(t / "demo", [GRID["k1-f1"]], seed=0)
    bag = episode_to_bag(HapticDataset.open(t / "ex").episode(0), t / "ep.mcap", metadata={"kind": "exploration"})
    return {"ex": t / "ex", "demo": t / "demo", "bag": bag, "root": t}


def _snapshot(root):
    return {p.relative_to(root): p.read_bytes() if p.is_file() else None for p in sorted(root.rglob("*"))}


COMMANDS = {
    "record explore --root": lambda d: ["record", "explore", "--root", d["ex"] / "data/chunk-000/x", "-n", 1],
    "record demo --root": lambda d: ["record", "demo", "--root", d["ex"] / "meta/d", "--sponges", "k1-f1"],
    "train pretrain --out": lambda d: ["train", "pretrain", "--explore", d["ex"], "--out", d["ex"] / "meta/ck"],
    "train lfd --out": lambda d: [
        "train",
        "lfd",
        "--demos",
        d["demo"],
        "--train-sponges",
        "k1-f1",
        "--no-pretrain",
        "--epochs",
        1,
        "--out",
        d["ex"] / "data/ck",
    ],
    "import mcap --root": lambda d: [
        "import",
        "mcap",
        d["bag"],
        "--root",
        d["ex"] / "meta/imported",
        "--sponge",
        "k1-f1",
    ],
    "export mcap --out": lambda d: ["export", "mcap", d["demo"], "--episode", 0, "--out", d["ex"] / "meta/x.mcap"],
    "dataset merge --out": lambda d: ["dataset", "merge", d["demo"], d["demo"], "--out", d["ex"] / "m"],
    "dataset select --out": lambda d: ["dataset", "select", d["demo"], "--out", d["ex"] / "meta/s", "--episodes", 0],
    "replay --record-root": lambda d: ["replay", "--dataset", d["demo"], "--record-root", d["ex"] / "meta/r"],
    "view --rrd": lambda d: ["view", d["demo"], "--rrd", d["ex"] / "meta/v.rrd"],
    "experiment --out": lambda d: ["experiment", "--config", "smoke", "--plan", "--out", d["ex"] / "meta/run"],
    "experiment --docs": lambda d: ["experiment", "--config", "smoke", "--plan", "--docs", d["ex"]],
    "demo --out": lambda d: ["demo", "--out", d["ex"] / "data/run"],
}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_no_output_option_writes_inside_a_dataset(data, name):
    before = _snapshot(data["ex"])
    _refused(COMMANDS[name](data), "inside the dataset", str(data["ex"].resolve()))
    assert _snapshot(data["ex"]) == before, "the dataset is as it was (no staging folder, no lock, nothing)"


def test_an_experiment_out_must_be_empty_or_its_own(data, tmp_path):
    unrelated = tmp_path / "notes"
    unrelated.mkdir()
    (unrelated / "thesis.tex").write_text("my own work\n")
    for args in (
        ["experiment", "--config", "smoke", "--plan", "--out", unrelated],
        ["experiment", "--config", "grid", "--plan", "--out", unrelated],
        ["demo", "--out", unrelated],
        ["experiment", "--config", "previous", "--out", unrelated, "--episodes", 10, "--m", 10],
    ):
        _refused(args, f"--out {unrelated} already holds thesis.tex, which this command does not write")
    assert sorted(p.name for p in unrelated.iterdir()) == ["thesis.tex"]
    # a dataset's own folder as --out: its meta/ and data/ are not a study's files
    _refused(["experiment", "--config", "smoke", "--plan", "--out", data["ex"]], "already holds meta")
    # an empty folder, or one holding only what the study writes (an earlier run), is accepted
    own = tmp_path / "run"
    (own / "replicates").mkdir(parents=True)
    result = runner.invoke(app, ["experiment", "--config", "smoke", "--plan", "--out", str(own)])
    assert result.exit_code == 0, result.output
    assert "[experiment]" in result.output
