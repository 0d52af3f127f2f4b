"""Issue 26 item 14: a run whose front is not verified in time domain says so, also in
penalty mode and on a scenario with operating conditions (``paper-robust``), with the
verification on (the default). Failed on 0fb6274: nothing was verified and nothing said."""

from __future__ import annotations

import pytest

from halfcar_tune.cli.app import main
from halfcar_tune.study.engine.search import NO_VERIFY_ENV, tune


@pytest.fixture(autouse=True)
def _verify_on(monkeypatch) -> None:
    monkeypatch.delenv(NO_VERIFY_ENV, raising=False)


def test_penalty_mode_says_it_is_not_verified(tmp_path) -> None:
    r = tune(trials=3, scenario="paper", mode="penalty", refine=False,
             storage=f"sqlite:///{tmp_path / 's.db'}")
    assert r.verification is None
    assert r.unverified is not None and "penalty" in r.unverified


def test_conditions_say_they_are_not_verified(tmp_path) -> None:
    r = tune(trials=2, scenario="paper-robust", refine=False,
             storage=f"sqlite:///{tmp_path / 's.db'}")
    assert r.verification is None
    assert r.unverified is not None and "conditions" in r.unverified


def test_run_output_says_so(tmp_path, capsys) -> None:
    rc = main(["run", "--scenario", "paper", "--mode", "penalty", "--trials", "3",
               "--no-refine", "--no-report", "--quiet", "--storage",
               f"sqlite:///{tmp_path / 's.db'}", "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "not verified in time domain: --mode penalty" in out
