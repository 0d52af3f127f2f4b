"""The typed yardstick results and their cache: round trips, entries written before the typed
classes, and damaged entries (recomputed, never a crash)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.lmi_result import BOUND_TOLERANCE, BoundResult
from halfcar_tune.study.yardsticks import yardstick
from halfcar_tune.study.yardsticks.direct import DirectGain

OLD_BOUND_ENTRY = {
    "scenario": "paper", "status": "optimal", "feasible": True, "comfort": 0.032786014040802794,
    "x90": {"x": 0.0031, "theta": 0.0021, "xp1": 0.0052, "xp2": 0.0049, "xt1": 0.0019,
            "xt2": 0.0021, "xp1_acc": 0.0065572, "xp2_acc": 0.0065572, "f1": 500.0,
            "f2": 499.9},
    "achieved_comfort": 0.03278610, "tolerance": 1e-4, "relax": {},
}
"""A cache entry as ``bound_json`` wrote it before :class:`BoundResult` had ``to_dict``."""
OLD_INFEASIBLE_ENTRY = {
    "scenario": "paper-table2", "status": "infeasible (every cap would need x1.18)",
    "feasible": False, "comfort": None, "x90": {}, "achieved_comfort": None,
    "tolerance": 1e-4, "relax": {"xp1": None, "f1": 1036.679704123787},
}


def test_bound_entries_written_before_load_and_round_trip() -> None:
    b = BoundResult.from_dict(OLD_BOUND_ENTRY)
    assert b.feasible and b.comfort == 0.032786014040802794 and b.gain is None
    assert b.x90["f1"] == 500.0 and b.tolerance == BOUND_TOLERANCE
    assert b.to_dict() == OLD_BOUND_ENTRY
    inf = BoundResult.from_dict(OLD_INFEASIBLE_ENTRY)
    assert not inf.feasible and math.isnan(inf.comfort) and math.isnan(inf.relax["xp1"])
    assert inf.relax["f1"] == 1036.679704123787
    assert inf.to_dict() == OLD_INFEASIBLE_ENTRY
    json.dumps(inf.to_dict(), allow_nan=False)  # plain JSON: NaN is written as null


def test_the_gain_does_not_enter_equality_or_the_cache() -> None:
    b = BoundResult.from_dict(OLD_BOUND_ENTRY)
    with_gain = BoundResult(**{**vars(b), "gain": np.ones((2, 23))})
    assert with_gain == b
    assert "gain" not in with_gain.to_dict()


@pytest.mark.parametrize("damage", [
    "not a dict", None, {}, {**OLD_BOUND_ENTRY, "comfort": "small"},
    {k: v for k, v in OLD_BOUND_ENTRY.items() if k != "x90"},
    {**OLD_BOUND_ENTRY, "feasible": "yes"}, {**OLD_BOUND_ENTRY, "x90": [1, 2]},
    {**OLD_BOUND_ENTRY, "comfort": None},
])
def test_a_damaged_bound_entry_is_recomputed(plant, tmp_path: Path, monkeypatch, damage) -> None:
    cache = tmp_path / "bound.json"
    cache.write_text(json.dumps({yardstick.fingerprint(plant): damage}))
    assert yardstick.cached_bound(plant, cache) is None
    from halfcar_tune.compute import lmi

    fresh = BoundResult.from_dict({**OLD_BOUND_ENTRY, "comfort": 0.0328})
    monkeypatch.setattr(lmi, "comfort_bound", lambda p: fresh)
    assert yardstick.bound_result(plant, path=cache) == fresh
    assert yardstick.cached_bound(plant, cache) == fresh  # and the entry was overwritten
    assert yardstick.bound_json(plant, path=cache) == fresh.to_dict()


def test_a_cache_that_is_not_json_is_recomputed(plant, tmp_path: Path, monkeypatch) -> None:
    cache = tmp_path / "bound.json"
    cache.write_text("{not json")
    from halfcar_tune.compute import lmi

    fresh = BoundResult.from_dict(OLD_BOUND_ENTRY)
    monkeypatch.setattr(lmi, "comfort_bound", lambda p: fresh)
    assert yardstick.bound_result(plant, path=cache) == fresh


DIRECT = DirectGain(scenario="paper", status="feasible", comfort=0.0345,
                    x90={"x": 0.003, "f1": 480.5}, gain=[[1.5, -2.0], [0.25, 3e4]],
                    spectral_abscissa=-0.1, evaluations=1234, starts=3)


def test_direct_gain_round_trips_and_old_nan_entries_load() -> None:
    assert DirectGain.from_dict(json.loads(json.dumps(DIRECT.to_dict()))) == DIRECT
    none = DirectGain("paper", "infeasible", math.nan, {}, [], math.nan, 7, 2)
    data = none.to_dict()
    assert data["comfort"] is None and data["spectral_abscissa"] is None
    json.dumps(data, allow_nan=False)
    back = DirectGain.from_dict(data)
    assert math.isnan(back.comfort) and back.gain == [] and back.evaluations == 7
    # written before to_dict mapped NaN to null: json's NaN
    old = json.loads(json.dumps({**data, "comfort": math.nan, "spectral_abscissa": math.nan}))
    assert math.isnan(DirectGain.from_dict(old).comfort)


@pytest.mark.parametrize("damage", [
    [1, 2], {k: v for k, v in DIRECT.to_dict().items() if k != "gain"},
    {**DIRECT.to_dict(), "gain": "K"}, {**DIRECT.to_dict(), "evaluations": 1.5},
    {**DIRECT.to_dict(), "x90": {"x": "big"}},
])
def test_a_damaged_direct_entry_reads_as_missing(plant, tmp_path: Path, damage) -> None:
    cache = tmp_path / "c.json"
    key = yardstick._direct_key(plant, "adm", "raw")
    cache.write_text(json.dumps({key: damage}))
    assert yardstick.cached_direct(plant, path=cache) is None
    cache.write_text(json.dumps({key: DIRECT.to_dict()}))
    assert yardstick.cached_direct(plant, path=cache) == DIRECT
