"""Study storages: SQLite (default), PostgreSQL, or a journal file; and the budget lock.

* ``sqlite:///path.db``: an Optuna RDB storage whose connections use WAL journalling,
  ``synchronous=NORMAL`` and a 60 s busy timeout, so several worker processes share one file
  without "database is locked" failures (WAL lets readers proceed beside the one writer; the
  timeout makes a writer wait for the lock instead of failing).
* ``postgresql://...``: an Optuna RDB storage, for workers on several machines.
* ``journal:///path.journal`` (or a path ending ``.journal``): Optuna's append-only journal
  file, with its own file lock.

:class:`BudgetLock` serialises the few milliseconds in which a worker counts the study's
complete trials and writes its own, so that N workers never overshoot ``--trials``: an
``fcntl`` lock file beside a file storage, a PostgreSQL advisory lock on a server.
"""

from __future__ import annotations

import fcntl
import sqlite3
import zlib
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from halfcar_tune.errors import ParameterError, StudyError

__all__ = ["DEFAULT_STORAGE", "BudgetLock", "StorageSpec", "first_line", "parse_storage"]

DEFAULT_STORAGE = "sqlite:///studies/halfcar.db"


@dataclass(frozen=True)
class StorageSpec:
    """A parsed storage URL."""

    url: str
    kind: str
    """``sqlite``, ``postgresql`` or ``journal``."""
    path: Path | None
    """The file, for ``sqlite`` and ``journal``."""

    def open(self) -> Any:
        """The Optuna storage object (created on first use; the folder is made if missing)."""
        import optuna
        from optuna.storages import JournalStorage, RDBStorage

        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StudyError(f"--storage: cannot create {self.path.parent}: "
                                 f"{exc.strerror}") from None
        try:
            if self.kind == "journal":
                from optuna.storages.journal import JournalFileBackend

                assert self.path is not None
                return JournalStorage(JournalFileBackend(str(self.path)))
            if self.kind == "sqlite":
                path = str(self.path)

                def connect() -> sqlite3.Connection:
                    conn = sqlite3.connect(path, timeout=60.0, check_same_thread=False)
                    conn.execute("PRAGMA journal_mode=WAL")
                    conn.execute("PRAGMA synchronous=NORMAL")
                    return conn

                return RDBStorage(self.url, engine_kwargs={"creator": connect})
            return RDBStorage(self.url, engine_kwargs={"pool_pre_ping": True})
        except (optuna.exceptions.StorageInternalError, OSError, sqlite3.Error) as exc:
            raise StudyError(f"--storage: cannot open {self.url}: {first_line(exc)}") from None
        except Exception as exc:  # sqlalchemy errors: a server that does not answer, etc.
            if type(exc).__module__.startswith("sqlalchemy"):
                raise StudyError(
                    f"--storage: cannot open {self.url}: {first_line(exc)}"
                ) from None
            raise


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type name if it has none)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def parse_storage(url: str) -> StorageSpec:
    """Check and classify a storage URL; raise :class:`ParameterError` if malformed."""
    if not isinstance(url, str) or not url.strip():
        raise ParameterError("--storage: empty storage URL")
    url = url.strip()
    if url.startswith("sqlite:///"):
        rest = url[len("sqlite:///"):]
        if not rest or rest.endswith("/"):
            raise ParameterError(f"--storage: {url!r} names no database file")
        return StorageSpec(url, "sqlite", Path(rest))
    if url.startswith("sqlite:"):
        raise ParameterError(f"--storage: {url!r}: write sqlite:///relative.db or "
                             "sqlite:////absolute.db")
    if url.startswith(("postgresql://", "postgresql+psycopg2://", "postgres://")):
        if url.startswith("postgres://"):
            url = "postgresql://" + url[len("postgres://"):]
        if "/" not in url.split("://", 1)[1]:
            raise ParameterError(f"--storage: {url!r} names no database")
        return StorageSpec(url, "postgresql", None)
    if url.startswith("journal:"):
        rest = url[len("journal:"):]
        rest = rest[2:] if rest.startswith("//") else rest
        if not rest:
            raise ParameterError(f"--storage: {url!r} names no journal file")
        return StorageSpec(url, "journal", Path(rest))
    if url.endswith(".journal") and "://" not in url:
        return StorageSpec(f"journal:{url}", "journal", Path(url))
    raise ParameterError(
        f"--storage: unsupported storage URL {url!r} (use sqlite:///FILE.db, "
        "postgresql://HOST/DB or journal:FILE.journal)"
    )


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
