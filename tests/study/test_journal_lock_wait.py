"""Issue 26 item 24: a journal lock left by another Optuna client is waited out (Optuna's
grace period: a live lock cannot be told from a stale one), and halfcar-tune says that it
waits, for what and for how long. Failed on 0fb6274: it waited 31 s in silence."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from halfcar_tune.study.store._journal import _OwnedSymlinkLock


def test_a_foreign_lock_is_waited_for_with_a_line(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    journal = tmp_path / "s.journal"
    journal.write_bytes(b"")
    link = tmp_path / "s.journal.lock"
    os.symlink(str(journal), link)  # what Optuna's own JournalFileSymlinkLock makes
    lock = _OwnedSymlinkLock(journal)
    lock.grace_period = 1  # Optuna's is 30 s; the test does not wait that long
    assert lock.acquire()
    try:
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if "waiting" in ln]
        assert len(lines) == 1, err
        assert str(link) in lines[0] and "another Optuna client" in lines[0]
        assert "up to 1 s" in lines[0]
    finally:
        lock.release()
    assert not os.path.lexists(link)


def test_no_line_without_a_foreign_lock(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    journal = tmp_path / "s.journal"
    journal.write_bytes(b"")
    lock = _OwnedSymlinkLock(journal)
    assert lock.acquire()
    lock.release()
    assert "waiting" not in capsys.readouterr().err
