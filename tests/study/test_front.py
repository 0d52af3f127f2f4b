"""Hypervolume: closed-form boxes, the history, and what a study stores."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.front import FrontQuality, hypervolume, hypervolume_history


def test_single_points_and_unions_of_boxes() -> None:
    assert hypervolume([[0.5, 0.5, 0.5]]) == pytest.approx(0.125)
    # two boxes [a,1]^3 overlapping: inclusion-exclusion
    a, b = np.array([0.2, 0.6, 0.4]), np.array([0.5, 0.1, 0.7])
    vol = np.prod(1 - a) + np.prod(1 - b) - np.prod(1 - np.maximum(a, b))
    assert hypervolume([a, b]) == pytest.approx(vol, rel=1e-12)
    assert hypervolume([]) == 0.0
    assert hypervolume([[1.2, 0.1, 0.1], [np.nan, 0.1, 0.1]]) == 0.0  # beyond the reference
    assert hypervolume([a, a, a]) == pytest.approx(np.prod(1 - a))  # duplicates count once


def test_monte_carlo_agrees() -> None:
    """The volume dominated by 30 random points, against a seeded Monte Carlo estimate."""
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        pts = 0.3 + 0.7 * rng.random((30, 3))
        samples = rng.random((200_000, 3))
        dominated = np.zeros(len(samples), bool)
        for p in pts:
            dominated |= np.all(samples >= p, axis=1)
        mc = dominated.mean()
        se = np.sqrt(mc * (1 - mc) / len(samples))
        assert abs(hypervolume(pts) - mc) < 4 * se


def test_history_is_the_running_hypervolume() -> None:
    rng = np.random.default_rng(3)
    pts = rng.random((40, 3))
    feas = rng.random(40) < 0.7
    h = hypervolume_history(pts, feas)
    assert np.all(np.diff(h) >= -1e-15)
    for k in (0, 9, 25, 39):
        assert h[k] == pytest.approx(hypervolume(pts[: k + 1][feas[: k + 1]]), rel=1e-12)
    assert list(itertools.accumulate(h, max)) == list(h)


def test_the_study_stores_its_hypervolume(tmp_path: Path) -> None:
    r = tune(60, storage=f"sqlite:///{tmp_path / 's.db'}", study_name="h")
    q = FrontQuality.of(r.study)
    assert r.quality == q and q.hypervolume is not None and q.hypervolume > 0
    assert r.study.user_attrs["hypervolume"] == pytest.approx(q.hypervolume, rel=1e-12)
    feas = [t.values for t in r.study.trials
            if all(v <= 0 for v in t.constraints.values())]
    assert q.hypervolume == pytest.approx(hypervolume(feas), rel=1e-12)
    inner = sum(t.user_attrs.get("evaluations", 0) for t in r.study.trials)
    unused = sum(v.get("evaluations", 0) for k, v in r.study.user_attrs.items()
                 if k.startswith("refine:"))  # solves that found nothing better
    assert q.evaluations == len(r.study.trials) + inner + unused
    assert q.refined == sum("refine_key" in t.user_attrs for t in r.study.trials) > 0
