"""File output: atomic writes (temporary file beside the target, then rename) with the
permissions a plain ``open`` would give, report directories built beside their target and
swapped in whole, and the checks of an output path before any work.

Temporary files and directories are named ``.NAME.PID.XXXXXXXX.tmp`` (an old directory
moved aside: ``.NAME.PID.XXXXXXXX.old``) beside their target: the first write of a process
into a directory removes those whose process is dead (a run killed with SIGKILL), and
every exception or SIGINT/SIGTERM (which the CLI turns into an exception) removes a run's
own.  A write that fails raises :class:`BlockIOError` naming the file and the likely cause.
"""

from __future__ import annotations

import errno
import os
import re
import secrets
import shutil
import signal
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

from aerotri.errors import AerotriError, BlockIOError, OutputPathError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock, the swap alone
    fcntl = None


def _umask() -> int:
    """The process's umask (read without changing it where the OS allows)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for ln in fh:
                if ln.startswith("Umask:"):
                    return int(ln.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # no other way to read it; restored at once
    os.umask(mask)
    return mask


def _final_mode(path: Path, new: int = 0o666) -> int:
    """Permission bits for the file (directory: ``new=0o777``) that replaces ``path``:
    those of the one it replaces, else what ``open(path, "w")`` (``mkdir``) would give,
    ``new`` less the umask.  ``mkstemp`` and ``mkdtemp`` make 0600 and 0700 entries, which
    would hide every output from the user's group."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        return new & ~_umask()


_CAUSES = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is exceeded",
           errno.EFBIG: "the file-size limit (ulimit -f) is reached",
           errno.EACCES: "no permission to write there", errno.EPERM: "no permission",
           errno.EROFS: "the file system is read-only",
           errno.ENOTDIR: "a part of the path is a file, not a directory",
           # mkdir(exist_ok=True) of a path that is a file
           errno.EEXIST: "a part of the path is a file, not a directory",
           errno.EISDIR: "the path is a directory"}


def write_error(path, e: OSError, what: str = "cannot write") -> BlockIOError:
    """The one-line :class:`BlockIOError` of a failed write: the file, what failed and the
    likely cause (disk full, file-size limit, permission)."""
    if isinstance(e, AerotriError):
        return e
    text = e.strerror or str(e)
    cause = _CAUSES.get(e.errno)
    return BlockIOError(f"{path}: {what}: {text}" + (f"; {cause}" if cause else ""),
                        code="io.write_failed")


def _temp_prefix(name: str) -> str:
    """Prefix of this process's temporary entries for ``name`` (the pid tells a later run
    whether their writer is alive)."""
    return f".{name}.{os.getpid()}."


_LEFTOVER = re.compile(r"^\..+\.(\d+)\.[A-Za-z0-9_]{8}\.(?:tmp|old)$")
_swept: set[str] = set()


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: another user's live process
        return True
    return True


def remove_leftovers(directory, *, again: bool = False) -> list[Path]:
    """Remove the temporary files and directories that killed runs left in ``directory``
    (``.NAME.PID.XXXXXXXX.tmp`` or ``.old`` whose process ``PID`` is dead on this machine).

    Done once per process and directory (``again``: once more), on the first write there.
    Returns the entries removed.
    """
    d = os.path.abspath(directory)
    if d in _swept and not again:
        return []
    _swept.add(d)
    removed = []
    try:
        entries = list(os.scandir(d))
    except OSError:
        return removed
    for e in entries:
        m = _LEFTOVER.match(e.name)
        if m is None or _alive(int(m.group(1))):
            continue
        try:
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.unlink(e.path)
            removed.append(Path(e.path))
        except OSError:
            pass
    return removed


@contextmanager
def _signals_held():
    """SIGINT and SIGTERM wait until the block ends (a swap or a clean-up is not cut): a
    signal that arrives meanwhile is recorded and raised again, to the handler it would
    have met, when the block is done.

    Python handlers, not the thread's signal mask: a process-directed signal goes to any
    thread that does not block it (numpy's BLAS threads), and Python then runs its handler
    in the main thread at once, whatever the main thread's mask."""
    import threading

    held = (signal.SIGINT, signal.SIGTERM)
    if threading.current_thread() is not threading.main_thread():
        yield                       # only the main thread receives Python's signals
        return
    pending: list[int] = []
    old = {s: signal.getsignal(s) for s in held}
    for s in held:
        signal.signal(s, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for s in held:
            signal.signal(s, signal.SIG_DFL if old[s] is None else old[s])
        if pending:
            signal.raise_signal(pending[0])


@contextmanager
def _locked(parent: Path, name: str):
    """An exclusive ``flock`` on ``parent/.NAME.lock``, removed on release.  A lock file
    unlinked by the previous holder while this process waited is not the lock any more:
    open it again."""
    if fcntl is None:  # pragma: no cover
        yield
        return
    lock = parent / f".{name}.lock"
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except FileNotFoundError:
            same = False
        except BaseException:
            os.close(fd)
            raise
        if same:
            break
        os.close(fd)
    try:
        yield
    finally:
        try:
            os.unlink(lock)
        except OSError:
            pass
        os.close(fd)


@contextmanager
def atomic_open(path, mode: str = "w", encoding: str | None = "utf-8", newline: str | None = None):
    """Open ``path`` for writing so that readers see the old file or the whole new one.

    The data go to a temporary file in the same directory, which is renamed over
    ``path`` only when the ``with`` block ends without an exception.  The new file gets the
    permissions of the file it replaces, or 0666 less the umask for a new one.  A symbolic
    link is followed (the file it points to is replaced, not the link).  A path that is no
    regular file (``/dev/stdout``, ``/dev/null``, a named pipe) is written directly: a
    rename would replace the device or pipe itself.
    """
    shown = Path(path)
    path = shown.resolve() if shown.is_symlink() else shown
    if path.exists() and not path.is_file():
        yield from _write_special(shown, path, mode, encoding, newline)
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_leftovers(path.parent)
        fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(path.name), suffix=".tmp",
                                   dir=path.parent)
    except OSError as e:
        raise write_error(path, e) from e
    try:
        os.fchmod(fd, _final_mode(path))
        kw = {} if "b" in mode else {"encoding": encoding, "newline": newline}
        with os.fdopen(fd, mode, **kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with _signals_held():
            try:
                os.unlink(tmp)
            except OSError:
                pass
        if isinstance(e, OSError) and not isinstance(e, AerotriError):
            raise write_error(path, e) from e
        raise


def _write_special(shown, path, mode, encoding, newline):
    """Write straight into a device or pipe (see :func:`atomic_open`)."""
    kw = {} if "b" in mode else {"encoding": encoding, "newline": newline}
    try:
        with open(path, mode, **kw) as fh:
            yield fh
    except OSError as e:
        raise write_error(shown, e) from e


REPLACEABLE_SUFFIXES = (".csv", ".json", ".txt", ".png", ".html", ".gpkg")
"""The kinds of file in a directory :func:`atomic_dir` may replace (a report's)."""


REPLACEABLE_KINDS = {
    "report": ("report.json", (), REPLACEABLE_SUFFIXES, "an aerotri report"),
    "batch": ("summary.json", (), REPLACEABLE_SUFFIXES, "an aerotri batch output"),
    "simulation": ("truth/README", ("truth",), (".toml", ".csv", ".tif"),
                   "an aerotri simulation"),
    "measure": ("measure.json", (), (".toml", ".csv", ".json"),
                "a block written by aerotri measure"),
}
"""What :func:`atomic_dir` may replace, by kind: (the file that marks such a directory,
the subdirectories it may hold, the suffixes of its files, what it is called in a
refusal)."""


def replace_problem(path, kind: str = "report") -> str | None:
    """Why :func:`atomic_dir` may not replace ``path`` (None: it may).

    A missing or empty directory may be replaced, and one of the ``kind`` aerotri writes
    (:data:`REPLACEABLE_KINDS`: a report holds ``report.json``, a batch output
    ``summary.json``, a simulation ``truth/README``) with only files aerotri writes there
    (``REPLACEABLE_SUFFIXES``, and the kind's own subdirectories): anything else (a block,
    a home directory, a report the user added files to) would be deleted.
    """
    marker, subdirs, suffixes, called = REPLACEABLE_KINDS[kind]
    p = Path(path)
    if not p.exists():
        return None
    if not p.is_dir():
        return "exists and is not a directory"
    names = [e for e in p.iterdir() if not _LEFTOVER.match(e.name)]
    if not names:
        return None
    foreign = sorted(e.name + ("/" if e.is_dir() else "") for e in names
                     if (e.is_dir() and e.name not in subdirs)
                     or (not e.is_dir() and e.suffix not in suffixes))
    if foreign or not (p / marker).is_file():
        what = (", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "") if foreign
                else f"no {marker}")
        return (f"exists and is not {called} ({what}); such a directory is replaced as a "
                f"whole: give a new directory or an old one of the same kind")
    return None


@contextmanager
def atomic_dir(path, kind: str = "report"):
    """Write the directory ``path`` as a whole: readers see the old one or the new one.

    Yields a temporary directory beside ``path`` (same parent, same file system) to write
    in.  When the ``with`` block ends without an exception, an old ``path`` is renamed
    aside, the new one renamed to ``path`` and the old one removed, under a lock on
    ``.NAME.lock`` beside it (two runs writing one directory: the last one's report, whole)
    and with SIGINT/SIGTERM held until the swap is done.  On any exception the temporary
    directory is removed and ``path`` is left as it was.  The directory gets the mode of the
    one it replaces, or 0777 less the umask.

    Raises
    ------
    OutputPathError
        ``path`` may not be replaced (:func:`replace_problem` of ``kind``).
    BlockIOError
        A write failed (naming the file and the likely cause).
    """
    shown = Path(path)
    real = shown.resolve()  # a symbolic link to a report: the report it points to
    parent, name = real.parent, real.name
    problem = replace_problem(real, kind)
    if problem:
        raise OutputPathError(f"{shown}: {problem}")
    kept = f"{shown} is left as it was" if real.exists() else f"{shown} is not written"
    try:
        parent.mkdir(parents=True, exist_ok=True)
        remove_leftovers(parent, again=True)
        tmp = Path(tempfile.mkdtemp(prefix=_temp_prefix(name), suffix=".tmp", dir=parent))
    except OSError as e:
        raise write_error(shown, e) from e
    try:
        os.chmod(tmp, _final_mode(real, 0o777))
        yield tmp
        with _signals_held(), _locked(parent, name):
            old = None
            if real.exists() or real.is_symlink():
                old = parent / f"{_temp_prefix(name)}{secrets.token_hex(4)}.old"
                os.rename(real, old)
            try:
                os.rename(tmp, real)
            except BaseException:
                if old is not None:
                    os.rename(old, real)
                raise
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
    except BaseException as e:
        with _signals_held():
            shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError):
            # a file of the temporary directory is named as the file it was to become
            err = write_error(shown, e)
            raise BlockIOError(str(err).replace(str(tmp), str(shown))
                               + f"; {kept}", code=err.code) from e
        raise


def replace_files(src, dst, names) -> None:
    """Move the files ``names`` of the directory ``src`` into ``dst`` together: each is
    renamed over its namesake (a name ``src`` lacks is removed from ``dst``), one after the
    other with SIGINT and SIGTERM held and under the lock of :func:`atomic_dir`, so that
    neither an interrupt nor a second writer leaves a mix of two sets; only a SIGKILL
    within the renames (microseconds) could.  ``src`` must be on the file system of
    ``dst`` (a temporary directory beside it); its files are written in full beforehand.
    Each file keeps the mode of the one it replaces (else 0666 less the umask).
    """
    src, real = Path(src), Path(dst).resolve()
    try:
        with _signals_held(), _locked(real.parent, real.name):
            for n in names:
                new, old = src / n, real / n
                if new.is_file():
                    os.chmod(new, _final_mode(old))
                    os.replace(new, old)
                elif old.is_file():
                    old.unlink()
    except OSError as e:
        raise write_error(Path(dst), e) from e


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_open(path, "w", newline="") as fh:
        fh.write(text)


def atomic_write_bytes(path, data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def check_output_path(path, option_name: str, *, directory: bool = False) -> None:
    """Check, before any work, that an output can be written where the user asked.

    Parameters
    ----------
    path : str or Path
        The path as given; ``"-"`` (standard output) is always accepted.
    option_name : str
        The option or argument the path came from (e.g. ``"--json"``), for the message.
    directory : bool
        The output is a directory (created if missing) rather than a file.

    Raises
    ------
    OutputPathError
        For a file output: ``path`` is an existing directory.  For a directory output:
        ``path`` is an existing file.  For both: the parent directory is missing, is not a
        directory, or cannot be written to (nor can an existing target).
    """
    if str(path) == "-":
        return
    p = Path(path)
    if not directory and p.is_dir():
        raise OutputPathError(f"{option_name} {path}: is a directory; give a file name "
                              f"(a path inside it, or '-' for standard output)")
    if directory and p.exists() and not p.is_dir():
        raise OutputPathError(f"{option_name} {path}: exists and is not a directory")
    if directory and p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputPathError(f"{option_name} {path}: directory is not writable")
        return
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise OutputPathError(f"{option_name} {path}: directory {parent} does not exist; "
                              f"create it first")
    if not parent.is_dir():
        raise OutputPathError(f"{option_name} {path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option_name} {path}: cannot write to directory {parent} "
                              f"(permission denied)")


def _within(a: Path, b: Path) -> bool:
    """``a`` is ``b`` or lies inside it (both resolved)."""
    return a == b or a.is_relative_to(b)


def _same(a: Path, b: Path) -> bool:
    try:
        return a == b or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return a == b


def check_not_input(output, label: str, inputs, *, whole: bool = False) -> None:
    """Refuse, before any work, an output that would write over an input.

    Parameters
    ----------
    output : str or Path or None
        The output path as given (None or ``"-"``: nothing to check).
    label : str
        The option or argument it came from (``"--json"``, ``"OUT_BLOCK"``), for the message.
    inputs : iterable of (label, path)
        What the command reads: block directories, input files (a path None is skipped).
    whole : bool
        The output is a directory written or replaced as a whole (``--report``, an imported
        block): it must not contain an input either.

    Raises
    ------
    OutputPathError
        The output is an input (the same file, through ``..`` or links too), lies inside an
        input directory (or inside the target of a link there), or, with ``whole``,
        contains an input.  The message names both paths.
    """
    if output is None or str(output) == "-":
        return
    out = Path(output).resolve()
    for in_label, given in inputs:
        if given is None:
            continue
        src = Path(given).resolve()
        hit = None
        if _same(out, src):
            hit = "is"
        elif src.is_dir() and _within(out, src):
            hit = "is inside"
        elif whole and _within(src, out):
            hit = "contains"
        elif src.is_dir():
            # a block's file may be a link to a file elsewhere: that file is read too
            # and an output may be a hard link to a block's file
            for e in src.iterdir():
                if e.is_symlink() and (_same(out, e.resolve())
                                       or (e.is_dir() and _within(out, e.resolve()))):
                    given, hit = e, "is (through a link)"
                    break
                if out.is_file() and e.is_file() and _same(out, e):
                    given, hit = e, "is (a hard link to)"
                    break
        if hit:
            raise OutputPathError(
                f"{label} {output} {hit} the input {in_label} {given}: writing there would "
                f"destroy what is read; write the output elsewhere")
