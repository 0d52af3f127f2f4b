"""Writing output files whole or not at all."""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Callable
from pathlib import Path

from halfcar_tune.errors import OutputError

__all__ = ["write_atomic"]


def write_atomic(path: Path, write: Callable[[Path], object]) -> Path:
    """Write ``path`` through a temporary file in its folder, renamed into place when whole.

    ``write(tmp)`` writes the content to ``tmp``, a new empty file next to ``path`` (created
    exclusively, with the permissions a plain new file gets); :func:`os.replace` then puts it
    in place of ``path`` in one step. Whatever happens, no temporary file is left behind, and
    ``path`` is either its old self or complete.

    Parameters
    ----------
    path : Path
        The file to write; its folder is created if missing.
    write : callable
        Writes the content to the path it is given (its return value is ignored).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        An :class:`OSError` while writing (no space left, file too large, no permission);
        the message names ``path`` and the reason.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.part")
    created = False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        created = True
        write(tmp)
        os.replace(tmp, path)
        created = False
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    finally:
        if created:
            with contextlib.suppress(OSError):  # the error being raised matters more
                tmp.unlink()
    return path
