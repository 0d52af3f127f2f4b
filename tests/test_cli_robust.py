"""``halfcar-tune evaluate`` on a scenario with operating conditions."""

from __future__ import annotations

import json

import pytest

from halfcar_tune.cli import main
from halfcar_tune.compute.robust import evaluate_robust
from halfcar_tune.model.scenario import TABLE3_VARIABLES, load_scenario

WEIGHTS = "x=30,f1=0.01,xp1_acc=100"


def test_evaluate_prints_one_row_per_condition_with_the_worst_marked(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--scenario", "paper-robust", "--weights", WEIGHTS]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("calibration: road Gd(n0) rescaled")
    assert lines[1].startswith("conditions: 12 (nominal v20-base-1x first); the 11 others")
    header = lines.index(next(ln for ln in lines if ln.startswith("condition ")))
    rows = lines[header + 1: header + 13]
    ev = evaluate_robust({"x": 30, "f1": 0.01, "xp1_acc": 100}, "adm", "paper-robust")
    limits = load_scenario("paper-robust").limits.as_dict()
    assert [r.split()[0] for r in rows] == list(ev.names)
    stars = dict.fromkeys(TABLE3_VARIABLES, 0)
    for r in rows:
        name, _, _, *cells = r.split()
        for v, cell in zip(TABLE3_VARIABLES, cells, strict=False):
            ratio = ev.by_condition[name][v] / limits[v]
            assert float(cell.rstrip("*")) == pytest.approx(ratio, abs=5e-4), (name, v)
            if cell.endswith("*"):
                stars[v] += 1
                assert ev.worst_condition[v] == name
    assert all(n == 1 for n in stars.values()), stars
    assert lines[header + 13].startswith("worst ")
    assert lines[header + 14].startswith("worst case: comfort ")


def test_evaluate_json_nests_by_condition(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--scenario", "paper-robust", "--json"]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert "calibration:" in captured.err
    ev = evaluate_robust(scenario="paper-robust")
    assert data["nominal"] == "v20-base-1x" and list(data["conditions"]) == list(ev.names)
    for name, x90 in ev.by_condition.items():
        assert data["conditions"][name]["x90"] == dict(x90)
    c = data["conditions"]["v30-load-2x"]
    assert c["overrides"] == {"vehicle.m_p1": 175.0, "vehicle.m_p2": 175.0,
                              "road.speed": 30.0, "gd_n0_scale": 2.0}
    assert c["road"]["speed"] == 30.0
    assert data["worst"]["f1"]["condition"] == "v30-load-2x"
    assert data["worst"]["f1"]["x90"] == max(x["f1"] for x in ev.x90)
    assert data["objectives"]["comfort"] == {"value": pytest.approx(0.759, abs=5e-4),
                                             "condition": "v30-base-2x"}
    assert data["feasible"] is True
