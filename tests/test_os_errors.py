"""What the system refuses is one line naming the path, exit 2, never an internal error, and what was
recorded stays intact (issue 22 item 6): a file where a folder should be, a 300-character name,
/proc, a read-only and a full file system (tmpfs mounts in a private mount namespace), a full
Rerun output (/dev/full), a training seed past 2^64, a null in a dataset's observation.force.

Run through `hapticlog.cli.main` (what the console script calls) or the installed entry point,
since the mapping of OSError to one line is the CLI's. The tests run as root, so permission bits
prove nothing: the read-only and full file systems are real tmpfs mounts."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hapticlog import cli

HL = Path(sys.executable).with_name("hapticlog")


def _main(monkeypatch, capsys, *argv) -> tuple[int, str]:
    """(exit code, stderr) of `hapticlog ARGV` in this process; stderr must be one line."""
    monkeypatch.setattr(sys, "argv", ["hapticlog", *map(str, argv)])
    with pytest.raises(SystemExit) as done:
        cli.main()
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return done.value.code, lines[0]


@pytest.fixture(scope="module")
def exploration(tmp_path_factory):
    from hapticlog.record.recorder import record_exploration

    root = tmp_path_factory.mktemp("ex") / "ex"
    record_exploration(root, 3, seed=0)
    return root


def _snapshot(root: Path) -> dict:
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# -- paths the system refuses -------------------------------------------------------------------


def test_a_file_where_a_folder_should_be(tmp_path, monkeypatch, capsys):
    afile = tmp_path / "afile"
    afile.write_text("mine\n")
    code, line = _main(monkeypatch, capsys, "record", "explore", "--root", afile / "x", "-n", 1)
    assert code == 2 and line.startswith(f"hapticlog: error: {afile}: ") and "not a folder" in line, line
    code, line = _main(monkeypatch, capsys, "train", "pretrain", "--explore", afile, "--out", afile / "y" / "ck")
    assert code == 2 and str(afile) in line and "Not a directory" in line, line
    assert afile.read_text() == "mine\n" and sorted(tmp_path.iterdir()) == [afile]


def test_a_300_character_file_name(tmp_path, monkeypatch, capsys):
    root = tmp_path / ("a" * 300)
    code, line = _main(monkeypatch, capsys, "record", "explore", "--root", root, "-n", 1)
    assert code == 2 and str(root) in line and "File name too long (ENAMETOOLONG)" in line, line
    assert list(tmp_path.iterdir()) == []


def test_a_root_under_proc(monkeypatch, capsys):
    code, line = _main(monkeypatch, capsys, "record", "explore", "--root", "/proc/1/x", "-n", 1)
    assert code == 2 and line.startswith("hapticlog: error: /proc/1/x: "), line


@pytest.mark.parametrize("command", ["record", "view"])
def test_a_full_rerun_output(exploration, tmp_path, monkeypatch, capsys, command):
    root = tmp_path / "ex"
    if command == "record":
        argv = ["record", "explore", "--root", root, "-n", 1, "--rrd", "/dev/full"]
    else:
        argv = ["view", exploration, "--rrd", "/dev/full"]
    code, line = _main(monkeypatch, capsys, *argv)
    assert code == 2 and line == "hapticlog: error: cannot write the Rerun recording /dev/full: No space left on device"
    assert not root.exists()


# -- training inputs ----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [2**64, 99999999999999999999999, -1])
def test_a_training_seed_outside_torchs_range(exploration, tmp_path, monkeypatch, capsys, seed):
    out = tmp_path / "ck"
    code, line = _main(
        monkeypatch, capsys, "train", "pretrain", "--explore", exploration, "--out", out, "--epochs", 1, "--seed", seed
    )
    assert code == 2 and line == (
        f"hapticlog: error: --seed {seed} is out of range: a training seed is a whole number in [0, 2^64 - 1]"
    )
    assert not out.exists()


def test_a_training_seed_outside_torchs_range_for_lfd(tmp_path, monkeypatch, capsys):
    from hapticlog.record.demos import record_demos
    from hapticlog.sponges import GRID

    record_demos(tmp_path / "demo", [GRID["k1-f1"]], seed=0)
    out = tmp_path / "ck"
    argv = ["train", "lfd", "--demos", tmp_path / "demo", "--train-sponges", "k1-f1", "--no-pretrain"]
    code, line = _main(monkeypatch, capsys, *argv, "--out", out, "--epochs", 1, "--seed", 2**64)
    assert code == 2 and "--seed 18446744073709551616 is out of range" in line, line
    assert not out.exists()


@pytest.mark.parametrize("where", ["value", "row"])
def test_a_null_in_observation_force(exploration, tmp_path, monkeypatch, capsys, where):
    """A data file rewritten with a missing force value (a null element, or a whole null row)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = tmp_path / "ex"
    shutil.copytree(exploration, root)
    path = next((root / "data").rglob("file-*.parquet"))
    table = pq.read_table(path)
    field = table.schema.field("observation.force")
    rows = table.column("observation.force").to_pylist()
    episode, frame = table.column("episode_index")[410].as_py(), table.column("frame_index")[410].as_py()
    if where == "value":
        rows[410][2] = None
    else:
        rows[410] = None
    table = table.set_column(table.schema.get_field_index(field.name), field, pa.array(rows, type=field.type))
    pq.write_table(table.replace_schema_metadata(pq.read_schema(path).metadata), path)
    before = _snapshot(root)
    code, line = _main(monkeypatch, capsys, "train", "pretrain", "--explore", root, "--out", tmp_path / "ck")
    assert code == 2 and line == (
        f"hapticlog: error: {path}: observation.force has a missing value (null) at episode {episode} frame {frame}; "
        "re-record or re-import that episode into a new dataset"
    )
    assert _snapshot(root) == before and not (tmp_path / "ck").exists()


# -- read-only and full file systems (real tmpfs mounts) -------------------------------------------


def _in_private_mounts(tmp_path: Path, script: str) -> None:
    """Run `script` (sh) as root in a private mount namespace, so its tmpfs mounts vanish with it."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1): cannot mount a private tmpfs")
    probe = subprocess.run(
        [
            "unshare",
            "-m",
            "sh",
            "-c",
            f"mkdir -p {tmp_path}/probe && mount -t tmpfs -o size=64k tmpfs {tmp_path}/probe",
        ],
        capture_output=True,
        text=True,
    )
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a private mount namespace here ({probe.stderr.strip()})")
    run = subprocess.run(
        ["unshare", "-m", "sh", "-c", textwrap.dedent(script)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
        env={"HL": str(HL), "T": str(tmp_path), "PATH": "/usr/bin:/bin:/usr/sbin:/sbin", "HOME": str(tmp_path)},
    )
    assert run.returncode == 0, run.stdout + run.stderr


def _one_error_line(path: Path) -> str:
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in path.read_text(), lines
    return lines[0]


def test_a_read_only_file_system(tmp_path):
    _in_private_mounts(
        tmp_path,
        """
        mkdir -p "$T/ro" && mount -t tmpfs -o ro,size=1m tmpfs "$T/ro"
        "$HL" record explore --root "$T/ro/x" -n 1 >"$T/out" 2>"$T/err"; echo $? >"$T/rc"
        "$HL" record explore --root "$T/ex" -n 1 >/dev/null 2>&1 || exit 11
        "$HL" train pretrain --explore "$T/ex" --out "$T/ro/ck" >"$T/out2" 2>"$T/err2"; echo $? >"$T/rc2"
        """,
    )
    assert (tmp_path / "rc").read_text().strip() == "2"
    line = _one_error_line(tmp_path / "err")
    assert line.startswith(f"hapticlog: error: {tmp_path}/ro/x: Read-only file system (EROFS); "), line
    assert (tmp_path / "rc2").read_text().strip() == "2"
    line = _one_error_line(tmp_path / "err2")
    assert line == f"hapticlog: error: cannot create the folder for --out {tmp_path}/ro/ck: Read-only file system"


def test_a_full_file_system_keeps_what_was_committed(tmp_path):
    """Record 2 episodes on a 1 MB tmpfs, fill it, resume to 30: one line, the 2 episodes intact;
    after freeing space the same --resume continues the same dataset."""
    _in_private_mounts(
        tmp_path,
        """
        mkdir -p "$T/disk" && mount -t tmpfs -o size=1m tmpfs "$T/disk"
        "$HL" record explore --root "$T/disk/x" -n 2 >/dev/null 2>&1 || exit 11
        cp -a "$T/disk/x" "$T/before"
        dd if=/dev/zero of="$T/disk/reserve" bs=4k count=4 >/dev/null 2>&1
        dd if=/dev/zero of="$T/disk/fill" bs=4k >/dev/null 2>&1
        rm "$T/disk/reserve"  # 16 kB free: the lock fits, the commit of 28 episodes does not
        "$HL" record explore --root "$T/disk/x" -n 30 --resume >"$T/out" 2>"$T/err"; echo $? >"$T/rc"
        rm "$T/disk/fill"
        cp -a "$T/disk/x" "$T/after"
        "$HL" record explore --root "$T/disk/x" -n 4 --resume >"$T/out2" 2>"$T/err2"; echo $? >"$T/rc2"
        cp -a "$T/disk/x" "$T/resumed"
        """,
    )
    from hapticlog.dataset.reader import HapticDataset

    assert (tmp_path / "rc").read_text().strip() == "2", (tmp_path / "err").read_text()
    line = _one_error_line(tmp_path / "err")
    assert line.startswith(f"hapticlog: error: {tmp_path}/disk/x/data/chunk-000/file-001.parquet: "), line
    assert line.endswith("No space left on device (ENOSPC); free some space and run the command again"), line
    before, after = HapticDataset.open(tmp_path / "before"), HapticDataset.open(tmp_path / "after")
    assert after.num_episodes == 2
    for i in range(2):
        np.testing.assert_array_equal(after.episode(i).force, before.episode(i).force)
    assert (tmp_path / "rc2").read_text().strip() == "0", (tmp_path / "err2").read_text()
    resumed = HapticDataset.open(tmp_path / "resumed")
    assert resumed.num_episodes == 4
    np.testing.assert_array_equal(resumed.episode(1).force, before.episode(1).force)
