"""One nominal gain on every operating condition, against independent computations."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import evaluate, make_design, prepare
from halfcar_tune.compute.independent_x90 import exact_delay_x90
from halfcar_tune.compute.robust import (
    evaluate_gain_robust,
    evaluate_robust,
    evaluate_robust_design,
    prepare_robust,
)
from halfcar_tune.errors import EvaluationError
from halfcar_tune.model.scenario import Weights, load_scenario
from halfcar_tune.study.problem.objectives import measure
from tests.helpers import paper_text_without_buildable, paper_without_buildable

PAPER = paper_text_without_buildable()  # the mechanics, without the buildability limits
CALIBRATED_GD = prepare("paper").scenario.road.gd_n0


def _robust_file(tmp_path: Path, conditions: str) -> Path:
    p = tmp_path / "r.toml"
    p.write_text(PAPER.replace('name = "paper"', 'name = "r"') + conditions)
    return p


def test_a_copy_of_the_nominal_gives_the_nominal_results(tmp_path: Path) -> None:
    """Two conditions, the second the nominal again: every x90 and objective equals the
    nominal scenario's to 1e-12 relative (the nominal design's fast modal covariance and the
    general one of a condition's plant agree to rounding)."""
    rp = prepare_robust(_robust_file(tmp_path, "[[conditions]]\nname = 'again'\n"))
    nominal = prepare(paper_without_buildable())
    assert rp.names == ("nominal", "again")
    assert rp.nominal.scenario.road == nominal.scenario.road  # calibrated alike
    for w in (Weights(), Weights(x=30.0, f1=0.01, xp1_acc=100.0)):
        ev = evaluate_robust_design(rp, make_design(rp.nominal, "adm", w))
        ref = evaluate(w, "adm", "paper")
        for x90 in ev.x90:
            assert dict(x90) == pytest.approx(ref, rel=1e-12, abs=0)
        m = measure(rp.nominal, "adm", w)
        m0 = measure(nominal, "adm", w)
        assert (m.comfort, m.handling, m.force) == pytest.approx(
            (m0.comfort, m0.handling, m0.force), rel=1e-12, abs=0)
        assert m.constraints == pytest.approx({f"{c}:{k}": v for c in rp.names
                                               for k, v in m0.constraints.items()},
                                              rel=1e-12, abs=1e-12)
        assert m.x90 == pytest.approx(m0.x90, rel=1e-12, abs=0)
        assert m.feasible == m0.feasible


def test_a_condition_equals_evaluate_on_the_equivalent_single_scenario(tmp_path: Path) -> None:
    """v30-base-2x changes only the road, so the nominal design is that scenario's own design
    too: its x90 equals ``evaluate`` on a scenario with the condition's speed and (literal)
    roughness to 1e-12 relative."""
    ev = evaluate_robust(scenario="paper-robust")
    single = tmp_path / "single.toml"
    single.write_text(f"[road]\nspeed = 30.0\ngd_n0 = {2 * CALIBRATED_GD!r}\n")
    ref = evaluate(None, "adm", load_scenario(single))
    got = ev.by_condition["v30-base-2x"]
    for v in VARIABLES:
        assert got[v] == pytest.approx(ref[v], rel=1e-12, abs=0), v


def test_roughness_scale_is_exactly_sqrt_2_and_calibration_is_inherited() -> None:
    """The loop is linear: twice Gd(n0) is sqrt(2) x every x90. Every condition without its
    own gd_n0 carries the nominal's calibrated roughness (the other speeds are not
    recalibrated: their passive body bounce is not 7.7418 mm)."""
    rp = prepare_robust("paper-robust")
    for p in rp.plants:
        scale = 2.0 if p.scenario.name.endswith("-2x") else 1.0
        assert p.scenario.road.gd_n0 == pytest.approx(scale * CALIBRATED_GD, rel=1e-15)
    ev = evaluate_robust(scenario="paper-robust")
    for base in ("v10-load", "v20-base", "v30-base"):
        a, b = ev.by_condition[f"{base}-1x"], ev.by_condition[f"{base}-2x"]
        for v in VARIABLES:
            assert b[v] == pytest.approx(math.sqrt(2) * a[v], rel=1e-10), (base, v)
    passive = evaluate_robust(method="passive", scenario="paper-robust").by_condition
    assert passive["v20-base-1x"]["x"] == pytest.approx(7.7418e-3, rel=1e-8)
    assert passive["v10-base-1x"]["x"] != pytest.approx(7.7418e-3, rel=1e-2)


def test_loaded_conditions_against_the_exact_delay() -> None:
    """A condition with other masses and speed (its own A, B and delay), the nominal gain:
    the Pade-10 covariance against the exact-delay covariance (no Pade), within the
    approximation's error on the default scenario (3.3e-4 but the forces, 2.3e-3)."""
    rp = prepare_robust("paper-robust")
    d = make_design(rp.nominal, "adm", Weights())
    ev = evaluate_robust_design(rp, d)
    for name in ("v10-load-2x", "v30-load-1x"):
        p = rp.plant(name)
        assert p.car.params.m_p1 == 175.0
        exact = exact_delay_x90(p.car, p.scenario.road, d.K)
        for i, v in enumerate(VARIABLES):
            tol = 2.3e-3 if v in ("f1", "f2") else 3.3e-4
            assert ev.by_condition[name][v] == pytest.approx(exact[i], rel=tol), (name, v)


def test_worst_condition_and_worst_case_objectives() -> None:
    rp = prepare_robust("paper-robust")
    m = measure(rp.nominal, "adm", Weights())
    assert set(m.conditions) == set(rp.names) and len(m.constraints) == 12 * 10
    assert m.comfort == max(c.comfort for c in m.conditions.values())
    assert m.handling == max(c.handling for c in m.conditions.values())
    assert m.force == max(c.force for c in m.conditions.values())
    for k in ("comfort", "handling", "force"):
        assert getattr(m.conditions[m.worst_condition[k]], k) == getattr(m, k)
    # Table 5 ADM: comfort worst at 30 m/s on the rough road, 0.759 of the limit
    assert m.worst_condition["comfort"] == "v30-base-2x"
    assert m.comfort == pytest.approx(0.759, abs=5e-4)
    for v in VARIABLES:
        assert m.x90[v] == max(c.x90[v] for c in m.conditions.values())
    attrs = m.condition_attrs()
    assert attrs["x90_conditions"]["v10-load-2x"]["xp1"] == m.conditions["v10-load-2x"].x90["xp1"]


def test_unstable_on_one_condition_names_it() -> None:
    """A loop stable on the nominal plant but not on one condition (here a condition whose
    plant matrix is shifted by +1 1/s, so the passive loop has eigenvalues in the right
    half-plane): the evaluation fails naming that condition."""
    rp = prepare_robust("paper-robust")
    n = rp.nominal.aug.n_plant
    K = np.zeros((2, n))
    assert np.max(np.linalg.eigvals(rp.nominal.car.A).real) < 0
    loaded = [i for i, nm in enumerate(rp.names) if "load" in nm]
    bad = replace(rp, plants=tuple(
        replace(p, aug=replace(p.aug, A=p.aug.A + np.diag(
            [1.0] * n + [0.0] * (p.aug.A.shape[0] - n)))) if i == loaded[0] else p
        for i, p in enumerate(rp.plants)))
    with pytest.raises(EvaluationError, match=rf"condition '{rp.names[loaded[0]]}': the "
                       r"closed loop is unstable"):
        evaluate_gain_robust(bad, K)


def test_a_robust_evaluation_costs_at_most_k_nominal_ones(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """One design and k covariances against one design and one covariance (the conditions
    prepared once). Counted, not timed (a ratio of timings depends on the machine's load):
    the Riccati solve and the closed-loop covariance are the cost of an evaluation."""
    import halfcar_tune.compute.design as design_module
    import halfcar_tune.compute.evaluate as evaluate_module

    rp = prepare_robust("paper-robust")
    nominal = rp.nominal
    plain = prepare("paper")
    w = Weights(x=3.0, f1=0.3)
    counts = {"design": 0, "covariance": 0}

    def counting(module: object, name: str, key: str) -> None:
        real = getattr(module, name)

        def spy(*args: object, **kwargs: object) -> object:
            counts[key] += 1
            return real(*args, **kwargs)

        monkeypatch.setattr(module, name, spy)

    counting(design_module, "_structured_design", "design")
    counting(evaluate_module, "_x90_of_variances", "covariance")  # once per covariance
    measure(plain, "adm", w)
    assert counts == {"design": 1, "covariance": 1}
    counts.update(design=0, covariance=0)
    measure(nominal, "adm", w)
    assert counts == {"design": 1, "covariance": len(rp)}
