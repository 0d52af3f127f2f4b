"""Optuna's journal file, checked and repaired (see :mod:`halfcar_tune.study.store.storage`).

Optuna (5.1) appends each operation as one line of compact JSON, ``{"op_code": ...}\\n``, in
one ``write`` under its journal lock (:class:`~optuna.storages.journal.JournalFileSymlinkLock`:
a symbolic link ``FILE.lock`` made with ``symlink``, which fails while another process holds
it). Its reader stops at an unterminated last line without complaint, but a decode error on
any line that has a successor is raised, so an append after a partial record (a writer killed
mid-write, a full disk) makes the journal unreadable for good. Here, with that same lock held,
the partial record is cut off before anything is appended.
"""

from __future__ import annotations

import fcntl
import json
import os
import sys
from pathlib import Path
from typing import Any

from optuna.storages.journal import JournalFileBackend, JournalFileSymlinkLock

from halfcar_tune.errors import StudyError

__all__ = ["CheckedJournalBackend", "ReadOnlyJournalBackend"]

_RECORD_START = b'{"op_code":'
"""How every record Optuna writes begins (``json.dumps`` of a dict whose first key is
``op_code``, compact separators)."""


def _record_problem(line: bytes) -> str | None:
    """Why one line of a journal is not a record of Optuna's, or None if it is one."""
    try:
        record = json.loads(line)
    except ValueError:  # JSONDecodeError, UnicodeDecodeError
        return "not JSON"
    if not isinstance(record, dict) or not isinstance(record.get("op_code"), int):
        return "JSON without an op_code"
    return None


def _tail_kind(tail: bytes) -> str:
    """What the bytes after a journal's last newline are: ``"none"``, ``"whole"`` (a record
    without its newline), ``"partial"`` (the start of a record) or ``"garbage"``."""
    if not tail:
        return "none"
    if _record_problem(tail) is None:
        return "whole"
    if tail.startswith(_RECORD_START) or _RECORD_START.startswith(tail):
        return "partial"
    return "garbage"


def _bad_record(path: Path, offset: int, number: int, why: str) -> StudyError:
    return StudyError(f"--storage: journal {path}: record {number} at byte offset {offset} is "
                      f"not an Optuna journal record ({why}); the file is not used")


def _scan_journal(path: Path) -> tuple[int, int, bytes]:
    """Check every whole line of a journal; return ``(end, records, tail)``: the byte offset
    just after the last newline, the number of records before it and the bytes after it.

    Raises
    ------
    StudyError
        A whole line is not a record (naming the file and its byte offset), or the tail is
        neither a record nor the start of one.
    """
    end = records = 0
    tail = b""
    with open(path, "rb") as f:
        for line in f:
            if not line.endswith(b"\n"):
                tail = line
                break
            why = _record_problem(line)
            if why is not None:
                raise _bad_record(path, end, records + 1, why)
            end += len(line)
            records += 1
    if _tail_kind(tail) == "garbage":
        raise _bad_record(path, end, records + 1, "not JSON")
    return end, records, tail


def _last_line_start(f: Any, size: int) -> int:
    """Byte offset just after the last newline of the open file ``f`` of ``size`` bytes."""
    pos = size
    while pos > 0:
        start = max(0, pos - 65536)
        f.seek(start)
        i = f.read(pos - start).rfind(b"\n")
        if i >= 0:
            return start + i + 1
        pos = start
    return 0


def _repair_tail(path: Path) -> None:
    """Cut a partial last record off the journal (or end a whole one with its newline).

    Call with Optuna's journal lock held: then no writer is mid-append, and bytes after the
    last newline are what a writer that died (or ran out of disk) left.
    """
    with open(path, "r+b") as f:
        size = f.seek(0, os.SEEK_END)
        end = _last_line_start(f, size)
        if end == size:
            return
        f.seek(end)
        tail = f.read()
        kind = _tail_kind(tail)
        if kind == "garbage":
            raise StudyError(f"--storage: journal {path}: the bytes at byte offset {end}, after "
                             "its last record, are not an Optuna journal record; the file is "
                             "not used")
        if kind == "whole":
            f.write(b"\n")
            note = f"ended the last record with its missing newline (offset {size})"
        else:
            f.truncate(end)
            note = f"removed a partial last record ({size - end} bytes at offset {end})"
        f.flush()
        os.fsync(f.fileno())
    sys.stderr.write(f"halfcar-tune: journal {path}: {note}\n")
    sys.stderr.flush()


class _OwnedSymlinkLock(JournalFileSymlinkLock):
    """Optuna's journal lock (the symbolic link ``FILE.lock``, which every Optuna process
    honours), whose holder, when it is a halfcar-tune process, is known to be alive.

    Optuna forces a lock open only after it has not changed for 30 s (its grace period), so a
    writer killed while it held the lock stalled the next command for 31-35 s. Here each
    holder also holds an ``flock`` on the journal file itself for as long as it holds the
    link (the kernel drops it when the process dies, however it dies), and makes the link
    point at the journal through the path ``DIR/./NAME``, which Optuna never writes. So a
    process that has the ``flock`` and finds such a link knows that its maker is dead, and
    removes it at once (with a note on stderr). A link of another tool (Optuna's own path)
    gets Optuna's grace period, as before, and stderr says once that the command waits for
    it and for how long at most.
    """

    def __init__(self, path: Path) -> None:
        super().__init__(str(path))
        self._journal = path
        absolute = os.path.abspath(path)
        self._plain = self._lock_target_file
        self._marked = os.path.join(os.path.dirname(absolute), ".", os.path.basename(absolute))
        self._held_fd: int | None = None
        self._said_wait = False

    def acquire(self) -> bool:
        fd = os.open(self._journal, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)  # no other halfcar-tune process holds the link
        except OSError:  # a file system without flock: Optuna's own lock, unmarked
            os.close(fd)
            self._lock_target_file = self._plain
            return super().acquire()
        self._lock_target_file = self._marked  # the link super().acquire() makes
        try:
            try:
                if os.readlink(self._lock_file) == self._marked:
                    os.unlink(self._lock_file)  # its maker died holding it
                    sys.stderr.write(f"halfcar-tune: journal {self._journal}: removed the lock "
                                     f"{self._lock_file} of a writer that died holding it\n")
                    sys.stderr.flush()
            except OSError:  # no link (the usual case), or not a link
                pass
            self._say_foreign_wait()
            super().acquire()
        except BaseException:
            os.close(fd)  # drops the flock
            raise
        self._held_fd = fd
        return True

    def _say_foreign_wait(self) -> None:
        """Under the ``flock``, a lock link that is still there is another Optuna client's:
        say once that the command waits for it, and for how long at most."""
        if self._said_wait or not os.path.lexists(self._lock_file):
            return
        self._said_wait = True
        grace = (f"up to {self.grace_period:g} s (Optuna forces a lock that has not changed for "
                 "that long; a live client's lock cannot be told from a stale one)"
                 if self.grace_period is not None else "until it is released")
        sys.stderr.write(f"halfcar-tune: journal {self._journal}: waiting for the lock "
                         f"{self._lock_file}, held by another Optuna client (not a "
                         f"halfcar-tune writer): {grace}\n")
        sys.stderr.flush()

    def release(self) -> None:
        try:
            super().release()
        finally:
            if self._held_fd is not None:
                os.close(self._held_fd)  # drops the flock, after the link is gone
                self._held_fd = None


class CheckedJournalBackend(JournalFileBackend):
    """Optuna's journal file for writing: the whole file is checked when opened, and the tail
    is repaired under the journal lock before every append (see the module docstring)."""

    def __init__(self, path: Path) -> None:
        self._path = path
        if not path.exists():
            open(path, "ab").close()  # as Optuna's backend does; the lock opens the file
        self._append_lock = _OwnedSymlinkLock(path)
        super().__init__(str(path), lock_obj=self._append_lock)
        self._append_lock.acquire()
        try:
            _scan_journal(path)
            _repair_tail(path)
        finally:
            self._append_lock.release()

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        """Repair the tail, then append, both under the lock (as Optuna's own append)."""
        self._append_lock.acquire()
        try:
            _repair_tail(self._path)
            text = "\n".join(json.dumps(log, separators=(",", ":")) for log in logs) + "\n"
            with open(self._path, "ab") as f:
                f.write(text.encode("utf-8"))
                f.flush()
                os.fsync(f.fileno())
        finally:
            self._append_lock.release()


class ReadOnlyJournalBackend(JournalFileBackend):
    """Optuna's journal file for reading: checked once, never locked, written or created
    (Optuna's reader itself skips an unterminated last line, a write in progress)."""

    def __init__(self, path: Path) -> None:
        _scan_journal(path)
        super().__init__(str(path))  # the file exists, so this creates nothing
        self._path = path

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        raise StudyError(f"--storage: journal {self._path} was opened read-only")
