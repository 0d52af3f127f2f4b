"""Writing output files whole or not at all."""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Callable
from pathlib import Path

from halfcar_tune.errors import OutputError

__all__ = ["MAX_READ_BYTES", "read_small_text", "write_atomic"]

MAX_READ_BYTES = 16 * 1024 * 1024
"""The largest file a command reads back as text (a weights file, a controller export)."""


def read_small_text(path: str | Path, what: str) -> str:
    """The UTF-8 text of the regular file ``path``, at most :data:`MAX_READ_BYTES`.

    Raises
    ------
    OSError
        It cannot be opened or read.
    ValueError
        It is not a regular file, is larger than the limit, or is not UTF-8 (the message
        says which, naming ``what``).
    """
    import os
    import stat

    with open(path, "rb") as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what} is not a regular file")
        data = f.read(MAX_READ_BYTES + 1)
    if len(data) > MAX_READ_BYTES:
        raise ValueError(f"{what} is larger than {MAX_READ_BYTES // (1024 * 1024)} MiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{what} is not UTF-8 text") from None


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
