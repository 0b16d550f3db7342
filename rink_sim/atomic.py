"""Write files so that an interrupted run never leaves a half-written one behind.

Everything rink_sim writes (trace CSV, JSON sidecars, metrics, scenes, PNGs) goes to a temporary
file in the destination folder and is renamed over the destination only when complete. A failure
or a Ctrl-C removes the temporary file. Operating-system errors become :class:`OutputError` with a
message that names the path and says what to fix.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from rink_sim.errors import OutputError


def check_output_path(path: str | os.PathLike[str], what: str = "output") -> Path:
    """Return ``path`` as a Path after checking its folder exists and is writable."""
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if p.exists() and p.is_dir():
        raise OutputError(
            f"{what} path {str(p)!r} is a folder; give a file name, e.g. {p / 'run.csv'}"
        )
    if not folder.exists():
        raise OutputError(
            f"{what} folder {str(folder)!r} does not exist; create it first (mkdir -p {folder})"
        )
    if not folder.is_dir():
        raise OutputError(f"{what} folder {str(folder)!r} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{what} folder {str(folder)!r} is not writable; choose another --out")
    return p


def describe_os_error(path: Path, err: OSError) -> str:
    """One line for an OSError hit while writing ``path``."""
    if err.errno == errno.ENOSPC:
        return f"no space left on device writing {str(path)!r}; free some space or write elsewhere"
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"permission denied writing {str(path)!r}; choose a writable folder"
    return f"cannot write {str(path)!r}: {err.strerror or err}"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], what: str = "output") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` when the block succeeds."""
    dest = check_output_path(path, what)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent or ".")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        publish_permissions(tmp)
        os.replace(tmp, dest)
    except OSError as e:
        _unlink(tmp)
        raise OutputError(describe_os_error(dest, e)) from e
    except BaseException:
        _unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str], mode: str = "w", what: str = "output", **kwargs: object
) -> Iterator[IO]:
    """``open()`` a temporary file beside ``path``; it replaces ``path`` if the block succeeds."""
    with atomic_path(path, what) as tmp:
        try:
            with open(tmp, mode, **kwargs) as fh:  # type: ignore[call-overload]
                yield fh
        except OSError as e:
            raise OutputError(describe_os_error(Path(path), e)) from e


def publish_permissions(path: Path) -> None:
    """Give a temporary file (mkstemp creates 0600) the permissions a plain ``open()`` would:
    ``0666 & ~umask``. Outputs are meant to be shared (a web folder, a coach's laptop)."""
    mask = os.umask(0o022)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def _unlink(p: Path) -> None:
    with contextlib.suppress(OSError):
        p.unlink()
