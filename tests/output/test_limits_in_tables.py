"""Issue 26 item 22: every limit in force gets its value and a verdict in the report's first
table, and its value in the units companions of trials.csv and pareto.csv. Failed on 0fb6274:
the buildability rows (min_damping, step_force_*, noise_force_*, travel, tyre) had no limit
and no verdict, so Table 5 ADM read as passing everything while its step_force_f1 of
-512.8 N breaks the 450 N limit, and the passive car's damping 0.027 (limit 0.05) was not
marked."""

from __future__ import annotations

import pandas as pd
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.output.report import x90_table
from halfcar_tune.output.study_tables import write_study_csvs
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.limits import limits_in_force
from halfcar_tune.study.views.report_data import reference_designs


@pytest.fixture(scope="module")
def table():
    plant = prepare("paper")
    designs = reference_designs(plant, "raw")
    t = x90_table(designs, limits_in_force(plant.scenario))
    head = t.rows[0]
    return {r[0]: dict(zip(head, r, strict=True)) for r in t.rows[1:]}, designs


def test_buildability_rows_have_limits_and_verdicts(table) -> None:
    rows, designs = table
    adm = next(d for d in designs if d.label == "Table 5 ADM")
    passive = next(d for d in designs if d.label == "passive")
    assert adm.gain_measures["step_force_f1"] == pytest.approx(-512.8, abs=0.1)
    assert passive.gain_measures["min_damping"] == pytest.approx(0.027, abs=0.001)
    assert rows["step_force_f1"]["limit"] == "±450"
    assert rows["step_force_f1"]["Table 5 ADM"].endswith("FAIL")
    assert "(1.14)" in rows["step_force_f1"]["Table 5 ADM"]
    assert rows["min_damping"]["limit"] == "min 0.05"
    assert rows["min_damping"]["passive"].endswith("FAIL")
    assert rows["min_damping"]["Table 5 ADM"].endswith("pass")
    assert rows["noise_force_f1"]["limit"] == "100"
    for v in ("travel1", "travel2", "tyre1", "tyre2"):
        assert rows[v]["limit"] != "", v
        assert rows[v]["Table 5 ADM"].endswith(("pass", "FAIL")), v
    # a force's limit in force is its saturation cap (1 % of the time above 500 N)
    assert float(rows["f1"]["limit"]) == pytest.approx(319.3, abs=0.1)
    # a value with no limit has neither
    assert rows["gain_position"]["limit"] == ""
    assert not rows["gain_position"]["Table 5 ADM"].endswith(("pass", "FAIL"))


def test_units_files_state_every_limit(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    r = tune(trials=2, scenario="paper", refine=False, storage=url, study_name="s")
    write_study_csvs(r.study, tmp_path)
    for name in ("trials", "pareto"):
        units = pd.read_csv(tmp_path / f"{name}.units.csv", keep_default_na=False
                            ).set_index("column")
        assert units.loc["x90_travel1", "limit"] != ""
        assert units.loc["x90_xp1_acc", "limit"] == "0.2"
        assert units.loc["min_damping", "limit"] == "min 0.05"
        assert units.loc["step_force_f1", "limit"] == "±450"
        assert units.loc["x90_xt1", "limit"] == "0.05"
        assert units.loc["gain_rate", "limit"] == ""
        assert "saturation_probability" in units.loc["x90_f1", "limit_source"]
