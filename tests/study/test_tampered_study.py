"""A shared study whose attributes were tampered with: every command that reads it (``run``,
``export``, ``crosscheck``) refuses it in one line naming the trial and the attribute, exit 2,
instead of a traceback; a damaged model identity refuses the run (issue 17, item 5)."""

from __future__ import annotations

import json
import shutil
import sqlite3
from collections.abc import Callable
from pathlib import Path

import optuna
import pytest

from halfcar_tune.study.engine.search import tune
from tests.helpers import cli

NAME = "paper-adm-pareto"


@pytest.fixture(scope="module")
def base_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    db = tmp_path_factory.mktemp("tampered") / "base.db"
    tune(12, storage=f"sqlite:///{db}", study_name=NAME, refine=False)
    return db


def _open(db: Path) -> optuna.Study:
    return optuna.load_study(study_name=NAME, storage=f"sqlite:///{db}")


def _set_trial_attr(db: Path, table: str, key: str, value: object) -> None:
    """Write an attribute of trial 3 straight into the SQLite file (Optuna refuses to change
    a finished trial, a tamperer need not ask it)."""
    with sqlite3.connect(db) as c:
        (tid,) = c.execute("select trial_id from trials where number = 3").fetchone()
        c.execute(f"delete from {table} where trial_id = ? and key = ?", (tid, key))
        c.execute(f"insert into {table} (trial_id, key, value_json) values (?, ?, ?)",
                  (tid, key, json.dumps(value)))


def _trial_attr(key: str, value: object) -> Callable[[Path], None]:
    def tamper(db: Path) -> None:
        _set_trial_attr(db, "trial_user_attributes", key, value)
    return tamper


def _study_attr(key: str, value: object) -> Callable[[Path], None]:
    def tamper(db: Path) -> None:
        _open(db).set_user_attr(key, value)
    return tamper


def _constraint(db: Path) -> None:
    _set_trial_attr(db, "trial_system_attributes", "constraints:x", "abc")


def _param_outside(db: Path) -> None:
    with sqlite3.connect(db) as c:
        (tid,) = c.execute("select trial_id from trials where number = 3").fetchone()
        c.execute("update trial_params set param_value = 1e6 where trial_id = ? "
                  "and param_name = 'w_x'", (tid,))


# (tampering, the start of what the error line says after "halfcar-tune: error: ")
CASES = {
    "refine_key": (_trial_attr("refine_key", [1, 2]),
                   f"study {NAME!r} is damaged: trial 3: user attribute refine_key = [1, 2] "
                   "is not a text"),
    "evaluations": (_trial_attr("evaluations", "lots"),
                    f"study {NAME!r} is damaged: trial 3: user attribute evaluations = 'lots' "
                    "is not a whole number >= 0"),
    "x90": (_trial_attr("x90", "oops"),
            f"study {NAME!r} is damaged: trial 3: user attribute x90 = 'oops' is not a "
            "mapping of finite numbers"),
    "constraint": (_constraint,
                   f"study {NAME!r} is damaged: trial 3: system attribute constraints:x = "
                   "'abc' is not a finite number"),
    "param": (_param_outside,
              f"study {NAME!r} is damaged: trial 3: parameter w_x = 1000000.0 is outside "
              "its distribution [0.001, 1000]"),
    "claim time": (_study_attr("refine:comfort:3", {"worker": "h:1", "time": "abc"}),
                   f"study {NAME!r} is damaged: study attribute refine:comfort:3 = "
                   "{'worker': 'h:1', 'time': 'abc'} is not a refinement claim"),
    "worker_slots": (_study_attr("worker_slots", "abc"),
                     f"study {NAME!r} is damaged: study attribute worker_slots = 'abc' is not "
                     "a whole number >= 0"),
    "model": (_study_attr("model", [1, 2]),
              f"study {NAME!r} is damaged: study attribute model = [1, 2] is not a model "
              "identity"),
}


def _tampered(base_db: Path, tmp_path: Path, case: str) -> str:
    db = tmp_path / "s.db"
    shutil.copy(base_db, db)
    CASES[case][0](db)
    return f"sqlite:///{db}"


def _one_line(r: object) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)  # type: ignore[attr-defined]
    err = r.stderr  # type: ignore[attr-defined]
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("command", ["run", "export", "crosscheck"])
def test_a_tampered_attribute_is_one_line_naming_it(base_db: Path, tmp_path: Path,
                                                    case: str, command: str) -> None:
    url = _tampered(base_db, tmp_path, case)
    args = {"run": ["run", "--trials", "12", "--no-refine", "--quiet", "--no-report",
                    "--out", str(tmp_path / "o")],
            "export": ["export", "--study-name", NAME, "--out", str(tmp_path / "o")],
            "crosscheck": ["crosscheck", "--study-name", NAME]}[command]
    line = _one_line(cli(*args, "--storage", url, cwd=tmp_path))
    assert line.startswith(f"halfcar-tune: error: {CASES[case][1]}"), line
    assert not (tmp_path / "o").exists()


def test_a_damaged_model_refuses_another_speed(base_db: Path, tmp_path: Path) -> None:
    """With model = [1, 2] a 35 m/s scenario was accepted into the 20 m/s study."""
    url = _tampered(base_db, tmp_path, "model")
    fast = tmp_path / "fast.toml"
    from halfcar_tune.model.scenario import bundled_scenario

    paper = bundled_scenario("paper")
    assert paper is not None
    fast.write_text(paper.read_text().replace("speed = 20.0", "speed = 35.0")
                    .replace('name = "paper"', 'name = "paper"'))
    before = len(_open(Path(url.removeprefix("sqlite:///"))).trials)
    line = _one_line(cli("run", "--scenario", str(fast), "--study-name", NAME, "--trials", "14",
                         "--no-refine", "--quiet", "--no-report", "--storage", url,
                         "--out", str(tmp_path / "o"), cwd=tmp_path))
    assert line.startswith(f"halfcar-tune: error: {CASES['model'][1]}"), line
    assert len(_open(Path(url.removeprefix("sqlite:///"))).trials) == before
