"""Unit tests of the storage URL parser and of the budget lock (file and PostgreSQL)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from halfcar_tune.errors import ParameterError, StudyError
from halfcar_tune.study.store.storage import BudgetLock, parse_storage
from tests.helpers import postgres_url


@pytest.mark.parametrize(("url", "kind", "path"), [
    ("sqlite:///studies/h.db", "sqlite", "studies/h.db"),
    ("sqlite:////abs/h.db", "sqlite", "/abs/h.db"),
    ("journal:runs/a.journal", "journal", "runs/a.journal"),
    ("journal:///abs/a.journal", "journal", "/abs/a.journal"),
    ("b.journal", "journal", "b.journal"),
    ("postgresql://u@h:5432/db", "postgresql", None),
    ("postgres://u@h/db", "postgresql", None),
])
def test_parse_storage_kinds(url: str, kind: str, path: str | None) -> None:
    spec = parse_storage(url)
    assert spec.kind == kind
    assert (str(spec.path) if spec.path is not None else None) == path
    if url.startswith("postgres://"):
        assert spec.url.startswith("postgresql://")


@pytest.mark.parametrize(("url", "match"), [
    ("", "empty"), ("   ", "empty"), ("sqlite:///", "names no database file"),
    ("sqlite:///dir/", "names no database file"), ("sqlite:/x.db", "sqlite:///"),
    ("postgresql://host", "names no database"), ("journal:", "names no journal file"),
    ("mysql://h/db", "unsupported storage URL"), ("x.db", "unsupported storage URL"),
])
def test_parse_storage_refuses(url: str, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        parse_storage(url)


def _exclusive(a: BudgetLock, b: BudgetLock) -> list[str]:
    """Enter ``a``, then try ``b`` from a thread: ``b`` must wait until ``a`` is left."""
    events: list[str] = []

    def second() -> None:
        with b:
            events.append("b in")

    with a:
        events.append("a in")
        t = threading.Thread(target=second)
        t.start()
        time.sleep(0.3)
        events.append("a out")
    t.join(timeout=10)
    return events


def test_file_lock_is_exclusive_and_reusable(tmp_path: Path) -> None:
    spec = parse_storage(f"sqlite:///{tmp_path / 'sub' / 's.db'}")
    a, b = BudgetLock(spec, "x"), BudgetLock(spec, "x")
    assert _exclusive(a, b) == ["a in", "a out", "b in"]
    assert (tmp_path / "sub" / "s.db.budget-lock").exists()
    with a:  # entered again after release
        pass
    a.close()
    b.close()


def test_file_lock_in_a_blocked_folder_is_one_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(StudyError, match="cannot lock"), BudgetLock(
            parse_storage(f"sqlite:///{blocker / 's.db'}"), "x"):
        pass


@pytest.mark.postgres
def test_advisory_lock_is_exclusive_per_study() -> None:
    url = postgres_url()
    if url is None:
        pytest.skip("no PostgreSQL server answers on 127.0.0.1:5432 (database test)")
    spec = parse_storage(url)
    a, b = BudgetLock(spec, "lock-test-a"), BudgetLock(spec, "lock-test-a")
    other = BudgetLock(spec, "lock-test-b")
    try:
        assert _exclusive(a, b) == ["a in", "a out", "b in"]
        with a, other:  # another study's lock does not wait
            pass
    finally:
        for lock in (a, b, other):
            lock.close()


def test_unreachable_server_is_one_error() -> None:
    spec = parse_storage("postgresql://postgres@127.0.0.1:1/none")
    lock = BudgetLock(spec, "x")
    with pytest.raises(StudyError, match="cannot open"), lock:
        pass
