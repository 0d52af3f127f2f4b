"""``halfcar-tune evaluate`` on a scenario with operating conditions."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from halfcar_tune.cli import main
from halfcar_tune.compute.robust import evaluate_robust
from halfcar_tune.model.scenario import TABLE3_VARIABLES, load_scenario
from tests.helpers import paper_text_without_buildable

WEIGHTS = "x=30,f1=0.01,xp1_acc=100"


def test_evaluate_prints_one_row_per_condition_with_the_worst_marked(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--scenario", "paper-robust", "--weights", WEIGHTS]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("calibration: road Gd(n0) rescaled")
    assert lines[1].startswith("conditions: 12 (the scenario itself, named 'v20-base-1x', "
                               "first); 11 of the 11 others set no road.gd_n0")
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


def test_run_on_conditions_prints_the_worst_case_note_and_the_yardstick(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:

    p = tmp_path / "two.toml"
    p.write_text(paper_text_without_buildable().replace('name = "paper"', 'name = "two"')
                 + "\n[[conditions]]\nname = 'fast'\nroad = { speed = 30.0 }\n")
    url = f"sqlite:///{tmp_path / 's.db'}"
    assert main(["run", "--scenario", str(p), "--trials", "22", "--no-refine", "--no-report",
                 "--quiet", "--storage", url, "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert ("conditions: 2 (the scenario itself, named 'nominal', first); 1 of the 1 others "
            "set no road.gd_n0") in out
    assert "(on two every objective and x90 / limit above is the worst case over its 2 " \
           "conditions" in out
    assert "robust yardstick: no per-condition LMI bound computed yet" in out
    assert "the ladder: LMI bound" not in out  # the nominal ladder does not apply
    header = (tmp_path / "out" / "trials.csv").read_text().splitlines()[0].split(",")
    assert header[-23:] == ["worst_comfort", "worst_handling", "worst_force",
                            *(f"{c}:x90_{v}" for c in ("nominal", "fast")
                              for v in TABLE3_VARIABLES)]


def test_bound_on_conditions_from_the_cache(capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Every condition's bound read from the cache (filled by hand: no SDP is solved). The
    entries carry no gain, so the check of a cached bound against its gain
    (tests/study/test_checked_cache.py) is switched off here."""
    import halfcar_tune.study.yardsticks.yardstick as ys
    from halfcar_tune.compute.robust import prepare_robust

    monkeypatch.setattr(ys, "bound_problem", lambda plant, b, best_design=float("nan"), **kw: "")

    rp = prepare_robust("paper-robust")
    saved = ys.CACHE.read_text() if ys.CACHE.exists() else None
    try:
        ys.CACHE.parent.mkdir(parents=True, exist_ok=True)
        from halfcar_tune.compute.lmi_result import BoundResult

        ys.CACHE.write_text(json.dumps({ys.fingerprint(p): BoundResult(
            scenario=p.scenario.name, status="optimal", feasible=True,
            comfort=0.01 * (i + 1), x90={}, achieved_comfort=0.01 * (i + 1), relax={}
        ).to_dict() for i, p in enumerate(rp.plants)}))
        assert main(["bound", "--scenario", "paper-robust"]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert lines[-1] == ("the worst-case comfort of any design over the 12 conditions is "
                             "at least 0.12 (the bound of v30-load-2x)")
        assert lines[-2].split()[:2] == ["v30-load-2x", "0.12"] and "<- largest" in lines[-2]
        assert main(["bound", "--scenario", "paper-robust", "--json"]) == 0
        data = json.loads(capsys.readouterr().out)
        assert data["largest"] == {"condition": "v30-load-2x", "comfort": 0.12}
        assert data["conditions"]["v20-base-1x"]["comfort"] == 0.01
        assert data["infeasible"] == []
    finally:
        if saved is None:
            ys.CACHE.unlink(missing_ok=True)
        else:
            ys.CACHE.write_text(saved)
