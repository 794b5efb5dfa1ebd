"""The CLI's checks of its inputs before it makes anything (the safety box and start jump against
the robot's limits, worker counts, displays, table heights, foreign info edits, out paths, sponge
lists) and what a restart does with uncommitted episodes (complete ones recovered, incomplete ones
discarded with one line). Each came from a new-user trial (issues 10 and 15) and failed before its
fix."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.record.demos import record_demos
from hapticlog.replay.safety import SafetyError, SafetyLimits
from hapticlog.robots.sim.arm import IIWA_HARD_LIMITS
from hapticlog.sponges import GRID

runner = CliRunner()


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo") / "d"
    record_demos(root, [GRID["k1-f1"]], seed=0)
    return root


# -- 1: the box and the start jump are capped at the robot's own limits ---------------------


@pytest.mark.parametrize(
    ("option", "value", "field"),
    [
        ("--below-table", "1.0", "below_table"),
        ("--below-table", "10", "below_table"),
        ("--above-table", "100", "above_table"),
        ("--max-start-jump", "1e6", "max_start_jump"),
    ],
)
def test_box_and_start_jump_above_the_robots_limits_refused(demo, option, value, field):
    result = runner.invoke(app, ["replay", "--dataset", str(demo), "--dry-run", option, value])
    assert isinstance(result.exception, SafetyError), result.output
    msg = str(result.exception)
    assert f"safety limit {field} = " in msg and "above the robot's hard limit" in msg and "\n" not in msg


def test_the_study_box_stays_allowed():
    from hapticlog.study.config import STUDY_LIMITS

    limits = SafetyLimits.for_table(below=STUDY_LIMITS["below"], max_acceleration=12.0)
    limits.check_within(IIWA_HARD_LIMITS)  # 0.08 m below the table: the study's box
    SafetyLimits.for_table(
        below=IIWA_HARD_LIMITS.max_below_table,
        above=IIWA_HARD_LIMITS.max_above_table,
        max_start_jump=IIWA_HARD_LIMITS.max_start_jump,
    ).check_within(IIWA_HARD_LIMITS)


# -- 2: a rolled-back info.json (= a crash just before the commit point) rolls forward ----------


@pytest.fixture(scope="module")
def demo2(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo2") / "d"
    record_demos(root, [GRID["k1-f1"], GRID["k2-f2"]], seed=0)  # one commit each
    return root


def _rolled_back_copy(demo2, tmp_path):
    import json
    import shutil

    root = tmp_path / "d"
    shutil.copytree(demo2, root)
    info_path = root / "meta/info.json"
    info = json.loads(info_path.read_text())
    info.update(total_episodes=1, total_frames=info["total_frames"] // 2, splits={"train": "0:1"})
    info_path.write_text(json.dumps(info, indent=4))
    return root


def test_complete_uncommitted_episodes_are_recovered_not_replaced(demo2, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hapticlog.dataset.reader import HapticDataset

    root = _rolled_back_copy(demo2, tmp_path)
    before = HapticDataset.open(demo2).episode(1).force
    result = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", "k3-f3"])
    assert result.exit_code == 0, result.output
    assert "recovered episode 1," in result.output and "discarded" not in result.output
    ds = HapticDataset.open(root)
    assert [s.name for s in ds.sponges] == ["k1-f1", "k2-f2", "k3-f3"]
    assert (ds.episode(1).force == before).all()
    assert LeRobotDataset("hapticlog/d", root=root).num_episodes == 3


def test_incomplete_uncommitted_episodes_are_discarded_with_one_line(demo2, tmp_path):
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.dataset.repair import repair

    root = _rolled_back_copy(demo2, tmp_path)
    sponges = root / "meta/sponges.jsonl"
    sponges.write_text(sponges.read_text().splitlines()[0] + "\n")  # episode 1's label never written
    done = repair(root)
    assert done.recovered == range(1, 1)
    (line,) = done.lines()
    assert "discarded" in line and "data/chunk-000/file-001.parquet" in line
    assert HapticDataset.open(root).num_episodes == 1


# -- 3: worker counts are capped at the CPU count ---------------------------------------------


@pytest.mark.parametrize(
    "command", [["record", "explore", "-n", "2", "--root"], ["experiment", "--out"], ["demo", "--out"]]
)
def test_more_workers_than_cpus_refused_before_anything_is_made(tmp_path, command):
    import os

    from hapticlog.errors import HapticlogError

    target, too_many = tmp_path / "x", os.cpu_count() + 1  # the report's 999 hung the machine
    result = runner.invoke(app, [*command, str(target), "--workers", str(too_many)])
    assert isinstance(result.exception, HapticlogError), result.output
    assert str(result.exception) == (
        f"--workers must be between 1 and this machine's {os.cpu_count()} CPUs, got {too_many}"
    )
    assert not target.exists()


# -- 4: a $DISPLAY that points at no X server is found out before anything is made -------------


def _free_display() -> int:
    import os

    return next(n for n in range(90, 200) if not os.path.exists(f"/tmp/.X11-unix/X{n}"))


def test_unreachable_display_refuses_gui_before_the_dataset_exists(tmp_path, monkeypatch):
    from hapticlog.errors import HapticlogError

    n = _free_display()
    monkeypatch.setenv("DISPLAY", f":{n}")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    root = tmp_path / "q"
    result = runner.invoke(app, ["record", "explore", "--root", str(root), "-n", "1", "--gui"])
    assert isinstance(result.exception, HapticlogError), result.output
    assert f"no X server at $DISPLAY=':{n}'" in str(result.exception) and "\n" not in str(result.exception)
    assert not root.exists()


def test_unreachable_display_view_suggests_rrd(demo, monkeypatch):
    from hapticlog.errors import HapticlogError

    monkeypatch.setenv("DISPLAY", f":{_free_display()}")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = runner.invoke(app, ["view", str(demo), "--episode", "0"])
    assert isinstance(result.exception, HapticlogError), result.output
    assert "--rrd FILE" in str(result.exception)


def test_a_listening_x_socket_counts_as_a_display(monkeypatch):
    """The check connects: a server on the display's (abstract) socket passes it."""
    import socket

    from hapticlog.robots.display import display_problem

    n = _free_display()
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as server:
        server.bind(f"\0/tmp/.X11-unix/X{n}")
        server.listen(1)
        monkeypatch.setenv("DISPLAY", f":{n}.0")
        monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
        assert display_problem() is None


# -- 6: appends verify info.json's format version, data path, fps type and robot type ----------


@pytest.mark.parametrize(
    ("key", "value", "fragment"),
    [
        ("codebase_version", "v2.1", "codebase_version is 'v2.1', expected 'v3.0'"),
        ("data_path", "../../../tmp/evil/{chunk_index}/{file_index}.parquet", "data_path is '../../../tmp/evil/"),
        ("fps", 100.0, "fps is 100.0"),
        ("robot_type", 5, "robot_type is 5, not a name"),
    ],
)
def test_append_refuses_foreign_info_edits(demo, tmp_path, key, value, fragment):
    import json
    import shutil

    from hapticlog.errors import HapticlogError

    root = tmp_path / "d"
    shutil.copytree(demo, root)
    info_path = root / "meta/info.json"
    info_path.write_text(json.dumps({**json.loads(info_path.read_text()), key: value}, indent=4))
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    result = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", "k2-f2"])
    assert isinstance(result.exception, HapticlogError), result.output
    assert fragment in str(result.exception) and "\n" not in str(result.exception)
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before


# -- 8: no output file inside a dataset (the check --rrd uses, shared) -------------------------


def test_export_mcap_refuses_an_out_path_inside_a_dataset(demo):
    from hapticlog.errors import HapticlogError

    out = demo / "meta/new.mcap"
    result = runner.invoke(app, ["export", "mcap", str(demo), "--episode", "0", "--out", str(out)])
    assert isinstance(result.exception, HapticlogError), result.output
    assert str(result.exception) == (
        f"refusing to write the MCAP bag {out} inside the dataset {demo.resolve()}; choose a path outside it"
    )
    assert not out.exists()


# -- 5: a table height the arm cannot reach is a usage error ----------------------------------


@pytest.mark.parametrize("robot", ["pybullet_iiwa", "lab_iiwa"])
def test_unreachable_table_height_is_one_usage_line(tmp_path, robot):
    root = tmp_path / "q"
    result = runner.invoke(
        app,
        [
            "record",
            "demo",
            "--root",
            str(root),
            "--sponges",
            "k1-f1",
            "--robot",
            robot,
            "--robot-option",
            "table_height=5",
        ],
    )
    from hapticlog.errors import HapticlogError

    assert isinstance(result.exception, HapticlogError), result.output
    assert "table_height must be above 0 and at most 0.75 m" in str(result.exception)
    assert not root.exists()


# -- 9: messages say what happened --------------------------------------------------------------


def test_headless_gui_robot_option_names_the_option(tmp_path, monkeypatch):
    from hapticlog.errors import HapticlogError

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = runner.invoke(
        app, ["record", "demo", "--root", str(tmp_path / "q"), "--sponges", "k1-f1", "--robot-option", "gui=true"]
    )
    assert isinstance(result.exception, HapticlogError), result.output
    msg = str(result.exception)
    assert msg.startswith("--robot-option gui=true (PyBullet's 3D window) needs a screen") and "--gui " not in msg


def test_kind_mismatch_uses_an_before_exploration(demo):
    from hapticlog.dataset.writer import HapticDatasetWriter
    from hapticlog.errors import HapticlogError

    with pytest.raises(HapticlogError, match=r"is a demo dataset, not an exploration dataset$"):
        HapticDatasetWriter.open(demo, "exploration")


def test_a_bag_damaged_before_its_first_message_says_nothing_can_be_recovered(tmp_path):
    from hapticlog.errors import HapticlogError
    from hapticlog.mcap.read import read_bag

    bag = tmp_path / "b.mcap"
    bag.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)  # the magic, then garbage
    with pytest.raises(HapticlogError, match="nothing can be recovered") as err:
        read_bag(bag)
    assert "0 messages" not in str(err.value)


# -- 7: a sponge is its values: the same values under another name are the same sponge ---------


def test_a_sponge_with_recorded_values_is_not_recorded_again(demo, tmp_path):
    import shutil

    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.errors import HapticlogError

    k1f1 = GRID["k1-f1"]
    same = f"k={k1f1.stiffness:g}:mu={k1f1.lateral_friction:g}:spin={k1f1.spinning_friction:g}"
    root = tmp_path / "d"
    shutil.copytree(demo, root)
    result = runner.invoke(app, ["record", "demo", "--root", str(root), "--sponges", same])
    assert isinstance(result.exception, HapticlogError), result.output
    assert "already holds a demonstration of" in str(result.exception)
    assert HapticDataset.open(root).num_episodes == 1


def test_the_same_values_listed_twice_are_refused():
    from hapticlog.errors import HapticlogError
    from hapticlog.sponges import parse_sponges

    k1f1 = GRID["k1-f1"]
    with pytest.raises(HapticlogError, match="listed twice"):
        parse_sponges(f"k1-f1,k={k1f1.stiffness:g}:mu={k1f1.lateral_friction:g}:spin={k1f1.spinning_friction:g}")
