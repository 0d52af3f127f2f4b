"""Study storages: journal repair and corruption, in-memory SQLite refused, read-only SQLite."""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from halfcar_tune.errors import ParameterError, StudyError
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.store.storage import parse_storage

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "halfcar_tune.cli", *args],  # type: ignore[call-overload]
                          capture_output=True, text=True, cwd=ROOT, timeout=600, **kw)


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


def listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


# ----------------------------------------------------------------------------- item 2
@pytest.mark.parametrize("url", [
    "sqlite:///:memory:",
    "sqlite://",
    "sqlite:///file::memory:?cache=shared",
    "sqlite:///file:studies?mode=memory&cache=shared",
    "sqlite:///:memory:?cache=shared",
])
def test_in_memory_sqlite_is_refused(url: str) -> None:
    with pytest.raises(ParameterError) as info:
        parse_storage(url)
    msg = str(info.value)
    assert msg.startswith(f"--storage: {url!r} is an in-memory database, which cannot hold a "
                          "study beyond one process")
    assert "\n" not in msg


def test_in_memory_sqlite_on_the_command_line(tmp_path: Path) -> None:
    r = cli("run", "--trials", "3", "--jobs", "2", "--storage", "sqlite:///:memory:",
            "--quiet", "--no-report", "--out", str(tmp_path / "out"))
    assert "is an in-memory database" in one_line_error(r)
    assert not (tmp_path / "out").exists()


def test_file_sqlite_still_accepted() -> None:
    spec = parse_storage("sqlite:///studies/memory.db")
    assert spec.kind == "sqlite" and spec.path == Path("studies/memory.db")


# ----------------------------------------------------------------------------- item 1
@pytest.fixture(scope="module")
def pristine_journal(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """The bytes of a journal study ``j`` with 21 complete trials."""
    folder = tmp_path_factory.mktemp("journal")
    tune(21, storage=f"journal:{folder / 'j.journal'}", study_name="j")
    return (folder / "j.journal").read_bytes()


def journal(tmp_path: Path, data: bytes) -> tuple[Path, str]:
    path = tmp_path / "j.journal"
    path.write_bytes(data)
    return path, f"journal:{path}"


def all_lines_are_records(path: Path) -> bool:
    data = path.read_bytes()
    return data.endswith(b"\n") and all(
        isinstance(json.loads(ln).get("op_code"), int) for ln in data.splitlines())


def n_complete(url: str, name: str = "j") -> int:
    study = optuna.load_study(study_name=name, storage=parse_storage(url).open())
    return sum(t.state == TrialState.COMPLETE for t in study.get_trials(deepcopy=False))


def test_truncated_journal_is_repaired_before_the_next_run(tmp_path: Path,
                                                          pristine_journal: bytes) -> None:
    cut = pristine_journal[:-37]
    path, url = journal(tmp_path, cut)
    end = cut.rfind(b"\n") + 1
    r = cli("run", "--trials", "30", "--storage", url, "--study-name", "j", "--quiet",
            "--no-report", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert (f"halfcar-tune: journal {path}: removed a partial last record "
            f"({len(cut) - end} bytes at offset {end})") in r.stderr.splitlines()
    assert all_lines_are_records(path)
    assert path.read_bytes().startswith(cut[:end])
    assert n_complete(url) == 30
    # a second run has nothing to repair
    r = cli("export", "--storage", url, "--study-name", "j", "--out", str(tmp_path / "out"))
    assert r.returncode == 0 and r.stderr == ""


def test_reading_a_truncated_journal_ignores_the_partial_record(tmp_path: Path,
                                                               pristine_journal: bytes) -> None:
    """Optuna's reader skips an unterminated last line; a read-only open changes nothing."""
    cut = pristine_journal[:-37]
    _, url = journal(tmp_path, cut)
    before = listing(tmp_path)
    study = optuna.load_study(study_name="j", storage=parse_storage(url).open(writable=False))
    assert listing(tmp_path) == before
    # what the whole records before the cut hold, read from a file that ends there
    whole = tmp_path / "whole"
    whole.mkdir()
    _, whole_url = journal(whole, cut[: cut.rfind(b"\n") + 1])
    ref = optuna.load_study(study_name="j", storage=parse_storage(whole_url).open())
    assert len(ref.trials) >= 20
    assert [(t.number, t.state, t.values, t.params) for t in study.trials] == [
        (t.number, t.state, t.values, t.params) for t in ref.trials]
    assert study.user_attrs == ref.user_attrs


def test_whole_last_record_without_its_newline_is_kept(tmp_path: Path,
                                                      pristine_journal: bytes) -> None:
    path, url = journal(tmp_path, pristine_journal[:-1])
    storage = parse_storage(url).open()
    assert path.read_bytes() == pristine_journal
    assert len(optuna.load_study(study_name="j", storage=storage).trials) == 21


def test_partial_record_left_by_another_writer_is_cut_before_appending(
        tmp_path: Path, pristine_journal: bytes, capsys: pytest.CaptureFixture[str]) -> None:
    """The check is repeated on every append: a writer that dies mid-append while this
    storage is open does not make this one append after its partial record."""
    path, url = journal(tmp_path, pristine_journal)
    study = optuna.load_study(study_name="j", storage=parse_storage(url).open())
    partial = b'{"op_code":5,"worker_id":"dead","trial_id":3,"user_attr":{"k":'
    with open(path, "ab") as f:
        f.write(partial)
    study.set_user_attr("after", "repair")
    assert (f"halfcar-tune: journal {path}: removed a partial last record ({len(partial)} "
            f"bytes at offset {len(pristine_journal)})") in capsys.readouterr().err
    assert all_lines_are_records(path)
    fresh = optuna.load_study(study_name="j", storage=parse_storage(url).open())
    assert fresh.user_attrs["after"] == "repair"


def test_repair_waits_for_a_concurrent_append_under_optunas_lock(
        tmp_path: Path, pristine_journal: bytes, capsys: pytest.CaptureFixture[str]) -> None:
    """A writer holding Optuna's journal lock mid-append is waited for, not cut."""
    from optuna.storages.journal import JournalFileSymlinkLock

    path, url = journal(tmp_path, pristine_journal)
    record = (b'{"op_code":2,"worker_id":"other","study_id":0,"user_attr":{"from":"other"}}\n')
    lock = JournalFileSymlinkLock(str(path))
    lock.acquire()
    with open(path, "ab") as f:
        f.write(record[:20])
        f.flush()
    opened: list[object] = []
    t = threading.Thread(target=lambda: opened.append(parse_storage(url).open()))
    t.start()
    time.sleep(0.5)
    assert t.is_alive() and not opened  # blocked on the lock
    assert path.read_bytes() == pristine_journal + record[:20]
    with open(path, "ab") as f:
        f.write(record[20:])
    lock.release()
    t.join(timeout=30)
    assert opened and "removed" not in capsys.readouterr().err
    assert path.read_bytes() == pristine_journal + record
    study = optuna.load_study(study_name="j", storage=opened[0])
    assert study.user_attrs["from"] == "other"


def _corrupt_middle(data: bytes) -> tuple[bytes, int]:
    lines = data.splitlines(keepends=True)
    bad = b'{"op_code":4,"trial_id":\x00garbage}\n'
    return b"".join([*lines[:4], bad, *lines[5:]]), sum(map(len, lines[:4]))


def _appended_after_a_partial(data: bytes) -> tuple[bytes, int]:
    """What the unrepaired journal of Optuna looked like after the next run."""
    cut = data[:-37]
    last = data.splitlines(keepends=True)[-1]
    return cut + last, cut.rfind(b"\n") + 1


GARBAGE: dict[str, Callable[[bytes], tuple[bytes, int]]] = {
    "random bytes": lambda d: (np.random.default_rng(3).bytes(4000), 0),
    "a text file": lambda d: (b"# my notes\nnot a journal\n", 0),
    "one line of text": lambda d: (b"hello", 0),
    "a corrupt record in the middle": _corrupt_middle,
    "a record appended after a partial one": _appended_after_a_partial,
    "text after the last record": lambda d: (d + b"hello", len(d)),
}


@pytest.mark.parametrize("case", list(GARBAGE))
def test_garbage_journal_is_refused_naming_file_and_offset(tmp_path: Path,
                                                          pristine_journal: bytes,
                                                          case: str) -> None:
    data, offset = GARBAGE[case](pristine_journal)
    path, url = journal(tmp_path, data)
    before = listing(tmp_path)
    for writable in (True, False):
        with pytest.raises(StudyError) as info:
            parse_storage(url).open(writable=writable)
        msg = str(info.value)
        assert str(path) in msg and f"byte offset {offset}" in msg and "\n" not in msg
        assert listing(tmp_path) == before  # refused, not repaired


@pytest.mark.parametrize("case", ["random bytes", "a corrupt record in the middle"])
def test_garbage_journal_on_the_command_line(tmp_path: Path, pristine_journal: bytes,
                                            case: str) -> None:
    data, offset = GARBAGE[case](pristine_journal)
    path, url = journal(tmp_path, data)
    out = tmp_path / "out"
    out.mkdir()
    before = listing(tmp_path)
    for args in (["run", "--trials", "30", "--quiet", "--no-report", "--out", str(out)],
                 ["export", "--out", str(out)]):
        line = one_line_error(cli(*args, "--storage", url, "--study-name", "j"))
        assert str(path) in line and f"byte offset {offset}" in line, line
        assert listing(tmp_path) == before and not any(out.iterdir())


# ----------------------------------------------------------------------------- item 3
_libc = ctypes.CDLL(None, use_errno=True)
_PR_CAPBSET_DROP = 24
_DAC_CAPS = (1, 2, 3)  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER


def _as_nobody() -> None:
    os.setgid(65534)
    os.setuid(65534)


def _without_dac_caps() -> None:
    """Root that obeys file permissions: the capabilities that bypass them are dropped from
    the bounding set, so the exec'd process does not get them back."""
    for cap in _DAC_CAPS:
        if _libc.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


@pytest.fixture(scope="module")
def unprivileged() -> Callable[..., subprocess.CompletedProcess[str]]:
    """Run a command as a user without write access to root's files.

    User nobody if it can run this Python (its interpreter may live under /root, mode 700),
    else root without the DAC capabilities.
    """
    if os.geteuid() != 0:
        pytest.skip("needs root, to run the reader as a user without write access")
    env = {**os.environ, "HOME": "/tmp", "PYTHONPATH": str(ROOT)}
    probe_dir = Path(tempfile.mkdtemp(dir="/tmp"))
    probe_dir.chmod(0o555)
    check = [sys.executable, "-c",
             f"import halfcar_tune; open({str(probe_dir / 'x')!r}, 'w')"]
    chosen = None
    try:
        for pre in (_as_nobody, _without_dac_caps):
            try:
                r = subprocess.run(check, preexec_fn=pre, env=env, capture_output=True,
                                   text=True, cwd=ROOT, timeout=60)
            except (PermissionError, OSError):
                continue
            if "PermissionError" in r.stderr and "import halfcar_tune" not in r.stderr:
                chosen = pre  # ran our Python, and was refused the write
                break
    finally:
        probe_dir.chmod(0o755)
        shutil.rmtree(probe_dir)
    if chosen is None:
        pytest.skip("neither user nobody nor root without CAP_DAC_OVERRIDE can run "
                    f"{sys.executable} without write access to a 0o555 folder")

    def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, *args], preexec_fn=chosen, env=env,
                              capture_output=True, text=True, cwd=ROOT, timeout=timeout)

    return run


READER = """
import json, sys
import optuna
from halfcar_tune.errors import HalfcarError
from halfcar_tune.study.store.storage import parse_storage
try:
    st = parse_storage(sys.argv[1]).open(writable=False)
    study = optuna.load_study(study_name=sys.argv[2], storage=st)
except HalfcarError as exc:
    print(f"error: {exc}", file=sys.stderr)
    raise SystemExit(2)
ts = study.get_trials(deepcopy=False)
print(json.dumps({"n": len(ts), "values": [t.values for t in ts]}))
"""


@pytest.fixture(scope="module")
def sqlite_study() -> Iterator[Path]:
    """A folder (traversable by anyone) holding ``s.db``, a study ``r`` of 21 trials."""
    folder = Path(tempfile.mkdtemp(dir="/tmp"))
    folder.chmod(0o755)
    tune(21, storage=f"sqlite:///{folder / 's.db'}", study_name="r")
    conn = sqlite3.connect(folder / "s.db")  # everything into s.db, which the tests copy
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()
    yield folder
    shutil.rmtree(folder)


@pytest.fixture
def locked_folder() -> Iterator[Path]:
    folder = Path(tempfile.mkdtemp(dir="/tmp"))
    folder.chmod(0o755)
    yield folder
    folder.chmod(0o755)
    shutil.rmtree(folder)


def lock_down(folder: Path) -> None:
    for p in folder.iterdir():
        p.chmod(0o444)
    folder.chmod(0o555)


def root_view(url: str, name: str = "r") -> dict[str, object]:
    study = optuna.load_study(study_name=name, storage=parse_storage(url).open())
    ts = study.get_trials(deepcopy=False)
    return {"n": len(ts), "values": [t.values for t in ts]}


@pytest.mark.parametrize("journal_mode", ["wal", "delete"])
def test_read_only_sqlite_is_readable(unprivileged: Callable[..., subprocess.CompletedProcess[str]],
                                      sqlite_study: Path, locked_folder: Path,
                                      journal_mode: str) -> None:
    db = locked_folder / "s.db"
    shutil.copy(sqlite_study / "s.db", db)
    with sqlite3.connect(db) as conn:
        assert conn.execute(f"PRAGMA journal_mode={journal_mode}").fetchone()[0] == journal_mode
    conn.close()
    url = f"sqlite:///{db}"
    expected = root_view(url)
    assert expected["n"] == 21
    lock_down(locked_folder)
    before = listing(locked_folder)
    r = unprivileged("-c", READER, url, "r")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == expected
    assert listing(locked_folder) == before


def test_read_only_sqlite_with_a_live_writer_sees_its_log(
        unprivileged: Callable[..., subprocess.CompletedProcess[str]], sqlite_study: Path,
        locked_folder: Path) -> None:
    """A WAL database whose writer is still connected: trials only in the -wal are read
    (an immutable open would miss them)."""
    db = locked_folder / "s.db"
    shutil.copy(sqlite_study / "s.db", db)
    url = f"sqlite:///{db}"
    writer = optuna.load_study(study_name="r", storage=parse_storage(url).open())
    writer.add_trial(optuna.trial.create_trial(
        params=writer.trials[0].params, distributions=writer.trials[0].distributions,
        values=[1.0, 2.0, 3.0]))
    assert (locked_folder / "s.db-wal").stat().st_size > 0
    expected = root_view(url)
    assert expected["n"] == 22
    lock_down(locked_folder)
    r = unprivileged("-c", READER, url, "r")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == expected
    del writer


def test_read_only_sqlite_with_an_unreadable_log_is_one_line(
        unprivileged: Callable[..., subprocess.CompletedProcess[str]], sqlite_study: Path,
        locked_folder: Path) -> None:
    """A -wal without its -shm in a folder the reader cannot write: no silent stale read."""
    live = Path(tempfile.mkdtemp(dir="/tmp"))
    try:
        shutil.copy(sqlite_study / "s.db", live / "s.db")
        url = f"sqlite:///{live / 's.db'}"
        writer = optuna.load_study(study_name="r", storage=parse_storage(url).open())
        writer.set_user_attr("only", "in the log")
        shutil.copy(live / "s.db", locked_folder / "s.db")
        shutil.copy(live / "s.db-wal", locked_folder / "s.db-wal")
        del writer
    finally:
        shutil.rmtree(live)
    lock_down(locked_folder)
    before = listing(locked_folder)
    db = locked_folder / "s.db"
    r = unprivileged("-c", READER, f"sqlite:///{db}", "r")
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(db) in lines[0] and "-shm" in lines[0], r.stderr
    assert listing(locked_folder) == before


def test_read_only_open_of_a_writable_sqlite_leaves_nothing_behind(sqlite_study: Path,
                                                                  locked_folder: Path) -> None:
    shutil.copy(sqlite_study / "s.db", locked_folder / "s.db")
    before = listing(locked_folder)
    url = f"sqlite:///{locked_folder / 's.db'}"
    st = parse_storage(url).open(writable=False)
    study = optuna.load_study(study_name="r", storage=st)
    assert len(study.trials) == 21
    with pytest.raises(optuna.exceptions.StorageInternalError):
        study.set_user_attr("not", "written")
    st.engine.dispose()
    del study, st
    assert listing(locked_folder) == before


def test_read_only_open_needs_the_file(tmp_path: Path) -> None:
    for url in (f"sqlite:///{tmp_path / 'none.db'}", f"journal:{tmp_path / 'none.journal'}"):
        with pytest.raises(StudyError, match="does not exist"):
            parse_storage(url).open(writable=False)
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_export_and_report_of_a_read_only_sqlite(
        unprivileged: Callable[..., subprocess.CompletedProcess[str]], sqlite_study: Path,
        locked_folder: Path) -> None:

    shutil.copy(sqlite_study / "s.db", locked_folder / "s.db")
    lock_down(locked_folder)
    out = Path(tempfile.mkdtemp(dir="/tmp"))
    out.chmod(0o777)
    try:
        r = unprivileged("-m", "halfcar_tune.cli", "export", "--storage",
                         f"sqlite:///{locked_folder / 's.db'}", "--study-name", "r",
                         "--out", str(out))
        assert r.returncode == 0, r.stderr
        trials = (out / "trials.csv").read_text().splitlines()
        assert len(trials) == 22  # header and 21 trials
        r = unprivileged("-m", "halfcar_tune.cli", "report", "--storage",
                         f"sqlite:///{locked_folder / 's.db'}", "--study-name", "r",
                         "--out", str(out / "report"))
        assert r.returncode == 0, r.stderr
        assert (out / "report" / "report.html").stat().st_size > 10_000
        assert sorted(p.name for p in locked_folder.iterdir()) == ["s.db"]
    finally:
        shutil.rmtree(out)


# ----------------------------------------------------------------------------- the driver
@pytest.mark.parametrize("url", ["postgresql://127.0.0.1/test", "postgres://h/db"])
def test_postgresql_without_its_driver_names_the_extra(
        url: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """psycopg is the optional extra ``postgres``: without it a PostgreSQL URL is one line
    naming the extra (a ``None`` entry in ``sys.modules`` makes ``import psycopg`` fail)."""
    monkeypatch.setitem(sys.modules, "psycopg", None)
    with pytest.raises(ParameterError) as info:
        parse_storage(url)
    assert str(info.value) == ("PostgreSQL storage needs the driver: "
                               "pip install 'halfcar-tune[postgres]'")
    assert parse_storage("sqlite:///studies/x.db").kind == "sqlite"  # other storages need none


def test_postgresql_without_its_driver_on_the_command_line(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['psycopg'] = None; from halfcar_tune.cli import main; "
            "raise SystemExit(main(sys.argv[1:]))")
    r = subprocess.run([sys.executable, "-c", code, "export", "--study-name", "s",
                        "--storage", "postgresql://postgres@127.0.0.1:5432/test", "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT,
                       timeout=600)
    assert one_line_error(r) == ("halfcar-tune: error: PostgreSQL storage needs the driver: "
                                 "pip install 'halfcar-tune[postgres]'")
