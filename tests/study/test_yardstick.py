"""The cross-check as a service: one typed row per design, failures reported, not raised."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from halfcar_tune.cli import main
from halfcar_tune.compute import h2_crosscheck as h2
from halfcar_tune.errors import SolverError
from halfcar_tune.model.scenario import Weights
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.yardsticks import crosscheck
from tests.helpers import paper_without_buildable


@pytest.fixture(scope="module")
def small_study(tmp_path_factory: pytest.TempPathFactory) -> str:
    url = f"sqlite:///{tmp_path_factory.mktemp('cc') / 's.db'}"
    tune(25, storage=url, study_name="cc")
    return url


def _fail_second(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make the second design's SDP fail as Clarabel did on trial 185."""
    real = h2.h2_crosscheck
    calls = []

    def flaky(plant, design):
        calls.append(design)
        if len(calls) == 2:
            raise SolverError("the SDP solver failed: Solver 'CLARABEL' failed")
        return real(plant, design)

    monkeypatch.setattr(h2, "h2_crosscheck", flaky)


def test_one_failure_never_hides_the_others(plant, monkeypatch: pytest.MonkeyPatch) -> None:
    _fail_second(monkeypatch)
    w = plant.scenario.weights
    designs = {"a": w, "b": Weights(**{**w.as_dict(), "x": 3.0}),
               "c": Weights(**{**w.as_dict(), "f1": 3.0})}
    rows = crosscheck.crosscheck_designs(plant, "adm", designs)
    assert [r.name for r in rows] == ["a", "b", "c"]
    assert all(isinstance(r, crosscheck.CrosscheckRow) for r in rows)
    assert [r.passed for r in rows] == [True, False, True]
    assert rows[1].status == "solver failed" and "CLARABEL" in rows[1].reason
    assert math.isnan(rows[1].gain_rel_diff)
    assert rows[0].gain_rel_diff < crosscheck.GAIN_TOLERANCE and rows[0].reason == ""


def test_a_gain_outside_the_tolerance_does_not_pass(plant, monkeypatch: pytest.MonkeyPatch
                                                     ) -> None:
    real = h2.h2_crosscheck

    def off(plant, design):
        r = real(plant, design)
        return h2.CrossCheck(r.status, 2e-3, r.cost_rel_diff, r.K_sdp)

    monkeypatch.setattr(h2, "h2_crosscheck", off)
    (row,) = crosscheck.crosscheck_designs(plant, "cm", {"Table 5 CM": plant.scenario.weights})
    assert row.status == "optimal" and not row.passed
    assert row.reason == "gain differs by 0.002 (tolerance 0.001)"


def test_study_rows_name_their_trials(small_study: str,
                                      monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    _fail_second(monkeypatch)
    assert main(["crosscheck", "--study-name", "cc", "--storage", small_study]) == 2
    cap = capsys.readouterr()
    lines = cap.out.splitlines()[2:]
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.tables.results import pareto_frame, trials_frame

    front = pareto_frame(trials_frame(load_existing_study("cc", small_study)))
    front = front[front["weighting"] != "gain"]  # left out, and said so in the header
    assert len(front) >= 3
    assert [ln.split()[1] for ln in lines] == [str(n) for n in front["number"]]
    failed = lines[1]
    assert failed.split()[2:4] == ["solver", "failed"] and "FAIL: the SDP solver" in failed
    assert all(ln.endswith("pass") for i, ln in enumerate(lines) if i != 1)
    second = int(front["number"].iloc[1])
    assert cap.err == (f"halfcar-tune: error: 1 of {len(front)} designs failed the "
                       f"cross-check (trial {second})\n")


def test_study_json_rows(small_study: str, monkeypatch: pytest.MonkeyPatch,
                         capsys: pytest.CaptureFixture[str]) -> None:
    _fail_second(monkeypatch)
    assert main(["crosscheck", "--study-name", "cc", "--storage", small_study, "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    rows = out["designs"]
    assert out["method"] == "adm"
    assert set(rows[0]) == {"name", "trial", "status", "gain_rel_diff", "cost_rel_diff",
                            "reason", "passed"}
    assert rows[1]["passed"] is False and rows[1]["gain_rel_diff"] is None
    assert rows[1]["name"] == f"trial {rows[1]['trial']}"
    assert all(r["passed"] for i, r in enumerate(rows) if i != 1)
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.tables.results import pareto_frame, trials_frame

    front = pareto_frame(trials_frame(load_existing_study("cc", small_study)))
    assert out["gain_designs_left_out"] == [int(n) for n in front.loc[
        front["weighting"] == "gain", "number"]]
    assert not {r["trial"] for r in rows} & set(out["gain_designs_left_out"])


@pytest.mark.slow
def test_the_main_jobs_study_crosschecks_whole(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """The default study of ``run --trials 200`` as it was before local refinement (the same
    seeds give the same trials), whose trial 185 the SDP once failed on."""
    url = f"sqlite:///{tmp_path / 's.db'}"
    # the default scenario as it was then: without its buildability limits, and no
    # time-domain verification of the front
    tune(200, paper_without_buildable(), storage=url, study_name="paper-adm-pareto",
         refine=False, verify=False)
    assert main(["crosscheck", "--study-name", "paper-adm-pareto", "--storage", url,
                 "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["designs"]
    assert len(rows) >= 30 and "trial 185" in {r["name"] for r in rows}
    assert all(r["passed"] for r in rows)
