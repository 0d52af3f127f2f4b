"""The speed schedule of an LQG export (halfcar_tune.model.schedule): what the verification
runs is what ``controller`` writes. The design is the stored LQG gain design of a 200-trial
``paper-sensors`` run (tests/data/lqg_gain_design.json); without the schedule (its 20 m/s
controller alone) it passes 11 of the 26 toleranced cars, with it 26.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune import load_controller
from halfcar_tune.compute.controller_law import ControllerLaw
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.tolerance import check_tolerances, gain_draws, model_draws
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.output.schedule_file import SCHEDULE_FORMAT
from halfcar_tune.output.weights_file import weights_record
from halfcar_tune.study.problem.objectives import lqg_controller, sampled_plant, speed_schedule
from tests.helpers import cli

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("controller_export")]

DATA = Path(__file__).parents[1] / "data"


def _spec() -> GainSpec:
    return GainSpec.from_record(json.loads((DATA / "lqg_gain_design.json").read_text()))


def _response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, T: float,
              f: float) -> np.ndarray:
    z = np.exp(2j * np.pi * f * T)
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D


def _law_response(law: ControllerLaw, f: float) -> np.ndarray:
    """The exported law without its clip: ``A = A0 + G C``, ``B = B0 + G D``."""
    return _response(law.A0 + law.G @ law.C, law.B0 + law.G @ law.D, law.C, law.D,
                     law.sample_time, f)


def _ctrl_response(c: LqgController, f: float) -> np.ndarray:
    return _response(c.A, c.B, c.C, c.D, c.sample_time, f)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("schedule")
    wf = tmp / "weights.json"
    wf.write_text(json.dumps(weights_record(_spec())))
    out = tmp / "out"
    p = cli("controller", "--scenario", "paper-sensors", "--weights-file", str(wf),
            "--no-fmu", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out, p.stdout


def test_the_index_names_every_table_speed_and_its_folder(exported) -> None:
    out, stdout = exported
    data = json.loads((out / "schedule.json").read_text())
    assert data["format"] == SCHEDULE_FORMAT and data["step"] == 1.0
    assert data["nominal_speed"] == 20.0
    assert [e["speed"] for e in data["speeds"]] == [float(v) for v in range(15, 26)]
    for e in data["speeds"]:
        folder = out / e["folder"]
        meta = json.loads((folder / "controller.json").read_text())
        assert meta["design"]["speed"] == e["speed"]
    assert "switch" in data["not_verified"]
    assert "wrote the speed schedule: 11 controllers, 15 to 25 m/s" in stdout


@pytest.mark.parametrize(("speed", "table"), [(15.3, 15), (18.6, 19), (24.5, 25)])
def test_each_folder_is_the_controller_the_verification_runs_there(exported, speed: float,
                                                                   table: int) -> None:
    """The law of the folder of the nearest table speed (its balanced realisation read back
    from controller.json) has the frequency response of the controller the tolerance check
    runs on a car at ``speed``, to 1e-6 relative, and differs from the nominal's."""
    out, _ = exported
    plant = prepare("paper-sensors")
    ctrl = speed_schedule(plant, "adm", _spec())(speed)
    folder = out / f"speed-{table}"  # the nearest, a tie to the faster
    law = load_controller(folder / "controller.json")
    nominal = load_controller(out / "controller.json")
    for f in (0.5, 2.0, 10.0, 60.0):
        want = _ctrl_response(ctrl, f)
        got = _law_response(law, f)
        assert np.abs(got - want).max() <= 1e-6 * np.abs(want).max(), f
        assert np.abs(_law_response(nominal, f) - want).max() > 1e-3 * np.abs(want).max()


def test_the_schedule_is_what_makes_the_design_pass_its_tolerances() -> None:
    """On the 26 cars of the verification (seed 0): the 20 m/s controller alone passes 11,
    the schedule 26 (measured; docs/export.md)."""
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    spec = _spec()
    ctrl = lqg_controller(plant, "adm", spec, sp)
    draws = gain_draws() + model_draws(np.random.default_rng(0), 20, ctrl.B.shape[1])
    alone = check_tolerances(plant, draws, controller=(sp, ctrl))
    scheduled = check_tolerances(plant, draws, controller=(sp, ctrl),
                                 schedule=speed_schedule(plant, "adm", spec))
    assert alone.passed == 11 and scheduled.passed == 26


def test_an_export_without_the_schedule_removes_an_earlier_table(tmp_path: Path) -> None:
    """``--no-schedule`` into a folder holding an earlier export's table: the index and the
    speed folders it lists that hold an export's files alone are removed and named; one
    holding a file of the user's stays, with a warning; a folder the index names outside
    the table's pattern (``../outside``) is not followed; a warning says the controller is
    one speed's."""
    out = tmp_path / "out"
    outside = tmp_path / "outside"
    for d in (out / "speed-21", out / "speed-22", outside):
        d.mkdir(parents=True)
        (d / "controller.json").write_text("{}\n")
    (out / "speed-22" / "notes.txt").write_text("mine\n")
    (out / "schedule.json").write_text(json.dumps({
        "format": "halfcar-tune-schedule/1", "speeds": [
            {"speed": 21.0, "folder": "speed-21"}, {"speed": 22.0, "folder": "speed-22"},
            {"speed": 23.0, "folder": "../outside"}]}))
    p = cli("controller", "--scenario", "paper-sensors", "--no-fmu", "--no-schedule",
            "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert not (out / "schedule.json").exists() and not (out / "speed-21").exists()
    assert (out / "speed-22" / "notes.txt").exists() and (outside / "controller.json").exists()
    assert "removed the earlier export's speed-21/, schedule.json" in p.stdout
    assert "left the earlier export's speed-22 (it holds other files)" in p.stderr
    assert "warning: --no-schedule: this controller is designed for 20 m/s alone" in p.stderr
