"""A run's gain designs: planned after the weights' comfort solve (from its result, from the
scenario's own weights and from the screened random starts), stored with their gains, read
back and checked, better than their starts, meeting every limit, and the same design for
every command that takes one back (the tables, the weights file, ``verify --trial``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.study.engine.gain_refine import QUICK_GAIN_ENV, screen_weights
from halfcar_tune.study.engine.refine import SCREENED, STATE_GAIN_STARTS
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.config import SCENARIO_WEIGHTS
from halfcar_tune.study.problem.design_spec import trial_spec
from halfcar_tune.study.problem.local_solve import GAIN
from halfcar_tune.study.tables.results import row_design, trials_frame
from tests.helpers import cli, paper_recommended_file

pytestmark = pytest.mark.xdist_group("gain_trials")  # one worker builds the module's study


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory):
    url = f"sqlite:///{tmp_path_factory.mktemp('gain') / 's.db'}"
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv(QUICK_GAIN_ENV, raising=False)  # the whole gain refinement
        return url, tune(40, storage=url, study_name="g").study


def test_two_gain_designs_beat_their_starts_and_meet_every_limit(run) -> None:
    """One from the weights' comfort solve, one from the scenario's own weights."""
    _, study = run
    gains = [t for t in study.trials if t.user_attrs.get("refine_kind") == GAIN
             and t.user_attrs["refine_key"] != SCREENED]
    assert len(gains) == STATE_GAIN_STARTS == 2
    starts = [study.trials[t.user_attrs["refined_from"]] for t in gains]
    assert starts[0].user_attrs["refine_kind"] == "comfort"  # the weights' comfort solve
    assert starts[1].user_attrs["warm_start"] == SCENARIO_WEIGHTS  # Table 5
    plant = prepare("paper")
    for t, start in zip(gains, starts, strict=True):
        assert t.values[0] < 0.75 * start.values[0]
        assert all(v <= 0 for v in t.constraints.values())
        spec = trial_spec(t)
        assert isinstance(spec, GainSpec)
        # measured again from what the study stores: the stored x90 and constraints
        m = objectives.measure(plant, "adm", spec)
        for k, v in t.user_attrs["x90"].items():
            assert m.x90[k] == pytest.approx(v, rel=1e-9), k
        assert m.comfort == pytest.approx(t.values[0], rel=1e-12)


def test_the_screened_gain_design_starts_from_the_seeds_random_weights(run) -> None:
    """The screened task's design: no start trial, its parameters the weights of the random
    start it kept (drawn from the study's seed), better than the other gain designs from the
    same limits, meeting every limit when measured again from its stored gain."""
    _, study = run
    screened = [t for t in study.trials if t.user_attrs.get("refine_key") == SCREENED]
    assert len(screened) == 1
    t = screened[0]
    assert "refined_from" not in t.user_attrs
    k = int(t.user_attrs["gain_start"].split()[2]) - 1
    assert t.params == pytest.approx(screen_weights(np.random.default_rng(0))[k], rel=1e-12)
    others = [u.values[0] for u in study.trials if u.user_attrs.get("refine_kind") == GAIN
              and u.number != t.number]
    assert t.values[0] < min(others)  # measured: 0.1610 against 0.1730 and 0.1623
    m = objectives.measure(prepare("paper"), "adm", trial_spec(t))
    assert m.feasible and m.comfort == pytest.approx(t.values[0], rel=1e-12)


def test_the_tables_the_weights_file_and_verify_take_the_same_design(run, tmp_path: Path
                                                                     ) -> None:
    url, study = run
    frame = trials_frame(study)
    row = frame[frame["weighting"] == "gain"].iloc[0]
    assert row[[c for c in frame.columns if c.startswith("w_")]].isna().all()
    spec = row_design(row)
    assert isinstance(spec, GainSpec)
    r = cli("export", "--study-name", "g", "--storage", url, "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    written = pd.read_csv(tmp_path / "trials.csv", keep_default_na=False)
    name = written.loc[written["number"] == row["number"], "weights_file"].item()
    data = json.loads((tmp_path / name).read_text())
    np.testing.assert_array_equal(np.array(data["K"]), spec.K)
    v = cli("verify", "--study-name", "g", "--storage", url, "--trial", str(row["number"]),
            "--json", "--realisations", "2", "--duration", "10", "--no-events",
            "--no-tolerances")
    assert v.returncode in (0, 1), v.stderr
    out = json.loads(v.stdout)
    for k, x in out["linear_x90"].items():
        assert x == pytest.approx(row[f"x90_{k}"], rel=1e-9), k
    assert out["robustness"]["disk_margin"]["alpha"] == pytest.approx(row["disk_margin"],
                                                                        rel=1e-9)


def test_no_gain_refine_keeps_every_design_to_the_ten_weights(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    study = tune(40, storage=url, study_name="n", gain_refine=False).study
    kinds = {t.user_attrs.get("refine_kind") for t in study.trials}
    assert "comfort" in kinds and GAIN not in kinds
    assert not any("design_gain" in t.user_attrs for t in study.trials)
    assert set(trials_frame(study)["weighting"]) == {"bryson"}


@pytest.mark.slow
def test_limits_no_weights_meet_get_gain_designs_from_the_nearest_starts(tmp_path: Path
                                                                        ) -> None:
    """paper with the whole recommended [robustness] set (load and offset limits no ten
    weights meet: 0 feasible weight designs): the refinement's gain tasks start from the
    Bryson trials nearest feasibility, at most three, and their designs meet every limit in
    the linear model (the time-domain check is what decides whether they are offered)."""
    from halfcar_tune.study.engine.refine import GAIN_RESCUES

    path = paper_recommended_file(tmp_path)
    study = tune(40, scenario=str(path), storage=f"sqlite:///{tmp_path / 's.db'}",
                 study_name="rec").study
    gains = [t for t in study.trials if "design_gain" in t.user_attrs]
    assert 1 <= len(gains) <= GAIN_RESCUES
    bryson = [t for t in study.trials if "design_gain" not in t.user_attrs]
    assert not any(all(c <= 0 for c in t.constraints.values()) for t in bryson
                   if t.state.name == "COMPLETE")
    plant = prepare(str(path))
    for t in gains:
        assert study.trials[t.user_attrs["refined_from"]] in bryson
        m = objectives.measure(plant, "adm", trial_spec(t))
        assert m.feasible  # the load and offset limits too, in the linear model
        assert m.robust["load_force"] <= 450 * (1 + 1e-6)
        assert m.robust["offset_force"] <= 100 * (1 + 1e-6)
