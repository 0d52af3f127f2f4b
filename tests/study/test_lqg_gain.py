"""The LQG gain task: a sampled LQG controller's regulator gain searched directly, its
scenario's filter and ``[lqg]`` structure kept (issue 29 item 4, issue 28's fixed-structure
reference).

Checked against what does not share its code: the controller of the weights' own gain is the
weights' controller to rounding; the forward-difference Jacobian (disk margin at the start's
dips) against central differences of the full measure; the solve's result re-measured from
its record, feasible, and its comfort against a time-domain simulation of the sampled loop."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.scenario import Weights, load_scenario
from halfcar_tune.model.vehicle import STATES
from halfcar_tune.output.weights_file import read_weights_file, write_weights_file
from halfcar_tune.study.engine.gain_refine import lqg_start
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.design_spec import gain_record_spec
from halfcar_tune.study.problem.gain_solve import lqg_plant_solver, solve_gain

# a feasible design of a 200-trial paper-sensors run (seed 0, trial 192): comfort 0.6606,
# its disk margin on its limit
START = Weights(x=0.8100540940114569, theta=0.8787744552791782, xp1=0.9584314696500199,
                xp2=4.667094562136576, xt1=0.43011639780945865, xt2=3.171790400378496,
                xp1_acc=1.001403781514457, xp2_acc=1.3590616594067755, f1=1.1902465162126477,
                f2=8.282252155544764)


@pytest.fixture(scope="module")
def sensors_plant():
    return prepare(load_scenario("paper-sensors"))


@pytest.mark.parametrize("whole", [False, True])
def test_the_weights_own_regulator_gives_the_weights_controller(sensors_plant,
                                                                whole: bool) -> None:
    """``lqg_controller`` of the regulator gain of the weights' controller (a GainSpec, over
    the regulated state or embedded in the whole design state with zeros, as the gain task
    starts) is the weights' controller: the same matrices to 1e-12 relative, so an LQG gain
    design is the same filter and structure with another regulator."""
    sp = objectives.sampled_plant(sensors_plant)
    c0 = objectives.lqg_controller(sensors_plant, "adm", START, sp)
    K = lqg_start(sp, c0.K) if whole else c0.K
    names = objectives.design_state_names(sp) if whole else ()
    assert len(names) in (0, 23) and names[:13] in ((), (*STATES, "road"))
    spec = GainSpec(K, np.eye(2), "lqg", names)
    c1 = objectives.lqg_controller(sensors_plant, "adm", spec, sp)
    for name in ("A", "B", "C", "D", "command_input"):
        a, b = getattr(c0, name), getattr(c1, name)
        assert np.abs(a - b).max() <= 1e-12 * max(np.abs(a).max(), 1.0), name
    m0 = objectives.measure_lqg(sensors_plant, "adm", START)
    m1 = objectives.measure_lqg(sensors_plant, "adm", spec)
    assert m1.comfort == pytest.approx(m0.comfort, rel=1e-10)
    assert m1.constraints == pytest.approx(m0.constraints, rel=1e-8, abs=1e-10)


def test_a_regulator_of_another_design_state_is_refused(sensors_plant) -> None:
    sp = objectives.sampled_plant(sensors_plant)
    K = lqg_start(sp, objectives.lqg_controller(sensors_plant, "adm", START, sp).K)
    names = list(objectives.design_state_names(sp))
    names[13] = "delay0"
    with pytest.raises(ParameterError, match="not the design state"):
        objectives.lqg_controller(sensors_plant, "adm",
                                  GainSpec(K, np.eye(2), "lqg", tuple(names)), sp)


def test_a_state_gain_is_not_an_lqg_regulator(sensors_plant) -> None:
    c0 = objectives.lqg_controller(sensors_plant, "adm", START)
    with pytest.raises(ParameterError, match="state-feedback gain"):
        objectives.lqg_controller(sensors_plant, "adm", GainSpec(c0.K, np.eye(2)))
    with pytest.raises(ParameterError, match="not a state feedback"):
        objectives.measure(sensors_plant, "adm", GainSpec(c0.K, np.eye(2), "lqg"))
    with pytest.raises(ParameterError, match=r"2 x 23 .* or 2 x 12"):
        objectives.lqg_controller(sensors_plant, "adm",
                                  GainSpec(np.zeros((2, 14)), np.eye(2), "lqg"))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_lqg_jacobian_is_the_full_measures_forward_difference(sensors_plant,
                                                                   seed: int) -> None:
    """The forward differences of :func:`lqg_plant_solver` (the disk margin at the start's
    dips alone) along three random directions against forward differences of the full
    measure (the margin on its whole grid) at the same step: every part and every constraint
    but the disk margin to 1e-6 of the largest of its kind (the same computation), the disk
    margin's to 2 % (its dip moves, to second order); and the parts against central
    differences to 15 % of the largest (first order: the comfort of a loop at its disk-margin
    limit is strongly curved, 10 % measured)."""
    from halfcar_tune.study.problem.gain_solve import LQG_FD_STEP

    measure, sensitivity, design_gain = lqg_plant_solver(sensors_plant, "raw")
    sp = objectives.sampled_plant(sensors_plant)
    K0 = lqg_start(sp, objectives.lqg_controller(sensors_plant, "adm", START, sp).K)
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(3, *K0.shape)) * np.maximum(np.abs(K0), 1e-3 * np.abs(K0).max())
    c = design_gain(K0, np.eye(2))
    m = measure(c)
    assert m is not None
    s = sensitivity(c, dirs)
    assert s.constraints == m.constraints
    h = LQG_FD_STEP
    names = list(s.constraints)
    dm = names.index("disk_margin")
    for j in range(dirs.shape[0]):
        up = measure(design_gain(K0 + h * dirs[j], np.eye(2)))
        dn = measure(design_gain(K0 - h * dirs[j], np.eye(2)))
        assert up is not None and dn is not None
        for k in objectives.OBJECTIVES:
            fw = (np.array(up.parts[k]) - np.array(m.parts[k])) / h
            np.testing.assert_allclose(s.parts_jacobian[k][:, j], fw, rtol=0,
                                       atol=1e-6 * np.abs(fw).max())
            central = (np.array(up.parts[k]) - np.array(dn.parts[k])) / (2 * h)
            np.testing.assert_allclose(s.parts_jacobian[k][:, j], central, rtol=0,
                                       atol=0.15 * np.abs(central).max())
        fw_c = np.array([(up.constraints[n] - m.constraints[n]) / h for n in names])
        keep = np.arange(len(names)) != dm
        np.testing.assert_allclose(s.constraints_jacobian[keep, j], fw_c[keep], rtol=0,
                                   atol=1e-6 * np.abs(fw_c[keep]).max())
        assert s.constraints_jacobian[dm, j] == pytest.approx(fw_c[dm], rel=0.02)


@pytest.mark.slow
def test_the_lqg_gain_solve_beats_its_start_and_meets_every_limit(sensors_plant,
                                                                  tmp_path: Path) -> None:
    """Two short stages from a feasible design on its disk-margin limit: the solve ends
    below 0.9 x its start; its gain, handed back through a trial record and a weights
    file, is re-measured feasible with the same comfort (1e-12); the x90 it reports agree
    with a time-domain simulation of the sampled loop with the sensors' noise (everything
    nonlinear off: within 3 standard errors over 4 roads of 100 s plus 1.5 %, as the
    simulation's own test)."""
    import math

    from halfcar_tune.compute.lqg_statistics import evaluate_lqg
    from halfcar_tune.compute.nonlinear import Nonlinearities
    from halfcar_tune.compute.nonlinear_sampled import simulate_sampled
    from halfcar_tune.model.road import generate_profile, resample_profile

    measure, sensitivity, design_gain = lqg_plant_solver(sensors_plant, "raw")
    sp = objectives.sampled_plant(sensors_plant)
    K0 = lqg_start(sp, objectives.lqg_controller(sensors_plant, "adm", START, sp).K)
    r = solve_gain(K0, np.eye(2), measure, sensitivity, design_gain,
                   stages=((0.02, 25), (0.002, 10)))
    assert r.K is not None
    assert r.value < 0.9 * r.start_value
    record = GainSpec(r.K, np.eye(2), "lqg", objectives.design_state_names(sp)).to_record()
    spec = gain_record_spec(json.loads(json.dumps(record)), "test")
    assert spec.controller == "lqg"
    m = objectives.measure(sensors_plant, "adm", spec, controller="lqg")
    assert m.feasible
    assert m.comfort == pytest.approx(r.value, rel=1e-12)
    path = write_weights_file(tmp_path / "w.json", spec, {"trial": 1})
    back = read_weights_file(path, sensors_plant.car)
    assert back.controller == "lqg" and np.array_equal(back.K, spec.K)
    assert back.states == objectives.design_state_names(sp)
    ctrl = objectives.lqg_controller(sensors_plant, "adm", back, sp)
    exact = evaluate_lqg(sp, ctrl).x90
    assert exact["xp2_acc"] == pytest.approx(m.x90["xp2_acc"], rel=1e-12)
    rng = np.random.default_rng(7)
    T = sp.sample_time
    runs = []
    for _ in range(4):
        fine = generate_profile(sensors_plant.scenario.road,
                                wheelbase=sensors_plant.car.params.wheelbase, duration=100.0,
                                dt=T / 16, rng=rng)
        res = simulate_sampled(sensors_plant, ctrl, sp, resample_profile(fine, T / 4), rng=rng,
                               switches=Nonlinearities.none(), settle=10.0, record_every=4)
        assert not res.diverged
        runs.append(res.x90())
    for v in ("xp1_acc", "xp2_acc", "f1", "f2", "travel1", "travel2"):
        values = np.array([x[v] for x in runs])
        se = values.std(ddof=1) / math.sqrt(values.size)
        assert abs(values.mean() - exact[v]) <= 3 * se + 0.015 * exact[v], v


@pytest.mark.parametrize("record, message", [
    ({"K": [[0.0] * 23] * 2, "R": [[1, 0], [0, 1]], "controller": "pid"}, "controller"),
    ({"K": [[0.0] * 23] * 2, "R": [[1, 0], [0, 1]], "controller": "lqg",
      "states": ["x"] * 22}, "22 states for 23"),
    ({"K": [[0.0] * 23] * 2, "R": [[1, 0], [0, 1]], "controller": "lqg", "states": [1] * 23},
     "list of names"),
    ({"K": [[0.0] * 23] * 2, "R": [[1, 0], [0, 1]]}, "2 x 12"),
])
def test_a_bad_lqg_gain_record_is_refused(record, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        GainSpec.from_record(record)


def test_a_weights_file_whose_q_is_not_the_matched_weighting_is_refused(sensors_plant,
                                                                          tmp_path: Path
                                                                          ) -> None:
    sp = objectives.sampled_plant(sensors_plant)
    K = lqg_start(sp, objectives.lqg_controller(sensors_plant, "adm", START, sp).K)
    spec = GainSpec(K, np.eye(2) * 1e-6, "lqg", objectives.design_state_names(sp))
    path = write_weights_file(tmp_path / "w.json", spec)
    data = json.loads(path.read_text())
    data["Q"][0][0] *= 1.01
    path.write_text(json.dumps(data))
    with pytest.raises(ParameterError, match="Q is not the matched weighting"):
        read_weights_file(path, sensors_plant.car)
    data["states"] = [*data["states"][1:], "x"]
    path.write_text(json.dumps(data))
    with pytest.raises(ParameterError, match="states must name its columns"):
        read_weights_file(path, sensors_plant.car)


@pytest.mark.slow
def test_an_lqg_study_hands_back_its_regulator_gain(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A 30-trial ``paper-sensors`` run (the gain task in two short stages): one gain trial,
    planned after the weights' comfort solve, better than its start, meeting every limit,
    stored as an LQG regulator over the design state; re-measured from its record to 1e-12;
    ``verify --study-name --trial`` runs it as the sampled LQG controller and ``controller``
    exports it (the exported law's x90 are the stored ones)."""
    from halfcar_tune.study.engine import gain_refine
    from halfcar_tune.study.engine.search import tune
    from halfcar_tune.study.problem.design_spec import trial_spec
    from halfcar_tune.study.problem.local_solve import GAIN
    from tests.helpers import cli

    monkeypatch.setattr(gain_refine, "LQG_STAGES", ((0.02, 20), (0.002, 6)))
    monkeypatch.setenv("HALFCAR_NO_VERIFY", "1")
    url = f"sqlite:///{tmp_path / 's.db'}"
    study = tune(30, scenario="paper-sensors", storage=url, study_name="lg").study
    gains = [t for t in study.trials if t.user_attrs.get("refine_kind") == GAIN]
    assert len(gains) == 1
    t = gains[0]
    start = study.trials[t.user_attrs["refined_from"]]
    assert start.user_attrs["refine_kind"] == "comfort"
    assert t.values[0] < 0.95 * start.values[0]
    assert all(v <= 0 for v in t.constraints.values())
    spec = trial_spec(t)
    assert isinstance(spec, GainSpec) and spec.controller == "lqg"
    assert spec.K.shape == (2, 23) and spec.states[12:14] == ("road", "pade0")
    plant = prepare(load_scenario("paper-sensors"))
    m = objectives.measure(plant, "adm", spec, controller="lqg")
    assert m.comfort == pytest.approx(t.values[0], rel=1e-12)
    r = cli("verify", "--study-name", "lg", "--storage", url, "--trial", str(t.number),
            "--no-tolerances", "--no-events", "--realisations", "2", "--duration", "20")
    assert r.returncode in (0, 1), r.stderr
    assert "sampled LQG controller of its 7 sensors" in r.stdout
    out = tmp_path / "ctrl"
    r = cli("controller", "--study-name", "lg", "--storage", url, "--trial", str(t.number),
            "--no-fmu", "--out", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "controller.json").read_text())
    assert data["design"]["controller"] == "lqg"
    assert data["x90"]["xp2_acc"] == pytest.approx(t.user_attrs["x90"]["xp2_acc"], rel=1e-9)


def test_the_lqg_weights_jacobian_is_the_full_measures_forward_difference(sensors_plant
                                                                          ) -> None:
    """:func:`objectives.measure_lqg_sensitivity` (the refinement's LQG gradient, the disk
    margin at the point's dips alone) against forward differences of the full measure along
    the ten log10 weights at the same step: every part and every constraint but the disk
    margin to 1e-6 of the largest of its kind, the disk margin's to 2 % (its dip moves)."""
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    h = 1e-4
    s = objectives.measure_lqg_sensitivity(sensors_plant, "adm", START, step=h)
    m = objectives.measure_lqg(sensors_plant, "adm", START)
    assert s.constraints == m.constraints and s.evaluations == 10
    names = list(s.constraints)
    dm = names.index("disk_margin")
    values = START.as_dict()
    for j, v in enumerate(TABLE3_VARIABLES):
        up = objectives.measure_lqg(sensors_plant, "adm",
                                    Weights(**{**values, v: values[v] * 10.0 ** h}))
        for k in objectives.OBJECTIVES:
            fw = (np.array(up.parts[k]) - np.array(m.parts[k])) / h
            np.testing.assert_allclose(s.parts_jacobian[k][:, j], fw, rtol=0,
                                       atol=1e-6 * np.abs(fw).max() + 1e-12)
        fw_c = np.array([(up.constraints[n] - m.constraints[n]) / h for n in names])
        keep = np.arange(len(names)) != dm
        np.testing.assert_allclose(s.constraints_jacobian[keep, j], fw_c[keep], rtol=0,
                                   atol=1e-6 * np.abs(fw_c[keep]).max())
        assert s.constraints_jacobian[dm, j] == pytest.approx(fw_c[dm], rel=0.02, abs=1e-3), v
