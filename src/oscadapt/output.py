"""Output folders: created on demand, and never touching a file oscadapt did not write.

A folder oscadapt writes into carries a marker file listing the files oscadapt wrote there. A
folder that exists, is not empty and has no marker belongs to somebody else, and is refused; in
a marked folder, only the files the marker lists are replaced, and only under plain file names
(so nothing is written outside the folder). Each file is written whole or not at all: to a
hidden temporary name carrying the writer's process id, then renamed; temporaries left by a
process that was killed are removed the next time the folder is prepared.
"""

from __future__ import annotations

import os
import re
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .errors import OscadaptError, OutputError, ParameterError

MARKER = ".oscadapt-output"
_MARKER_HEADER = "This folder holds output of oscadapt; it may be rewritten. Files oscadapt wrote:\n"
#: A plain file name: no folder part, not hidden, no characters a shell or another system
#: would read differently.
_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
PLAIN_NAME_RULE = ("a plain file name: 1 to 100 letters, digits, '.', '_' or '-', starting with a "
                   "letter or digit")
#: ``.NAME.PID.XXXXXX.tmp``, the temporaries of :func:`atomic_file`.
_TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.tmp")


def check_file_name(key: str, name: object) -> str:
    """``name`` if it is a plain file name, else :class:`ParameterError` naming ``key``."""
    if not isinstance(name, str) or not _PLAIN_NAME.fullmatch(name):
        raise ParameterError(key, name, PLAIN_NAME_RULE)
    return name


@dataclass(frozen=True)
class OutputDir:
    """An output folder prepared by :func:`prepare_output_dir`."""

    path: Path

    def written(self) -> set[str]:
        """The names of the files oscadapt wrote here (from the marker)."""
        lines = (self.path / MARKER).read_text(encoding="utf-8", errors="replace").splitlines()
        return {line for line in lines[1:] if _PLAIN_NAME.fullmatch(line)}

    def file(self, name: str) -> Path:
        """The path for output file ``name``, recorded in the marker before it is written.

        Raises :class:`OutputError` when a file of that name exists that oscadapt did not
        write; ``name`` must be a plain file name.
        """
        check_file_name("output file name", name)
        target = self.path / name
        written = self.written()
        if name not in written:
            if target.exists() or target.is_symlink():
                raise OutputError(f"{target} exists and oscadapt did not write it; move it away "
                                  "or choose another --out")
            write_text_atomic(self.path / MARKER, _MARKER_HEADER + "".join(
                f"{n}\n" for n in sorted(written | {name})))
        return target


def prepare_output_dir(path: str | os.PathLike) -> OutputDir:
    """Create (or reuse) an output folder, or raise :class:`OscadaptError` saying why not.

    Temporaries that a killed oscadapt process left in a marked folder are removed.
    """
    out = Path(path)
    try:
        if out.exists() and not out.is_dir():
            raise OscadaptError(f"--out {str(out)!r} is a file, not a folder")
        if out.is_dir() and not (out / MARKER).is_file():
            # a process killed while writing the marker of a new folder leaves only the marker's
            # temporary: the folder is still oscadapt's, and empty
            stale = [e for e in out.iterdir() if _stale_marker_temporary(e)]
            if any(e not in stale for e in out.iterdir()):
                raise OscadaptError(f"--out {str(out)!r} holds files oscadapt did not write; "
                                    "choose an empty or new folder")
            for entry in stale:
                entry.unlink(missing_ok=True)
        out.mkdir(parents=True, exist_ok=True)
        if not (out / MARKER).is_file():
            write_text_atomic(out / MARKER, _MARKER_HEADER)
        _remove_stale_temporaries(out)
    except OscadaptError:
        raise
    except OSError as exc:
        raise OutputError(f"cannot write to --out {str(out)!r}: {exc.strerror or exc}") from None
    return OutputDir(out)


def _remove_stale_temporaries(out: Path) -> None:
    """Remove the temporaries of :func:`atomic_file` whose writer is no longer running."""
    for entry in out.iterdir():
        match = _TEMPORARY.fullmatch(entry.name)
        if match and entry.is_file() and not _running(int(match["pid"])):
            entry.unlink(missing_ok=True)


def _stale_marker_temporary(entry: Path) -> bool:
    """True for a temporary of the marker file whose writer is no longer running."""
    match = _TEMPORARY.fullmatch(entry.name)
    return bool(match and match["name"] == MARKER and entry.is_file() and not _running(int(match["pid"])))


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
    the umask).
    """
    import tempfile

    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8", "newline": ""})) as fh:
            yield fh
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
    if tmp is not None and os.path.exists(tmp):
        os.unlink(tmp)


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all."""
    with atomic_file(path) as fh:
        fh.write(text)
    return path
