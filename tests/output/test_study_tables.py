"""The run summary, the --weights strings, the gain table and the units companions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from halfcar_tune.cli import parse_weights
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.output.study_tables import (
    column_units,
    design_options,
    summary_frame,
    summary_text,
    weights_argument,
    write_study_csvs,
)
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.tables.results import trials_frame
from tests.conftest import random_weights


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory):
    url = f"sqlite:///{tmp_path_factory.mktemp('tables') / 's.db'}"
    return tune(40, storage=url, study_name="tables").study


def test_weights_argument_round_trips_exactly() -> None:
    rng = np.random.default_rng(12)
    for _ in range(50):
        w = Weights(**random_weights(rng))
        text = weights_argument(w)
        assert text.split(",")[0].startswith("x=") and text.count("=") == 10
        assert Weights.from_mapping(parse_weights(text)) == w  # every bit
    tiny = Weights(**{n: 1e-300 * (i + 1) for i, n in enumerate(TABLE3_VARIABLES)})
    assert Weights.from_mapping(parse_weights(weights_argument(tiny))) == tiny
    assert design_options("passive", None) == "--method passive"
    assert design_options("cm", Weights()).startswith("--method cm --weights x=1.0,theta=1.0,")


def test_units_of_every_written_column(study, tmp_path: Path) -> None:
    trials_csv, pareto_csv, _ = write_study_csvs(study, tmp_path)
    for path in (trials_csv, pareto_csv):
        table = pd.read_csv(path)
        units = pd.read_csv(path.with_name(path.stem + ".units.csv"), keep_default_na=False)
        assert units["column"].tolist() == list(table.columns)
        assert (units["unit"] != "").all()
    gains = sorted(int(n) for n, w in zip(trials_frame(study)["number"],
                                           trials_frame(study)["weighting"], strict=True)
                   if w == "gain")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "pareto.csv", "pareto.units.csv", "trials.csv", "trials.units.csv",
        *(["weights"] if gains else [])]
    # one weights file per gain design, named in the weights_file column
    written = pd.read_csv(trials_csv, keep_default_na=False)
    assert sorted(int(n) for n, f in zip(written["number"], written["weights_file"],
                                         strict=True) if f) == gains
    assert sorted(p.name for p in (tmp_path / "weights").glob("*.json")) == [
        f"trial-{n:04d}.json" for n in gains]
    with pytest.raises(KeyError):
        column_units(["no such column"])


def test_penalty_score_has_a_unit() -> None:
    assert column_units(["score"])["unit"].tolist() == ["-"]


def test_summary_shows_weights_legend_and_static_deflections(study, plant) -> None:
    trials = trials_frame(study)
    df = summary_frame(trials, plant, "adm", "raw")
    text = summary_text(df)
    lines = text.splitlines()
    assert "handling = tyre x90 / static deflection (0.1147 m front, 0.0959 m rear)" in text
    assert "xt1/xt2 front/rear axle absolute displacement (not tyre deflection)" in text
    assert "xp1/xp2 driver/rear passenger seat displacement" in text
    start = lines.index("weights (options of halfcar-tune evaluate or crosscheck):")
    options = lines[start + 1:]
    assert len(options) == len(df) == 4
    assert options[0].split()[:3] == ["Table", "5", "ADM"]
    assert Weights.from_mapping(parse_weights(options[0].split("--weights ")[1])) == Weights()
    by_number = trials.set_index("number")
    for ln, (_, row) in zip(options[1:], df.iloc[1:].iterrows(), strict=True):
        assert ln.split()[:3] == [*row["design"].split(), f"#{row['trial']}"]
        if row["weighting"] == "gain":  # its weights file, by trial number
            assert ln.split()[-2:] == ["--weights-file",
                                       f"weights/trial-{int(row['trial']):04d}.json"]
            continue
        w = Weights.from_mapping(parse_weights(ln.split("--weights ")[1]))
        assert w.as_dict() == {n: by_number.loc[row["trial"], f"w_{n}"]
                               for n in TABLE3_VARIABLES}
        assert ln.split()[3:5] == ["--method", "adm"]


# ----------------------------------------------------------------------------- issue 17
def _front_as_written(trials: pd.DataFrame, out: Path) -> pd.DataFrame:
    from halfcar_tune.output.study_tables import write_trial_csvs
    from halfcar_tune.study.tables.results import pareto_frame

    write_trial_csvs(trials, pareto_frame(trials), out)
    return pd.read_csv(out / "pareto.csv")


def _dominated_rows(front: pd.DataFrame) -> int:
    from halfcar_tune.study.problem.front import pareto_mask

    return int((~pareto_mask(front[["comfort", "handling", "force"]].to_numpy())).sum())


def test_no_row_of_pareto_csv_is_dominated_as_written(tmp_path: Path) -> None:
    """Two designs that do not dominate each other at full precision, one of which dominated
    the other once rounded to 8 digits (as trials 111 and 179 of the issue did: written
    (0.034123055, 0.16077771, 0.9999998) and (0.034074181, 0.1607731, 0.9999998))."""
    trials = pd.DataFrame({
        "number": [0, 1], "feasible": [True, True],
        "comfort": [0.1, 0.09],
        "handling": [0.2, 0.2000000001],
        "force": [0.99999981, 0.99999979],
        **{f"w_{n}": [1.0, 1.0] for n in TABLE3_VARIABLES},
    })
    front = _front_as_written(trials, tmp_path)
    assert len(front) == 2
    assert _dominated_rows(front) == 0
    # the values read back are the values the front was taken of, every bit
    back = front.sort_values("number")[["comfort", "handling", "force"]].to_numpy()
    assert (back == trials[["comfort", "handling", "force"]].to_numpy()).all()


@pytest.mark.parametrize("mode", ["pareto", "penalty"])
def test_pareto_csv_of_a_study_read_back_has_no_dominated_row(tmp_path: Path,
                                                              mode: str) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    result = tune(30, storage=url, study_name=f"front-{mode}", mode=mode)
    _, _, trials = write_study_csvs(result.study, tmp_path)
    front = pd.read_csv(tmp_path / "pareto.csv")
    assert len(front) >= 2
    assert _dominated_rows(front) == 0
    back = pd.read_csv(tmp_path / "trials.csv")
    done = trials["state"] == "COMPLETE"
    assert (back.loc[done, "comfort"].to_numpy() == trials.loc[done, "comfort"].to_numpy()).all()


def test_wk_summary_labels_the_wk_measure_and_the_raw_feasibility(tmp_path: Path,
                                                                  plant) -> None:
    """Issue 17 item 13: with ``--comfort wk`` the comfort column is the Wk-weighted
    acceleration x90 / limit, not "acc x90 / limit", and feasibility is the raw limits'."""
    url = f"sqlite:///{tmp_path / 'wk.db'}"
    study = tune(8, storage=url, study_name="wk", method="cm", comfort="wk",
                 refine=False).study
    trials = trials_frame(study)
    df = summary_frame(trials, plant, "cm", "wk")
    # the Table 5 row's comfort is its Wk measure (0.1856 m/s^2 / 0.2 at the front seat),
    # its xp1_acc column the raw x90 / limit (0.3319 / 0.2)
    assert df.loc[0, "comfort"] == pytest.approx(0.185623 / 0.2, rel=1e-5)
    assert df.loc[0, "xp1_acc"] == pytest.approx(0.331913 / 0.2, rel=1e-5)
    text = summary_text(df)
    assert "comfort = acc x90 / limit" not in text
    assert ("comfort = ISO 2631-1 Wk-weighted acc x90 / acc limit (feasibility: the raw "
            "xp1_acc, xp2_acc columns, as every Table 3 variable, within 1)") in text
    raw = summary_text(summary_frame(trials, plant, "cm", "raw"))
    assert "comfort = acc x90 / limit," in raw and "Wk" not in raw
