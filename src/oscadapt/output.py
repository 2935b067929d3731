"""Output folders: created on demand, and never silently overwriting a user's files.

A folder oscadapt writes into carries a marker file. A folder that exists, is not empty and has
no marker belongs to somebody else, and is refused; files oscadapt wrote earlier into a marked
folder are replaced (each file whole: written to a temporary name, then renamed).
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import OscadaptError

MARKER = ".oscadapt-output"


def prepare_output_dir(path: str | os.PathLike) -> Path:
    """Create (or reuse) an output folder, or raise :class:`OscadaptError` saying why not."""
    out = Path(path)
    try:
        if out.exists() and not out.is_dir():
            raise OscadaptError(f"--out {str(out)!r} is a file, not a folder")
        if out.is_dir() and any(out.iterdir()) and not (out / MARKER).exists():
            raise OscadaptError(f"--out {str(out)!r} holds files oscadapt did not write; "
                                "choose an empty or new folder")
        out.mkdir(parents=True, exist_ok=True)
        (out / MARKER).write_text("This folder holds output of oscadapt; it may be rewritten.\n")
    except OscadaptError:
        raise
    except OSError as exc:
        raise OscadaptError(f"cannot write to --out {str(out)!r}: {exc.strerror or exc}") from None
    return out


@contextmanager
def atomic_file(path: Path, mode: str = "w"):
    """Open a temporary file beside ``path`` and rename it onto ``path`` once written whole.

    On any error the temporary file is removed and ``path`` is left as it was. The file gets
    the permissions a plain ``open`` would give (0666 less the umask).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8", "newline": ""})) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all."""
    with atomic_file(path) as fh:
        fh.write(text)
    return path
