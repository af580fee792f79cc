"""Safe output files: never overwrite without --force, never leave a half-written file behind.

Every command that writes goes through here, so the rules hold in one place: an existing output
is refused without `force`; a folder is never taken for a file; a result appears under its
final name only once complete (written beside it, then renamed); a failed write removes its
temporary file; and an operating-system refusal (read-only disk, no permission, disk full)
becomes one `DexemgError` line naming the path, not a traceback.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from dexemg_cli.errors import DexemgError

PARTIAL_SUFFIX = ".partial"


def os_error(exc: OSError, path: str | os.PathLike[str] | None = None,
             action: str = "write") -> DexemgError:
    """One line for an OSError: what could not be done, to which path (`path`, else the
    error's own file name), and why."""
    where = path if path is not None else exc.filename
    reason = exc.strerror or type(exc).__name__
    if exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
        reason += "; choose a writable folder"
    elif exc.errno == errno.ENOSPC:
        reason += "; free some space or choose another disk"
    return DexemgError(f"cannot {action} {where}: {reason}")


def check_writable(folder: str | os.PathLike[str]) -> None:
    """Fail now, not after minutes of work, where files cannot be created in `folder` (or in
    its nearest existing ancestor): a read-only disk, no permission, a pseudo-filesystem.
    Probes with an anonymous temporary file, which leaves nothing behind."""
    folder = Path(folder)
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise os_error(exc, folder, "write in") from None


def check_output_path(path: str | os.PathLike[str], force: bool) -> None:
    """Refuse to clobber an existing file unless the user asked for it, and refuse a folder
    where a file is expected (even with force: replacing a folder would lose its contents)."""
    path = Path(path)
    if path.is_dir():
        raise DexemgError(f"{path} is a folder; give the path of a file to write")
    if path.exists() and not force:
        raise DexemgError(f"{path} already exists; pass --force to overwrite it")
    parent = path.parent
    if not parent.exists():
        raise DexemgError(f"output folder {parent} does not exist")
    if not parent.is_dir():
        raise DexemgError(f"{parent} is a file, not a folder; cannot write {path} inside it")
    check_writable(parent)


def check_output_dir(path: str | os.PathLike[str], parents: bool = False) -> None:
    """A folder to write into: it may exist (as a folder) or be created, in an existing
    folder unless `parents`."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise DexemgError(f"{path} is a file, not a folder; give a folder (or a new name) "
                          "for the output")
    if not path.exists() and not parents and not path.parent.is_dir():
        raise DexemgError(f"output folder {path.parent} does not exist")
    check_writable(path)


def make_output_dir(path: str | os.PathLike[str], parents: bool = False) -> Path:
    """Create the output folder `path` (and missing parents if `parents`); OSError as one
    line."""
    path = Path(path)
    check_output_dir(path, parents)
    try:
        path.mkdir(parents=parents, exist_ok=True)
    except OSError as exc:
        raise os_error(exc, path, "create the folder") from None
    return path


@contextlib.contextmanager
def removed_on_failure(path: str | os.PathLike[str],
                       keep: Callable[[Path], bool] = lambda p: False) -> Iterator[None]:
    """On failure, remove the folder `path` if this block created it, unless `keep(path)`
    (say, it already holds a checkpoint worth resuming from). A folder that existed before
    is never touched."""
    path = Path(path)
    existed = path.exists()
    try:
        yield
    except BaseException:
        if not existed and path.is_dir() and not keep(path):
            shutil.rmtree(path, ignore_errors=True)
        raise


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str], force: bool = False,
                  suffix: str = PARTIAL_SUFFIX) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds.

    The temporary file is removed if the block fails. An OSError while writing or renaming
    becomes one DexemgError line.
    """
    path = Path(path)
    check_output_path(path, force)
    tmp = path.with_name(path.name + suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if exc.filename not in (None, str(tmp), str(path)):
            raise  # about another file (an input, say): not ours to rephrase
        raise os_error(exc, path) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_output_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Like `atomic_output`, for a folder of files (a cache entry): filled beside `path` under
    a temporary name, then put in place of any older `path`; removed if the block fails."""
    path = Path(path)
    tmp = path.with_name(path.name + PARTIAL_SUFFIX)
    shutil.rmtree(tmp, ignore_errors=True)  # a crashed earlier attempt
    try:
        tmp.mkdir(parents=True)
        yield tmp
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise os_error(exc, path) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_text_atomic(path: str | os.PathLike[str], text: str, force: bool = False) -> Path:
    """Write a whole text file through `atomic_output`."""
    with atomic_output(path, force) as tmp:
        tmp.write_text(text)
    return Path(path)


def create_exclusive(path: str | os.PathLike[str]) -> BinaryIO:
    """Open a new file for writing; FileExistsError if it exists (O_EXCL: exactly one of two
    racing creators succeeds). Other OSErrors become one DexemgError line."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        raise
    except OSError as exc:
        raise os_error(exc, path, "create") from None
    return os.fdopen(fd, "wb")


def lock_exclusive(f: BinaryIO) -> bool:
    """Take an advisory exclusive lock on an open file without waiting; False if held."""
    try:
        import fcntl
    except ImportError:  # no advisory locks here (Windows): O_EXCL still holds
        return True
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def is_locked(path: str | os.PathLike[str]) -> bool:
    """Whether a live process holds `lock_exclusive` on the file at `path`."""
    try:
        with open(path, "rb") as f:
            return not lock_exclusive(f)  # closing the file drops a lock we took
    except OSError:
        return False
