"""The robust direct-gain optimum read back from the cache is checked before it is printed
(issue 17, item 2 for the robust ladder): its gain is re-evaluated on every condition, stable
with the margin, every limit met, its worst-case comfort reproduced to 1e-6 and not below the
largest per-condition bound; a failing entry is recomputed and the output says so."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from halfcar_tune.compute.evaluate import Plant, make_design, prepare
from halfcar_tune.compute.robust import prepare_robust
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.yardsticks import direct as direct_mod
from halfcar_tune.study.yardsticks import yardstick
from halfcar_tune.study.yardsticks.direct import DirectGain, measure_gain_robust


@pytest.fixture(scope="module")
def robust_plant() -> Plant:
    return prepare("paper-robust")


def _robust_entry(plant: Plant) -> DirectGain:
    """Table 5 ADM's gain measured on every condition (it is feasible on all twelve)."""
    K = make_design(plant, "adm").K
    m = measure_gain_robust(prepare_robust(plant), K)
    assert m is not None and m.feasible
    return DirectGain("paper-robust", "feasible", m.comfort, m.x90, K.tolist(),
                      m.spectral_abscissa, 1, 1)


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every cache read and write goes to a file of the test's own."""
    path = tmp_path / "c.json"
    path.write_text("{}")
    read, write = yardstick._read_cache, yardstick._write_cache
    monkeypatch.setattr(yardstick, "_read_cache", lambda p=None: read(path))
    monkeypatch.setattr(yardstick, "_write_cache", lambda k, v, p=None: write(k, v, path))
    return path


def _trials(comfort: float) -> pd.DataFrame:
    """One feasible trial of the given worst-case comfort, with Table 5's weights."""
    w = Weights()
    return pd.DataFrame([{"number": 7, "state": "COMPLETE", "feasible": True,
                          "comfort": comfort,
                          **{f"w_{n}": getattr(w, n) for n in TABLE3_VARIABLES}}])


def _all_bounds(plant: Plant, comfort: float) -> yardstick.RobustBound:
    names = prepare_robust(plant).names
    return yardstick.RobustBound(tuple(yardstick.ConditionBound(n, "optimal", True, comfort,
                                                                {}) for n in names))


@pytest.mark.parametrize("edit", [
    {"comfort": 0.001, "gain": (1e6 * np.ones((2, 12))).tolist()},  # the edit
    {"comfort": 0.5},  # a comfort its gain does not reach
])
def test_an_edited_robust_direct_entry_is_recomputed_and_said(
        robust_plant: Plant, cache: Path, monkeypatch: pytest.MonkeyPatch, edit) -> None:
    from halfcar_tune.study.engine import runner

    good = _robust_entry(robust_plant)
    key = yardstick._robust_direct_key(robust_plant, "adm", "raw")
    cache.write_text(json.dumps({key: {**good.to_dict(), **edit}}))
    solves: list[int] = []

    def solve(*a: object, **k: object) -> DirectGain:
        solves.append(1)
        return good

    monkeypatch.setattr(direct_mod, "direct_gain_robust", solve)
    monkeypatch.setattr(yardstick, "cached_robust_bound",
                        lambda p, path=None: _all_bounds(robust_plant, 0.5 * good.comfort))
    trials = _trials(1.2 * good.comfort)
    lines = runner.robust_yardstick_lines(robust_plant, trials[trials["feasible"]], trials)
    text = "\n".join(lines)
    assert "0.001 (" not in text and "direct-gain optimum on every condition 0.5 " not in text
    assert solves == [1]
    assert any(ln.startswith("the cached robust direct-gain optimum (") and "failed its check"
               in ln and ln.endswith(f"recomputed: {good.comfort:.5g}") for ln in lines), text
    assert f"direct-gain optimum on every condition {good.comfort:.5g} (2.000 x)" in text
    assert DirectGain.from_dict(json.loads(cache.read_text())[key]) == good


def test_a_robust_entry_below_the_largest_bound_fails_and_a_good_one_is_checked(
        robust_plant: Plant, cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from halfcar_tune.study.engine import runner

    good = _robust_entry(robust_plant)
    key = yardstick._robust_direct_key(robust_plant, "adm", "raw")
    cache.write_text(json.dumps({key: good.to_dict()}))
    monkeypatch.setattr(direct_mod, "direct_gain_robust", lambda *a, **k: good)
    trials = _trials(1.2 * good.comfort)
    feas = trials[trials["feasible"]]
    # a bound above the entry: the entry (or the bound) is wrong, and it is said
    monkeypatch.setattr(yardstick, "cached_robust_bound",
                        lambda p, path=None: _all_bounds(robust_plant, 1.1 * good.comfort))
    text = "\n".join(runner.robust_yardstick_lines(robust_plant, feas, trials))
    assert "below the largest per-condition LMI bound" in text
    # a consistent entry: used, and said to be from the cache and checked
    monkeypatch.setattr(yardstick, "cached_robust_bound",
                        lambda p, path=None: _all_bounds(robust_plant, 0.5 * good.comfort))
    lines = runner.robust_yardstick_lines(robust_plant, feas, trials)
    assert any(ln.startswith("robust direct-gain optimum from the cache (computed 20")
               and "checked" in ln for ln in lines), lines
    assert math.isclose(good.comfort / (0.5 * good.comfort), 2.0)
    assert f"direct-gain optimum on every condition {good.comfort:.5g} (2.000 x)" in "\n".join(
        lines)
