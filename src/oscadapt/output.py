"""Output folders: created on demand, and never touching a file oscadapt did not write.

One policy for every writer (``run``, ``reproduce``, ``sweep``):

- A folder oscadapt writes into carries a marker file listing the names oscadapt wrote there
  (files and folders). A folder that exists, is not empty and has no marker belongs to somebody
  else, and is refused.
- In a marked folder, only the names the marker lists are written, and only plain names (so
  nothing is written outside the folder); a name that exists but is not listed is refused.
- No symbolic link inside the folder is followed or replaced: a link where oscadapt would
  write, read or remove is refused, whatever the marker says.
- Each file is written whole or not at all: to a hidden temporary name carrying the writer's
  process id, then renamed. Temporaries left by a process that was killed are removed the next
  time the folder is prepared, matched by the writer's own names only (``.NAME.PID.XXXXXX.tmp``
  for a NAME the marker lists); any other hidden file is left alone.
- The marker is updated under an advisory lock of the folder, so concurrent writers (two runs
  of one sweep) do not lose each other's names.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from .errors import OscadaptError, OutputError, ParameterError

try:
    import fcntl
except ImportError:  # not POSIX: no lock (concurrent writers may lose a name of the marker)
    fcntl = None

MARKER = ".oscadapt-output"
_MARKER_HEADER = "This folder holds output of oscadapt; it may be rewritten. Files oscadapt wrote:\n"
#: A plain file name: no folder part, not hidden, no characters a shell or another system
#: would read differently.
_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
PLAIN_NAME_RULE = ("a plain file name: 1 to 100 letters, digits, '.', '_' or '-', starting with a "
                   "letter or digit")
#: ``.NAME.PID.XXXXXX.tmp``, the temporaries of :func:`atomic_file` and :meth:`OutputDir.scratch`.
_TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.tmp")


def check_file_name(key: str, name: object) -> str:
    """``name`` if it is a plain file name, else :class:`ParameterError` naming ``key``."""
    if not isinstance(name, str) or not _PLAIN_NAME.fullmatch(name):
        raise ParameterError(key, name, PLAIN_NAME_RULE)
    return name


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None


def refuse_link(path: Path) -> None:
    """Raise :class:`OutputError` if ``path`` is a symbolic link (never followed or replaced)."""
    st = _lstat(path)
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise OutputError(f"{path} is a symbolic link, which oscadapt never follows or replaces; "
                          "remove it or choose another --out")


def is_regular_file(path: Path) -> bool:
    """True for a regular file that is not a symbolic link."""
    st = _lstat(path)
    return st is not None and stat.S_ISREG(st.st_mode)


@contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """Hold an exclusive advisory lock of ``folder`` (its directory entry, no extra file)."""
    if fcntl is None:
        yield
        return
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


@dataclass(frozen=True)
class OutputDir:
    """An output folder prepared by :func:`prepare_output_dir`."""

    path: Path

    def written(self) -> set[str]:
        """The names of the files and folders oscadapt wrote here (from the marker)."""
        refuse_link(self.path / MARKER)
        lines = (self.path / MARKER).read_text(encoding="utf-8", errors="replace").splitlines()
        return {line for line in lines[1:] if _PLAIN_NAME.fullmatch(line)}

    def locked(self):
        """A context that holds the folder's lock (for a check-then-write of one of its files
        that concurrent writers must not interleave)."""
        return _locked(self.path)

    def _claim(self, name: str) -> Path:
        check_file_name("output file name", name)
        target = self.path / name
        refuse_link(target)
        with _locked(self.path):
            written = self.written()
            if name not in written:
                if _lstat(target) is not None:
                    raise OutputError(f"{target} exists and oscadapt did not write it; move it "
                                      "away or choose another --out")
                write_text_atomic(self.path / MARKER, _MARKER_HEADER + "".join(
                    f"{n}\n" for n in sorted(written | {name})))
        return target

    def file(self, name: str) -> Path:
        """The path for output file ``name``, recorded in the marker before it is written.

        Raises :class:`OutputError` when something of that name exists that oscadapt did not
        write, or is a symbolic link; ``name`` must be a plain file name.
        """
        try:
            return self._claim(name)
        except OscadaptError:
            raise
        except OSError as exc:
            raise OutputError(f"cannot write to {self.path / name}: {exc.strerror or exc}") from None

    def folder(self, name: str) -> Path:
        """The sub-folder ``name``, recorded in the marker and created if missing (as
        :meth:`file`; a symbolic link or a file of that name is refused)."""
        target = self.file(name)
        try:
            target.mkdir(exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create {target}: {exc.strerror or exc}") from None
        st = _lstat(target)
        if st is None or not stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{target} is not a folder; move it away or choose another --out")
        return target

    @contextmanager
    def scratch(self, name: str) -> Iterator[Path]:
        """A temporary folder ``.NAME.PID.XXXXXX.tmp`` here, removed on exit (or, if the
        process is killed, the next time the folder is prepared)."""
        import tempfile

        self.file(name)  # recorded, so a killed writer's scratch is recognised as ours
        path = Path(tempfile.mkdtemp(dir=self.path, prefix=f".{name}.{os.getpid()}.", suffix=".tmp"))
        try:
            yield path
        finally:
            shutil.rmtree(path, ignore_errors=True)

    def remove_stale_temporaries(self, folder: Path | None = None,
                                 owned: Callable[[str], bool] | None = None) -> None:
        """Remove the temporaries whose writer is no longer running, in this folder (names
        the marker lists) or in its sub-folder ``folder`` (names for which ``owned`` is true)."""
        where = self.path if folder is None else folder
        if owned is None:
            names = self.written() | {MARKER}
            owned = names.__contains__
        _remove_stale(where, owned)


def prepare_output_dir(path: str | os.PathLike) -> OutputDir:
    """Create (or reuse) an output folder, or raise :class:`OscadaptError` saying why not.

    Temporaries that a killed oscadapt process left in a marked folder are removed (see the
    module's docstring).
    """
    out = Path(path)
    try:
        check_output_dir(out)
        out.mkdir(parents=True, exist_ok=True)
        with _locked(out):
            refuse_link(out / MARKER)
            if not (out / MARKER).is_file():
                write_text_atomic(out / MARKER, _MARKER_HEADER)
        folder = OutputDir(out)
        folder.remove_stale_temporaries()
    except OscadaptError:
        raise
    except OSError as exc:
        raise OutputError(f"cannot write to --out {str(out)!r}: {exc.strerror or exc}") from None
    return folder


def check_output_dir(out: Path) -> bool:
    """Refuse ``out`` (without writing anything) unless it is missing, empty or oscadapt's;
    True when it exists and is oscadapt's."""
    try:
        if out.is_symlink() and not out.exists():
            raise OscadaptError(f"--out {str(out)!r} is a symbolic link to nothing; choose a folder")
        if out.exists() and not out.is_dir():
            raise OscadaptError(f"--out {str(out)!r} is a file, not a folder")
        if not out.is_dir():
            return False
        refuse_link(out / MARKER)
        if (out / MARKER).is_file():
            return True
        # a folder being created by another oscadapt process, or left by one killed while it
        # wrote the marker, holds only the marker's temporary: it is still oscadapt's, and empty
        entries = list(out.iterdir())
        if any(not _marker_temporary(e) for e in entries):
            raise OscadaptError(f"--out {str(out)!r} holds files oscadapt did not write; "
                                "choose an empty or new folder")
        return False
    except OscadaptError:
        raise
    except OSError as exc:
        raise OutputError(f"cannot read --out {str(out)!r}: {exc.strerror or exc}") from None


def _remove_stale(folder: Path, owned: Callable[[str], bool]) -> None:
    for entry in folder.iterdir():
        match = _TEMPORARY.fullmatch(entry.name)
        if not match or not owned(match["name"]) or _running(int(match["pid"])):
            continue
        st = _lstat(entry)
        if st is not None and stat.S_ISREG(st.st_mode):
            entry.unlink(missing_ok=True)
        elif st is not None and stat.S_ISDIR(st.st_mode):
            shutil.rmtree(entry, ignore_errors=True)  # never follows links inside


def _marker_temporary(entry: Path) -> bool:
    """True for a temporary of the marker file (a regular file)."""
    match = _TEMPORARY.fullmatch(entry.name)
    return bool(match and match["name"] == MARKER and is_regular_file(entry))


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return pid < 2**31  # running, as another user; an absurd pid is nobody's
    return True


@contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "w"):
    """Open a temporary file beside ``path`` and rename it onto ``path`` once written whole.

    On any error the temporary file is removed and ``path`` is left as it was; an error of the
    file system (disk full, no permission) is raised as :class:`OutputError` naming ``path``,
    never the temporary. The file gets the permissions a plain ``open`` would give (0666 less
    the umask). A symbolic link at ``path`` is refused, never replaced.
    """
    with atomic_path(path) as tmp:
        try:
            fh = open(tmp, mode, **({} if "b" in mode else {"encoding": "utf-8", "newline": ""}))
        except OSError as exc:
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        with fh:
            yield fh


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` (an empty file) for a writer that wants a name, renamed
    onto ``path`` when the block ends without an error (see :func:`atomic_file`)."""
    import tempfile

    path = Path(path)
    tmp = None
    try:
        refuse_link(path)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
        os.close(fd)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        yield Path(tmp)
        refuse_link(path)
        os.replace(tmp, path)
    except OSError as exc:
        _discard(tmp)
        if isinstance(exc, OscadaptError):
            raise
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        _discard(tmp)
        raise


def _discard(tmp: str | None) -> None:
    if tmp is not None and os.path.lexists(tmp):
        os.unlink(tmp)


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all."""
    with atomic_file(path) as fh:
        fh.write(text)
    return path
