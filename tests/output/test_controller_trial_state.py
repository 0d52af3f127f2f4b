"""Issue 26 item 12: ``controller --study-name S --trial N`` exports only a complete, feasible
design (an infeasible one only with ``--allow-infeasible``, and a warning), and records the
study, trial and state in ``controller.json``. Failed on 0fb6274: failed, running and
infeasible trials were exported with rc 0 and no word."""

from __future__ import annotations

import json

import optuna
import pytest
from optuna.trial import TrialState, create_trial

from halfcar_tune.cli.app import main
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.tables.results import trials_frame


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A 4-trial state-feedback study of paper-sensors without its [robustness] limits (a
    state gain cannot meet its load limits; trial 2 feasible, 0 not), with a FAIL trial 4
    and a RUNNING trial 5 of trial 0's weights added."""
    import dataclasses

    from halfcar_tune.model.robustness import Robustness
    from halfcar_tune.model.scenario import load_scenario

    url = f"sqlite:///{tmp_path_factory.mktemp('st') / 's.db'}"
    scenario = dataclasses.replace(load_scenario("paper-sensors"), robustness=Robustness())
    tune(trials=4, scenario=scenario, refine=False, verify=False, controller="state",
         storage=url, study_name="s")
    st = optuna.load_study(study_name="s", storage=url)
    t0 = st.trials[0]
    st.add_trial(create_trial(state=TrialState.FAIL, params=t0.params,
                              distributions=t0.distributions))
    st._storage.create_new_trial(st._study_id, template_trial=create_trial(
        state=TrialState.RUNNING, params=t0.params, distributions=t0.distributions))
    frame = trials_frame(st).set_index("number")
    assert bool(frame.loc[2, "feasible"]) and not bool(frame.loc[0, "feasible"])
    return url


@pytest.mark.parametrize(("trial", "word"), [(4, "FAIL"), (5, "RUNNING"),
                                              (0, "infeasible")])
def test_not_a_complete_feasible_design_is_refused(study, tmp_path, capsys, trial, word
                                                   ) -> None:
    out = tmp_path / "c"
    rc = main(["controller", "--study-name", "s", "--storage", study, "--trial", str(trial),
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert f"trial {trial}" in err and word in err
    assert not out.exists()


def test_an_infeasible_design_with_the_flag_warns_and_records(study, tmp_path, capsys
                                                              ) -> None:
    out = tmp_path / "c"
    rc = main(["controller", "--study-name", "s", "--storage", study, "--trial", "0",
               "--allow-infeasible", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "warning" in err and "trial 0" in err and "infeasible" in err
    src = json.loads((out / "controller.json").read_text())["source"]
    assert src == {"study": "s", "trial": 0, "state": "COMPLETE", "feasible": False,
                   "verified": None}


def test_a_feasible_design_records_its_source(study, tmp_path, capsys) -> None:
    out = tmp_path / "c"
    rc = main(["controller", "--study-name", "s", "--storage", study, "--trial", "2",
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "warning" not in err
    src = json.loads((out / "controller.json").read_text())["source"]
    assert src == {"study": "s", "trial": 2, "state": "COMPLETE", "feasible": True,
                   "verified": None}
