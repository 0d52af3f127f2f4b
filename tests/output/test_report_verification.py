"""The report's verification section: the designs simulated with the car's nonlinearities,
the same numbers as ``verify_design`` on the same seed, and data text shown as text."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.output.document import render_html, render_markdown
from halfcar_tune.output.report import report_blocks
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.verification.verify import verify_design
from halfcar_tune.study.views.report_data import (
    VERIFY_SETTINGS,
    ReportData,
    collect_report_data,
    verification_rng,
)

SEED = 3


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> ReportData:
    url = f"sqlite:///{tmp_path_factory.mktemp('rv') / 's.db'}"
    return collect_report_data(tune(12, storage=url, study_name="rv").study, seed=SEED,
                               duration=10.0)


def _section(md: str, name: str) -> str:
    """The Markdown of one design's verification, up to the next design's heading."""
    start = md.index(f"### {name.replace('#', chr(92) + '#')}: ")
    end = md.find("\n### ", start + 1)
    return md[start:end if end > 0 else None]


def test_section_verifies_adm_and_the_four_pareto_designs(data: ReportData) -> None:
    view = data.verification
    assert view is not None and not view.errors
    names = [d.name for d in data.designs if d.label not in ("passive", "Table 5 CM")]
    assert list(view.results) == names and len(names) == 5
    assert (view.realisations, view.duration, view.seed) == (8, 60.0, SEED)
    for v in view.results.values():
        assert v.realisations == 8 and v.duration == 60.0
        assert [e.event.kind for e in v.events] == ["bump", "pothole", "step", "ramp"]


def test_simulated_x90_is_verify_designs_on_the_same_seed(data: ReportData) -> None:
    plant = prepare("paper")
    best = data.chosen[0]
    assert best.label == "best comfort"
    again = verify_design(plant, best.gain, rng=verification_rng(SEED), label=best.name,
                          settings=VERIFY_SETTINGS)
    got = data.verification.results[best.name]  # type: ignore[union-attr]
    assert got.simulated_x90 == again.simulated_x90  # the same roads, bit for bit
    assert got.ci == again.ci and got.passes == again.passes
    assert got.saturated_fraction == again.saturated_fraction
    # the rendered table shows those numbers
    md = render_markdown(report_blocks(data, []))
    sec = _section(md, best.name)
    rows = {cells[0]: cells for ln in sec.splitlines() if ln.startswith("| ")
            for cells in [[c.strip() for c in ln.strip("|").split("|")]]}
    for var in TABLE3_VARIABLES:
        key, row = (f"{var}_cmd", rows[f"{var} commanded"]) if var in ("f1", "f2") \
            else (var, rows[var])
        sim, ci = (float(x) for x in row[4].split(" +- "))
        assert f"{sim:.4g}" == f"{again.simulated_x90[key]:.4g}", var
        assert f"{ci:.2g}" == f"{again.ci[key]:.2g}", var
        assert float(row[3]) == pytest.approx(best.x90[var], rel=5e-4)  # linear x90
        lim = again.limits[var]  # below the limit with 95 % confidence, or exactly linear
        below = (again.linear_x90[var] <= lim * (1 + 1e-9) if again.linear_loop
                 else again.simulated_x90[key] + again.ci[key] <= lim)
        assert row[5].endswith(" pass") == below, var
    sat = rows["actuator saturated \\[% of time\\]"]
    assert sat[1] == f"{100 * again.saturated_fraction['f1']:.3g}"  # shown to 3 figures
    bump = next(c for k, c in rows.items() if k.startswith("bump"))
    e = again.events[0]
    assert float(bump[2]) == pytest.approx(e.peaks["xp1_acc"], rel=5e-4)
    assert float(bump[5]) == pytest.approx(e.peaks["f2"], rel=5e-4)
    assert float(bump[7]) == pytest.approx(e.steady_force[0], abs=0.05)
    verdict = "passes" if again.passes else "FAILS"
    assert sec.startswith(f"### {best.name.replace('#', chr(92) + '#')}: {verdict}")


def test_step_forces_at_the_actuator_limit_fail_adm_and_say_why(data: ReportData) -> None:
    adm = data.verification.results["Table 5 ADM"]  # type: ignore[union-attr]
    step = next(e for e in adm.events if e.event.kind == "step")
    # on the paper's car ADM's steady front force after a 5 cm step exceeds 500 N
    assert abs(step.steady_force[0]) > 500.0
    assert not adm.passes
    md = render_markdown(report_blocks(data, []))
    sec = _section(md, "Table 5 ADM")
    assert "Table 5 ADM fails:" in sec
    for r in adm.reasons:
        assert f"- {r}" in sec


def test_reasons_from_data_are_escaped(data: ReportData) -> None:
    view = data.verification
    assert view is not None
    name = data.chosen[0].name
    evil = ("![x](/etc/passwd)", "<script>alert(1)</script> & <b>bold</b>")
    bad = dataclasses.replace(view.results[name], passes=False, reasons=evil)
    hostile = dataclasses.replace(
        data, verification=dataclasses.replace(view, results={**view.results, name: bad}))
    blocks = report_blocks(hostile, [])
    page = render_html(blocks, title="t", written=frozenset())
    assert "<script>" not in page and "<b>bold" not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &lt;b&gt;bold&lt;/b&gt;" in page
    assert "<img" not in page.lower()
    md = render_markdown(blocks)
    assert "- \\!\\[x\\](/etc/passwd)" in md
    assert "\\<script\\>alert(1)\\</script\\> \\& \\<b\\>bold\\</b\\>" in md
    assert not re.search(r"(?<!\\)!\[x\]", md) and "<script>" not in md


def test_the_realisations_are_the_same_for_every_design() -> None:
    a, b = verification_rng(SEED), verification_rng(SEED)
    np.testing.assert_array_equal(a.standard_normal(5), b.standard_normal(5))
    assert not np.array_equal(verification_rng(SEED).standard_normal(5),
                              verification_rng(SEED + 1).standard_normal(5))


def test_design_table_gives_each_designs_damping_gains_and_forces(data: ReportData) -> None:
    from halfcar_tune.compute.buildable import gain_measures
    from halfcar_tune.compute.evaluate import make_design

    plant = prepare("paper")
    adm = next(d for d in data.designs if d.label == "Table 5 ADM")
    design = make_design(plant, "adm")
    g = gain_measures(plant.car, design.K, design.eigvals, step_height=0.05)
    assert adm.gain_measures["min_damping"] == pytest.approx(g.min_damping, rel=1e-12)
    assert adm.gain_measures["min_damping"] == pytest.approx(0.136, abs=1e-3)  # issue 20
    assert adm.gain_measures["gain_position"] == pytest.approx(np.abs(design.K[:, :6]).max())
    assert adm.gain_measures["gain_rate"] == pytest.approx(np.abs(design.K[:, 6:]).max())
    assert adm.gain_measures["step_force_f1"] == pytest.approx(g.step_force[0], rel=1e-12)
    assert adm.gain_measures["noise_force_f2"] == pytest.approx(g.noise_force[1], rel=1e-12)
    passive = data.designs[0]
    assert passive.gain_measures["step_force_f1"] == 0 == passive.gain_measures["gain_rate"]
    trials = data.trials.set_index("number")
    for d in data.chosen:  # the same numbers as trials.csv
        for k, v in d.gain_measures.items():
            assert v == pytest.approx(trials.loc[d.trial, k], rel=1e-9), (d.name, k)
    md = render_markdown(report_blocks(data, []))
    row = next(ln for ln in md.splitlines() if ln.startswith("| min_damping |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "-" and len(cells) == 3 + len(data.designs)
    # with its limit in force and a verdict (issue 26 item 22)
    assert cells[2] == "min 0.05"
    assert cells[3 + 2] == (f"{adm.gain_measures['min_damping']:.4g} "
                            f"({adm.gain_measures['min_damping'] / 0.05:.2f}) pass")
    step = next(ln for ln in md.splitlines() if ln.startswith("| step_force_f1 |"))
    assert step.split("|")[2].strip() == "N"


def test_time_history_is_simulate_nonlinear_on_the_seeded_road(data: ReportData) -> None:
    from halfcar_tune.compute.nonlinear import DEFAULT_DT, simulate_nonlinear
    from halfcar_tune.model.road import generate_profile
    from halfcar_tune.study.views.report_data import HISTORY_SETTLE, _road_seed

    plant = prepare("paper")
    best = data.chosen[0]
    road = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=10.0 + HISTORY_SETTLE, dt=DEFAULT_DT,
                            rng=np.random.default_rng(_road_seed(SEED)))
    again = simulate_nonlinear(plant, best.gain, road, settle=HISTORY_SETTLE, record_every=4)
    got = data.time_histories[best.name]
    for k in ("xp1_acc", "f1", "f1_cmd", "tyre2"):
        np.testing.assert_allclose(got.outputs[k], again.outputs[k], rtol=0, atol=1e-12)
    blocks = render_markdown(report_blocks(data, []))
    assert "Time histories: simulated with the car's nonlinearities" not in blocks  # no PNG


def test_captions_say_what_the_dashed_lines_are(data: ReportData, tmp_path) -> None:
    from halfcar_tune.output.report import draw_figures

    figures = draw_figures(data, tmp_path)
    assert {p.name for p in figures} >= {"time_histories.png", "event.png"}
    md = render_markdown(report_blocks(data, figures))
    assert ("The red dashed lines are the actuators' saturation, +-max_force (500 N front, "
            "500 N rear)") in md
    assert "The grey dash-dot lines are the Table 3 limits. A limit bounds x90" in md
    assert "Road event: the car from rest over a step 0.05 m x 0 m at 20 m/s" in md
