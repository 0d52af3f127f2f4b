"""The report's view across operating conditions: the same numbers as the robust engine, the
nominal best taken from a nominal study when the storage holds one, else computed."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from halfcar_tune.cli import main
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.robust import evaluate_robust
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.output.report import robust_design_table
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.objectives import measure
from halfcar_tune.study.tables.results import row_weights, trials_frame
from halfcar_tune.study.views.robust_view import collect_robust_view
from tests.helpers import paper_text_without_buildable, paper_without_buildable

PAPER = paper_text_without_buildable()  # the mechanics, without the buildability limits
TWO = ("\n[[conditions]]\nname = 'fast-rough'\nroad = { speed = 30.0 }\ngd_n0_scale = 2.0\n"
       "vehicle = { m_p1 = 175.0 }\n")


def _robust(tmp_path: Path) -> Path:
    p = tmp_path / "two.toml"
    p.write_text(PAPER.replace('name = "paper"', 'name = "two"') + TWO)
    return p


@pytest.mark.slow
def test_view_with_a_nominal_study_in_the_storage(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    path = _robust(tmp_path)
    nominal_study = tune(22, paper_without_buildable(), storage=url, study_name="nom",
                         refine=False).study
    study = tune(22, path, storage=url, study_name="rob", refine=False).study
    plant = prepare(path)
    view = collect_robust_view(study, plant, "adm", "raw")
    assert view.conditions == ("nominal", "fast-rough")
    assert [d.label for d in view.designs] == ["Table 5 ADM", "nominal best", "robust best"]
    nom = trials_frame(nominal_study)
    best_nominal = nom[nom["feasible"]].nsmallest(1, "comfort").iloc[0]
    d = view.designs[1]
    assert d.source == f"nominal study 'nom', trial {int(best_nominal['number'])}"
    assert d.weights == row_weights(best_nominal)
    # the same numbers as the engine, per condition
    limits = plant.scenario.limits.as_dict()
    for d in view.designs:
        ev = evaluate_robust(d.weights, "adm", path)
        expected = np.array([[x[v] / limits[v] for v in TABLE3_VARIABLES] for x in ev.x90])
        np.testing.assert_allclose(d.ratios, expected, rtol=1e-12)
        m = measure(plant, "adm", d.weights)
        assert d.worst["comfort"] == m.comfort
        assert d.nominal["comfort"] == pytest.approx(
            measure(prepare(paper_without_buildable()), "adm", d.weights).comfort, rel=1e-12)
    robust_best = trials_frame(study)
    robust_best = robust_best[robust_best["feasible"]].nsmallest(1, "comfort").iloc[0]
    assert view.designs[2].worst["comfort"] == pytest.approx(robust_best["comfort"], rel=1e-12)
    table = robust_design_table(view, view.designs[0])
    assert table.rows[0] == ("condition", *TABLE3_VARIABLES)
    assert [r[0] for r in table.rows[1:]] == ["nominal", "fast-rough"]


def test_view_computes_the_nominal_best_without_a_nominal_study(tmp_path: Path) -> None:
    """No nominal study in the storage: the nominal best is the comfort solve from Table 5 on
    the nominal plant alone: feasible there, and far better there than Table 5."""
    url = f"sqlite:///{tmp_path / 's.db'}"
    path = _robust(tmp_path)
    study = tune(22, path, storage=url, study_name="rob", refine=False).study
    view = collect_robust_view(study, prepare(path), "adm", "raw")
    d = view.designs[1]
    assert d.source.startswith("computed: comfort solve from Table 5")
    at_nominal = measure(prepare(paper_without_buildable()), "adm", d.weights)
    assert at_nominal.feasible and np.all(d.ratios[0] <= 1.0)
    assert at_nominal.comfort < 0.2 * view.designs[0].nominal["comfort"]


@pytest.mark.slow
def test_report_of_a_robust_study(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    path = _robust(tmp_path)
    tune(22, path, storage=url, study_name="rob", refine=False)
    out = tmp_path / "out"
    assert main(["report", "--study-name", "rob", "--storage", url, "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "## Across the operating conditions" in md
    assert "### nominal best: x90 / limit on every condition" in md
    assert "every value is the worst case over its 2 operating conditions" in md
    img = mpimg.imread(out / "conditions.png")
    assert img.shape[1] >= 600 and img[..., :3].std() > 0.05
    assert "conditions.png" in (out / "report.html").read_text() or "data:image/png" in (
        out / "report.html").read_text()
    assert (out / "trials.units.csv").read_text().count("on condition fast-rough") == 10
