"""The buildability limits: scenario blocks, the search's constraints and their gradients."""

from __future__ import annotations

import math

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.errors import ScenarioError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights, load_scenario
from halfcar_tune.study.problem import objectives as o
from halfcar_tune.study.problem.robustness_terms import is_robust_constraint


def _scenario(tmp_path, text: str):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_scenario(p)


def test_the_bundled_default_sets_every_limit() -> None:
    b = load_scenario("paper").buildable
    assert b.min_damping == 0.05 and b.saturation_probability == 0.01
    assert b.step_height == 0.05 and b.noise_force == 100.0
    assert dict(b.response_limits) == {"travel1": 0.04, "travel2": 0.04, "tyre1": 0.01886,
                                       "tyre2": 0.01578}


def test_blocks_are_checked_and_named(tmp_path) -> None:
    s = _scenario(tmp_path, "[limits]\ntravel1 = 0.03\n[buildable]\nmin_damping = 0.1\n")
    assert s.buildable.travel1 == 0.03 and s.buildable.min_damping == 0.1
    assert s.limits.f1 == 500.0  # the Table 3 limits are untouched
    with pytest.raises(ScenarioError, match=r"unknown key buildable\.damping"):
        _scenario(tmp_path, "[buildable]\ndamping = 0.1\n")
    with pytest.raises(ScenarioError, match=r"buildable\.min_damping must be below 1"):
        _scenario(tmp_path, "[buildable]\nmin_damping = 1.5\n")
    with pytest.raises(ScenarioError, match=r"limits\.tyre2 must be positive"):
        _scenario(tmp_path, "[limits]\ntyre2 = -0.01\n")


def test_table5_constraints_have_the_closed_form_values() -> None:
    plant = prepare("paper")
    m = o.measure(plant, "adm", Weights())
    x90 = m.x90
    cap = o.saturation_x90(500.0, 0.01)
    assert cap == pytest.approx(1.6448536 * 500 / 2.5758293, rel=1e-6)  # 319.3 N
    assert m.constraints["saturation:f1"] == pytest.approx(x90["f1"] / cap - 1, rel=1e-12)
    assert m.constraints["travel2"] == pytest.approx(x90["travel2"] / 0.04 - 1, rel=1e-12)
    # the steady force after the 5 cm step, 512.8 N, is above 0.9 x 500 N: Table 5 fails it
    assert m.constraints["step_force:f1"] == pytest.approx((512.81 / 450) ** 2 - 1, abs=1e-4)
    assert not m.feasible
    assert m.constraints["damping"] == pytest.approx(1 - 0.13582 / 0.05, abs=1e-4)


def test_without_the_blocks_only_table3_remains() -> None:
    plant = prepare("paper-table2")
    assert list(o.measure(plant, "adm", Weights()).constraints) == list(TABLE3_VARIABLES)


@pytest.mark.parametrize("seed", [3, 4])
def test_exact_gradients_of_every_constraint(seed: int) -> None:
    """The refinement's Jacobian rows of the new constraints against central differences
    along the log10 weights (relative 1e-4 plus the differences' rounding)."""
    plant = prepare("paper")
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.5, 1.5, 10)

    def w(v):
        return Weights(**dict(zip(TABLE3_VARIABLES, 10.0**v, strict=True)))

    s = o.measure_sensitivity(plant, "adm", w(x))
    assert list(s.constraints) == list(o.measure(plant, "adm", w(x)).constraints)
    # the [robustness] rows are forward differences or screened (test_sensitivity)
    exact = [i for i, k in enumerate(s.constraints) if not is_robust_constraint(k)]
    names = [list(s.constraints)[i] for i in exact]
    h = 1e-6
    for i in range(10):
        e = np.zeros(10)
        e[i] = h
        cp = o.measure(plant, "adm", w(x + e)).constraints
        cm = o.measure(plant, "adm", w(x - e)).constraints
        fd = np.array([(cp[k] - cm[k]) / (2 * h) for k in names])
        assert np.all(np.abs(fd - s.constraints_jacobian[exact, i])
                      <= 1e-4 * np.abs(fd) + 1e-6), (i, names)
    assert all(math.isfinite(v) for v in s.constraints.values())


def test_every_condition_carries_the_gains_own_limits(tmp_path) -> None:
    """On a robust copy of paper the gain's limits hold per condition, each equal to the
    nominal's (the same plant), and the sensitivity names them alike."""
    from halfcar_tune.model.scenario import load_scenario as load

    text = (load("paper").source and open(load("paper").source).read())
    p = tmp_path / "r.toml"
    p.write_text(text.replace('name = "paper"', 'name = "r"')
                 + "\n[[conditions]]\nname = 'again'\n")
    rp, nominal = prepare(p), prepare("paper")
    m, m0 = o.measure(rp, "adm", Weights()), o.measure(nominal, "adm", Weights())
    for name in ("damping", "step_force:f1", "noise_force:f2", "saturation:f1", "tyre2"):
        for c in ("nominal", "again"):
            assert m.constraints[f"{c}:{name}"] == pytest.approx(m0.constraints[name],
                                                                 rel=1e-9, abs=1e-12)
    s = o.measure_sensitivity(rp, "adm", Weights())
    assert list(s.constraints) == list(m.constraints)
