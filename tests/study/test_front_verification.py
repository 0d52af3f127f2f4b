"""The front a study offers is verified in time domain: failures leave it, and the designs
they dominated are verified in their place."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import optuna
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.model.buildable import Buildable
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.study.problem.front import pareto_mask
from halfcar_tune.study.tables.results import pareto_frame, trials_frame
from halfcar_tune.study.verification import front as vf
from halfcar_tune.study.verification import verify as verify_mod

SCENARIO = replace(load_scenario("paper"), buildable=Buildable())
"""The default scenario without its buildability limits: many feasible designs at once."""


@pytest.fixture
def study(tmp_path) -> optuna.Study:
    from halfcar_tune.study.engine.search import tune

    return tune(trials=30, scenario=SCENARIO, refine=False, verify=False,
                storage=f"sqlite:///{tmp_path / 's.db'}", study_name="v").study


def test_failed_designs_leave_the_front_and_the_dominated_are_checked(study, monkeypatch
                                                                      ) -> None:
    """A fake check fails every design of comfort below the median of the feasible ones:
    the offered front then holds only designs that passed, every one verified."""
    feas = [t for t in study.get_trials() if vf.is_feasible(t)]
    assert len(feas) >= 5
    cut = float(np.median([t.values[0] for t in feas]))
    calls: list[float] = []

    def fake(plant, K, *, rng, label, **kw):
        comfort = next(t.values[0] for t in feas if f"trial {t.number}" == label)
        calls.append(comfort)
        ok = comfort >= cut
        return SimpleNamespace(passes=ok, reasons=() if ok else ("too good to be true",))

    monkeypatch.setattr(verify_mod, "verify_design", fake)
    r = vf.verify_front(study, prepare(SCENARIO), "adm", seed=0)
    assert r.verified == len(calls) and r.passed + len(r.failed) == r.verified
    assert all(reasons == ("too good to be true",) for _, reasons in r.failed)
    rows = trials_frame(study)
    front = pareto_frame(rows)
    assert len(front) == r.front > 0
    assert set(front["verified"]) == {"pass"}
    failed = rows[rows["verified"] == "fail"]
    assert not failed["feasible"].any() and failed["linear_feasible"].all()
    assert (failed["verify_reasons"] == "too good to be true").all()
    # the offered front is the front of the linearly feasible designs that did not fail
    keep = rows[rows["linear_feasible"] & (rows["verified"] != "fail")]
    mask = pareto_mask(keep[["comfort", "handling", "force"]].to_numpy())
    assert sorted(keep[mask]["number"]) == sorted(front["number"])
    # a second call has nothing left to verify
    assert vf.verify_front(study, prepare(SCENARIO), "adm", seed=0).verified == 0


def test_the_tables_show_each_designs_gain(study) -> None:
    """Damping, gain size, step and noise forces per trial, as the gain's own measures."""
    from halfcar_tune.compute.buildable import gain_measures
    from halfcar_tune.compute.evaluate import make_design
    from halfcar_tune.output.study_tables import column_units
    from halfcar_tune.study.tables.results import GAIN_COLUMNS, row_weights

    rows = trials_frame(study)
    plant = prepare(SCENARIO)
    for _, r in rows[rows["state"] == "COMPLETE"].head(3).iterrows():
        d = make_design(plant, "adm", row_weights(r))
        g = gain_measures(plant.car, d.K, d.eigvals, step_height=0.05)
        assert r["min_damping"] == pytest.approx(g.min_damping, rel=1e-12)
        assert r["step_force_f1"] == pytest.approx(g.step_force[0], rel=1e-12)
        assert r["noise_force_f2"] == pytest.approx(g.noise_force[1], rel=1e-12)
        assert r["gain_position"] == pytest.approx(abs(d.K[:, :6]).max(), rel=1e-12)
    units = column_units(GAIN_COLUMNS).set_index("column")["unit"]
    assert units["step_force_f1"] == "N" and units["min_damping"] == "-"


def test_no_verify_env_skips_the_check_and_the_run_says_so(tmp_path, monkeypatch) -> None:
    """``HALFCAR_NO_VERIFY`` (set for the suite in conftest): no design is simulated and no
    verdict stored, the result says why, and ``run``'s tally says the front is not verified
    (without it a search verifies its front: test_search's test_csv_columns_and_pareto_front)."""
    from halfcar_tune.study.engine.search import NO_VERIFY_ENV, tune
    from tests.helpers import cli

    def boom(*args, **kw):
        raise AssertionError("verify_design was called")

    monkeypatch.setenv(NO_VERIFY_ENV, "1")
    with monkeypatch.context() as m:
        m.setattr(verify_mod, "verify_design", boom)
        r = tune(trials=30, scenario=SCENARIO, refine=False,
                 storage=f"sqlite:///{tmp_path / 's.db'}", study_name="n")
    assert r.verification is None and r.unverified == f"{NO_VERIFY_ENV} is set"
    assert not vf.read_verdicts(r.study.user_attrs)
    assert set(trials_frame(r.study)["verified"]) == {""}
    off = tune(trials=21, scenario=SCENARIO, refine=False, verify=False,
               storage=f"sqlite:///{tmp_path / 'o.db'}", study_name="o")
    assert off.verification is None and "--no-verify" in (off.unverified or "")
    p = cli("run", "--trials", "21", "--no-refine", "--quiet", "--no-report",
            "--storage", f"sqlite:///{tmp_path / 'c.db'}", "--study-name", "c",
            "--out", str(tmp_path / "out"))
    assert p.returncode == 0, p.stderr
    assert f"not verified in time domain: {NO_VERIFY_ENV} is set" in p.stdout
    assert "verified in time domain (" not in p.stdout
