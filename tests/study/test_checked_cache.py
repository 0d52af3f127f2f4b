"""Every cached yardstick number is checked before it is printed (issue 17, item 2): a cached
gain is re-evaluated and must reproduce its figures, the ladder's order is checked against
the study's designs, and an entry that fails is recomputed, saying so."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute import lmi_result
from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import Plant, covariance_x90, make_design
from halfcar_tune.model.scenario import Weights
from halfcar_tune.output.ladder import ladder_lines
from halfcar_tune.study.yardsticks import direct as direct_mod
from halfcar_tune.study.yardsticks import yardstick
from halfcar_tune.study.yardsticks.direct import DirectGain, measure_gain


def _design_as_bound(plant: Plant, weights: Weights | None = None) -> lmi_result.BoundResult:
    """A self-consistent bound entry whose gain is a weight design's (``u = -K x``, nothing
    on the road states): cheap, and it passes every check that does not need a study (the
    Table 3 bound's: its limits alone)."""
    K = make_design(plant, "adm", weights or Weights()).K
    n_in = plant.aug.blocks["inputs"].stop - plant.aug.blocks["inputs"].start
    Kz = np.hstack([-K, np.zeros((2, n_in))])
    x90 = dict(zip(VARIABLES, map(float, covariance_x90(plant.aug, K)), strict=True))
    lim = plant.scenario.limits.as_dict()
    assert all(x90[k] <= v for k, v in lim.items())
    comfort = max(x90["xp1_acc"] / lim["xp1_acc"], x90["xp2_acc"] / lim["xp2_acc"])
    return lmi_result.BoundResult(
        scenario="paper", status="optimal", feasible=True, comfort=comfort,
        x90={k: x90[k] for k in lim}, achieved_comfort=comfort, relax={}, augmented_gain=Kz)


FEASIBLE = Weights(x=0.001, theta=1.1021304355298653, xp1=110.78327422426818,
                   xp2=21.50327379297848, xt1=0.002605410049749997, xt2=0.001,
                   xp1_acc=136.07298527155586, xp2_acc=44.143505380240946,
                   f1=63.9211120686228, f2=43.778562303434946)
"""Weights whose ADM design meets every limit of paper (a run's best weight design)."""


def _direct_entry(plant: Plant) -> DirectGain:
    K = make_design(plant, "adm", FEASIBLE).K
    m = measure_gain(plant, K)
    assert m is not None and m.feasible  # the direct rung holds every limit of the search
    return DirectGain("paper", "feasible", m.comfort, m.x90, K.tolist(), m.spectral_abscissa,
                      1, 1)


def _write(path: Path, key: str, entry: dict[str, object]) -> None:
    path.write_text(json.dumps({key: entry}))


@pytest.fixture
def fresh_bound(plant: Plant, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The LMI solve replaced by a known result (the Table 5 design as a bound); the list
    counts the solves."""
    from halfcar_tune.compute import lmi

    calls: list[int] = []
    fresh = _design_as_bound(plant)

    def solve(p: Plant) -> lmi_result.BoundResult:
        calls.append(1)
        return fresh

    monkeypatch.setattr(lmi, "comfort_bound", solve)
    return calls


def test_a_consistent_bound_entry_is_used_and_says_it_is_from_the_cache(
        plant: Plant, tmp_path: Path, fresh_bound: list[int]) -> None:
    cache = tmp_path / "c.json"
    b = _design_as_bound(plant)
    yardstick._write_cache(yardstick.fingerprint(plant), b.to_dict(), cache)
    c = yardstick.checked_bound(plant, path=cache)
    assert c.result == b and fresh_bound == []
    (note,) = c.notes
    assert note.startswith("LMI bound from the cache (computed 20")
    # issue 26 item 5: this entry is the Table 5 design planted as a bound; re-evaluating its
    # gain shows it is reached, not that it is a bound, so it is not called checked
    assert "checked:" not in note
    assert note.endswith("so that comfort is reachable; that none lower is (that it is a "
                         "bound) rests on the SDP solve that wrote it and is not re-checked "
                         "here (halfcar-tune bound --no-cache solves it again)")


def test_a_bound_solved_by_this_run_is_not_said_to_be_from_the_cache(
        plant: Plant, tmp_path: Path, fresh_bound: list[int]) -> None:
    """Issue 26 item 6: a fresh run said "from the cache" of the bound its own second
    process had computed a minute earlier."""
    cache = tmp_path / "c.json"
    b = _design_as_bound(plant)
    yardstick._write_cache(yardstick.fingerprint(plant), b.to_dict(), cache)
    (note,) = yardstick.checked_bound(plant, path=cache, solved_by_this_run=True).notes
    assert note.startswith("LMI bound solved by this run (in a second process during its "
                           "search, written 20")
    assert "from the cache" not in note


@pytest.mark.parametrize("edit", [
    {"comfort": 0.5, "achieved_comfort": 0.5},  # the edited bound
    {"comfort": 0.01},  # below its own gain's comfort
    {"augmented_gain": None},  # an entry written before the gain was kept
    {"augmented_gain": (1e6 * np.ones((2, 23))).tolist()},  # an unstable gain
])
def test_an_edited_bound_is_recomputed(plant: Plant, tmp_path: Path,
                                        fresh_bound: list[int], edit) -> None:
    cache = tmp_path / "c.json"
    entry = {**_design_as_bound(plant).to_dict(), **edit}
    if entry["augmented_gain"] is None:
        del entry["augmented_gain"]
    key = yardstick.fingerprint(plant)
    _write(cache, key, entry)
    r = yardstick.bound_result(plant, path=cache)  # what `bound` prints
    good = _design_as_bound(plant)
    assert r.comfort == pytest.approx(good.comfort, rel=1e-12) and fresh_bound == [1]
    assert json.loads(cache.read_text())[key]["comfort"] == pytest.approx(good.comfort,
                                                                          rel=1e-12)
    _write(cache, key, entry)
    c = yardstick.checked_bound(plant, path=cache)
    assert c.notes[0].startswith("the cached LMI bound (") and "failed its check" in c.notes[0]
    assert c.notes[0].endswith(f"recomputed: {good.comfort:.5g}")


def test_a_bound_above_or_infeasible_beside_feasible_designs_is_recomputed(
        plant: Plant, tmp_path: Path, fresh_bound: list[int]) -> None:
    cache = tmp_path / "c.json"
    key = yardstick.fingerprint(plant)
    b = _design_as_bound(plant)
    _write(cache, key, b.to_dict())
    c = yardstick.checked_bound(plant, best_design=0.9 * b.comfort, path=cache)
    assert "above the study's best feasible design" in c.notes[0]
    # the recomputed one (here the same figure) still contradicts the study: said too
    assert c.notes[1].startswith("the recomputed LMI bound contradicts the study too")
    infeasible = {**b.to_dict(), "feasible": False, "comfort": None, "status": "infeasible"}
    _write(cache, key, infeasible)
    c = yardstick.checked_bound(plant, best_design=1.1 * b.comfort, path=cache)
    assert c.result == b and len(c.notes) == 1 and fresh_bound == [1, 1]
    assert "says no linear feedback meets the limits, but the study has feasible" in c.notes[0]


def test_an_edited_direct_entry_is_replaced(plant: Plant, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The issue's edit: comfort 0.001 with a gain of 1e6 entries; `direct` replaced it never."""
    cache = tmp_path / "c.json"
    key = yardstick._direct_key(plant, "adm", "raw")
    good = _direct_entry(plant)
    forged = {**good.to_dict(), "comfort": 0.001, "gain": (1e6 * np.ones((2, 12))).tolist()}
    _write(cache, key, forged)
    monkeypatch.setattr(direct_mod, "direct_gain", lambda *a, **k: good)
    assert yardstick.direct_certificate(plant, [Weights()], path=cache) == good
    assert DirectGain.from_dict(json.loads(cache.read_text())[key]) == good
    _write(cache, key, forged)
    c = yardstick.checked_direct(plant, [], solve="if-failed", path=cache)
    assert c.result == good and not c.from_cache
    assert "failed its check: its gain, re-evaluated, does not stabilise the car" in c.notes[0]
    # a comfort the gain does not reach, or one below the bound, fails too
    _write(cache, key, {**good.to_dict(), "comfort": 0.9 * good.comfort})
    c = yardstick.checked_direct(plant, [], solve="if-failed", path=cache)
    assert "reaches comfort" in c.notes[0] and c.result == good
    _write(cache, key, good.to_dict())
    c = yardstick.checked_direct(plant, [], solve="if-failed", bound=1.1 * good.comfort,
                                 path=cache)
    assert "below the LMI bound" in c.notes[0]


def test_a_better_study_design_gets_its_chance(plant: Plant, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """The cached optimum (from Table 5 alone) is worse than the study's best design: the
    direct solve is re-run from the study's designs."""
    cache = tmp_path / "c.json"
    key = yardstick._direct_key(plant, "adm", "raw")
    cached = _direct_entry(plant)
    _write(cache, key, cached.to_dict())
    better = DirectGain(**{**vars(cached), "comfort": 0.8 * cached.comfort, "starts": 2})
    seen: list[list[Weights]] = []

    def solve(p, starts, **kw):
        seen.append(list(starts))
        return better

    monkeypatch.setattr(direct_mod, "direct_gain", solve)
    study_best = Weights(x=2.0)
    c = yardstick.checked_direct(plant, [study_best], solve="if-failed",
                                 best_design=0.9 * cached.comfort, path=cache)
    assert seen == [[plant.scenario.weights, study_best]]
    assert c.result == better and not c.from_cache
    assert "beats the cached direct-gain optimum" in c.notes[0]
    # not beaten: the cache's entry, checked, and no solve
    _write(cache, key, cached.to_dict())
    c = yardstick.checked_direct(plant, [study_best], solve="if-failed",
                                 best_design=1.5 * cached.comfort, path=cache)
    assert len(seen) == 1 and c.from_cache
    assert "from the cache (computed at an unknown time)" in c.notes[0]


def test_direct_command_says_when_it_answers_from_the_cache(
        plant: Plant, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from halfcar_tune.cli import main

    cache = tmp_path / "c.json"
    monkeypatch.setattr(yardstick, "CACHE", cache)
    monkeypatch.setattr(yardstick.checked_direct, "__kwdefaults__",
                        {**yardstick.checked_direct.__kwdefaults__, "path": cache})
    good = _direct_entry(plant)
    yardstick._write_cache(yardstick._direct_key(plant, "adm", "raw"), good.to_dict(),
                           cache)
    worse = DirectGain(**{**vars(good), "comfort": 2 * good.comfort})
    monkeypatch.setattr(direct_mod, "direct_gain", lambda *a, **k: worse)
    assert main(["direct"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("direct-gain optimum from the cache (computed 20")
    assert f"reached {worse.comfort:.5g}; the cache's is kept" in out
    assert "found (the cache's entry) reaches comfort" in out


def test_the_ladder_never_prints_a_false_order() -> None:
    d = DirectGain("paper", "feasible", 0.046458, {}, [], -0.1, 1, 1)
    (_, ladder) = ladder_lines(0.033943, 0.032786, d)
    assert "direct-gain optimum 0.046458 (1.417 x;" in ladder
    assert "> (out of order!) best design of the search 0.033943" in ladder
    assert "<= direct-gain" in ladder
    assert math.isclose(0.046458 / 0.032786, 1.417, rel_tol=1e-3)


def test_bound_does_not_state_a_cached_value_as_the_best(plant: Plant, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """Issue 26 item 5: `bound` on a planted, self-consistent cache entry (the Table 5 design
    as a bound, comfort 0.461) printed "the best comfort any linear state feedback ... can
    reach is" that value; it now says the cache says so, and that it is not checked."""
    from tests.helpers import cli

    cache = tmp_path / "c.json"
    yardstick._write_cache(yardstick.fingerprint(plant), _design_as_bound(plant).to_dict(),
                           cache)
    p = cli("bound", env={**__import__("os").environ, "HALFCAR_BOUND_CACHE": str(cache)})
    assert p.returncode == 0, p.stderr
    line = next(x for x in p.stdout.splitlines() if "can reach is" in x)
    assert line.startswith("scenario paper: the cache says the best comfort")
    assert "not checked here (--no-cache solves it again)" in line
