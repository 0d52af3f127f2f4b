"""Weights files: a gain design written and read back exactly, a user's full weighting
designed by the Riccati solver, every inconsistency refused with a one-line error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import evaluate_design, make_design
from halfcar_tune.compute.weighting import GainSpec, gain_design
from halfcar_tune.errors import ParameterError
from halfcar_tune.output.weights_file import (
    FORMAT,
    read_weights_file,
    weights_record,
    write_weights_file,
)
from tests.helpers import cli


@pytest.fixture(scope="module")
def spec(plant) -> GainSpec:
    d = make_design(plant, "adm", plant.scenario.weights)
    return GainSpec(d.K * 1.1, d.problem.R)  # a gain that no ten weights give


def test_a_written_file_reads_back_as_its_gain(plant, spec, tmp_path: Path) -> None:
    path = write_weights_file(tmp_path / "w.json", spec, {"trial": 7})
    data = json.loads(path.read_text())
    assert data["format"] == FORMAT and data["trial"] == 7
    K = np.array(data["K"])
    Q, R, N = (np.array(data[k]) for k in "QRN")
    np.testing.assert_allclose(Q, K.T @ R @ K, rtol=1e-12)
    np.testing.assert_allclose(N, K.T @ R, rtol=1e-12)
    back = read_weights_file(path, plant.car)
    np.testing.assert_array_equal(back.K, spec.K)


def test_a_full_weighting_of_ones_own_is_designed(plant, tmp_path: Path) -> None:
    """Bryson's Q, R, N of Table 5, written without K: the file's design is Table 5 ADM."""
    d = make_design(plant, "adm", plant.scenario.weights)
    rec = {"format": FORMAT, "Q": d.problem.Q.tolist(), "R": d.problem.R.tolist(),
           "N": d.problem.N.tolist()}
    (tmp_path / "own.json").write_text(json.dumps(rec))
    got = read_weights_file(tmp_path / "own.json", plant.car)
    np.testing.assert_allclose(got.K, d.K, rtol=1e-8, atol=1e-8 * np.abs(d.K).max())


@pytest.mark.parametrize("edit, match", [
    (lambda r: r.update(format="x"), "not a weights file"),
    (lambda r: r.update(K=(np.array(r["K"]) * 1.01).tolist()), "not the LQR gain"),
    (lambda r: r.update(R=[[1.0, 0.0], [0.0, 0.0]]), "positive definite"),
    (lambda r: r.update(Q=[[1.0]]), "Q must be 12 x 12"),
    (lambda r: r.update(states=["a"] * 12), "states are not this model's"),
    (lambda r: [r.pop(k) for k in ("Q", "N", "K")], "give K, or the weighting"),
])
def test_an_inconsistent_file_is_refused(plant, spec, tmp_path: Path, edit, match) -> None:
    rec = weights_record(spec)
    edit(rec)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(rec))
    with pytest.raises(ParameterError, match=match):
        read_weights_file(path, plant.car)


def test_evaluate_takes_a_weights_file(plant, spec, tmp_path: Path) -> None:
    path = write_weights_file(tmp_path / "w.json", spec)
    r = cli("evaluate", "--weights-file", str(path), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["weights"] is None and out["weights_file"] == str(path)
    ev = evaluate_design(plant, gain_design(plant.car, spec.K, spec.R))
    for v in VARIABLES:
        assert out["x90"][v] == pytest.approx(ev.x90[v], rel=1e-12)
    np.testing.assert_allclose(out["gain"]["values"], spec.K, rtol=1e-15)
    for args, match in [
        (["--weights-file", str(tmp_path / "none.json")], "cannot read it"),
        (["--weights-file", str(path), "--weights", "x=2"], "not both"),
        (["--weights-file", str(path), "--method", "passive"], "passive"),
    ]:
        bad = cli("evaluate", *args)
        assert bad.returncode == 2, bad.stderr
        assert match in bad.stderr and "Traceback" not in bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr
