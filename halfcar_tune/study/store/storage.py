"""Study storages: SQLite (default), PostgreSQL, or a journal file; and the budget lock.

* ``sqlite:///path.db``: an Optuna RDB storage whose connections use WAL journalling,
  ``synchronous=NORMAL`` and a 60 s busy timeout, so several worker processes share one file
  without "database is locked" failures (WAL lets readers proceed beside the one writer; the
  timeout makes a writer wait for the lock instead of failing).
* ``postgresql://...``: an Optuna RDB storage, for workers on several machines.
* ``journal:///path.journal`` (or a path ending ``.journal``): Optuna's append-only journal
  file, with its own file lock. A writer that dies mid-append (or a full disk) leaves a partial
  last record; Optuna's reader skips it, but the next append would be glued onto it and make
  the journal unreadable. So before each append, under Optuna's journal lock (the one every
  :class:`~optuna.storages.journal.JournalFileBackend` takes to append, hence never while
  another writer is mid-append), a partial last record is cut off, with a note on stderr. A
  file that is not a journal, or has a corrupt record before its last line, is refused with
  the byte offset of the first bad record: that is not repaired.

In-memory SQLite (``sqlite:///:memory:``, ``sqlite://``, ``mode=memory``) is refused: it would
hold a study for one process only, so ``--jobs`` workers and later commands would not see it.

``StorageSpec.open(writable=False)``, for commands that only read, creates and modifies no
file and needs only read access: SQLite with ``PRAGMA query_only`` if the file and its folder
are writable (so the last connection still removes ``-wal`` and ``-shm``), else through
``file:PATH?mode=ro``, or ``immutable=1`` when the folder is not writable and there is no
``-wal`` or ``-shm`` (a WAL-mode file cannot be opened ``mode=ro`` without creating its
``-shm``); a journal is checked but neither locked nor repaired; PostgreSQL is opened as for
writing (the server's grants decide).

:class:`BudgetLock` serialises the few milliseconds in which a worker counts the study's
complete trials and writes its own, so that N workers never overshoot ``--trials``: an
``fcntl`` lock file beside a file storage, a PostgreSQL advisory lock on a server.
"""

from __future__ import annotations

import fcntl
import os
import sqlite3
import stat
import zlib
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any
from urllib.parse import quote

from halfcar_tune.errors import ParameterError, StudyError
from halfcar_tune.study.problem import DEFAULT_STORAGE

__all__ = ["DEFAULT_STORAGE", "BudgetLock", "StorageSpec", "first_line", "parse_storage",
           "root_cause"]


@dataclass(frozen=True)
class StorageSpec:
    """A parsed storage URL."""

    url: str
    kind: str
    """``sqlite``, ``postgresql`` or ``journal``."""
    path: Path | None
    """The file, for ``sqlite`` and ``journal``."""

    def open(self, writable: bool = True) -> Any:
        """The Optuna storage object.

        Parameters
        ----------
        writable : bool
            True (default), for commands that write trials: the folder and file are created
            if missing, SQLite connections use WAL journalling, a journal's partial last
            record is cut off before each append. False, for commands that only read
            (``export``, ``report``): the file must exist and nothing is created, locked or
            modified; read access to the file is enough.

        Raises
        ------
        StudyError
            The storage cannot be opened (missing file when reading, no permission, a server
            that does not answer, a journal that is not a journal); one line.
        """
        import optuna
        from optuna.storages import JournalStorage

        from halfcar_tune.study.store.optuna_adapter import FastReadRDBStorage

        if self.path is not None:
            if not writable:
                if not self.path.is_file():
                    raise StudyError(f"--storage: {self.path} does not exist")
            else:
                try:
                    self.path.parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise StudyError(f"--storage: cannot create {self.path.parent}: "
                                     f"{exc.strerror}") from None
        try:
            if self.kind == "journal":
                from halfcar_tune.study.store._journal import (
                    CheckedJournalBackend,
                    ReadOnlyJournalBackend,
                )

                assert self.path is not None
                backend = (CheckedJournalBackend(self.path) if writable
                           else ReadOnlyJournalBackend(self.path))
                try:
                    return JournalStorage(backend)
                except (AssertionError, KeyError, ValueError, TypeError, IndexError) as exc:
                    # well-formed JSON that Optuna cannot replay (an unknown op code, a
                    # missing field, a bad date): refuse, never append after it
                    raise StudyError(
                        f"--storage: journal {self.path}: a record Optuna cannot replay "
                        f"({type(exc).__name__}: {first_line(exc)}); restore the file or "
                        "choose another") from None
            if self.kind == "sqlite":
                assert self.path is not None
                if not writable:
                    return _closed_at_exit(FastReadRDBStorage(
                        self.url, engine_kwargs={"creator": _sqlite_reader(self.path)},
                        skip_table_creation=True))
                path = str(self.path)

                def connect() -> sqlite3.Connection:
                    conn = sqlite3.connect(path, timeout=60.0, check_same_thread=False)
                    conn.execute("PRAGMA journal_mode=WAL")
                    conn.execute("PRAGMA synchronous=NORMAL")
                    return conn

                return _closed_at_exit(FastReadRDBStorage(self.url,
                                                          engine_kwargs={"creator": connect}))
            return _closed_at_exit(FastReadRDBStorage(self.url,
                                                      engine_kwargs={"pool_pre_ping": True}))
        except (optuna.exceptions.StorageInternalError, OSError, sqlite3.Error) as exc:
            raise StudyError(f"--storage: cannot open {self.url}: {first_line(exc)}") from None
        except Exception as exc:  # sqlalchemy errors: a server that does not answer, etc.
            if type(exc).__module__.startswith("sqlalchemy"):
                raise StudyError(
                    f"--storage: cannot open {self.url}: {first_line(exc)}"
                ) from None
            raise


def _closed_at_exit(storage: Any) -> Any:
    """``storage``, its connections closed when it is collected or, at the latest, when the
    interpreter exits (the ``halfcar-tune`` command freezes the collector before it exits,
    so Optuna's own ``__del__`` would not run; SQLite's last connection to close checkpoints
    the ``-wal`` file and removes ``-wal`` and ``-shm``)."""
    import weakref

    weakref.finalize(storage, storage.engine.dispose)
    return storage


def _sqlite_reader(path: Path) -> Any:
    """A connection factory that opens ``path`` read-only (see the module docstring).

    * file and folder writable: an ordinary connection with ``PRAGMA query_only``, so that
      the last one to close still checkpoints and removes ``-wal`` and ``-shm`` as usual;
    * otherwise ``mode=ro``, which reads a WAL-mode file through its existing ``-wal`` and
      ``-shm`` (a writer may be live);
    * folder not writable and neither ``-wal`` nor ``-shm``: ``immutable=1`` (every commit is
      in the file, and no writer can start without creating a ``-wal`` there); ``mode=ro``
      would need to create the ``-shm``;
    * folder not writable, a ``-wal`` but no ``-shm``: refused, since ``immutable`` would
      silently miss the commits in the ``-wal``.
    """
    folder = path.resolve().parent
    wal, shm = (path.with_name(path.name + s) for s in ("-wal", "-shm"))
    uri = f"file:{quote(str(path.resolve()))}"
    if os.access(path, os.W_OK) and os.access(folder, os.W_OK | os.X_OK):
        def connect() -> sqlite3.Connection:
            conn = sqlite3.connect(str(path), timeout=60.0, check_same_thread=False)
            conn.execute("PRAGMA query_only=ON")
            return conn

        return connect
    if not os.access(folder, os.W_OK | os.X_OK):
        if not wal.exists() and not shm.exists():
            uri += "?mode=ro&immutable=1"
        elif wal.exists() and not shm.exists():
            raise StudyError(
                f"--storage: cannot read {path}: it has a write-ahead log {wal.name} but no "
                f"{shm.name}, which SQLite must create in {folder} (not writable); open it once "
                "with write access to that folder, or copy the database with its -wal"
            )
        else:
            uri += "?mode=ro"
    else:
        uri += "?mode=ro"

    def connect_ro() -> sqlite3.Connection:
        return sqlite3.connect(uri, uri=True, timeout=60.0, check_same_thread=False)

    return connect_ro


def root_cause(exc: BaseException) -> BaseException:
    """The innermost cause of ``exc`` (Optuna wraps the driver's "database or disk is
    full" in a generic commit error)."""
    seen = {id(exc)}
    while (inner := exc.__cause__ or exc.__context__) is not None and id(inner) not in seen:
        seen.add(id(inner))
        exc = inner
    return exc


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type name if it has none)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _in_memory(rest: str) -> bool:
    """Whether the part of a ``sqlite:///`` URL after the slashes names an in-memory database
    (``:memory:``, ``file::memory:?cache=shared``, ``file:NAME?mode=memory``)."""
    name, _, query = rest.partition("?")
    return ":memory:" in name or "mode=memory" in query


def parse_storage(url: str) -> StorageSpec:
    """Check and classify a storage URL; raise :class:`ParameterError` if malformed."""
    if not isinstance(url, str) or not url.strip():
        raise ParameterError("--storage: empty storage URL")
    url = url.strip()
    if url == "sqlite://" or (url.startswith("sqlite:///") and _in_memory(url[10:])):
        raise ParameterError(
            f"--storage: {url!r} is an in-memory database, which cannot hold a study beyond one "
            "process (worker processes and later commands would not see it): give a file, "
            "sqlite:///FILE.db or journal:FILE.journal; for a study in memory use optuna "
            "directly (optuna.create_study() without a storage)"
        )
    if url.startswith("sqlite:///"):
        rest = url[len("sqlite:///"):]
        if not rest or rest.endswith("/"):
            raise ParameterError(f"--storage: {url!r} names no database file")
        return _checked_file(StorageSpec(url, "sqlite", Path(rest)))
    if url.startswith("sqlite:"):
        raise ParameterError(f"--storage: {url!r}: write sqlite:///relative.db or "
                             "sqlite:////absolute.db")
    if url.startswith(("postgresql://", "postgresql+psycopg2://", "postgres://")):
        if url.startswith("postgres://"):
            url = "postgresql://" + url[len("postgres://"):]
        if "/" not in url.split("://", 1)[1]:
            raise ParameterError(f"--storage: {url!r} names no database")
        _require_driver(url)
        return StorageSpec(url, "postgresql", None)
    if url.startswith("journal:"):
        rest = url[len("journal:"):]
        rest = rest[2:] if rest.startswith("//") else rest
        if not rest:
            raise ParameterError(f"--storage: {url!r} names no journal file")
        return _checked_file(StorageSpec(url, "journal", Path(rest)))
    if url.endswith(".journal") and "://" not in url:
        return _checked_file(StorageSpec(f"journal:{url}", "journal", Path(url)))
    raise ParameterError(
        f"--storage: unsupported storage URL {url!r} (use sqlite:///FILE.db, "
        "postgresql://HOST/DB or journal:FILE.journal)"
    )


def _checked_file(spec: StorageSpec) -> StorageSpec:
    """``spec``, unless its file exists and is not one the storage can be: not a regular
    file (``/dev/null``, a folder, a pipe), or for SQLite a non-empty file without SQLite's
    header (a text file). Nothing is created: a refused storage leaves no lock file or
    ``-journal`` beside the file."""
    assert spec.path is not None
    try:
        st = os.stat(spec.path)
    except OSError:  # missing: created by the first command that writes; unreachable
        return spec  # (a file for a folder, no permission): said when it is opened or locked
    if not stat.S_ISREG(st.st_mode):
        raise ParameterError(f"--storage: {spec.path} is not a regular file, so it cannot hold "
                             f"a study")
    if spec.kind == "sqlite" and st.st_size > 0:
        # Asked of SQLite itself, not by reading the file: closing a descriptor of the file
        # drops every POSIX lock this process holds on it, so a plain open() and close() beside
        # an open connection lets other writers in, and the file gets corrupted ("database
        # disk image is malformed", seen with concurrent creators). SQLite keeps its own.
        try:
            conn = sqlite3.connect(f"{spec.path.resolve().as_uri()}?mode=ro", uri=True,
                                   timeout=60.0)
            try:
                conn.execute("PRAGMA schema_version")
            finally:
                conn.close()
        except sqlite3.DatabaseError as exc:
            if "not a database" in str(exc) or "malformed" in str(exc):
                raise ParameterError(f"--storage: {spec.path} is not an SQLite database"
                                     ) from None
            # locked, unreadable: said when it is opened or locked
    return spec


def _require_driver(url: str) -> None:
    """Raise :class:`ParameterError` unless the PostgreSQL driver of ``url`` imports.

    ``postgresql://`` is read by SQLAlchemy with psycopg (version 3), the optional extra
    ``postgres``; ``postgresql+psycopg2://`` with psycopg2, which halfcar-tune does not ship.
    """
    module = "psycopg2" if url.startswith("postgresql+psycopg2://") else "psycopg"
    try:
        __import__(module)
    except ImportError:
        hint = ("pip install psycopg2-binary" if module == "psycopg2"
                else "pip install 'halfcar-tune[postgres]'")
        raise ParameterError(f"PostgreSQL storage needs the driver: {hint}") from None


class BudgetLock:
    """An inter-process lock for one study (see the module docstring)."""

    def __init__(self, spec: StorageSpec, study_name: str) -> None:
        self._spec = spec
        self._key = zlib.crc32(study_name.encode()) & 0x7FFFFFFF
        self._fh: Any = None
        self._conn: Any = None
        if spec.kind == "postgresql":
            import sqlalchemy

            self._engine = sqlalchemy.create_engine(spec.url, poolclass=sqlalchemy.pool.NullPool,
                                                   connect_args={"connect_timeout": 10})
        else:
            assert spec.path is not None
            self._lock_path = spec.path.with_name(spec.path.name + ".budget-lock")

    def __enter__(self) -> BudgetLock:
        if self._spec.kind == "postgresql":
            import sqlalchemy

            try:
                if self._conn is None:
                    self._conn = self._engine.connect()
                self._conn.execute(sqlalchemy.text("SELECT pg_advisory_lock(:k)"),
                                   {"k": self._key})
                self._conn.commit()
            except sqlalchemy.exc.SQLAlchemyError as exc:
                self.close()
                raise StudyError(f"--storage: cannot open {self._spec.url}: "
                                 f"{first_line(exc)}") from None
        else:
            try:
                self._lock_path.parent.mkdir(parents=True, exist_ok=True)
                self._fh = open(self._lock_path, "a")
            except OSError as exc:
                raise StudyError(f"--storage: cannot lock {self._lock_path}: "
                                 f"{exc.strerror}") from None
            fcntl.flock(self._fh.fileno(), fcntl.LOCK_EX)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._conn is not None:
            import sqlalchemy

            self._conn.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:k)"), {"k": self._key})
            self._conn.commit()
        if self._fh is not None:
            fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None

    def close(self) -> None:
        """Release the server connection, if any."""
        if self._conn is not None:
            import sqlalchemy

            try:
                self._conn.close()
            except sqlalchemy.exc.SQLAlchemyError:
                pass
            self._conn = None
