"""The robust yardstick: per-condition LMI bounds, cached one by one; the largest bounds the
worst-case comfort of every design from below."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.robust import prepare_robust
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.engine.runner import robust_yardstick_lines
from halfcar_tune.study.problem.objectives import measure
from halfcar_tune.study.yardsticks.yardstick import cached_robust_bound, fingerprint, robust_bound
from tests.helpers import paper_text_without_buildable, restored_bound_cache

PAPER = paper_text_without_buildable()  # the mechanics, without the buildability limits


def _entry(comfort: float | None, feasible: bool = True) -> dict[str, object]:
    """A cache entry as the bound writes it (BoundResult.to_dict), filled by hand."""
    from halfcar_tune.compute.lmi_result import BoundResult

    value = float("nan") if comfort is None else comfort
    return BoundResult(scenario="paper-robust", status="optimal" if feasible else "infeasible",
                       feasible=feasible, comfort=value, x90={}, achieved_comfort=value,
                       relax={} if feasible else {"xp1_acc": 0.3}).to_dict()


@pytest.fixture
def cache(monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The session's bound cache (a temporary file, see conftest), restored afterwards. The
    entries these tests fill by hand carry no gain, so the check of each cached bound against
    its gain (tests/study/test_checked_cache.py) is switched off here."""
    import halfcar_tune.study.yardsticks.yardstick as ys

    monkeypatch.setattr(ys, "bound_problem", lambda plant, b, best_design=float("nan"): "")
    with restored_bound_cache() as path:
        yield path


def test_cached_bounds_largest_and_missing(cache: Path) -> None:
    """Bounds are read per condition from the cache (by each condition plant's own
    fingerprint); the largest computed one is the yardstick, with its count."""
    plant = prepare("paper-robust")
    rp = prepare_robust(plant)
    assert len({fingerprint(p) for p in rp.plants}) == 12
    assert fingerprint(rp.nominal) == fingerprint(prepare("paper"))  # shares paper's bound
    values = {"v20-base-1x": 0.0328, "v30-base-2x": 0.061, "v10-load-1x": 0.012}
    cache.write_text(json.dumps({fingerprint(rp.plant(n)): _entry(v) for n, v in values.items()}))
    rb = cached_robust_bound(plant, cache)
    assert rb.computed == 3 and rb.infeasible == ()
    assert rb.largest is not None
    assert (rb.largest.condition, rb.largest.comfort) == ("v30-base-2x", 0.061)
    assert [b.status for b in rb.bounds].count("not computed") == 9
    trials = pd.DataFrame({"comfort": [0.07625, 0.2], "feasible": [True, True],
                           **{f"w_{n}": [1.0, 1.0] for n in TABLE3_VARIABLES}})
    # a partial set is no yardstick (issue 17 item 15): no ratio, no ladder
    line, = robust_yardstick_lines(plant, trials)
    assert line == ("yardstick incomplete: 3 of 12 bounds computed; run `halfcar-tune bound "
                    "--scenario paper-robust` to finish")
    # with every condition cached, the ratio
    full = {fingerprint(p): _entry(0.01) for p in rp.plants}
    full.update({fingerprint(rp.plant(n)): _entry(v) for n, v in values.items()})
    cache.write_text(json.dumps(full))
    line, hint = robust_yardstick_lines(plant, trials)
    assert hint.startswith("(for the middle rung: halfcar-tune direct --from-study")
    assert line.startswith("best worst-case comfort 0.07625 is 1.250 x the largest "
                           "per-condition LMI bound 0.061 (v30-base-2x; 12 of 12 conditions")
    cache.write_text(json.dumps({fingerprint(rp.plant("v30-load-2x")): _entry(None, False)}))
    line, = robust_yardstick_lines(plant, trials)
    assert line.startswith("LMI bound: on condition v30-load-2x no linear state feedback meets "
                           "every limit (relaxing one of xp1_acc alone")


@pytest.mark.slow
def test_per_condition_bounds_are_lower_bounds_of_the_worst_case(tmp_path: Path) -> None:
    """Two conditions, the nominal and 30 m/s on twice the roughness: each bound is computed
    on its own plant (the rough fast one is larger) and lies below that condition's comfort
    of designs feasible on both; the largest bounds their worst case."""
    p = tmp_path / "two.toml"
    p.write_text(PAPER + "\n[[conditions]]\nname = 'fast-rough'\nroad = { speed = 30.0 }\n"
                 "gd_n0_scale = 2.0\n")
    plant = prepare(p)
    cache = tmp_path / "b.json"
    rb = robust_bound(plant, path=cache)
    assert rb.computed == 2 and rb.largest is not None
    nominal, fast = rb.bounds
    assert nominal.comfort == pytest.approx(0.032786, rel=1e-3)  # the README's paper bound
    assert fast.comfort > nominal.comfort and rb.largest.condition == "fast-rough"
    assert cached_robust_bound(plant, cache) == rb
    for w in (Weights(), Weights(x=4.74, xp1=45.7, xp2=17.3, xp1_acc=13.4, xp2_acc=3.77,
                                 f1=1.53, f2=0.0204)):
        m = measure(plant, "adm", w)
        assert m.feasible
        assert m.conditions["fast-rough"].comfort >= fast.comfort
        assert m.conditions["nominal"].comfort >= nominal.comfort
        assert m.comfort >= rb.largest.comfort


def test_no_feasible_design_names_the_nearest_miss(cache: Path) -> None:
    """Every condition's bound feasible, no trial feasible on all: the line names the trial
    nearest to feasible and the condition and limit it exceeds."""
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    plant = prepare("paper-robust")
    rp = prepare_robust(plant)
    cache.write_text(json.dumps({fingerprint(p): _entry(0.05) for p in rp.plants}))
    lim = plant.scenario.limits.as_dict()
    rows = []
    for number, (cond, var, ratio) in enumerate((("v30-base-2x", "f1", 1.5),
                                                 ("v10-load-2x", "xp1", 1.04))):
        row = {f"{c}:x90_{v}": 0.5 * lim[v] for c in rp.names for v in TABLE3_VARIABLES}
        row[f"{cond}:x90_{var}"] = ratio * lim[var]
        rows.append({"number": number, "state": "COMPLETE", "comfort": 0.3,
                     "feasible": False, **row})
    trials = pd.DataFrame(rows)
    line, = robust_yardstick_lines(plant, trials[trials["feasible"]], trials)
    assert line.endswith("no design found is feasible on every condition; the nearest "
                         "design, trial 1, exceeds v10-load-2x:xp1 by 4 %")


@pytest.mark.slow
def test_direct_gain_on_every_condition(tmp_path: Path) -> None:
    """One 2 x 12 gain optimised on two conditions at once: feasible on both with the
    stability margin on both, no worse than its start, and measured like any robust gain."""
    from halfcar_tune.compute.evaluate import make_design
    from halfcar_tune.compute.robust import evaluate_gain_robust
    from halfcar_tune.study.problem.objectives import robust_measures
    from halfcar_tune.study.yardsticks.direct import (
        STABILITY_MARGIN,
        direct_gain_robust,
        measure_gain_robust,
    )

    p = tmp_path / "two.toml"
    p.write_text(PAPER + "\n[[conditions]]\nname = 'fast-loaded'\nroad = { speed = 30.0 }\n"
                 "vehicle = { m_p1 = 175.0, m_p2 = 175.0 }\n")
    plant = prepare(p)
    rp = prepare_robust(plant)
    K = make_design(plant, "adm", Weights()).K
    m = measure_gain_robust(rp, K)
    ref = robust_measures(rp, evaluate_gain_robust(rp, K))
    assert m is not None and m.comfort == ref.comfort
    assert set(m.constraints) == {*ref.constraints, "stability"}
    r = direct_gain_robust(plant, [Weights()])
    assert r.status == "feasible" and r.comfort < ref.comfort
    best = measure_gain_robust(rp, np.array(r.gain))
    assert best is not None and best.feasible and best.comfort == pytest.approx(r.comfort)
    assert best.spectral_abscissa <= -STABILITY_MARGIN


def test_a_damaged_robust_direct_entry_is_recomputed_not_a_crash(cache: Path) -> None:
    """A robust direct-gain cache entry that does not read as a DirectGain (a missing key, a
    wrong type) is treated as absent, as the nominal one is."""
    import halfcar_tune.study.yardsticks.yardstick as ys

    plant = prepare("paper-robust")
    for bad in ({"scenario": "paper-robust"}, {**_entry(0.05), "status": 3}):
        cache.write_text(json.dumps({ys._robust_direct_key(plant, "adm", "raw"): bad}))
        assert ys.cached_direct_robust(plant, path=cache) is None


def test_the_robust_direct_gain_moves_from_table5() -> None:
    """On paper-robust, one start from Table 5 (worst-case comfort 0.759, every limit met
    with room): the direct-gain solve reaches well below it. SLSQP walks along the limits
    from just outside them; before the restoration point was measured with forward
    differences too, its best feasible point stayed at the start (0.75899)."""
    from halfcar_tune.compute.evaluate import make_design
    from halfcar_tune.study.yardsticks.direct import (
        STABILITY_MARGIN,
        direct_gain_robust,
        measure_gain_robust,
    )

    plant = prepare("paper-robust")
    rp = prepare_robust(plant)
    start = measure_gain_robust(rp, make_design(plant, "adm", plant.scenario.weights).K)
    assert start is not None and start.feasible
    r = direct_gain_robust(plant, [plant.scenario.weights])
    assert r.status == "feasible" and r.comfort < 0.5 * start.comfort
    best = measure_gain_robust(rp, np.array(r.gain))
    assert best is not None and best.feasible and best.comfort == pytest.approx(r.comfort)
    assert best.spectral_abscissa <= -STABILITY_MARGIN


def test_a_partial_yardstick_is_never_printed_as_the_result(cache: Path) -> None:
    """Issue 17 item 15: with 6 of 12 bounds cached (as when the wait was capped under load),
    no ratio or ladder is built from the partial set; the line says how to finish."""
    plant = prepare("paper-robust")
    rp = prepare_robust(plant)
    cache.write_text(json.dumps({fingerprint(p): _entry(0.05) for p in rp.plants[:6]}))
    trials = pd.DataFrame([{"number": 0, "state": "COMPLETE", "comfort": 0.06,
                            "feasible": True}])
    lines = robust_yardstick_lines(plant, trials, trials)
    assert lines == ["yardstick incomplete: 6 of 12 bounds computed; run `halfcar-tune bound "
                     "--scenario paper-robust` to finish"]
