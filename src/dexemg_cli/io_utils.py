"""Safe outputs: never overwrite without --force, never leave a half-written file behind.

Every command that writes goes through here, so one rule holds for every output, file or
folder (see "Outputs and errors" in docs/architecture.md):

- it is written under a hidden temporary name beside its final path (`.NAME.tmp.EXT`,
  `temp_path`) and renamed into place only once complete (`atomic_output`,
  `atomic_output_folder`);
- a second writer of the same output is refused at once (`output_lock`: an flock on
  `.NAME.lock`), so two runs never both succeed nor mix their files;
- an existing output is refused without `force`, and `force` replaces it only at the final
  rename; a folder is never taken for a file;
- the parent folder must exist: no command creates missing parents (a typo in a path
  should not grow a new tree of folders);
- on any failure the temporary is removed, and an operating-system refusal (disk full, file
  too large, read-only disk, no permission) becomes one `DexemgError` line naming the path and
  the reason. The one file a failure may leave is a recording's own `NAME.mcap.partial`,
  which `dexemg doctor --recover` saves.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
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
    if exc.errno is None and str(exc):  # numpy's tofile: "N requested and M written"
        reason = f"the write was cut short ({exc}); is the disk full?"
    if exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
        reason += "; choose a writable folder"
    elif exc.errno in (errno.ENOSPC, errno.EDQUOT):
        reason += "; free some space or choose another disk"
    elif exc.errno == errno.EFBIG:
        reason += "; over this system's file-size limit (ulimit -f)"
    if where is None:  # a write() on an open file names none
        return DexemgError(f"cannot {action} the output: {reason}")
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


def temp_path(path: str | os.PathLike[str], tag: str = "tmp") -> Path:
    """`.NAME.tmp.EXT` beside `path`: hidden, on the same disk (so the final rename is atomic),
    and ending in the output's own extension, from which torch and matplotlib pick a format."""
    path = Path(path)
    return path.with_name(f".{path.name}.{tag}{path.suffix}")


def lock_path(path: str | os.PathLike[str]) -> Path:
    """`.NAME.lock` beside `path`: the lock file of `output_lock`."""
    path = Path(path)
    return path.with_name(f".{path.name}.lock")


@contextlib.contextmanager
def output_lock(path: str | os.PathLike[str]) -> Iterator[None]:
    """Hold the one-writer lock of the output `path` for the block, or refuse at once.

    The lock is an advisory `flock` on `.NAME.lock` beside `path`, so a second dexemg writing
    the same output (two `eval -o X`, two `train --force` into one folder) fails with one line
    instead of mixing or replacing files. The kernel drops the lock when its holder dies, so a
    lock file left by `kill -9` never blocks a later run. Where advisory locks do not exist
    (Windows), the final no-clobber rename still lets only one of two writers publish."""
    path = Path(path)
    lock = lock_path(path)
    for _ in range(8):  # the holder may remove the file between our open and our lock
        try:
            f = os.fdopen(os.open(lock, os.O_RDWR | os.O_CREAT, 0o644), "r+b")
        except OSError as exc:
            raise os_error(exc, path, "lock") from None
        if not lock_exclusive(f):
            f.close()
            raise DexemgError(f"another process is writing {path}; wait for it to finish "
                              "or choose another output")
        try:
            same = os.path.samestat(os.fstat(f.fileno()), os.stat(lock))
        except OSError:
            same = False
        if same:
            break
        f.close()
    else:
        raise DexemgError(f"cannot lock {path}: its lock file keeps changing; "
                          "is another process writing it?")
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)  # before closing: a waiter holding the old file retries
        f.close()


def remove_path(path: Path) -> None:
    """Remove a file or folder if present (a temporary left by a killed run)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


def publish_file(tmp: Path, path: Path, force: bool) -> None:
    """Rename the finished `tmp` onto `path`: replacing it only with `force`, else failing
    if `path` appeared meanwhile (a hard link is the atomic no-clobber rename)."""
    if force:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise DexemgError(f"{path} already exists; pass --force to overwrite it") from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV,
                             errno.EMLINK):
            raise
        if path.exists():  # no hard links on this disk: the lock keeps other dexemg out
            raise DexemgError(f"{path} already exists; pass --force to overwrite it") from None
        os.replace(tmp, path)
        return
    tmp.unlink()


def publish_folder(tmp: Path, path: Path, force: bool) -> None:
    """Rename the finished folder `tmp` onto `path`: an empty `path` is simply replaced; one
    with files only with `force`, and then only at this last step (the old one is moved aside,
    the new one renamed in, the old one removed)."""
    if path.is_dir():
        with contextlib.suppress(OSError):
            path.rmdir()  # empty: nothing to lose
    if not path.exists():
        os.rename(tmp, path)
        return
    if not force:
        raise DexemgError(f"{path} already exists; pass --force to replace it")
    old = temp_path(path, "old")
    remove_path(old)
    os.rename(path, old)
    os.rename(tmp, path)
    shutil.rmtree(old, ignore_errors=True)


def _own_os_error(exc: OSError, *paths: Path) -> bool:
    """Whether `exc` is about one of our output paths (or names no file: a write() failing)."""
    return exc.filename is None or str(exc.filename) in {str(p) for p in paths}


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str], force: bool = False,
                  suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds.

    The one way to write an output file. The output is locked against a second writer for
    the whole block (`output_lock`); the temporary (`temp_path`, or `NAME + suffix`) is removed
    if the block fails; `force` replaces an existing file only at the final rename. An OSError
    while writing or renaming (disk full, file too large, read-only disk) becomes one
    DexemgError line naming `path` and the reason.
    """
    path = Path(path)
    check_output_path(path, force)
    with output_lock(path):
        check_output_path(path, force)  # again under the lock: a writer may just have finished
        tmp = path.with_name(path.name + suffix) if suffix else temp_path(path)
        remove_path(tmp)
        try:
            yield tmp
            publish_file(tmp, path, force)
        except OSError as exc:
            remove_path(tmp)
            if not _own_os_error(exc, tmp, path):
                raise  # about another file (an input, say): not ours to rephrase
            raise os_error(exc, path) from None
        except BaseException:
            remove_path(tmp)
            raise


@contextlib.contextmanager
def atomic_outputs(paths: Sequence[str | os.PathLike[str]],
                   force: bool = False) -> Iterator[list[Path]]:
    """`atomic_output` for a set of files that belong together (a report's .json, .md and
    .png in a shared folder): every one locked and checked before any work, written under its
    temporary name, and renamed into place only once all are complete."""
    with contextlib.ExitStack() as stack:
        paths = [Path(p) for p in paths]
        for path in paths:
            check_output_path(path, force)
        for path in paths:
            stack.enter_context(output_lock(path))
        tmps = [temp_path(p) for p in paths]
        for path, tmp in zip(paths, tmps, strict=True):
            check_output_path(path, force)
            remove_path(tmp)
        try:
            yield tmps
            for path, tmp in zip(paths, tmps, strict=True):
                publish_file(tmp, path, force)
        except OSError as exc:
            for tmp in tmps:
                remove_path(tmp)
            if not _own_os_error(exc, *paths, *tmps):
                raise
            raise os_error(exc, paths[0].parent) from None
        except BaseException:
            for tmp in tmps:
                remove_path(tmp)
            raise


def check_output_folder(path: str | os.PathLike[str], force: bool,
                        owned: Callable[[Path], bool] | None = None, what: str = "output") -> None:
    """The rules for a folder that a command writes as a whole (a report, a run): it may be
    new or empty; one with files is replaced only with `force`, and only if `owned(path)` says
    it holds an earlier output of the same kind (never a folder of someone's other files)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise DexemgError(f"{path} is a file, not a folder; give a folder (or a new name) "
                          "for the output")
    if not path.parent.is_dir():
        raise DexemgError(f"output folder {path.parent} does not exist; create it first")
    if path.is_dir() and any(path.iterdir()):
        if owned is not None and not owned(path):
            raise DexemgError(f"{path} holds files that are not a {what}; choose a new or "
                              "empty folder")
        if not force:
            raise DexemgError(f"{path} already holds a {what}; pass --force to overwrite it")
    check_writable(path.parent)


@contextlib.contextmanager
def atomic_output_folder(path: str | os.PathLike[str], force: bool = False,
                         owned: Callable[[Path], bool] | None = None,
                         what: str = "output") -> Iterator[Path]:
    """Yield a temporary folder beside `path`, renamed onto `path` only if the block succeeds.

    The one way to write an output folder (an eval report, a run folder): locked like
    `atomic_output`, filled under `.NAME.tmp`, removed entirely on failure, and published by
    `publish_folder`. See `check_output_folder` for which existing folders may be replaced.
    """
    path = Path(path)
    check_output_folder(path, force, owned, what)
    with output_lock(path):
        check_output_folder(path, force, owned, what)
        with staged_folder(path, force) as tmp:
            yield tmp


@contextlib.contextmanager
def staged_folder(path: Path, force: bool,
                  on_interrupt: Callable[[Path], None] | None = None) -> Iterator[Path]:
    """The staging half of `atomic_output_folder`, for a caller already holding the output
    lock: a fresh `.NAME.tmp` beside `path`, published onto `path` when the block succeeds and
    removed when it fails. An OS error on a file of the staging folder (or on `path`) is one
    line naming `path`; a `DexemgError` names the final path instead of the temporary one.
    `on_interrupt(tmp)` runs on Ctrl-C before the folder is removed (e.g. to publish a run
    worth resuming)."""
    tmp = temp_path(path)
    remove_path(tmp)
    try:
        tmp.mkdir()
        yield tmp
        publish_folder(tmp, path, force)
    except KeyboardInterrupt:
        if on_interrupt is not None:
            on_interrupt(tmp)
        remove_path(tmp)
        raise
    except OSError as exc:
        remove_path(tmp)
        if exc.filename is not None and not str(exc.filename).startswith(str(tmp)) \
                and str(exc.filename) != str(path):
            raise
        raise os_error(exc, path) from None
    except DexemgError as exc:
        remove_path(tmp)
        raise in_final_folder(exc, tmp, path) from None
    except BaseException:
        remove_path(tmp)
        raise


def in_final_folder(exc: DexemgError, tmp: Path, path: Path) -> DexemgError:
    """`exc` naming the output folder's final path instead of its temporary one (a file in
    it that could not be written is `REPORT/report.html` to the user, not `.REPORT.tmp/…`)."""
    return DexemgError(str(exc).replace(str(tmp), str(path)))


@contextlib.contextmanager
def atomic_output_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A cache entry: a folder filled beside `path` and put in place of any older `path`
    (always replaced, no --force: a cache is derived data, and its missing parents are
    created); removed if the block fails. Not locked: two runs sharing a cache may fill one
    entry side by side, each under its own temporary name, and either result is right."""
    path = Path(path)
    tmp = temp_path(path, f"tmp{os.getpid()}")
    try:
        tmp.mkdir(parents=True)
        yield tmp
        if path.exists():
            shutil.rmtree(path, ignore_errors=True)
        os.replace(tmp, path)
    except OSError as exc:
        remove_path(tmp)
        if not path.is_dir() or not any(path.iterdir()):
            raise os_error(exc, path) from None
        # another run filled the entry first (replace onto a non-empty folder): keep theirs
    except BaseException:
        remove_path(tmp)
        raise


def write_text_atomic(path: str | os.PathLike[str], text: str, force: bool = False) -> Path:
    """Write a whole text file through `atomic_output`."""
    with atomic_output(path, force) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_buffered(path: str | os.PathLike[str], fill: Callable[[BinaryIO], None],
                   force: bool = False) -> Path:
    """Write a file whose writer cannot report a full disk cleanly: `fill` writes into memory,
    then the bytes go to disk through `atomic_output`. torch's archive writer turns ENOSPC
    into a RuntimeError (`torch.save`) or aborts the process (`torch.jit.save`); in memory it
    cannot fail that way, and the plain write that follows raises an ordinary OSError."""
    import io

    buffer = io.BytesIO()
    fill(buffer)
    with atomic_output(path, force) as tmp, open(tmp, "wb") as f:
        f.write(buffer.getbuffer())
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
