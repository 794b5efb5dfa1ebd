"""A dataset's own meta files and durable writes: the hapticlog meta paths and constants,
write-to-temp-then-rename for text, JSON and parquet, directory fsyncs, and the lock that lets
one writer at a time hold a dataset (docs/datasets.md)."""

from __future__ import annotations

import ctypes
import errno
import fcntl
import json
import os
import shutil
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from hapticlog.dataset.lerobot_format import (
    DatasetInfo,
    serialize_dict,
)
from hapticlog.errors import HapticlogError

if TYPE_CHECKING:
    import numpy.typing as npt
    import pyarrow as pa

HAPTICLOG_META = "meta/hapticlog.json"
SPONGES_META = "meta/sponges.jsonl"
LOCK_PATH = "meta/.hapticlog.lock"
KINDS = ("exploration", "demo", "replay")
RESTORE = "restore it from a backup (nothing was changed)"


def one_line(err: BaseException) -> str:
    return " ".join(f"{err.__class__.__name__}: {err}".split())


def a_dataset(kind: str) -> str:
    """'an exploration dataset', 'a demo dataset': the kind with its article, for messages."""
    return f"{'an' if str(kind)[:1] in 'aeiou' else 'a'} {kind} dataset"


FORMAT_VERSION = 1


def refuse_inside_dataset(path: str | Path, what: str) -> None:
    """Refuse (one line) an output file `what` at `path` inside a dataset folder (one with
    meta/info.json), symlinks resolved: no output of hapticlog's may land among a dataset's files.
    Called for every output: new datasets (the writer), checkpoint folders, bags, Rerun recordings
    and a study's folders (hapticlog.outputs)."""
    parent = Path(path).resolve().parent
    for folder in (parent, *parent.parents):
        if (folder / "meta" / "info.json").is_file():
            raise HapticlogError(
                f"refusing to write {what} {path} inside the dataset {folder}; choose a path outside it"
            )


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_text(path: Path, text: str) -> None:
    """Write to a temporary file, fsync it, rename it over `path`, fsync the directory: a reader
    (or a crash) sees the old file or the new one, never a truncated one."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    except OSError as err:  # a write error (a full disk) names no file: name it, and free the partial one
        tmp.unlink(missing_ok=True)
        raise _naming(err, path) from err
    os.replace(tmp, path)
    fsync_dir(path.parent)


def _naming(err: OSError, path: Path) -> OSError:
    """`err` with `path` as its file name when it has none (write(2) errors do not carry one)."""
    if err.filename is not None or err.errno is None:
        return err
    return OSError(err.errno, os.strerror(err.errno), str(path))


def _write_json_atomically(data: dict[str, Any], path: Path) -> None:
    # LeRobot's write_info/write_stats truncate the file and write it in place; same JSON here
    # (indent=4, ensure_ascii=False, as LeRobot's write_json), but atomically.
    atomic_write_text(path, json.dumps(data, indent=4, ensure_ascii=False))


def write_info(info: DatasetInfo, root: Path) -> None:
    _write_json_atomically(info.to_dict(), root / "meta/info.json")


def write_stats(stats: dict[str, Any], root: Path) -> None:
    _write_json_atomically(serialize_dict(stats), root / "meta/stats.json")


def chunk_file(file_number: int, chunks_size: int) -> tuple[int, int]:
    return file_number // chunks_size, file_number % chunks_size


def write_parquet_atomically(pq: ModuleType, table: pa.Table, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("." + path.name + ".tmp")
    try:
        # Page checksums (CRC32 per data page, in the file itself, so they travel with it through any
        # copy): the readers verify them, so a flipped byte is refused instead of read as a value.
        pq.write_table(table, tmp, compression="snappy", use_dictionary=True, write_page_checksum=True)
    except OSError as err:  # pyarrow's (a full disk) names no file: name it, and free the partial one
        tmp.unlink(missing_ok=True)
        raise _naming(err, path) from err
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


class CreatedMeanwhile(HapticlogError):
    pass


# -- the commit point: one atomic directory swap ---------------------------------------------------
# LeRobot reads a dataset from several files at once (meta/info.json's counts, every data and
# episodes-metadata parquet its globs find), so no order of writing files into the dataset makes
# every instant consistent for it. A commit therefore builds the next state of the dataset beside
# it (hard links to every committed file, plus the new ones) and swaps the two folders with one
# renameat2(RENAME_EXCHANGE): a reader, or a crash, sees the old dataset or the new, never a mix.
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100
_UNSUPPORTED = {errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV}


def write_frames(path: Path, schema: pa.Schema, columns: dict[str, npt.NDArray[Any]]) -> None:
    """A data file: Arrow arrays straight from numpy, in the schema (and HF metadata) LeRobot derives
    from the features: `datasets.Dataset.from_dict` would encode every row in Python, ~15 ms/episode."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = []
    for field in schema:
        values = columns[field.name]
        if pa.types.is_fixed_size_list(field.type):
            flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=field.type.value_type)
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, type=field.type))
        else:
            arrays.append(pa.array(values, type=field.type))
    write_parquet_atomically(pq, pa.Table.from_arrays(arrays, schema=schema), path)


def write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    """An episodes-metadata file: one row per episode."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    write_parquet_atomically(pq, pa.Table.from_pylist(rows), path)


def _renameat2(a: Path, b: Path, flags: int) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is None:  # a libc without it (glibc < 2.28)
        raise OSError(errno.ENOSYS, "renameat2 is not available", str(a))
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), flags) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err), str(a), None, str(b))


def exchange_dirs(a: Path, b: Path) -> None:
    """Swap the directory entries `a` and `b` atomically (Linux renameat2 RENAME_EXCHANGE)."""
    _renameat2(a, b, _RENAME_EXCHANGE)


def can_exchange(folder: Path) -> bool:
    """Whether the filesystem holding `folder` can swap two of its entries atomically (ext4, xfs,
    btrfs, tmpfs and overlayfs can; some network filesystems cannot)."""
    probe = folder / f".hapticlog-exchange-probe-{os.getpid()}"
    try:
        (probe / "a").mkdir(parents=True)
        (probe / "b").mkdir()
        exchange_dirs(probe / "a", probe / "b")
        return True
    except OSError as err:
        if err.errno in _UNSUPPORTED:
            return False
        raise
    finally:
        shutil.rmtree(probe, ignore_errors=True)


def link_tree(src: Path, dst: Path) -> None:
    """`dst` (an empty folder) made to hold what `src` holds, every file a hard link to src's:
    the next commit's starting point, at the cost of one link per file. Files are only ever
    replaced by rename (atomic_write_text, write_parquet_atomically), never rewritten in place,
    so changing a file in `dst` never changes the one in `src`. Every folder is fsynced."""
    for here, dirs, files in os.walk(src):
        rel = Path(here).relative_to(src)
        for d in dirs:
            (dst / rel / d).mkdir()
        for f in files:
            os.link(Path(here) / f, dst / rel / f)
    for here, _, _ in os.walk(dst):
        fsync_dir(Path(here))


def sibling_workspace(root: Path, what: str) -> Path:
    """A new hidden folder beside `root` (same filesystem, so a rename or swap with it is atomic),
    named after it: `.NAME.XXXX.creating` for a dataset not yet committed once, `.NAME.XXXX.commit`
    for the next state of one being committed."""
    import tempfile

    path = Path(tempfile.mkdtemp(prefix=f".{root.name}.", suffix=f".{what}", dir=root.parent))
    # mkdtemp makes it 0700; the dataset keeps the mode it has (or a new folder's, under the umask)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, root.stat().st_mode & 0o7777 if root.is_dir() else 0o777 & ~umask)
    return path


def remove_stale_workspaces(root: Path, holding_lock: bool) -> list[Path]:
    """Remove what killed writers left beside `root`: a `.commit` folder (the old state after the
    swap, or an unfinished next state; called only by the holder of root's lock, so no live writer
    owns one) and a `.creating` folder whose own lock no process holds (its writer died before its
    first commit, so it holds no finished episode). Returns what it removed."""
    removed = []
    for path in sorted(root.parent.glob(f".{root.name}.*.commit")) if holding_lock else []:
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    for path in sorted(root.parent.glob(f".{root.name}.*.creating")):
        try:
            fd = os.open(path / LOCK_PATH, os.O_RDWR | os.O_CLOEXEC)
        except FileNotFoundError:
            # killed before it took its lock: it holds no episode (a creator that is alive in that
            # instant, racing this one for the same new dataset, is refused at its next step)
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
            continue
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            continue  # its writer is alive
        finally:
            os.close(fd)
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    return removed


class WriterLock:
    """An exclusive `flock` on DIR/meta/.hapticlog.lock for a writer's whole life: a second writer
    (another process, or another writer in this one) is refused instead of committing the same
    episode indices over the first one's. The kernel drops the lock when its holder dies, so a
    crash never leaves a stale lock; the file only records the holder's pid for the message, and
    exists only while a writer holds it: `release` removes it (still holding the lock), so a
    command refused after opening a dataset leaves the folder as it was. A writer that locked a
    file its releasing holder had just removed opens the new one instead (the inode check)."""

    def __init__(self, root: Path) -> None:
        self.path = Path(root) / LOCK_PATH
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                if holder == str(os.getpid()):
                    raise HapticlogError(f"{root} is already open for writing in this process") from None
                raise HapticlogError(
                    f"{root} is being written by another process (pid {holder}); "
                    "run this again when it has finished (nothing was changed)"
                ) from None
            except BaseException:
                os.close(fd)
                raise
            if self._is_at_path(fd):
                break
            os.close(fd)  # removed by the holder that released it meanwhile: lock the new one
        self._fd: int | None = fd
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except OSError as err:  # a full disk: say which file, and leave no lock behind
            self.release()
            raise _naming(err, self.path) from err

    def _is_at_path(self, fd: int) -> bool:
        try:
            here = os.stat(self.path)
        except FileNotFoundError:
            return False
        mine = os.fstat(fd)
        return (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino)

    def moved_to(self, root: Path) -> None:
        """The locked dataset folder was renamed to `root` (a new dataset, built under a temporary name)."""
        self.path = Path(root) / LOCK_PATH

    def release(self) -> None:
        if self._fd is not None:
            try:
                if self._is_at_path(self._fd):
                    self.path.unlink()
            except OSError:  # gone already, or a folder we may not change: the lock goes with the fd
                pass
            os.close(self._fd)
            self._fd = None


def read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise HapticlogError(f"{path} is missing or damaged ({err.__class__.__name__}: {err})") from None
    if not isinstance(data, dict):
        raise HapticlogError(f"{path} is damaged: expected a JSON object")
    return data
